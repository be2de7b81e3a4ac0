"""Latency and resources of the fixed-point codebook-convolution kernel
(``hls_kernels/conv/codebook.cpp.tmpl``) on an FPGA target, before synthesis.

The kernel is a sequence of loop nests whose innermost loops are pipelined at II = 1 and run
one after another (one input per call, nothing overlaps).  With H x W inputs, P = H W input
positions, Q = HO WO output positions, S subspaces of N' channels, K representatives
(codewords K_vq, or Lambda rows K_dl), L atoms, alpha non-zeros and M output channels,
and f = READ_LATENCY + MUL_LATENCY + ADD_LATENCY + LOOP_OVERHEAD the fill of a pipelined
multiply-accumulate loop (f_add without the multiply):

* responses, VQ: S K (P + N' (P + f) + P)            clear, N' dot-product passes, store
* responses, DL: S L (P + N' (P + f) + P) + S K (P + alpha (P + f) + P)
* bias: M Q;  store: M Q
* taps: sum over the kernel taps (u, v) of S M rows(u) (cols(v) + f_add), where rows and cols
  count the output rows and columns whose input falls inside the image (taps in the padding
  add nothing and are skipped, as the kernel does)

DSPs: one multiplier dsp(input_bits, weight_bits) for the dot products, and for DL one
dsp(lam_bits, response_bits) for R = Y Lambda.  Memories, one bank each, in BRAM18
(:func:`~hwcodesign.cost.fpga_blocks.bram18_for`): the response planes S K P x response_bits, the
DL atom responses L P x 32, the output accumulators M Q x 32, and the ROMs (codebook or
dictionary S N' rows x weight_bits, Lambda and its indices, Gamma, the bias).  The input and
output stay in DDR behind their m_axi ports; their transfer is not counted separately (the
single-value reads sit in the pipelined loops).  LUT/FF: a rough constant per datapath, as
for the ERT kernel (ESTIMATOR.md).

What it does not model: burst efficiency of the m_axi reads (one value a cycle is assumed),
any overlap between loop nests, array partitioning (there is none in the template), and the
line buffers a layer too large for on-chip memory would need (the estimate then reports a
BRAM figure above the target's capacity).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ..bitwidth import index_bits
from ..errors import ConfigError
from ..quantize.fixed_conv import ConvQuantSpec, FixedConv
from .fpga_blocks import (
    ADD_LATENCY,
    BASE_FFS,
    BASE_LUTS,
    LOOP_OVERHEAD,
    M_AXI_FFS,
    M_AXI_LUTS,
    MUL_LATENCY,
    READ_LATENCY,
    bram18_for,
    capacity_of,
    dsp_for,
    fpga_target,
)

#: pipeline fill of a multiply-accumulate loop and of an add loop
MAC_FILL = READ_LATENCY + MUL_LATENCY + ADD_LATENCY + LOOP_OVERHEAD
ADD_FILL = READ_LATENCY + ADD_LATENCY + LOOP_OVERHEAD


@dataclass
class ConvEstimate:
    """Cycles per input (by loop nest), latency, memories and resources of a conv kernel."""

    target: str
    clock_mhz: float
    cycles: dict
    memories: list = field(default_factory=list)
    resources: dict = field(default_factory=dict)
    capacity: dict = field(default_factory=dict)

    @property
    def total_cycles(self) -> int:
        return int(sum(self.cycles.values()))

    @property
    def latency_ms(self) -> float:
        return self.total_cycles / (self.clock_mhz * 1e3)

    def utilization(self) -> dict:
        return {k: (self.resources[k] / cap if cap else float("inf"))
                for k, cap in self.capacity.items()}

    def violations(self) -> list[str]:
        return [f"{k}: needs {self.resources[k]:,}, {self.target} has {cap:,}"
                for k, cap in self.capacity.items() if self.resources[k] > cap]

    def to_dict(self) -> dict:
        return {"target": self.target, "clock_mhz": self.clock_mhz, "cycles": dict(self.cycles),
                "total_cycles": self.total_cycles, "latency_ms": self.latency_ms,
                "memories": [dict(m) for m in self.memories], "resources": dict(self.resources)}


@dataclass(frozen=True)
class ConvDims:
    """The sizes of a codebook conv layer the estimate needs: of a FixedConv (:meth:`of`) or of
    the ``layer`` entry an exported project records (:meth:`from_layer`)."""

    method: str
    subspaces: int
    subspace_dim: int
    k: int
    out_channels: int
    dict_size: int | None
    alpha: int | None
    kernel_size: tuple
    stride: tuple
    dilation: tuple
    padding: tuple                  # top, bottom, left, right
    input_size: tuple
    output_size: tuple

    @classmethod
    def of(cls, fixed: FixedConv, input_size) -> ConvDims:
        h, w = input_size
        return cls(fixed.method, fixed.n_subspaces, fixed.subspace_dim, fixed.k,
                   fixed.out_channels, fixed.dict_size, fixed.alpha, tuple(fixed.kernel_size),
                   tuple(fixed.stride), tuple(fixed.dilation), tuple(fixed.pad), (h, w),
                   tuple(fixed.output_size(h, w)))

    @classmethod
    def from_layer(cls, layer: dict) -> ConvDims:
        try:
            return cls(layer["method"], int(layer["subspaces"]), int(layer["subspace_dim"]),
                       int(layer["k"]), int(layer["out_channels"]),
                       None if layer.get("dict_size") is None else int(layer["dict_size"]),
                       None if layer.get("alpha") is None else int(layer["alpha"]),
                       *(tuple(int(v) for v in layer[key]) for key in (
                           "kernel_size", "stride", "dilation", "padding", "input_size",
                           "output_size")))
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(f"conv layer entry: missing or malformed {exc}") from None

    @property
    def rows(self) -> int:
        """Rows correlated with the input: K_vq codewords or L_dl atoms."""
        return self.k if self.method == "vq" else self.dict_size


def _inside(n_out: int, stride: int, offset: int, size: int) -> int:
    """Outputs o in [0, n_out) whose input o * stride + offset lies in [0, size)."""
    return sum(1 for o in range(n_out) if 0 <= o * stride + offset < size)


def conv_cycles(d: ConvDims) -> dict:
    """Cycles per input of each loop nest (module notes)."""
    (h, w), (ho, wo) = d.input_size, d.output_size
    p, q = h * w, ho * wo
    s, n_sub, k, m = d.subspaces, d.subspace_dim, d.k, d.out_channels
    dot = p + n_sub * (p + MAC_FILL) + p
    if d.method == "vq":
        responses = s * k * dot
    else:
        responses = s * d.dict_size * dot + s * k * (p + d.alpha * (p + MAC_FILL) + p)
    (kh, kw), (sh, sw), (dh, dw) = d.kernel_size, d.stride, d.dilation
    top, _, left, _ = d.padding
    taps = 0
    for u in range(kh):
        rows = _inside(ho, sh, u * dh - top, h)
        for v in range(kw):
            cols = _inside(wo, sw, v * dw - left, w)
            taps += s * m * rows * (cols + ADD_FILL) if cols else 0
    return {"responses": responses, "bias": m * q, "taps": taps, "store": m * q}


def _memories(d: ConvDims, spec: ConvQuantSpec) -> list[dict]:
    (h, w), (ho, wo) = d.input_size, d.output_size
    p, q = h * w, ho * wo
    s, k, m = d.subspaces, d.k, d.out_channels
    kh, kw = d.kernel_size
    mems = [("responses", s * k * p, spec.response_bits),
            ("out_acc", m * q, 32),
            ("codebook", s * d.subspace_dim * d.rows, spec.weight_bits),
            ("gamma", kh * kw * s * m, index_bits(k)),
            ("bias", m, 32)]
    if d.method == "dl":
        mems += [("atom_responses", d.dict_size * p, 32),
                 ("lambda", s * k * d.alpha, spec.lam_bits + index_bits(d.dict_size))]
    return [{"name": n, "depth": dd, "width_bits": b, "bits": dd * b,
             "bram18": bram18_for(dd, b)} for n, dd, b in mems]


def estimate_conv(dims: ConvDims, spec: ConvQuantSpec, target,
                  clock_mhz: float | None = None) -> ConvEstimate:
    """The estimate of a layer (``dims``: :class:`ConvDims`, or a FixedConv with
    ``input_size`` given as ``dims=(fixed, (H, W))``) for an FPGA ``target`` (name, path or
    FPGATarget) at ``clock_mhz`` (default: the target's clock)."""
    if isinstance(dims, tuple):
        dims = ConvDims.of(*dims)
    t = fpga_target(target)
    mems = _memories(dims, spec)
    dsps = dsp_for(spec.input_bits, spec.weight_bits)
    if dims.method == "dl":
        dsps += dsp_for(spec.lam_bits, spec.response_bits)
    ports = 2  # x and z
    resources = {
        "bram18": sum(mm["bram18"] for mm in mems), "uram": 0, "dsps": dsps,
        "luts": BASE_LUTS + ports * M_AXI_LUTS + 64 * spec.acc_bits,
        "ffs": BASE_FFS + ports * M_AXI_FFS + 16 * spec.acc_bits,
    }
    return ConvEstimate(t.name, float(clock_mhz or t.clock_mhz), conv_cycles(dims), mems,
                        resources, capacity_of(t))
