"""The ERT flows a user runs: a dlib model quantized to a QuantSpec, exported as a Vitis HLS
project with the emulator's golden outputs and operation counts recorded, and the cost estimate
for its target -- one place for the CLI, ``explore`` and ``dsm``.

:func:`export_verified` takes a quantized model; :func:`export_ert_project` starts from a model
file (``.dat`` or ``dlib-68`` / ``dlib-5``), a spec and optionally an imglab XML of testbench
faces.  ``hwcodesign verify`` then checks the project (:mod:`hwcodesign.verify`).
"""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..cost import HLSDesign, Widths, estimate
from ..emit.hls_ert import export_hls
from ..emit.tb_data import default_tb_faces
from ..quantize import FixedERT
from ..verify.ert_emulator import Counters, emulate
from ..verify.project_record import target_record

__all__ = ["export_ert_project", "export_verified", "load_tb_faces"]


def export_verified(fixed: FixedERT, out_dir: str | os.PathLike, *, target, design: HLSDesign,
                    name: str = "ert_predictor", ap_types: bool | None = None,
                    flow: str = "vitis", tb_faces: list | None = None,
                    budgets: dict | None = None) -> tuple[Path, object]:
    """Estimate, then export ``fixed`` as the design the estimate priced, with the emulator's
    golden outputs and counters recorded in the project; return (project path, estimate).

    ``design.leaf_storage='auto'`` becomes the storage the estimator chose for ``target`` and an
    unset ``leaf_values_per_cycle`` the leaf word it priced, so the kernel emitted is the one
    estimated; ``ap_types`` (when given) replaces ``design.ap_types``; ``flow`` is ``vitis``
    (an XRT kernel) or ``vivado`` (an IP core).  ``budgets`` (``latency_ms``, ``macs``) are
    recorded for :func:`hwcodesign.verify.verify_project` to check when it is given none."""
    if ap_types is not None and bool(ap_types) != design.ap_types:
        design = replace(design, ap_types=bool(ap_types))
    est = estimate(fixed, Widths.of(fixed.spec), design, target)
    faces = default_tb_faces() if tb_faces is None else tb_faces
    counters = Counters()
    expected = emulate(fixed, faces, counters=counters)
    ddr = est.leaf_storage == "ddr"
    path = export_hls(
        fixed, out_dir, name=name, trees_in_parallel=design.trees_in_parallel,
        leaf_storage=est.leaf_storage,
        values_per_word=None if ddr else est.structure.capacity["VALUES_PER_WORD"],
        ddr_port_bits=design.ddr_port_bits, ap_types=design.ap_types, flow=flow,
        part=target.part, clock_mhz=est.clock_mhz, tb_faces=faces, expected=expected,
        extra_config={"target": target_record(target),
                      "design_estimated": design.to_dict(),
                      "emulator_counts_per_face": counters.per_face(),
                      "estimate": est.to_dict(),
                      **({"budgets": dict(budgets)} if budgets else {})})
    return path, est


def load_tb_faces(xml: str | os.PathLike, *, allow_outside: bool = False) -> list:
    """The testbench faces of an imglab XML: (grey image, (B, 4) boxes) per image, the
    ignored boxes left out."""
    from ..data import group_by_image, load_gray, load_imglab

    samples = (s for s in load_imglab(xml, allow_outside=allow_outside) if not s.ignore)
    return [(load_gray(path), np.array([s.box for s in group]))
            for path, group in group_by_image(samples)]


def export_ert_project(model: str | os.PathLike, out_dir: str | os.PathLike, *, target,
                       design: HLSDesign, quant=None, name: str | None = None,
                       ap_types: bool | None = None, flow: str = "vitis",
                       tb_xml: str | os.PathLike | None = None,
                       allow_outside: bool = False) -> tuple[Path, object]:
    """Quantize the model file ``model`` (a ``.dat`` or a name of
    :data:`hwcodesign.resources.DLIB_MODELS`) to ``quant`` (a QuantSpec, a YAML path or None
    for the defaults) and export it verified (:func:`export_verified`), with the faces of
    ``tb_xml`` as testbench (default: the bundled demo faces and synthetic edge cases); return
    (project path, estimate)."""
    from ..ert import load_dat
    from ..quantize import QuantSpec, quantize_ert
    from ..resources import resolve_model

    spec = quant if isinstance(quant, QuantSpec) else (
        QuantSpec.load(quant) if quant else QuantSpec())
    fixed = quantize_ert(load_dat(resolve_model(model)), spec)
    faces = None if tb_xml is None else load_tb_faces(tb_xml, allow_outside=allow_outside)
    return export_verified(fixed, out_dir, target=target, design=design,
                           name=name or Path(model).stem, ap_types=ap_types, flow=flow,
                           tb_faces=faces)
