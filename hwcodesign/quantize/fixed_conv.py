"""The fixed-point codebook convolution: a VQ or DL :class:`~hwcodesign.cnn.layers.CodebookConv2d`
as integers, its quantization spec (:class:`ConvQuantSpec`, YAML) and the arithmetic that the
emulator (:mod:`hwcodesign.verify.conv_emulator`) and the HLS kernel
(:mod:`hwcodesign.emit.hls_conv`) both perform, step by step.

Notation: I = input_frac, F = weight_frac (codewords / atoms), G = lam_frac (Lambda values),
R = response_frac, O = out_frac; ``>>`` is an arithmetic right shift (floor, also on
negatives); ``sat(v, b)`` clamps to the b-bit signed range, ``wrap(v, b)`` keeps the low b bits
(two's complement); ``ovf`` is the accumulators' rule (``acc_overflow``: sat or wrap to
``acc_bits``), applied after *every* addition, so the order of the additions is part of the
spec.  No floats: constants are rounded to nearest (half to even) once, here.  F and G are
chosen per layer as the most fractional bits for which the largest magnitude still fits
``weight_bits`` / ``lam_bits`` (at most 24).

The input X (N channels, H x W, Q I, ``input_bits``), subspace s holding channels
s N' .. s N' + N' - 1; every input position (y, x), with the loop order written out:

  1. responses (VQ: the K_vq codewords ``cw``; DL: the L atoms ``at``), for each row r::

        acc = 0;  for i in 0 .. N'-1:  acc = ovf(acc + X[s N' + i][y][x] * w[s][r][i])
        Y[s][r] = sat(acc >> (I + F - R), response_bits)                        (Q R)

  2. DL only, for each of the K_dl representatives k (its alpha slots in order)::

        acc = 0;  for a in 0 .. alpha-1:  acc = ovf(acc + lam[s][k][a] * Y[s][idx[s][k][a]])
        Rsp[s][k] = sat(acc >> G, response_bits)                                 (Q R)

     VQ: Rsp = Y.
  3. the output, channel m at output position (oy, ox), bias b (Q R, ``sat`` to acc_bits)::

        acc = b[m]
        for u in 0..kh-1, v in 0..kw-1, s in 0..S-1:   (iy, ix = oy sh - top + u dh, ...)
            acc = ovf(acc + Rsp[s][Gamma[s][(u kw + v) M + m]][iy][ix])  if (iy, ix) inside
        Z[m][oy][ox] = sat(acc >> (R - O), out_bits)                             (Q O)

Multiplications: step 1 makes H W N K_vq (VQ) or H W N L_dl (DL), step 2 H W alpha S K_dl:
T_vq = m^2 N K_vq and T_dl = m^2 (N L_dl + alpha S K_dl) of the reference (eqs. 10, 12) with
m^2 = H W, the input positions; step 3 only adds.  The widths make every product and every
sum of an accumulator and a product fit 32 bits, so the kernel computes in int32 and the
emulator in int64 with the same results.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from ..config import Choice, Config, Integer
from ..errors import ConfigError
from .scaling import sat

#: allowed range (inclusive) of every integer field
_RANGES = {
    "input_bits": (2, 16),
    "input_frac": (0, 15),
    "weight_bits": (2, 16),
    "lam_bits": (2, 16),
    "response_bits": (4, 16),
    "response_frac": (0, 15),
    "acc_bits": (8, 32),
    "out_bits": (4, 32),
    "out_frac": (0, 15),
}
_CHOICES = {"acc_overflow": ("saturate", "wrap")}
#: most fractional bits chosen for the codewords / atoms and the Lambda values
MAX_FRAC = 24
#: largest right shift of step 1 (the kernel shifts int32 values)
MAX_SHIFT = 31


@dataclass(frozen=True)
class ConvQuantSpec(Config):
    """Widths (``*_bits``, signed) and fractional bits (``*_frac``) of the fixed-point codebook
    convolution (see the module notes for the arithmetic).

    - ``input_*``: the input activations X.
    - ``weight_bits``: codewords (VQ) or atoms (DL); their fractional bits are chosen per layer.
    - ``lam_bits``: the Lambda coefficients (DL); fractional bits chosen per layer.
    - ``response_*``: the responses Y and R (saturated to ``response_bits``).
    - ``acc_*``: every accumulator (dot products, Lambda sums, output sums) and its overflow
      rule after each addition, ``saturate`` or ``wrap``.
    - ``out_*``: the output Z (saturated to ``out_bits``); ``out_frac <= response_frac``.
    ``input_bits + weight_bits`` and ``lam_bits + response_bits`` are at most 31, so that a
    product and its sum with an accumulator stay within 32 bits.
    """

    input_bits: int = 8
    input_frac: int = 6
    weight_bits: int = 8
    lam_bits: int = 8
    response_bits: int = 16
    response_frac: int = 8
    acc_bits: int = 32
    acc_overflow: str = "saturate"
    out_bits: int = 16
    out_frac: int = 8

    WHAT = "conv quant spec"
    CONSTRAINTS = {**{name: Integer(lo, hi) for name, (lo, hi) in _RANGES.items()},
                   **{name: Choice(options) for name, options in _CHOICES.items()}}

    def check_rules(self) -> None:
        """Products and their sums must fit 32 bits; the output shift must not be negative."""
        self.require(self.input_bits + self.weight_bits <= 31,
                     f"input_bits + weight_bits ({self.input_bits} + {self.weight_bits}) must "
                     "be at most 31 (products in 32 bits)")
        self.require(self.lam_bits + self.response_bits <= 31,
                     f"lam_bits + response_bits ({self.lam_bits} + {self.response_bits}) must "
                     "be at most 31 (products in 32 bits)")
        self.require(self.out_frac <= self.response_frac, f"out_frac ({self.out_frac}) must "
                     f"not exceed response_frac ({self.response_frac})")


@dataclass
class FixedConv:
    """A codebook Conv2d in the integers of a :class:`ConvQuantSpec` (see the module notes).

    Geometry: ``pad`` is (top, bottom, left, right) zero padding; ``stride`` and ``dilation``
    (h, w).  ``assignments`` (S, P*M) is Gamma, row ``j = (u*kw + v)*M + m``.  VQ:
    ``codewords_q`` (S, K, N') Q ``weight_frac``.  DL: ``atoms_q`` (S, L, N') Q ``weight_frac``,
    ``lam_index`` / ``lam_q`` (S, K, alpha), Q ``lam_frac``.  ``bias_q`` (M,) Q response_frac.
    """

    spec: ConvQuantSpec
    method: str
    in_channels: int
    out_channels: int
    kernel_size: tuple[int, int]
    stride: tuple[int, int]
    pad: tuple[int, int, int, int]
    dilation: tuple[int, int]
    subspace_dim: int
    assignments: np.ndarray
    bias_q: np.ndarray
    weight_frac: int
    codewords_q: np.ndarray | None = None
    atoms_q: np.ndarray | None = None
    lam_index: np.ndarray | None = None
    lam_q: np.ndarray | None = None
    lam_frac: int = 0
    has_bias: bool = False

    @property
    def n_subspaces(self) -> int:
        return self.in_channels // self.subspace_dim

    @property
    def kernel_positions(self) -> int:
        return self.kernel_size[0] * self.kernel_size[1]

    @property
    def k(self) -> int:
        """Representatives per subspace: K_vq or K_dl."""
        book = self.codewords_q if self.method == "vq" else self.lam_q
        return int(book.shape[1])

    @property
    def rows(self) -> int:
        """Rows correlated with the input in step 1: K_vq codewords or L_dl atoms."""
        book = self.codewords_q if self.method == "vq" else self.atoms_q
        return int(book.shape[1])

    @property
    def dict_size(self) -> int | None:
        return None if self.method == "vq" else int(self.atoms_q.shape[1])

    @property
    def alpha(self) -> int | None:
        return None if self.method == "vq" else int(self.lam_q.shape[2])

    @property
    def response_shift(self) -> int:
        """Step 1's right shift, I + F - R."""
        return self.spec.input_frac + self.weight_frac - self.spec.response_frac

    @property
    def out_shift(self) -> int:
        """Step 3's right shift, R - O."""
        return self.spec.response_frac - self.spec.out_frac

    def output_size(self, h: int, w: int) -> tuple[int, int]:
        """(HO, WO) of an H x W input."""
        top, bottom, left, right = self.pad
        (kh, kw), (sh, sw), (dh, dw) = self.kernel_size, self.stride, self.dilation
        return ((h + top + bottom - dh * (kh - 1) - 1) // sh + 1,
                (w + left + right - dw * (kw - 1) - 1) // sw + 1)

    def macs(self, h: int, w: int) -> int:
        """Multiplications of one H x W input: T_vq = m^2 N K_vq or T_dl = m^2 (N L + alpha S K)
        with m^2 = H W (eqs. 10 and 12 of the reference)."""
        from ..cnn.codebooks import macs_dl, macs_vq

        if self.method == "vq":
            return macs_vq(h * w, self.in_channels, self.k)
        return macs_dl(h * w, self.in_channels, self.subspace_dim, self.dict_size, self.alpha,
                       self.k)

    def dense_macs(self, h: int, w: int) -> int:
        """Multiplications of the direct convolution (zero taps included): HO WO P M N."""
        ho, wo = self.output_size(h, w)
        return ho * wo * self.kernel_positions * self.out_channels * self.in_channels

    def dense_weight(self) -> np.ndarray:
        """The float weight W_hat (M, N, kh, kw) this fixed layer stands for (from its integers:
        codewords / 2^F, or (Lambda / 2^G) (atoms / 2^F))."""
        s, sub, m = self.n_subspaces, self.subspace_dim, self.out_channels
        kh, kw = self.kernel_size
        if self.method == "vq":
            reps = self.codewords_q / float(1 << self.weight_frac)
        else:
            atoms = self.atoms_q / float(1 << self.weight_frac)
            picked = atoms[np.arange(s)[:, None, None], self.lam_index]  # (S, K, alpha, N')
            reps = np.einsum("ska,skan->skn", self.lam_q / float(1 << self.lam_frac), picked)
        cols = np.take_along_axis(reps, self.assignments[:, :, None], axis=1)  # (S, P*M, N')
        wc = cols.reshape(s, kh, kw, m, sub).transpose(0, 4, 1, 2, 3).reshape(s * sub, kh, kw, m)
        return np.ascontiguousarray(wc.transpose(3, 0, 1, 2))


def frac_for(values: np.ndarray, bits: int, what: str) -> int:
    """The most fractional bits (<= MAX_FRAC) for which every value, rounded, fits ``bits``."""
    peak = float(np.abs(values).max()) if np.size(values) else 0.0
    if not np.isfinite(peak):
        raise ConfigError(f"conv quant spec: the {what} hold NaN or infinite values")
    limit = (1 << (bits - 1)) - 1
    frac = MAX_FRAC
    while frac > -MAX_FRAC and np.rint(peak * 2.0 ** frac) > limit:
        frac -= 1
    if frac < 0:
        raise ConfigError(f"conv quant spec: the {what} reach {peak:.4g}, which {bits} bits "
                          "cannot hold with a fractional part; widen them")
    return frac


def quantize_values(x, frac: int, bits: int) -> np.ndarray:
    """round(x 2^frac) (half to even), saturated to ``bits`` signed bits, as int64."""
    q = np.rint(np.asarray(x, dtype=np.float64) * float(1 << frac))
    return sat(q.astype(np.int64), bits)


def quantize_input(x, spec: ConvQuantSpec) -> np.ndarray:
    """A float input (N, H, W) or (B, N, H, W) as int64, Q input_frac, saturated."""
    return quantize_values(x, spec.input_frac, spec.input_bits)


def _pair(value, name: str) -> tuple[int, int]:
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        value = (int(value), int(value))
    try:
        a, b = (int(v) for v in value)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be an integer or a pair of integers, got "
                          f"{value!r}") from None
    return a, b


def _padding(padding, kernel, dilation, stride) -> tuple[int, int, int, int]:
    if isinstance(padding, str):
        if padding == "valid":
            return (0, 0, 0, 0)
        if padding == "same":
            if stride != (1, 1):
                raise ConfigError("padding='same' needs stride 1")
            th, tw = dilation[0] * (kernel[0] - 1), dilation[1] * (kernel[1] - 1)
            return (th // 2, th - th // 2, tw // 2, tw - tw // 2)
        raise ConfigError(f"padding must be 'same', 'valid', an int or a pair, got {padding!r}")
    if isinstance(padding, (tuple, list)) and len(padding) == 4:
        return tuple(int(p) for p in padding)
    ph, pw = _pair(padding, "padding")
    return (ph, ph, pw, pw)


def quantize_conv(layer_or_codebook, spec: ConvQuantSpec | None = None, *, bias=None,
                  stride=1, padding=0, dilation=1) -> FixedConv:
    """A :class:`FixedConv` of a ``CodebookConv2d`` (its codebook tensors, bias and geometry) or
    of a :class:`~hwcodesign.cnn.codebooks.Codebook` with ``bias`` (M floats or None),
    ``stride``, ``padding`` (int, pair, (top, bottom, left, right), 'same', 'valid') and
    ``dilation``.  Raises ConfigError naming the spec field that cannot hold the layer."""
    from ..cnn.codebooks import Codebook

    spec = spec or ConvQuantSpec()
    if not isinstance(spec, ConvQuantSpec):
        raise ConfigError(f"quantize_conv needs a ConvQuantSpec, got {type(spec).__name__}")
    book, arrays = _codebook_arrays(layer_or_codebook)
    if arrays is not None:  # a CodebookConv2d: its geometry and bias
        layer = layer_or_codebook
        stride, dilation = layer.stride, layer.dilation
        padding = tuple(layer._pad)
        bias = None if layer.bias is None else layer.bias.detach().cpu().double().numpy()
    elif not isinstance(book, Codebook):
        raise ConfigError("quantize_conv needs a CodebookConv2d or a Codebook, got "
                          f"{type(layer_or_codebook).__name__}")
    p = book.params
    s, sub, m = p.n_subspaces, p.subspace_dim, p.out_channels
    kernel = tuple(int(v) for v in p.kernel_size)
    stride, dilation = _pair(stride, "stride"), _pair(dilation, "dilation")
    if min(stride) < 1 or min(dilation) < 1:
        raise ConfigError(f"stride {stride} and dilation {dilation} must be at least 1")
    pad = _padding(padding, kernel, dilation, stride)
    if min(pad) < 0:
        raise ConfigError(f"padding {pad} must not be negative")
    assign = np.asarray(book.assignments, dtype=np.int64)
    if assign.shape != (s, p.kernel_positions * m):
        raise ConfigError(f"codebook assignments have shape {assign.shape}, expected (S, P*M) = "
                          f"{(s, p.kernel_positions * m)}")
    if assign.size and (assign.min() < 0 or assign.max() >= p.k):
        raise ConfigError(f"codebook assignments must index the {p.k} representatives")
    if bias is None:
        bias_q, has_bias = np.zeros(m, np.int64), False
    else:
        b = np.asarray(bias, dtype=np.float64).reshape(-1)
        if b.shape != (m,) or not np.isfinite(b).all():
            raise ConfigError(f"bias must be {m} finite values, got shape {b.shape}")
        bias_q, has_bias = quantize_values(b, spec.response_frac, spec.acc_bits), True
    common = dict(spec=spec, method=p.method, in_channels=p.in_channels, out_channels=m,
                  kernel_size=kernel, stride=stride, pad=pad, dilation=dilation,
                  subspace_dim=sub, assignments=assign, bias_q=bias_q, has_bias=has_bias)
    if p.method == "vq":
        cw = arrays["codewords"] if arrays else np.asarray(book.codewords, np.float64)
        if cw.shape != (s, p.k, sub):
            raise ConfigError(f"codewords have shape {cw.shape}, expected {(s, p.k, sub)}")
        frac = frac_for(cw, spec.weight_bits, "codewords (weight_bits)")
        fixed = FixedConv(**common, weight_frac=frac,
                          codewords_q=quantize_values(cw, frac, spec.weight_bits))
    else:
        atoms = arrays["atoms"] if arrays else np.asarray(book.atoms, np.float64)
        idx = np.asarray(book.lam_index, dtype=np.int64)
        val = arrays["lam_value"] if arrays else np.asarray(book.lam_value, np.float64)
        if atoms.shape != (s, p.dict_size, sub) or idx.shape != (s, p.k, p.alpha) \
                or val.shape != idx.shape:
            raise ConfigError("the DL codebook's atoms / Lambda do not match its parameters")
        if idx.size and (idx.min() < 0 or idx.max() >= p.dict_size):
            raise ConfigError(f"Lambda indices must index the {p.dict_size} atoms")
        frac = frac_for(atoms, spec.weight_bits, "atoms (weight_bits)")
        lam_frac = frac_for(val, spec.lam_bits, "Lambda values (lam_bits)")
        fixed = FixedConv(**common, weight_frac=frac,
                          atoms_q=quantize_values(atoms, frac, spec.weight_bits),
                          lam_index=idx, lam_q=quantize_values(val, lam_frac, spec.lam_bits),
                          lam_frac=lam_frac)
    if not 0 <= fixed.response_shift <= MAX_SHIFT:
        raise ConfigError(f"conv quant spec: input_frac + weight_frac - response_frac = "
                          f"{spec.input_frac} + {fixed.weight_frac} - {spec.response_frac} = "
                          f"{fixed.response_shift} must be in 0..{MAX_SHIFT} for this layer; "
                          "change response_frac or input_frac")
    return fixed


def _codebook_arrays(obj):
    """(codebook, float arrays of the layer's own tensors or None) of a CodebookConv2d or a
    Codebook; the layer's tensors are what its forward pass uses."""
    from ..cnn.layers import CodebookConv2d

    if not isinstance(obj, CodebookConv2d):
        from ..cnn.layers import _CodebookLayer

        if isinstance(obj, _CodebookLayer):
            raise ConfigError(f"only CodebookConv2d layers have a fixed-point kernel, got "
                              f"{type(obj).__name__}")
        return obj, None
    p = obj.params
    s, sub = p.n_subspaces, p.subspace_dim
    arrays = {}
    if p.method == "vq":
        arrays["codewords"] = obj.codewords.detach().cpu().double().numpy().reshape(s, p.k, sub)
    else:
        arrays["atoms"] = obj.atoms.detach().cpu().double().numpy().reshape(s, p.dict_size, sub)
        # (alpha, S*K) -> (S, K, alpha)
        arrays["lam_value"] = (obj.lam_value.detach().cpu().double().numpy()
                               .reshape(p.alpha, s, p.k).transpose(1, 2, 0))
    return obj.codebook, arrays


def load_checkpoint_layer(path: str | os.PathLike, layer: str | None = None):
    """(name, Codebook, bias or None, geometry) of one codebook Conv2d of a stage-wise
    checkpoint (``checkpoint.pt`` of :mod:`hwcodesign.cnn.stagewise`, read with
    ``torch.load(weights_only=True)``).  ``layer`` may be left out when the checkpoint holds one
    codebook layer.  ModelFormatError for an unreadable file, ConfigError for a missing layer
    (naming those it holds) or one that is not a Conv2d."""
    from pathlib import Path

    from ..cnn.stagewise import checkpoint_codebook, read_checkpoint
    from ..errors import ModelFormatError

    p = Path(path)
    state = read_checkpoint(p)
    try:
        books, arrays, model = state["meta"]["codebooks"], state["codebooks"], state["model"]
    except (KeyError, TypeError) as exc:
        raise ModelFormatError(f"{p}: not a readable stage-wise checkpoint ({exc})") from None
    if not isinstance(books, dict) or not books:
        raise ConfigError(f"{p}: the checkpoint holds no codebook layer")
    if layer is None:
        if len(books) != 1:
            raise ConfigError(f"{p}: holds {len(books)} codebook layers; choose one with --layer "
                              f"({', '.join(sorted(books))})")
        layer = next(iter(books))
    if layer not in books or layer not in arrays:
        raise ConfigError(f"{p}: no codebook layer {layer!r}; it holds "
                          + ", ".join(sorted(books)))
    try:
        record = books[layer]
        geometry = dict(record.get("geometry") or {})
        book = checkpoint_codebook(record, arrays[layer])
        bias = model.get(f"{layer}.bias")
        bias = None if bias is None else bias.double().numpy()
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise ModelFormatError(f"{p}: codebook layer {layer!r} is malformed ({exc})") from None
    if "output_padding" in geometry or "stride" not in geometry:
        kind = "a ConvTranspose2d" if "output_padding" in geometry else "a Linear layer"
        raise ConfigError(f"{p}: codebook layer {layer!r} is {kind}; only Conv2d layers have a "
                          "fixed-point kernel")
    return layer, book, bias, geometry
