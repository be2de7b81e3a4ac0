"""The HLS emit stage of the fixed-point ERT: a Vitis HLS project that computes, bit for bit,
what :func:`hwcodesign.verify.ert_emulator.emulate` computes.

:func:`export_hls` fills the templates of ``hls_kernels/ert/`` (``{{name}}`` placeholders, no
template engine) and writes, atomically::

    <out>/firmware/<name>.cpp, <name>.h, fixed_point.h, ert_ops.h
    <out>/tb/<name>_tb.cpp
    <out>/tb_data/model.bin, faces.bin, expected.bin (and leaves.bin for leaf_storage 'ddr')
    <out>/build.tcl, README.md, hwcodesign.yaml, .hwcodesign-export (the marker)

The kernel holds no model constants: its memories are RAMs that a ``COMMAND_LOAD`` call fills
from the model image ``tb_data/model.bin`` (:mod:`.ert_layout`); the binary files of
``tb_data/`` are :mod:`.tb_data`'s and :mod:`.ert_layout`'s, what every HLS export shares
(templates, C text, argument checks, the atomic write) :mod:`.hls_project`'s.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..bitwidth import container_bits
from ..errors import ConfigError, ExportError
from ..quantize.fixed_ert import FixedERT
from .ert_layout import layout_of, model_file, model_image, rows_file
from .hls_ert_docs import build_tcl, config_yaml, readme
from .hls_ert_files import header, host_program, kernel, testbench
from .hls_ert_parts import (
    DDR_PORT_BITS,
    DEFAULT_STEPS,
    FLOWS,
    KERNEL_NAMES,
    LEAF_STORAGES,
    MARKER_TEXT,
    ErtExport,
    T,
    codebook_method,
    kernel_identifier,
    leaf_kind,
    shared_header,
)
from .hls_project import MARKER, check_project_args, check_target, fill, publish
from .tb_data import check_faces, default_tb_faces, write_faces, write_landmarks


def export_hls(fixed: FixedERT, out_dir: str | os.PathLike, *, name: str = "ert_predictor",
               trees_in_parallel: int = 1, leaf_storage: str = "bram",
               values_per_word: int | None = None, ddr_port_bits: int = 128,
               ap_types: bool = False, flow: str = "vitis", part: str = "xczu9eg-ffvb1156-2-e",
               clock_mhz: float = 300.0, tb_faces: list | None = None,
               extra_config: dict | None = None, expected=None) -> Path:
    """Write a Vitis HLS project of ``fixed`` to ``out_dir`` and return its path.

    - ``name``: any string; the top function and file names use :func:`kernel_identifier`.
    - ``trees_in_parallel``: tree lanes, 1 .. trees per cascade.
    - ``leaf_storage``: ``"bram"`` / ``"uram"`` (on-chip RAMs loaded with the model) or
      ``"ddr"`` (leaf rows behind an m_axi port of ``ddr_port_bits`` bits,
      ``tb_data/leaves.bin``).
    - ``values_per_word``: leaf values of one on-chip leaf word (default: as many as a 72-bit
      URAM word holds, at most 2N); with ``ddr`` the port word's, which it must then equal.
    - ``ap_types``: storage and intermediate types as ``ap_int<W>`` / ``ap_uint<W>`` at their
      widths instead of ``<cstdint>`` types (needs ``ap_int.h`` to compile).
    - ``flow``: ``"vitis"`` (a kernel ``.xo`` for XRT) or ``"vivado"`` (an IP catalog core).
    - ``part``, ``clock_mhz``: the target of ``build.tcl``.
    - ``tb_faces``: the testbench's (uint8 grey image, (B, 4) boxes) pairs; default
      :func:`default_tb_faces`.
    - ``expected``: the emulator's landmarks (F, N, 2) int32 for those faces.  The verify stage
      computes them: use :func:`hwcodesign.pipeline.export_verified`.
    - ``extra_config``: merged into ``hwcodesign.yaml`` (new keys and sub-keys only).

    The project is written to a temporary folder beside ``out_dir`` and renamed into place: an
    existing export there is replaced, any other non-empty folder is refused (ExportError).
    Bad arguments raise ConfigError, an unexportable model or spec ExportError.
    """
    _check_args(fixed, name, trees_in_parallel, leaf_storage, values_per_word, ddr_port_bits,
                ap_types, flow, part, clock_mhz, extra_config)
    out = Path(out_dir)
    if out.name in ("", ".", ".."):
        raise ConfigError(f"out_dir {str(out_dir)!r} must name a folder")
    out = out.parent.resolve() / out.name
    check_target(out)
    faces = default_tb_faces() if tb_faces is None else check_faces(tb_faces)
    n_faces = sum(len(b) for _, b in faces)
    expected = np.asarray(expected) if expected is not None else None
    if expected is None or expected.shape != (n_faces, fixed.n_landmarks, 2) \
            or expected.dtype != np.int32:
        got = "nothing" if expected is None else f"{expected.dtype} {expected.shape}"
        raise ExportError(f"export_hls needs the emulator's int32 landmarks for the "
                          f"{n_faces} testbench faces as expected=, got {got}")
    layout = layout_of(fixed, leaf_kind(fixed, leaf_storage), leaf_storage,
                                  int(trees_in_parallel), values_per_word=values_per_word,
                                  port_bits=int(ddr_port_bits), ap_types=bool(ap_types))
    export = ErtExport(fixed, kernel_identifier(name), name, layout, flow, part, float(clock_mhz),
                     faces, expected)
    publish(out, render_files(export, extra_config))
    return out




def render_files(e: ErtExport, extra_config: dict | None) -> dict:
    """Relative path -> text or bytes of every file of the export."""
    ident, lay = e.ident, e.layout
    files: dict[str, str | bytes] = {
        f"firmware/{ident}.h": header(e),
        f"firmware/{ident}.cpp": kernel(e),
        "firmware/fixed_point.h": shared_header("fixed_point.h"),
        "firmware/ert_ops.h": shared_header("ert_ops.h"),
        f"tb/{ident}_tb.cpp": testbench(e),
        "tb_data/model.bin": model_file(lay, model_image(lay, e.fixed)),
        "tb_data/faces.bin": write_faces(e.faces),
        "tb_data/expected.bin": write_landmarks(e.expected),
    }
    if e.flow == "vitis":
        files[f"host/{ident}_host.cpp"] = host_program(e)
    if e.ddr:
        files["tb_data/leaves.bin"] = rows_file(lay, e.fixed)
    files["build.tcl"] = build_tcl(e)
    files["README.md"] = readme(e)
    files["hwcodesign.yaml"] = config_yaml(e, extra_config)
    files[MARKER] = MARKER_TEXT
    return files


def _check_args(fixed, name, trees_in_parallel, leaf_storage, values_per_word, port_bits,
                ap_types, flow, part, clock_mhz, extra_config):
    if not isinstance(fixed, FixedERT):
        raise ExportError(f"export_hls needs a FixedERT (hwcodesign.quantize.quantize_ert), got "
                          f"{type(fixed).__name__}")
    if not fixed.cascades:
        raise ExportError("the model has no cascades: nothing to export")
    if not isinstance(name, str):
        raise ConfigError(f"name must be a string, got {type(name).__name__}")
    if isinstance(trees_in_parallel, bool) or not isinstance(trees_in_parallel, (int, np.integer)):
        raise ConfigError(f"trees_in_parallel must be an integer, got {trees_in_parallel!r}")
    max_trees = max(c.n_trees for c in fixed.cascades)
    if not 1 <= int(trees_in_parallel) <= max(1, max_trees):
        raise ConfigError(f"trees_in_parallel = {trees_in_parallel} must be between 1 and the "
                          f"largest number of trees in a cascade ({max_trees})")
    if leaf_storage not in LEAF_STORAGES:
        raise ConfigError(f"leaf_storage must be one of {', '.join(LEAF_STORAGES)}, got "
                          f"{leaf_storage!r}")
    n_values = 2 * fixed.n_landmarks
    if values_per_word is not None and (
            isinstance(values_per_word, bool) or not isinstance(values_per_word, (int, np.integer))
            or not 1 <= int(values_per_word) <= n_values):
        raise ConfigError(f"values_per_word must be an integer in [1, {n_values}] (2N) or "
                          f"None, got {values_per_word!r}")
    if port_bits not in DDR_PORT_BITS or isinstance(port_bits, bool):
        raise ConfigError(f"ddr_port_bits must be one of {', '.join(map(str, DDR_PORT_BITS))}, "
                          f"got {port_bits!r}")
    if not isinstance(ap_types, (bool, np.bool_)):
        raise ConfigError(f"ap_types must be True or False, got {ap_types!r}")
    if flow not in FLOWS:
        raise ConfigError(f"flow must be one of {', '.join(FLOWS)}, got {flow!r}")
    check_project_args(part, clock_mhz, extra_config)
    if leaf_storage == "ddr" and codebook_method(fixed):
        raise ExportError("leaf codebooks are kept on chip: export them with leaf_storage "
                          "'bram' or 'uram', not 'ddr'")
    if leaf_storage == "ddr" and container_bits(fixed.spec.leaf_bits) > port_bits:
        raise ConfigError(f"ddr_port_bits = {port_bits} is narrower than one "
                          f"{container_bits(fixed.spec.leaf_bits)}-bit leaf value")
    _check_shifts(fixed)


def _check_shifts(fixed: FixedERT) -> None:
    spec = fixed.spec
    shifts = {
        "shape_frac + recip_frac - coef_frac (the similarity shift)":
            spec.shape_frac + spec.recip_frac - spec.coef_frac,
        "coef_frac + delta_frac - shape_frac (the feature shift)":
            spec.coef_frac + spec.delta_frac - spec.shape_frac,
        "shape_frac - out_frac (the output shift)": spec.shape_frac - spec.out_frac,
    }
    shifts.update({f"cascade {i}'s leaf shift": c.leaf_shift
                   for i, c in enumerate(fixed.cascades)})
    for what, value in shifts.items():
        if not 0 <= value < 64:
            raise ExportError(f"quant spec: {what} is {value}; the kernel (and the spec's "
                              "arithmetic shifts) need it in 0..63")


def xrt_stub_binding(identifier: str, ddr: bool) -> str:
    """The binding (``hls_kernels/ert/xrt_stub_bind.cpp.tmpl``) of ``hls_kernels/xrt_stub``'s
    kernel calls to the kernel ``identifier``, for running the generated host program on a CPU
    (:func:`hwcodesign.verify.csim.run_host_program`)."""
    ns = f"{identifier}_model"
    return fill(f"{T}/xrt_stub_bind.cpp.tmpl", {
        "name": identifier, "n_args": 11 if ddr else 10,
        "leaves": fill(f"{T}/leaves_port/stub_arg.inc.tmpl", {"ns": ns}) if ddr else ""})


def c_driver(identifier: str, ddr: bool, leaf_value_bytes: int = 2) -> str:
    """The C driver (``hls_kernels/ert/capi.cpp.tmpl``) that
    :func:`hwcodesign.verify.csim.build_library` compiles beside the kernel of the export whose
    top function is ``identifier``: ``hwc_load`` (COMMAND_LOAD with a model image),
    ``hwc_set_leaves`` (the leaf rows of leaf_storage 'ddr', ``leaf_value_bytes`` each),
    ``hwc_predict`` and ``hwc_counters``."""
    ns = f"{identifier}_model"
    port = f"{T}/leaves_port"
    return fill(f"{T}/capi.cpp.tmpl", {
        "name": identifier, "ns": ns, "leaf_value_bytes": leaf_value_bytes,
        "leaves_null": fill(f"{port}/null.inc.tmpl") if ddr else "",
        "leaves_arg": fill(f"{port}/capi_arg.inc.tmpl", {"ns": ns}) if ddr else "",
        "store_leaves": (fill(f"{port}/capi_store.inc.tmpl", {"ns": ns}) if ddr
                         else fill(f"{port}/capi_store_none.inc.tmpl"))})


__all__ = ["DEFAULT_STEPS", "FLOWS", "KERNEL_NAMES", "LEAF_STORAGES", "c_driver",
           "codebook_method", "export_hls", "kernel_identifier", "leaf_kind", "render_files",
           "xrt_stub_binding"]
