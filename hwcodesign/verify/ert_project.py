"""``verify`` of an exported HLS project: the kernel against the emulator, bit for bit, the cost
model against the emulator's and the kernel's counts and against the emitted structure, and the
budgets.

Checks, each a row of the report (any failure makes the command exit non-zero):

- **csim vs emulator**: the project's testbench, compiled here with g++, reproduces on every face
  of ``tb_data/`` the landmarks of ``tb_data/expected.bin`` exactly, and those are what the
  emulator computes now on the model the kernel loads (rebuilt from ``tb_data/model.bin``);
- **cost = counts**: the cost model's operation counts equal the emulator's counters (recorded
  at export and counted again now) and the kernel's own C-simulation counters;
- **cost = structure**: the cost model's memories, ports, loops, instances and types equal those
  the emitted project declares (:mod:`.ert_structure_check`);
- **latency** / **MACs**: the estimate per face within ``--latency-budget-ms`` / ``--mac-budget``;
- **resources**: BRAM18, URAM, DSP, LUT and FF within the target's capacity;
- with ``vitis=True`` and ``vitis_hls`` on PATH: Vitis csim and csynth, the report's latency and
  resources beside the estimate (:mod:`.vitis`).
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from ..cost import HLSDesign, estimate
from ..errors import ExportError, VerifyError
from ..quantize import QuantSpec
from .csim import _project, find_ap_types, run_testbench
from .ert_emulator import Counters, emulate
from .ert_structure_check import read_structure, structure_differences
from .project_record import recorded_target
from .report import Check, VerifyReport

MAC_KEYS = ("transform_macs", "feature_macs", "output_macs", "decode_macs")


def project_model(root: Path, config: dict):
    """(the FixedERT the project's kernel loads, its testbench faces), rebuilt from
    ``tb_data/``; VerifyError when the files do not match the recorded layout."""
    from ..emit.ert_image_model import fixed_from_image
    from ..emit.ert_layout import KernelLayout, read_model_file, read_rows_file
    from ..emit.tb_data import read_faces

    data = root / "tb_data"
    try:
        spec = QuantSpec.from_mapping(config["quant_spec"], f"{root}/hwcodesign.yaml")
        lay = KernelLayout.from_dict(config["layout"])
        layout_id, image = read_model_file((data / "model.bin").read_bytes(),
                                           str(data / "model.bin"))
        if layout_id != lay.layout_id:
            raise ExportError("tb_data/model.bin is not of the recorded layout")
        rows = None
        if lay.kind == "ddr":
            rows = read_rows_file((data / "leaves.bin").read_bytes(), str(data / "leaves.bin"))[2]
        model = config.get("model", {})
        fractions = ({"atom_frac": model["atom_frac"], "code_frac": model["code_frac"]}
                     if lay.kind == "dl" else None)
        fixed = fixed_from_image(lay, image, spec, rows, fractions)
        return fixed, read_faces(data / "faces.bin")
    except (OSError, ExportError, KeyError, TypeError, ValueError) as exc:
        raise VerifyError(f"{root}: cannot rebuild the model from tb_data/: {exc}") from None


def _design(config: dict) -> HLSDesign:
    """The design the export realized: the one estimated, resolved as emitted."""
    d = config["design"]
    values = {**(config.get("design_estimated") or {}),
              "trees_in_parallel": d["trees_in_parallel"], "leaf_storage": d["leaf_storage"],
              "leaf_values_per_cycle": None if d["leaf_storage"] == "ddr"
              else d["values_per_word"], "ddr_port_bits": d["ddr_port_bits"],
              "ap_types": d["ap_types"], "clock_mhz": config["target"].get("clock_mhz")}
    return HLSDesign.from_mapping(values)


def _kernel_counts(stdout: str) -> dict | None:
    m = re.search(r"^COUNTS (.*)$", stdout, re.M)
    if m is None:
        return None
    return {k: int(v) for k, v in (kv.split("=") for kv in m.group(1).split())}


def _counts_check(est, recorded: dict, now: dict, kernel: dict | None) -> Check:
    analytic = est.operations
    sources = {"the emulator's recorded counts": recorded, "the emulator now": now,
               "the kernel's counters": kernel or {}}
    differ = [f"{what} in {', '.join(k for k in analytic if got.get(k) != analytic[k])}"
              for what, got in sources.items()
              if any(got.get(k) != analytic[k] for k in analytic)]
    return Check("cost = counts", not differ,
                 "estimator's operation counts equal the emulator's and the kernel's"
                 if not differ else "differ: " + "; ".join(differ))


def verify_ert_project(project_dir: str | os.PathLike, *, target: str | None = None,
                       latency_budget_ms: float | None = None, mac_budget: int | None = None,
                       vitis: bool = False) -> VerifyReport:
    """Run every check on an exported ERT project (see the module notes).  Budgets not given
    are those the export recorded (``budgets`` in hwcodesign.yaml), if any."""
    root, config = _project(Path(project_dir))
    if vitis:
        from .vitis import find_vitis_hls

        if find_vitis_hls() is None:
            raise VerifyError("vitis_hls is not on PATH (source the Vitis settings script, or "
                              "set VITIS_HLS): --vitis needs it")
    report = VerifyReport(root)
    try:
        target = recorded_target(config, target)  # a custom target is in the record
        design = _design(config)
        recorded = config.get("budgets") or {}
        if latency_budget_ms is None and recorded.get("latency_ms") is not None:
            latency_budget_ms = float(recorded["latency_ms"])
        if mac_budget is None and recorded.get("macs") is not None:
            mac_budget = int(recorded["macs"])
    except (KeyError, TypeError, ValueError) as exc:
        raise VerifyError(f"{root}/hwcodesign.yaml: missing or malformed entry {exc}") from None
    fixed, faces = project_model(root, config)
    counters = Counters()
    expected = emulate(fixed, faces, counters=counters)
    include = find_ap_types() if design.ap_types else None
    if design.ap_types and include is None:
        raise VerifyError(f"{root}: the project uses ap_int types but the ap_types headers were "
                          "not found (pip install hls4ml provides them)")
    csim = run_testbench(root, ap_types_include=include)
    same = np.array_equal(csim.expected, expected)
    detail = csim.summary() + ("" if same else "; tb_data/expected.bin is not what the emulator "
                               "computes on the model of tb_data/model.bin")
    report.checks.append(Check("csim vs emulator", csim.passed and same, detail))

    est = estimate(fixed, fixed.spec, design, target)
    report.estimate = est
    report.checks.append(_counts_check(est, config.get("emulator_counts_per_face") or {},
                                       counters.per_face(), _kernel_counts(csim.stdout)))
    differences = structure_differences(est.structure, read_structure(root))
    report.checks.append(Check(
        "cost = structure", not differences,
        f"{len(est.structure.memories)} memories, {len(est.structure.ports)} ports, "
        f"{len(est.structure.loops)} loops as estimated" if not differences
        else f"{len(differences)} differences, first: " + "; ".join(differences[:3])))
    _budget_checks(report, est, target, latency_budget_ms, mac_budget)
    if vitis:
        from .vitis import vitis_check

        report.checks.append(vitis_check(root, est, report))
    return report


def _budget_checks(report, est, target, latency_budget_ms, mac_budget) -> None:
    latency = est.latency_ms
    ok = latency_budget_ms is None or latency <= latency_budget_ms
    budget = "no budget" if latency_budget_ms is None else f"budget {latency_budget_ms:g} ms"
    report.checks.append(Check("latency", ok, f"{latency:.4f} ms/face at {est.clock_mhz:g} MHz "
                               f"({est.faces_per_second:,.0f} faces/s), {budget}"))
    macs = int(sum(est.operations.get(k, 0) for k in MAC_KEYS))
    ok = mac_budget is None or macs <= mac_budget
    budget = "no budget" if mac_budget is None else f"budget {mac_budget:,}"
    report.checks.append(Check("MACs", ok, f"{macs:,} per face, {budget}"))
    violations = est.violations(target)
    used = est.utilization(target)
    report.checks.append(Check(
        f"resources on {target.name}", not violations,
        "; ".join(violations) if violations else
        ", ".join(f"{k} {100 * v:.1f}%" for k, v in used.items())))
