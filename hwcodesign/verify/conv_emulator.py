"""Bit-exact numpy emulator of the fixed-point codebook convolution kernel, with operation and
memory counters; and the dense fixed-point reference of the same layer (the direct kernel's).

:func:`emulate_conv` computes exactly the integer arithmetic of
:mod:`hwcodesign.quantize.fixed_conv` in int64, batched over inputs, with the additions of every
accumulator in the spec's order (the overflow rule is applied after each one).  The counters
grow with the operations it performs (element counts of its array operations), so a test can
hold them against T_vq / T_dl and ``CodebookConv2d.count_multiplications``.

:func:`emulate_dense` is the direct convolution of the same layer in fixed point: the weight
W_hat of the fixed layer (its codewords, or Lambda times atoms, requantized to weight_bits at
their own fractional bits), every tap multiplied (zero padding included), accumulated by the
same ``acc_overflow`` rule over (u, v, n) in that order, bias at Q(I + F_dense), then
``sat((acc >> (I + F_dense - O)), out_bits)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..bitwidth import container_bytes, index_container_bytes
from ..errors import VerifyError
from ..quantize.fixed_conv import FixedConv, frac_for, quantize_values
from ..quantize.scaling import sat, wrap

CONV_COUNTER_KEYS = ("response_macs", "lambda_macs", "output_adds", "bytes_input",
                     "bytes_codebook", "bytes_lambda", "bytes_assign", "bytes_responses",
                     "bytes_output")


@dataclass
class ConvCounters:
    """What the kernel does for the emulated inputs: multiplications of step 1 (responses)
    and step 2 (Lambda), additions of step 3 (taps in the padding add nothing), and the bytes
    it reads from / writes to each memory as it works a plane at a time (every input plane
    once per codeword / atom, every constant once, every response once per addition)."""

    inputs: int = 0
    counts: dict = field(default_factory=lambda: dict.fromkeys(CONV_COUNTER_KEYS, 0))

    @property
    def macs(self) -> int:
        """All multiplications: response_macs + lambda_macs."""
        return self.counts["response_macs"] + self.counts["lambda_macs"]

    def total(self) -> dict:
        return {**self.counts, "macs": self.macs}

    def per_input(self) -> dict:
        """Totals divided by the number of inputs (exact: every input does the same work)."""
        return {k: v // max(1, self.inputs) for k, v in self.total().items()}


def _ovf(v: np.ndarray, fixed: FixedConv) -> np.ndarray:
    spec = fixed.spec
    return sat(v, spec.acc_bits) if spec.acc_overflow == "saturate" else wrap(v, spec.acc_bits)


def check_input(fixed: FixedConv, x) -> np.ndarray:
    """``x`` as int64 (B, N, H, W); a (N, H, W) input becomes a batch of one.  VerifyError when
    its channels or values do not fit the layer and the spec."""
    a = np.asarray(x)
    if a.dtype.kind not in "iu":
        raise VerifyError(f"the fixed-point input must be integers (Q input_frac), got {a.dtype}")
    if a.ndim == 3:
        a = a[None]
    if a.ndim != 4 or a.shape[1] != fixed.in_channels:
        raise VerifyError(f"the input must be (B, {fixed.in_channels}, H, W), got {a.shape}")
    a = a.astype(np.int64)
    bits = fixed.spec.input_bits
    lo, hi = -(1 << (bits - 1)), (1 << (bits - 1)) - 1
    if a.size and (a.min() < lo or a.max() > hi):
        raise VerifyError(f"input values must fit input_bits = {bits} ([{lo}, {hi}])")
    ho, wo = fixed.output_size(a.shape[2], a.shape[3])
    if ho < 1 or wo < 1:
        raise VerifyError(f"input {a.shape[2]}x{a.shape[3]} is smaller than the dilated kernel")
    return a


def responses(fixed: FixedConv, x: np.ndarray, counters: ConvCounters | None = None
              ) -> np.ndarray:
    """Steps 1 and 2: the responses (B, S, K, H, W) int64, Q response_frac."""
    spec = fixed.spec
    b, _, h, w = x.shape
    s, sub = fixed.n_subspaces, fixed.subspace_dim
    xs = x.reshape(b, s, sub, h, w)
    book = fixed.codewords_q if fixed.method == "vq" else fixed.atoms_q  # (S, rows, N')
    acc = np.zeros((b, s, book.shape[1], h, w), np.int64)
    for i in range(sub):  # the dot products, channel after channel
        acc = _ovf(acc + xs[:, :, None, i] * book[None, :, :, i, None, None], fixed)
    y = sat(acc >> np.int64(fixed.response_shift), spec.response_bits)
    if counters is not None:  # the kernel reads every input plane once per row it weighs
        counters.counts["response_macs"] += acc.size * sub
        counters.counts["bytes_input"] += x.size * book.shape[1] * container_bytes(
            spec.input_bits)
        counters.counts["bytes_codebook"] += b * book.size * container_bytes(spec.weight_bits)
    if fixed.method == "vq":
        return y
    acc = np.zeros((b, s, fixed.k, h, w), np.int64)
    rows = np.arange(s)[:, None]
    for a in range(fixed.alpha):  # the alpha slots of every representative, in order
        picked = y[:, rows, fixed.lam_index[:, :, a]]  # (B, S, K, H, W)
        acc = _ovf(acc + fixed.lam_q[None, :, :, a, None, None] * picked, fixed)
    if counters is not None:
        counters.counts["lambda_macs"] += acc.size * fixed.alpha
        counters.counts["bytes_lambda"] += b * fixed.lam_q.size * (
            container_bytes(spec.lam_bits) + index_container_bytes(fixed.dict_size))
    return sat(acc >> np.int64(fixed.lam_frac), spec.response_bits)


def emulate_conv(fixed: FixedConv, x, counters: ConvCounters | None = None) -> np.ndarray:
    """The kernel's output (B, M, HO, WO) int32, Q out_frac, for integer inputs ``x``
    (B, N, H, W) or (N, H, W) (then B = 1), Q input_frac.  ``counters``, if given, is filled
    with what the hardware does."""
    spec = fixed.spec
    x = check_input(fixed, x)
    b, _, h, w = x.shape
    ho, wo = fixed.output_size(h, w)
    r = responses(fixed, x, counters)
    top, bottom, left, right = fixed.pad
    r = np.pad(r, ((0, 0), (0, 0), (0, 0), (top, bottom), (left, right)))
    (kh, kw), (sh, sw), (dh, dw) = fixed.kernel_size, fixed.stride, fixed.dilation
    s, m = fixed.n_subspaces, fixed.out_channels
    acc = np.broadcast_to(sat(fixed.bias_q, spec.acc_bits)[None, :, None, None],
                          (b, m, ho, wo)).copy()
    adds = 0
    for u in range(kh):
        for v in range(kw):
            window = r[:, :, :, u * dh: u * dh + sh * (ho - 1) + 1: sh,
                       v * dw: v * dw + sw * (wo - 1) + 1: sw]  # (B, S, K, HO, WO)
            plug = fixed.assignments[:, (u * kw + v) * m: (u * kw + v + 1) * m]  # (S, M)
            for si in range(s):  # a zero (padding) response changes no accumulator
                acc = _ovf(acc + window[:, si, plug[si]], fixed)
            # the kernel skips the taps in the padding: only the others are additions
            rows = _inside(ho, sh, u * dh - top, h)
            cols = _inside(wo, sw, v * dw - left, w)
            adds += b * m * s * rows * cols
    out = sat(acc >> np.int64(fixed.out_shift), spec.out_bits)
    if counters is not None:
        counters.inputs += b
        counters.counts["output_adds"] += adds
        counters.counts["bytes_assign"] += (b * fixed.assignments.size
                                             * index_container_bytes(fixed.k))
        counters.counts["bytes_responses"] += adds * container_bytes(spec.response_bits)
        counters.counts["bytes_output"] += out.size * container_bytes(spec.out_bits)
    return out.astype(np.int32)


def _inside(n_out: int, stride: int, offset: int, size: int) -> int:
    """How many of i = o * stride + offset, o < n_out, lie in 0 .. size-1."""
    i = np.arange(n_out) * stride + offset
    return int(((i >= 0) & (i < size)).sum())


@dataclass
class DenseFixed:
    """The direct convolution's integers: ``weight_q`` (M, N, kh, kw) Q ``weight_frac``
    (weight_bits), ``bias_q`` (M,) Q(input_frac + weight_frac), and the output shift."""

    weight_q: np.ndarray
    weight_frac: int
    bias_q: np.ndarray
    out_shift: int


def dense_fixed(fixed: FixedConv) -> DenseFixed:
    """The dense fixed-point twin of ``fixed`` (see the module notes)."""
    spec = fixed.spec
    weight = fixed.dense_weight()
    frac = frac_for(weight, spec.weight_bits, "dense weights (weight_bits)")
    shift = spec.input_frac + frac - spec.out_frac
    if not 0 <= shift <= 31:
        raise VerifyError(f"the dense twin's output shift {shift} is outside 0..31")
    bias = fixed.bias_q.astype(np.float64) / float(1 << spec.response_frac)
    bias_q = quantize_values(bias, spec.input_frac + frac, spec.acc_bits)
    return DenseFixed(quantize_values(weight, frac, spec.weight_bits), frac, bias_q, shift)


def emulate_dense(fixed: FixedConv, x, dense: DenseFixed | None = None,
                  counters: ConvCounters | None = None) -> np.ndarray:
    """The direct convolution of ``fixed``'s dense twin on integer inputs (B, M, HO, WO) int32,
    Q out_frac: what the direct kernel of the benchmark computes.  ``counters`` gets its
    multiplications as ``response_macs`` (every tap, zero padding included)."""
    spec = fixed.spec
    dense = dense or dense_fixed(fixed)
    x = check_input(fixed, x)
    b, n, h, w = x.shape
    ho, wo = fixed.output_size(h, w)
    top, bottom, left, right = fixed.pad
    xp = np.pad(x, ((0, 0), (0, 0), (top, bottom), (left, right)))
    (kh, kw), (sh, sw), (dh, dw) = fixed.kernel_size, fixed.stride, fixed.dilation
    m = fixed.out_channels
    acc = np.broadcast_to(dense.bias_q[None, :, None, None], (b, m, ho, wo)).copy()
    for u in range(kh):
        for v in range(kw):
            window = xp[:, :, u * dh: u * dh + sh * (ho - 1) + 1: sh,
                        v * dw: v * dw + sw * (wo - 1) + 1: sw]  # (B, N, HO, WO)
            for c in range(n):
                acc = _ovf(acc + window[:, c, None] * dense.weight_q[None, :, c, u, v, None, None],
                           fixed)
                if counters is not None:
                    counters.counts["response_macs"] += acc.size
    if counters is not None:
        counters.inputs += b
    return sat(acc >> np.int64(dense.out_shift), spec.out_bits).astype(np.int32)


def to_float(z_q: np.ndarray, frac: int) -> np.ndarray:
    """Fixed-point values (Q ``frac``) as float64."""
    return np.asarray(z_q, dtype=np.float64) / float(1 << frac)
