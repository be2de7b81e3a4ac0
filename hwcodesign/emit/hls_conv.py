"""The HLS emit stage of the fixed-point codebook convolution: a Vitis HLS project that computes,
bit for bit, what :func:`hwcodesign.verify.conv_emulator.emulate_conv` computes (or, with
``structure="direct"``, the dense twin of :func:`~hwcodesign.verify.conv_emulator.emulate_dense`).

:func:`export_conv_hls` fills the templates of ``hls_kernels/conv/`` (and the ERT project's
``build.tcl``) and writes, atomically, the project layout of the ERT kernels::

    <out>/firmware/<name>.cpp, <name>.h, <name>_data.h, fixed_point.h
    <out>/tb/<name>_tb.cpp
    <out>/tb_data/inputs.bin, expected.bin
    <out>/build.tcl, README.md, hwcodesign.yaml (kind: conv_hls), .hwcodesign-export

``inputs.bin`` / ``expected.bin`` / ``output.bin`` (:func:`write_tensors`, :func:`read_tensors`;
little-endian): ``b"HWCTENS1"``, u32 count, u32 channels, u32 height, u32 width, then
count x channels x height x width i32 values.
"""

from __future__ import annotations

import math
import os
import re
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from .. import __version__
from ..bitwidth import container_bytes, index_bits
from ..errors import ConfigError, ExportError
from ..quantize.fixed_conv import FixedConv
from .hls_project import (
    MARKER,
    YamlDumper,
    c_init,
    check_project_args,
    check_target,
    clock_period_ns,
    clock_period_text,
    int_type,
    merge,
    publish,
    render,
    template,
    yaml_safe,
)
from .identifiers import c_comment, c_identifier, c_string_literal

TENSORS_MAGIC = b"HWCTENS1"
STRUCTURES = ("codebook", "direct")
DEFAULT_STEPS = ("csim", "csynth")
KIND = "conv_hls"
#: Names the generated kernel, testbench and C driver define beside the top function.
CONV_KERNEL_NAMES = frozenset("""
    accumulate requantize responses count_macs mac_count Reader put_u32 fail header hwc_conv
    input_t output_t weight_t lam_t lam_index_t rep_index_t response_t
""".split())
_MAX_INT = (1 << 31) - 1


# ---------------------------------------------------------------------------------------------
# tb_data


def write_tensors(values: np.ndarray) -> bytes:
    """``inputs.bin`` / ``expected.bin`` of (count, channels, height, width) integers (int32)."""
    a = np.asarray(values)
    if a.ndim != 4:
        raise ExportError(f"tensors must be (count, channels, height, width), got {a.shape}")
    return TENSORS_MAGIC + struct.pack("<IIII", *a.shape) + \
        np.ascontiguousarray(a, dtype="<i4").tobytes()


def read_tensors(path: str | os.PathLike) -> np.ndarray:
    """The (count, channels, height, width) int32 array of a tensor file."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise ExportError(f"{p}: cannot read ({exc.strerror or exc})") from None
    if len(data) < 24 or data[:8] != TENSORS_MAGIC:
        raise ExportError(f"{p}: not a hwcodesign tensor file")
    shape = struct.unpack_from("<IIII", data, 8)
    if len(data) != 24 + 4 * math.prod(shape):
        raise ExportError(f"{p}: truncated or inconsistent ({shape} values)")
    return np.frombuffer(data, dtype="<i4", offset=24).astype(np.int32).reshape(shape)


def default_tb_inputs(fixed: FixedConv, input_size: tuple[int, int], count: int = 3,
                      seed: int = 2024) -> np.ndarray:
    """A small deterministic testbench set (count, N, H, W) int64: uniform random values over
    the whole input_bits range, then (if count > 1) every value at its largest and (count > 2)
    alternating extremes, which drive the accumulators into their overflow rule."""
    bits = fixed.spec.input_bits
    lo, hi = -(1 << (bits - 1)), (1 << (bits - 1)) - 1
    rng = np.random.default_rng(seed)
    shape = (fixed.in_channels, *input_size)
    items = [rng.integers(lo, hi + 1, shape)]
    if count > 1:
        items.append(np.full(shape, hi))
    if count > 2:
        items.append(np.where(rng.random(shape) < 0.5, lo, hi))
    items += [rng.integers(lo, hi + 1, shape) for _ in range(count - 3)]
    return np.stack(items).astype(np.int64)


# ---------------------------------------------------------------------------------------------
# C text


def kernel_identifier(name: str) -> str:
    """The top function's name for a user's ``name`` (``c_identifier`` minus our own names)."""
    return c_identifier(name, reserved=CONV_KERNEL_NAMES)


@dataclass
class _Export:
    """Everything the files of one export are rendered from."""

    fixed: FixedConv
    ident: str
    name: str
    structure: str
    input_size: tuple[int, int]
    part: str
    clock_mhz: float
    inputs: np.ndarray
    expected: np.ndarray
    dense: object = None  # DenseFixed for structure 'direct'

    @property
    def spec(self):
        return self.fixed.spec

    @property
    def ns(self) -> str:
        return f"{self.ident}_layer"

    @property
    def output_size(self) -> tuple[int, int]:
        return self.fixed.output_size(*self.input_size)

    @property
    def macs(self) -> int:
        h, w = self.input_size
        return self.fixed.macs(h, w) if self.structure == "codebook" else \
            self.fixed.dense_macs(h, w)

    @property
    def weight_frac(self) -> int:
        return self.fixed.weight_frac if self.structure == "codebook" else self.dense.weight_frac

    @property
    def out_shift(self) -> int:
        return self.fixed.out_shift if self.structure == "codebook" else self.dense.out_shift

    def types(self) -> dict[str, tuple[str, str]]:
        """Type name -> (C type, what it holds)."""
        spec, f = self.spec, self.fixed
        types = {"input_t": (int_type(spec.input_bits, True),
                             f"{spec.input_bits} bits: input activations, Q INPUT_FRAC"),
                 "weight_t": (int_type(spec.weight_bits, True),
                              f"{spec.weight_bits} bits: " + (
                                  "codewords / atoms, Q WEIGHT_FRAC" if self.structure ==
                                  "codebook" else "dense weights, Q WEIGHT_FRAC"))}
        if self.structure == "codebook":
            types["rep_index_t"] = (int_type(index_bits(f.k), False),
                                    "index of a representative (Gamma)")
            types["response_t"] = (int_type(spec.response_bits, True),
                                   f"{spec.response_bits} bits: responses, Q RESPONSE_FRAC")
            if f.method == "dl":
                types["lam_t"] = (int_type(spec.lam_bits, True),
                                  f"{spec.lam_bits} bits: Lambda coefficients, Q LAM_FRAC")
                types["lam_index_t"] = (int_type(index_bits(f.dict_size), False),
                                        "index of an atom (Lambda's rows)")
        types["output_t"] = (int_type(spec.out_bits, True),
                             f"{spec.out_bits} bits: outputs, Q OUT_FRAC")
        return types

    def banner(self, prefix: str, title: str) -> str:
        lines = [title, f"Generated by hwcodesign {__version__}; layer: {_layer_text(self)}.",
                 "Do not edit: re-export instead (hwcodesign.emit.hls_conv.export_conv_hls)."]
        return "\n".join(f"{prefix} {c_comment(line, 300)}" for line in lines)

    def common(self) -> dict:
        return {"name": self.ident, "ns": self.ns, "guard": self.ident.upper(),
                "name_literal": c_string_literal(self.name),
                "acc_overflow": self.spec.acc_overflow}


def _layer_text(e: _Export) -> str:
    f = e.fixed
    what = f"{f.method.upper()} codebook" if e.structure == "codebook" else \
        f"dense twin of a {f.method.upper()} codebook"
    return (f"{c_string_literal(e.name)}, {what} conv {f.in_channels}->{f.out_channels} "
            f"{f.kernel_size[0]}x{f.kernel_size[1]}")


def exact_loops(e: _Export) -> dict[str, tuple[bool, int]]:
    """Per accumulating loop, (whether its overflow rule can never act, the bound on its
    partial sums): the largest |partial sum| any input within input_bits can produce, from the
    largest stored constants, against 2^(acc_bits - 1) - 1.  Where it never acts the kernel adds
    plainly (``*_EXACT``), which gives the same results."""
    f, spec = e.fixed, e.spec
    limit = (1 << (spec.acc_bits - 1)) - 1
    x_max, r_max = 1 << (spec.input_bits - 1), 1 << (spec.response_bits - 1)
    peak = lambda a: int(np.abs(a).max(initial=0))  # noqa: E731
    if e.structure == "direct":
        kh, kw = f.kernel_size
        dot = peak(e.dense.bias_q) + kh * kw * f.in_channels * x_max * peak(e.dense.weight_q)
        return {"DOT_EXACT": (dot <= limit, dot)}
    book = f.codewords_q if f.method == "vq" else f.atoms_q
    loops = {"DOT_EXACT": f.subspace_dim * x_max * peak(book)}
    if f.method == "dl":
        loops["LAMBDA_EXACT"] = f.alpha * r_max * peak(f.lam_q)
    loops["PLUG_EXACT"] = peak(f.bias_q) + f.kernel_positions * f.n_subspaces * r_max
    return {k: (v <= limit, v) for k, v in loops.items()}


def _constants(e: _Export) -> str:
    f, spec = e.fixed, e.spec
    (h, w), (ho, wo) = e.input_size, e.output_size
    (kh, kw), (sh, sw), (dh, dw) = f.kernel_size, f.stride, f.dilation
    top, _, left, _ = f.pad
    lines = [
        f"constexpr int N_IN = {f.in_channels};      // input channels N",
        f"constexpr int N_OUT = {f.out_channels};     // output channels M",
        f"constexpr int IN_H = {h};", f"constexpr int IN_W = {w};",
        f"constexpr int OUT_H = {ho};", f"constexpr int OUT_W = {wo};",
        f"constexpr int KH = {kh};", f"constexpr int KW = {kw};",
        f"constexpr int STRIDE_H = {sh};", f"constexpr int STRIDE_W = {sw};",
        f"constexpr int DILATION_H = {dh};", f"constexpr int DILATION_W = {dw};",
        f"constexpr int PAD_TOP = {top};   // zero padding (bottom / right follow from OUT_H / "
        "OUT_W)",
        f"constexpr int PAD_LEFT = {left};",
        "constexpr int IN_VALUES = N_IN * IN_H * IN_W;      // x, channel-major, row-major",
        "constexpr int OUT_VALUES = N_OUT * OUT_H * OUT_W;  // z, likewise",
    ]
    if e.structure == "codebook":
        lines += [f"constexpr int SUB_DIM = {f.subspace_dim};    // N': channels per subspace",
                  f"constexpr int SUBSPACES = {f.n_subspaces};  // S = N / N'",
                  f"constexpr int REPS = {f.k};     // representatives per subspace, "
                  f"K_{f.method}"]
        if f.method == "dl":
            lines += [f"constexpr int ATOMS = {f.dict_size};    // dictionary size L_dl",
                      f"constexpr int ALPHA = {f.alpha};    // non-zeros per Lambda column"]
    lines += [
        f"constexpr int INPUT_BITS = {spec.input_bits};",
        f"constexpr int INPUT_FRAC = {spec.input_frac};   // I",
        f"constexpr int WEIGHT_BITS = {spec.weight_bits};",
        f"constexpr int WEIGHT_FRAC = {e.weight_frac};  // F, chosen for this layer",
    ]
    if e.structure == "codebook":
        if f.method == "dl":
            lines += [f"constexpr int LAM_BITS = {spec.lam_bits};",
                      f"constexpr int LAM_FRAC = {f.lam_frac};    // G, chosen for this layer"]
        lines += [f"constexpr int RESPONSE_BITS = {spec.response_bits};",
                  f"constexpr int RESPONSE_FRAC = {spec.response_frac};  // R",
                  "constexpr int RESPONSE_SHIFT = INPUT_FRAC + WEIGHT_FRAC - RESPONSE_FRAC;"]
    lines += [
        f"constexpr int ACC_BITS = {spec.acc_bits};     // every accumulator",
        f"constexpr bool ACC_SATURATE = {'true' if spec.acc_overflow == 'saturate' else 'false'};"
        f"  // acc_overflow: {spec.acc_overflow}",
        f"constexpr int OUT_BITS = {spec.out_bits};",
        f"constexpr int OUT_FRAC = {spec.out_frac};     // O",
    ]
    if e.structure == "codebook":
        lines.append("constexpr int OUT_SHIFT = RESPONSE_FRAC - OUT_FRAC;")
    else:
        lines.append("constexpr int OUT_SHIFT = INPUT_FRAC + WEIGHT_FRAC - OUT_FRAC;")
    what = {"DOT_EXACT": "dot products", "LAMBDA_EXACT": "Lambda sums",
            "PLUG_EXACT": "output sums"}
    for key, (exact, bound) in exact_loops(e).items():
        lines.append(f"constexpr bool {key} = {'true' if exact else 'false'};  // "
                     f"{what[key]}: |partial sum| <= {bound:,}"
                     f" {'<' if exact else '>='} 2^(ACC_BITS-1)")
    formula = ("T_vq = H W N K_vq" if f.method == "vq" else "T_dl = H W (N L_dl + ALPHA S K_dl)")
    if e.structure == "direct":
        formula = "T_0 = OUT_H OUT_W KH KW M N"
    lines.append(f"constexpr uint64_t MACS_PER_INPUT = {e.macs};  // {formula}")
    checks = ["OUT_SHIFT >= 0 && OUT_SHIFT < 32"]
    if e.structure == "codebook":
        checks.insert(0, "RESPONSE_SHIFT >= 0 && RESPONSE_SHIFT < 32")
    lines += [f'static_assert({c}, "shift out of range");' for c in checks]
    return "\n".join(lines)


def _typedefs(e: _Export) -> str:
    lines = []
    for name, (ctype, doc) in e.types().items():
        lines.append(f"typedef {ctype} {name};{' ' * max(1, 24 - len(ctype) - len(name))}// {doc}")
    return "\n".join(lines)


def _array(ctype: str, decl: str, values: np.ndarray, doc: str) -> str:
    return f"\n// {doc}\nstatic const {ctype} {decl} = {c_init(np.asarray(values))};\n"


def _data(e: _Export) -> str:
    f = e.fixed
    kh, kw = f.kernel_size
    if e.structure == "direct":
        note = "the dense weight W_hat and the bias."
        arrays = _array("weight_t", "WEIGHT[KH][KW][N_IN][N_OUT]",
                        e.dense.weight_q.transpose(2, 3, 1, 0),
                        "per tap (u, v) and input channel n: the N_OUT filter weights, Q "
                        "WEIGHT_FRAC")
        arrays += _array("int32_t", "BIAS[N_OUT]", e.dense.bias_q,
                         "bias, Q (INPUT_FRAC + WEIGHT_FRAC), within ACC_BITS")
    else:
        gamma = f.assignments.reshape(f.n_subspaces, kh, kw, f.out_channels).transpose(1, 2, 0, 3)
        if f.method == "vq":
            note = "the codewords, Gamma and the bias."
            arrays = _array("weight_t", "CODEBOOK[SUBSPACES][SUB_DIM][REPS]",
                            f.codewords_q.transpose(0, 2, 1),
                            "per subspace and channel: component i of the K_vq codewords, Q "
                            "WEIGHT_FRAC")
        else:
            note = "the atoms, Lambda, Gamma and the bias."
            arrays = _array("weight_t", "ATOM_BOOK[SUBSPACES][SUB_DIM][ATOMS]",
                            f.atoms_q.transpose(0, 2, 1),
                            "per subspace and channel: component i of the L_dl atoms, Q "
                            "WEIGHT_FRAC")
            arrays += _array("lam_t", "LAM[SUBSPACES][REPS][ALPHA]", f.lam_q,
                             "per subspace and representative: its ALPHA Lambda coefficients, Q "
                             "LAM_FRAC")
            arrays += _array("lam_index_t", "LAM_INDEX[SUBSPACES][REPS][ALPHA]", f.lam_index,
                             "... and the atoms they multiply")
        arrays += _array("rep_index_t", "GAMMA[KH][KW][SUBSPACES][N_OUT]", gamma,
                         "Gamma: per tap (u, v), subspace and output channel, the representative "
                         "whose response is added")
        arrays += _array("int32_t", "BIAS[N_OUT]", f.bias_q,
                         "bias, Q RESPONSE_FRAC, within ACC_BITS")
    return render(template("conv/data.h.tmpl"), {
        **e.common(), "banner": e.banner("//", f"{e.ident}_data.h: layer constants"),
        "data_note": note, "arrays": arrays}, "conv/data.h.tmpl")


def _kernel(e: _Export) -> str:
    f = e.fixed
    h, w = e.input_size
    ho, wo = e.output_size
    values = {**e.common(), "banner": e.banner("//", f"{e.ident}.cpp: the kernel"),
              "input_depth": f.in_channels * h * w, "output_depth": f.out_channels * ho * wo}
    if e.structure == "direct":
        return render(template("conv/direct.cpp.tmpl"), values, "conv/direct.cpp.tmpl")
    body = template(f"conv/responses_{f.method}.inc.tmpl").rstrip("\n")
    buffers = ("// The atom responses Y of the subspace being computed, Q RESPONSE_FRAC.\n"
               "static int32_t atom_responses[ATOMS][IN_PLANE];\n" if f.method == "dl" else "")
    return render(template("conv/codebook.cpp.tmpl"), {
        **values, "method_upper": f.method.upper(), "dl_buffers": buffers,
        "dl_step": " and 2" if f.method == "dl" else "", "response_body": body,
    }, "conv/codebook.cpp.tmpl")


def _header(e: _Export) -> str:
    return render(template("conv/kernel.h.tmpl"), {
        **e.common(), "banner": e.banner("//", f"{e.ident}.h: top-level signature"),
        "typedefs": _typedefs(e), "constants": _constants(e)}, "conv/kernel.h.tmpl")


def _testbench(e: _Export) -> str:
    return render(template("conv/tb.cpp.tmpl"), {
        **e.common(), "banner": e.banner("//", f"{e.ident}_tb.cpp: testbench")},
        "conv/tb.cpp.tmpl")


def _build_tcl(e: _Export) -> str:
    return render(template("ert/build.tcl.tmpl"), {
        **e.common(), "banner": e.banner("#", "build.tcl: Vitis HLS build"),
        "part": e.part, "clock_period_ns": clock_period_text(e.clock_mhz),
        "clock_mhz": f"{e.clock_mhz:g}",
        "default_steps": " ".join(DEFAULT_STEPS)}, "build.tcl.tmpl")


def _file_rows(ident: str) -> str:
    rows = [(f"firmware/{ident}.cpp", f"the kernel (top function {ident}, one input per call)"),
            (f"firmware/{ident}.h", "its signature, storage types and constants"),
            (f"firmware/{ident}_data.h", "the layer constants (codebook, Lambda, Gamma, bias)"),
            ("firmware/fixed_point.h", "integer helpers (arithmetic shift, sat, wrap)"),
            (f"tb/{ident}_tb.cpp", "testbench: reads tb_data/, runs the kernel, compares"),
            ("tb_data/", "testbench inputs and the emulator's expected outputs"),
            ("build.tcl", "vitis_hls script: csim, csynth, cosim, export"),
            ("hwcodesign.yaml", "layer sizes, quantization spec, design, target, MAC counts")]
    width = max(len(r[0]) for r in rows) + 2
    return "\n".join(f"{path:<{width}}{what}" for path, what in rows)


_DESIGN_CODEBOOK = """\
The kernel works a plane at a time (weight-stationary): step 1 (and 2) computes, per subspace
and representative, the response plane over all input positions into the on-chip buffer
`responses[SUBSPACES][REPS][IN_H * IN_W]` ({response_bytes:,} bytes), adding the weighted input
channel planes in order (`DOT_PLANE`, II=1); step 3 adds, per tap (u, v), subspace and output
channel, the response plane Gamma selects, shifted by the tap, to the channel's accumulator
plane `out_acc[N_OUT][OUT_H * OUT_W]` ({acc_bytes:,} bytes; `PLUG_COL`, II=1).  Every
accumulator still receives its terms in the spec's order, so the result is the emulator's.
Loops whose partial sums are proved to stay within ACC_BITS add plainly (`*_EXACT` in the
header).  The kernel multiplies only in steps 1 and 2: {macs:,} multiplications per input, the
formula {formula} of the reference."""

_DESIGN_DIRECT = """\
The direct convolution: for every output position, tap and input channel (`CHANNEL`
pipelined at II=1) the N_OUT products with the dense weight are added (the weight partitioned
by output channel).  {macs:,} multiplications per input, {formula}."""


def _readme(e: _Export) -> str:
    from ..quantize import fixed_conv

    f, spec = e.fixed, e.spec
    (h, w), (ho, wo) = e.input_size, e.output_size
    if e.structure == "codebook":
        formula = "T_vq = m^2 N K_vq" if f.method == "vq" else \
            "T_dl = m^2 (N L_dl + alpha S K_dl)"
        design = _DESIGN_CODEBOOK.format(
            macs=e.macs, formula=f"`{formula}` (m^2 = H W)",
            response_bytes=f.n_subspaces * f.k * h * w * container_bytes(spec.response_bits),
            acc_bytes=4 * f.out_channels * ho * wo)
        emulator = "hwcodesign.verify.conv_emulator.emulate_conv"
        structure_text = f"{f.method.upper()} codebook convolution"
    else:
        design = _DESIGN_DIRECT.format(macs=e.macs, formula="`OUT_H OUT_W KH KW M N`")
        emulator = "hwcodesign.verify.conv_emulator.emulate_dense"
        structure_text = "direct convolution"
    rows = [("method", f.method), ("subspace dimension N'", f.subspace_dim),
            ("subspaces S", f.n_subspaces), ("representatives K", f.k)]
    if f.method == "dl":
        rows += [("atoms L_dl", f.dict_size), ("alpha", f.alpha), ("lam_frac", f.lam_frac)]
    rows += [("weight_frac", e.weight_frac), ("bias", "yes" if f.has_bias else "no"),
             ("multiplications per input", f"{e.macs:,}")]
    readme_name = re.sub(r"([\\`*_{}\[\]()#+\-.!<>|~])", r"\\\1", c_comment(e.name))
    doc = (fixed_conv.__doc__ or "").strip()
    start = doc.find("Notation:")
    return render(template("conv/README.md.tmpl"), {
        **e.common(), "version": __version__, "structure_text": structure_text,
        "layer_text": f"the layer \"{readme_name}\"" if e.name else "an unnamed layer",
        "in_channels": f.in_channels, "out_channels": f.out_channels,
        "kh": f.kernel_size[0], "kw": f.kernel_size[1], "stride": f"{f.stride}",
        "pad": f"{f.pad} (top, bottom, left, right)", "dilation": f"{f.dilation}",
        "in_h": h, "in_w": w, "out_h": ho, "out_w": wo, "emulator": emulator,
        "file_rows": _file_rows(e.ident), "default_steps": " ".join(DEFAULT_STEPS),
        "part": e.part, "clock_mhz": f"{e.clock_mhz:g}",
        "clock_period_ns": clock_period_text(e.clock_mhz),
        "in_values": f.in_channels * h * w, "out_values": f.out_channels * ho * wo,
        "input_frac": spec.input_frac, "input_bits": spec.input_bits,
        "out_frac": spec.out_frac, "out_bits": spec.out_bits, "design_text": design,
        "layer_rows": "\n".join(f"| {k} | {v} |" for k, v in rows),
        "spec_rows": "\n".join(f"| {k} | {v} |" for k, v in spec.to_dict().items()),
        "arithmetic": doc[start:] if start >= 0 else doc,
        "tb_inputs": int(e.inputs.shape[0]),
    }, "conv/README.md.tmpl")


def layer_config(fixed: FixedConv, input_size: tuple[int, int]) -> dict:
    """The ``layer`` entry of ``hwcodesign.yaml``: what verify needs to recompute the counts."""
    f = fixed
    return {"method": f.method, "in_channels": f.in_channels, "out_channels": f.out_channels,
            "kernel_size": list(f.kernel_size), "stride": list(f.stride),
            "padding": list(f.pad), "dilation": list(f.dilation),
            "subspace_dim": f.subspace_dim, "subspaces": f.n_subspaces, "k": f.k,
            "dict_size": f.dict_size, "alpha": f.alpha, "weight_frac": f.weight_frac,
            "lam_frac": f.lam_frac if f.method == "dl" else None, "bias": f.has_bias,
            "input_size": list(input_size), "output_size": list(f.output_size(*input_size))}


def _config(e: _Export, extra_config: dict | None) -> str:
    ident = e.ident
    config = {
        "hwcodesign_export": 1,
        "kind": KIND,
        "name": e.name,
        "identifier": ident,
        "generator": f"hwcodesign {__version__}",
        "files": {"kernel": f"firmware/{ident}.cpp", "header": f"firmware/{ident}.h",
                  "data": f"firmware/{ident}_data.h", "testbench": f"tb/{ident}_tb.cpp",
                  "tb_data": "tb_data", "build": "build.tcl"},
        "layer": layer_config(e.fixed, e.input_size),
        "quant_spec": e.spec.to_dict(),
        "design": {"structure": e.structure, "weight_frac": e.weight_frac,
                   "out_shift": e.out_shift,
                   "exact_loops": {k: v[0] for k, v in exact_loops(e).items()},
                   "types": {k: v[0] for k, v in e.types().items()}},
        "macs_per_input": e.macs,
        "target": {"part": e.part, "clock_mhz": e.clock_mhz,
                   "clock_period_ns": round(clock_period_ns(e.clock_mhz), 6)},
        "testbench": {"inputs": int(e.inputs.shape[0]), "steps_default": list(DEFAULT_STEPS)},
    }
    if extra_config:
        config = merge(config, yaml_safe(extra_config, ""))
    return yaml.dump(config, Dumper=YamlDumper, sort_keys=False, allow_unicode=True, width=100)


def _render_files(e: _Export, extra_config: dict | None) -> dict:
    ident = e.ident
    return {
        f"firmware/{ident}.h": _header(e),
        f"firmware/{ident}_data.h": _data(e),
        f"firmware/{ident}.cpp": _kernel(e),
        "firmware/fixed_point.h": template("fixed_point.h"),
        f"tb/{ident}_tb.cpp": _testbench(e),
        "tb_data/inputs.bin": write_tensors(e.inputs),
        "tb_data/expected.bin": write_tensors(e.expected),
        "build.tcl": _build_tcl(e),
        "README.md": _readme(e),
        "hwcodesign.yaml": _config(e, extra_config),
        MARKER: ("This folder was written by hwcodesign.emit.export_conv_hls; a new export to "
                 "the same path replaces it.\n"),
    }


# ---------------------------------------------------------------------------------------------
# the export


def _check_args(fixed, name, structure, input_size, part, clock_mhz, extra_config):
    if not isinstance(fixed, FixedConv):
        raise ExportError("export_conv_hls needs a FixedConv (hwcodesign.quantize.fixed_conv."
                          f"quantize_conv), got {type(fixed).__name__}")
    if not isinstance(name, str):
        raise ConfigError(f"name must be a string, got {type(name).__name__}")
    if structure not in STRUCTURES:
        raise ConfigError(f"structure must be one of {', '.join(STRUCTURES)}, got {structure!r}")
    try:
        h, w = (int(v) for v in input_size)
    except (TypeError, ValueError):
        raise ConfigError(f"input_size must be (height, width), got {input_size!r}") from None
    if not (1 <= h <= 4096 and 1 <= w <= 4096):
        raise ConfigError(f"input_size {h}x{w} must be within 1..4096 on each side")
    ho, wo = fixed.output_size(h, w)
    if ho < 1 or wo < 1:
        raise ConfigError(f"input {h}x{w} is smaller than the layer's dilated kernel")
    check_project_args(part, clock_mhz, extra_config)
    if fixed.in_channels * h * w > _MAX_INT or fixed.out_channels * ho * wo > _MAX_INT:
        raise ConfigError("the layer's input or output is too large for one kernel call")
    return h, w


def export_conv_hls(fixed: FixedConv, out_dir: str | os.PathLike, *, input_size,
                    name: str = "codebook_conv", structure: str = "codebook",
                    part: str = "xczu9eg-ffvb1156-2-e", clock_mhz: float = 300.0,
                    tb_inputs=None, expected=None, extra_config: dict | None = None,
                    dense=None) -> Path:
    """Write a Vitis HLS project of ``fixed`` for (H, W) = ``input_size`` inputs to ``out_dir``
    and return its path.

    - ``structure``: ``"codebook"`` (the accelerated layer, steps 1-3 of the spec) or
      ``"direct"`` (the dense twin; ``dense`` is its
      :class:`~hwcodesign.verify.conv_emulator.DenseFixed`).
    - ``name``: any string; the top function and file names use :func:`kernel_identifier`.
    - ``tb_inputs``: (count, N, H, W) integers, Q input_frac; default :func:`default_tb_inputs`.
    - ``expected``: the emulator's int32 outputs (count, M, HO, WO) for those inputs, which the
      testbench must reproduce; the verify stage computes them
      (:func:`hwcodesign.verify.conv_project.export_verified_conv`).
    - ``extra_config``: merged into ``hwcodesign.yaml`` (new keys and sub-keys only).

    Written to a temporary folder beside ``out_dir`` and renamed into place: an existing export
    there is replaced, any other non-empty folder is refused (ExportError).
    """
    h, w = _check_args(fixed, name, structure, input_size, part, clock_mhz, extra_config)
    if structure == "direct" and dense is None:
        raise ExportError("a direct-convolution export needs the dense twin (dense=)")
    out = Path(out_dir)
    if out.name in ("", ".", ".."):
        raise ConfigError(f"out_dir {str(out_dir)!r} must name a folder")
    out = out.parent.resolve() / out.name
    check_target(out)
    inputs = default_tb_inputs(fixed, (h, w)) if tb_inputs is None else np.asarray(tb_inputs)
    bits = fixed.spec.input_bits
    if inputs.dtype.kind not in "iu" or inputs.ndim != 4 or inputs.shape[0] < 1 \
            or inputs.shape[1:] != (fixed.in_channels, h, w):
        raise ExportError(f"tb_inputs must be integers (count >= 1, {fixed.in_channels}, {h}, "
                          f"{w}), got {inputs.dtype} {inputs.shape}")
    if inputs.min() < -(1 << (bits - 1)) or inputs.max() >= 1 << (bits - 1):
        raise ExportError(f"tb_inputs must fit input_bits = {bits}")
    ho, wo = fixed.output_size(h, w)
    want = (inputs.shape[0], fixed.out_channels, ho, wo)
    expected = None if expected is None else np.asarray(expected)
    if expected is None or expected.shape != want or expected.dtype != np.int32:
        got = "nothing" if expected is None else f"{expected.dtype} {expected.shape}"
        raise ExportError(f"export_conv_hls needs the emulator's int32 outputs {want} as "
                          f"expected=, got {got}")
    export = _Export(fixed, kernel_identifier(name), name, structure, (h, w), part,
                     float(clock_mhz), inputs, expected, dense)
    publish(out, _render_files(export, extra_config))
    return out
