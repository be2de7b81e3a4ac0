"""``hwcodesign verify PATH``: every check of an exported project or ONNX file, chosen by the
kind the artifact records (:mod:`hwcodesign.verify.registry`); exit 1 if any check fails.
``--vitis`` adds Vitis HLS csim and csynth of an ERT project (:mod:`hwcodesign.verify.vitis`)."""

from __future__ import annotations

from .base import Command


class Verify(Command):
    name = "verify"
    help = "check an exported project or ONNX file: csim vs emulator, budgets"

    @staticmethod
    def add_arguments(parser) -> None:
        parser.add_argument("project", help="folder written by hwcodesign export hls, or a "
                            ".onnx file written by hwcodesign export onnx")
        parser.add_argument("--latency-budget-ms", metavar="X", help="largest latency per face")
        parser.add_argument("--mac-budget", metavar="N", help="largest multiply count per face")
        parser.add_argument("--target", help="check resources against this target instead")
        parser.add_argument("--vitis", action="store_true",
                            help="ERT projects: also run Vitis HLS csim and csynth (vitis_hls "
                                 "on PATH) and print the synthesis report beside the estimate")

    @staticmethod
    def run(args) -> int:
        from ..errors import VerifyError
        from ..verify import verify_project
        from ..verify.registry import artifact_kind
        from ..verify.report import parse_budget

        latency = parse_budget(args.latency_budget_ms, "--latency-budget-ms")
        macs = parse_budget(args.mac_budget, "--mac-budget")
        budgets = dict(target=args.target, latency_budget_ms=latency,
                       mac_budget=None if macs is None else int(macs))
        if args.vitis:
            from ..verify.ert_project import verify_ert_project

            if artifact_kind(args.project) != "ert_hls":
                raise VerifyError(f"{args.project}: --vitis runs Vitis HLS on ERT HLS projects "
                                  "only")
            report = verify_ert_project(args.project, vitis=True, **budgets)
        else:
            report = verify_project(args.project, **budgets)
        print(report.format_table())
        return 0 if report.passed else 1
