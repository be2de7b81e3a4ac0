"""``hwcodesign calibrate REPORT... --target T --out FILE``: fit the ERT estimator's LUT, FF and
DSP constants (:class:`hwcodesign.cost.ert_kernel.LogicConstants`) to Vitis HLS synthesis
reports of exported projects, and write them as the target's calibration file
(:mod:`hwcodesign.cost.calibration`)."""

from __future__ import annotations

from pathlib import Path

from ..errors import ConfigError
from .base import Command


def _project_of(path: Path) -> tuple[Path, Path]:
    """(project folder, csynth.xml) of a REPORT argument: a project folder built by its
    build.tcl, or a csynth.xml inside one."""
    from ..verify.vitis import report_path

    if path.is_dir():
        report = report_path(path)
        if report is None:
            raise ConfigError(f"{path}: no synthesis report (run vitis_hls -f build.tcl, or "
                              "hwcodesign verify --vitis, first)")
        return path, report
    for parent in path.parents:
        if (parent / "hwcodesign.yaml").is_file():
            return parent, path
    raise ConfigError(f"{path}: not a synthesis report inside an exported project")


def pairs_of(paths, target) -> list[tuple]:
    """(estimate at the default constants, report resources) of every REPORT."""
    from ..cost import estimate
    from ..cost.ert_kernel import LogicConstants
    from ..verify.csim import _project
    from ..verify.ert_project import _design, project_model
    from ..verify.vitis import read_csynth

    pairs = []
    for given in paths:
        root, report = _project_of(Path(given))
        _, config = _project(root)
        fixed, _ = project_model(root, config)
        est = estimate(fixed, fixed.spec, _design(config), target, constants=LogicConstants())
        pairs.append((est, read_csynth(report)["resources"]))
    return pairs


class Calibrate(Command):
    name = "calibrate"
    help = "fit the ERT estimator's LUT/FF/DSP constants to Vitis HLS synthesis reports"

    @staticmethod
    def add_arguments(parser) -> None:
        parser.add_argument("reports", nargs="+", metavar="REPORT",
                            help="an exported project built by Vitis HLS, or its csynth.xml")
        parser.add_argument("--target", required=True, help="the target the constants are for")
        parser.add_argument("--out", required=True, metavar="YAML",
                            help="calibration file to write (targets/calibration/<target>.yaml "
                                 "in the package, or a folder named by "
                                 "$HWCODESIGN_CALIBRATION_DIR, is used by the estimator)")

    @staticmethod
    def run(args) -> int:
        from ..cost.calibration import fit_constants, write_calibration
        from .base import fpga_target

        target = fpga_target(args.target)
        pairs = pairs_of(args.reports, target)
        constants = fit_constants(pairs)
        path = write_calibration(args.out, target.name, constants, list(args.reports))
        for est, rep in pairs:
            print(f"{est.dims.n_landmarks} landmarks, {est.leaf_storage}: estimate "
                  f"{est.resources['luts']:,} LUT / {est.resources['ffs']:,} FF / "
                  f"{est.resources['dsps']} DSP, report {rep['luts']:,} / {rep['ffs']:,} / "
                  f"{rep['dsps']}")
        print(f"calibration of {target.name} ({len(pairs)} reports) -> {path}")
        return 0
