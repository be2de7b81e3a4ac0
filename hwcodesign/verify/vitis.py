"""Vitis HLS on an exported ERT project, when ``vitis_hls`` is on PATH: C simulation and
synthesis by the project's ``build.tcl`` (:func:`run_vitis`), the synthesis report's latency and
resources (:func:`read_csynth`, from ``csynth.xml``: ``AreaEstimates/Resources`` and
``PerformanceEstimates/SummaryOfOverallLatency``) and the table of estimate against report that
``verify --vitis`` prints (:func:`vitis_check`).  ``hwcodesign calibrate`` fits the estimator's
constants from such reports.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import xml.etree.ElementTree as ElementTree
from pathlib import Path

from ..errors import VerifyError
from .report import Check

#: csynth.xml's resource names -> the estimator's
RESOURCES = {"LUT": "luts", "FF": "ffs", "DSP": "dsps", "BRAM_18K": "bram18", "URAM": "uram"}


def find_vitis_hls() -> str | None:
    """The ``vitis_hls`` executable on PATH (``$VITIS_HLS`` if set), or None."""
    name = os.environ.get("VITIS_HLS") or "vitis_hls"
    return shutil.which(name)


def report_path(project_dir) -> Path | None:
    """The top-level synthesis report of a project built by its build.tcl, or None."""
    root = Path(project_dir)
    for solution in sorted(root.glob("*_prj/solution*/syn/report")):
        for name in ("csynth.xml", *(p.name for p in solution.glob("*_csynth.xml"))):
            if (solution / name).is_file():
                return solution / name
    return None


def run_vitis(project_dir, steps=("csim", "csynth"), timeout_s: float = 7200.0) -> Path:
    """Run ``vitis_hls -f build.tcl -tclargs STEPS`` in the project; the synthesis report's
    path.  VerifyError when vitis_hls is missing, fails or writes no report."""
    exe = find_vitis_hls()
    if exe is None:
        raise VerifyError("vitis_hls is not on PATH (source the Vitis settings script, or set "
                          "VITIS_HLS): --vitis needs it")
    root = Path(project_dir)
    try:
        proc = subprocess.run([exe, "-f", "build.tcl", "-tclargs", *steps], cwd=root,
                              capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        raise VerifyError(f"vitis_hls ran longer than {timeout_s:g} s on {root}") from None
    if proc.returncode != 0:
        tail = "\n".join((proc.stdout + proc.stderr).strip().splitlines()[-20:])
        raise VerifyError(f"vitis_hls failed on {root} (exit status {proc.returncode}):\n{tail}")
    report = report_path(root)
    if report is None:
        raise VerifyError(f"vitis_hls wrote no synthesis report under {root}/*_prj")
    return report


def _number(node, path: str):
    found = node.find(path)
    if found is None or found.text is None:
        return None
    try:
        return float(found.text.strip())
    except ValueError:
        return None


def read_csynth(path) -> dict:
    """A csynth.xml's top module: ``resources`` (luts, ffs, dsps, bram18, uram), ``latency``
    (best and worst cycles), ``interval``, ``clock_ns`` (estimated and target) and ``top``."""
    try:
        root = ElementTree.parse(path).getroot()
    except (OSError, ElementTree.ParseError) as exc:
        raise VerifyError(f"{path}: not a readable synthesis report ({exc})") from None
    area = root.find("AreaEstimates/Resources")
    if area is None:
        raise VerifyError(f"{path}: no AreaEstimates/Resources: not a csynth.xml")
    resources = {}
    for tag, key in RESOURCES.items():
        value = _number(area, tag)
        if value is None and tag == "DSP":
            value = _number(area, "DSP48E")   # the name in earlier releases
        resources[key] = int(value or 0)
    lat = "PerformanceEstimates/SummaryOfOverallLatency/"
    return {"top": (root.findtext("UserAssignments/TopModelName") or "").strip(),
            "resources": resources,
            "latency": {"best": _number(root, lat + "Best-caseLatency"),
                        "worst": _number(root, lat + "Worst-caseLatency")},
            "interval": _number(root, lat + "Interval-max"),
            "clock_ns": {"estimated": _number(root, "PerformanceEstimates/"
                                                    "SummaryOfTimingAnalysis/"
                                                    "EstimatedClockPeriod"),
                         "target": _number(root, "UserAssignments/TargetClockPeriod")}}


def comparison_table(estimate, report: dict) -> str:
    """Estimate and synthesis report side by side (and their ratio)."""
    lines = [f"{'':<22}{'estimate':>12}{'csynth':>12}{'ratio':>8}"]
    worst = report["latency"]["worst"]
    rows = [("cycles per face", estimate.total_cycles, worst)]
    rows += [(key, estimate.resources[key], report["resources"][key]) for key in
             ("bram18", "uram", "dsps", "luts", "ffs")]
    for label, mine, theirs in rows:
        ratio = f"{theirs / mine:.2f}" if mine and theirs is not None else "-"
        lines.append(f"  {label:<20}{mine:>12,}{'' if theirs is None else f'{theirs:,.0f}':>12}"
                     f"{ratio:>8}")
    clock = report["clock_ns"]
    if clock["estimated"]:
        lines.append(f"  clock: {clock['estimated']:g} ns estimated by csynth, target "
                     f"{clock['target'] or '?'} ns")
    return "\n".join(lines)


def vitis_check(project_dir, estimate, report) -> Check:
    """``verify --vitis``: Vitis csim and csynth of the project; the comparison table goes to
    the verify report's tables.  The check fails when vitis_hls fails (csim included)."""
    path = run_vitis(project_dir)
    synth = read_csynth(path)
    report.tables.append(comparison_table(estimate, synth))
    return Check("vitis csim + csynth", True,
                 f"{path.relative_to(Path(project_dir))}: {synth['resources']['luts']:,} LUT, "
                 f"{synth['resources']['dsps']} DSP, worst {synth['latency']['worst']} cycles")
