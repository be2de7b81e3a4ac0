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
    fill,
    int_type,
    merge,
    publish,
    template,
    typedefs,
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
        return _namespace(self.ident)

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


def _variant(e: _Export) -> str:
    """The template variant of the layer: ``"vq"``, ``"dl"`` (codebook structures) or
    ``"direct"``."""
    return e.fixed.method if e.structure == "codebook" else "direct"


def _constant_values(e: _Export) -> dict:
    """The kernel header's geometry and spec constants, and the ``*_EXACT`` flags with their
    bounds (``conv/constants_<variant>.inc.tmpl`` takes the ones of its variant)."""
    f, spec = e.fixed, e.spec
    (h, w), (ho, wo) = e.input_size, e.output_size
    (kh, kw), (sh, sw), (dh, dw) = f.kernel_size, f.stride, f.dilation
    top, _, left, _ = f.pad
    values = {"in_channels": f.in_channels, "out_channels": f.out_channels,
              "in_h": h, "in_w": w, "out_h": ho, "out_w": wo, "kh": kh, "kw": kw,
              "stride_h": sh, "stride_w": sw, "dilation_h": dh, "dilation_w": dw,
              "pad_top": top, "pad_left": left,
              "subspace_dim": f.subspace_dim, "subspaces": f.n_subspaces, "reps": f.k,
              "atoms": f.dict_size, "alpha": f.alpha,
              "input_bits": spec.input_bits, "input_frac": spec.input_frac,
              "weight_bits": spec.weight_bits, "weight_frac": e.weight_frac,
              "lam_bits": spec.lam_bits, "lam_frac": f.lam_frac,
              "response_bits": spec.response_bits, "response_frac": spec.response_frac,
              "acc_bits": spec.acc_bits,
              "acc_saturate": "true" if spec.acc_overflow == "saturate" else "false",
              "out_bits": spec.out_bits, "out_frac": spec.out_frac, "macs": e.macs}
    for key, (exact, bound) in exact_loops(e).items():
        loop = key.removesuffix("_EXACT").lower()
        values.update({f"{loop}_exact": "true" if exact else "false",
                       f"{loop}_bound": f"{bound:,}", f"{loop}_compare": "<" if exact else ">="})
    return values


def _typedefs(e: _Export) -> str:
    return typedefs([(name, ctype, doc) for name, (ctype, doc) in e.types().items()], 24)


def _data(e: _Export) -> str:
    f = e.fixed
    kh, kw = f.kernel_size
    values = {**e.common(), "banner": e.banner("//", f"{e.ident}_data.h: layer constants")}
    if e.structure == "direct":
        values.update(weight=c_init(np.asarray(e.dense.weight_q.transpose(2, 3, 1, 0))),
                      bias=c_init(np.asarray(e.dense.bias_q)))
    else:
        gamma = f.assignments.reshape(f.n_subspaces, kh, kw, f.out_channels).transpose(1, 2, 0, 3)
        values.update(gamma=c_init(np.asarray(gamma)), bias=c_init(np.asarray(f.bias_q)))
        if f.method == "vq":
            values["codebook"] = c_init(np.asarray(f.codewords_q.transpose(0, 2, 1)))
        else:
            values.update(atom_book=c_init(np.asarray(f.atoms_q.transpose(0, 2, 1))),
                          lam=c_init(np.asarray(f.lam_q)),
                          lam_index=c_init(np.asarray(f.lam_index)))
    return fill(f"conv/data_{_variant(e)}.h.tmpl", values)


def _kernel(e: _Export) -> str:
    f = e.fixed
    h, w = e.input_size
    ho, wo = e.output_size
    values = {**e.common(), "banner": e.banner("//", f"{e.ident}.cpp: the kernel"),
              "input_depth": f.in_channels * h * w, "output_depth": f.out_channels * ho * wo}
    if e.structure == "direct":
        return fill("conv/direct.cpp.tmpl", values)
    return fill("conv/codebook.cpp.tmpl", {
        **values, "method_upper": f.method.upper(),
        "atom_responses": fill("conv/atom_responses_dl.tmpl") if f.method == "dl" else "",
        "responses": fill(f"conv/responses_{f.method}.inc.tmpl"),
    })


def _header(e: _Export) -> str:
    values = {**e.common(), **_constant_values(e)}
    return fill("conv/kernel.h.tmpl", {
        **values, "banner": e.banner("//", f"{e.ident}.h: top-level signature"),
        "typedefs": _typedefs(e),
        "spec_constants": fill(f"conv/constants_{_variant(e)}.inc.tmpl", values)})


def _testbench(e: _Export) -> str:
    return fill("conv/tb.cpp.tmpl", {
        **e.common(), "banner": e.banner("//", f"{e.ident}_tb.cpp: testbench")})


def c_driver(identifier: str) -> str:
    """The C driver (``hls_kernels/conv/capi.cpp.tmpl``, ``hwc_conv``) that
    :class:`hwcodesign.verify.conv_project.ConvKernelLibrary` compiles beside the kernel of the
    export whose top function is ``identifier``."""
    return fill("conv/capi.cpp.tmpl", {"name": identifier, "ns": _namespace(identifier)})


def _namespace(identifier: str) -> str:
    """The C++ namespace of a conv kernel's types and constants."""
    return f"{identifier}_layer"


def _build_tcl(e: _Export) -> str:
    return fill("ert/build.tcl.tmpl", {
        **e.common(), "banner": e.banner("#", "build.tcl: Vitis HLS build"),
        "part": e.part, "clock_period_ns": clock_period_text(e.clock_mhz),
        "clock_mhz": f"{e.clock_mhz:g}",
        "default_steps": " ".join(DEFAULT_STEPS)})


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


def _readme(e: _Export) -> str:
    from ..quantize import fixed_conv

    f, spec = e.fixed, e.spec
    (h, w), (ho, wo) = e.input_size, e.output_size
    if e.structure == "codebook":
        formula = "T_vq = m^2 N K_vq" if f.method == "vq" else \
            "T_dl = m^2 (N L_dl + alpha S K_dl)"
        design = fill("conv/readme_design_codebook.inc.tmpl", {
            "macs": f"{e.macs:,}", "formula": f"`{formula}` (m^2 = H W)",
            "response_bytes":
                f"{f.n_subspaces * f.k * h * w * container_bytes(spec.response_bits):,}",
            "acc_bytes": f"{4 * f.out_channels * ho * wo:,}"})
        emulator = "hwcodesign.verify.conv_emulator.emulate_conv"
        structure_text = f"{f.method.upper()} codebook convolution"
    else:
        design = fill("conv/readme_design_direct.inc.tmpl", {
            "macs": f"{e.macs:,}", "formula": "`OUT_H OUT_W KH KW M N`"})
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
    return fill("conv/README.md.tmpl", {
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
    })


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
      (:func:`hwcodesign.pipeline.export_verified_conv`).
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
