"""``verify`` of an exported HLS project: the kernel against the emulator, bit for bit, and the
cost model against the emulator's counts and the budgets.

Checks, each a row of the report (any failure makes the command exit non-zero):

- **csim**: the project's testbench, compiled here with g++, reproduces the emulator's landmarks
  on every face of ``tb_data/`` exactly;
- **counts**: the cost model's operation counts equal the emulator's counters (cost = counts);
- **latency** / **MACs**: the estimate per face within ``--latency-budget-ms`` / ``--mac-budget``;
- **resources**: BRAM18, URAM, DSP, LUT and FF within the target's capacity.
"""

from __future__ import annotations

import os
from pathlib import Path

from ..cost import HLSDesign, ModelDims, Widths, estimate
from ..errors import VerifyError
from ..quantize import QuantSpec
from .csim import find_ap_types, read_project, run_testbench
from .project_record import recorded_target
from .report import Check, VerifyReport

MAC_KEYS = ("transform_macs", "feature_macs", "output_macs", "decode_macs")


def verify_ert_project(project_dir: str | os.PathLike, *, target: str | None = None,
                       latency_budget_ms: float | None = None, mac_budget: int | None = None
                       ) -> VerifyReport:
    """Run every check on an exported ERT project (see the module notes).  Budgets not given
    are those the export recorded (``budgets`` in hwcodesign.yaml), if any."""
    root = Path(project_dir)
    _, config = read_project(root, "ert_hls", "an ERT HLS project")
    report = VerifyReport(root)
    try:
        model, design_cfg = config["model"], config["design"]
        spec = QuantSpec.from_mapping(config["quant_spec"], f"{root}/hwcodesign.yaml")
        target = recorded_target(config, target)  # a custom target is in the record
        clock = config["target"].get("clock_mhz")
        dims = ModelDims(model["landmarks"], list(zip(model["trees"], model["depths"],
                                                      model["feature_pool_sizes"])),
                         model.get("codebooks") or ())
        design = HLSDesign.from_mapping({**config.get("design_estimated", {}),
                                         "trees_in_parallel": design_cfg["trees_in_parallel"],
                                         "leaf_storage": design_cfg["leaf_storage"],
                                         "clock_mhz": clock})
        recorded = config.get("budgets") or {}
        if latency_budget_ms is None and recorded.get("latency_ms") is not None:
            latency_budget_ms = float(recorded["latency_ms"])
        if mac_budget is None and recorded.get("macs") is not None:
            mac_budget = int(recorded["macs"])
    except (KeyError, TypeError, ValueError) as exc:
        raise VerifyError(f"{root}/hwcodesign.yaml: missing or malformed entry {exc}") from None

    include = find_ap_types() if design_cfg.get("ap_types") else None
    if design_cfg.get("ap_types") and include is None:
        raise VerifyError(f"{root}: the project uses ap_int types but the ap_types headers were "
                          "not found (pip install hls4ml provides them)")
    csim = run_testbench(root, ap_types_include=include)
    report.checks.append(Check("csim vs emulator", csim.passed, csim.summary()))

    est = estimate(dims, Widths.of(spec), design, target)
    report.estimate = est
    analytic = est.operations  # per face, totals over the cascades
    counted = config.get("emulator_counts_per_face") or {}
    differ = [k for k in analytic if counted.get(k) != analytic[k]]
    report.checks.append(Check(
        "cost = counts", not differ and bool(counted),
        "estimator's operation counts equal the emulator's" if not differ and counted else
        f"differ in {', '.join(differ) or 'all (no emulator counts recorded)'}"))

    latency = est.latency_ms
    ok = latency_budget_ms is None or latency <= latency_budget_ms
    budget = "no budget" if latency_budget_ms is None else f"budget {latency_budget_ms:g} ms"
    report.checks.append(Check("latency", ok, f"{latency:.4f} ms/face at "
                               f"{design.clock_mhz or target.clock_mhz:g} MHz "
                               f"({est.faces_per_second:,.0f} faces/s), {budget}"))
    macs = int(sum(analytic.get(k, 0) for k in MAC_KEYS))
    ok = mac_budget is None or macs <= mac_budget
    budget = "no budget" if mac_budget is None else f"budget {mac_budget:,}"
    report.checks.append(Check("MACs", ok, f"{macs:,} per face, {budget}"))
    violations = est.violations(target)
    used = est.utilization(target)
    report.checks.append(Check(
        f"resources on {target.name}", not violations,
        "; ".join(violations) if violations else
        ", ".join(f"{k} {100 * v:.1f}%" for k, v in used.items())))
    return report
