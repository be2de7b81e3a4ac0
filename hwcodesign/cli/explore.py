"""``hwcodesign explore``: a design-space exploration (Optuna study) of model variants for a
target; building its arguments imports neither optuna nor torch."""

from __future__ import annotations

from ..errors import ConfigError
from .base import Command


class Explore(Command):
    name = "explore"
    help = ("design-space exploration: Pareto front of model variants (accuracy, latency, "
            "resources) for a target")

    @staticmethod
    def add_arguments(parser) -> None:
        parser.description = (
            "Explore model variants for a target: train, quantize, emulate bit-exactly and "
            "estimate each trial, then write the Pareto set, plots and a report to "
            "--out/results. With no arguments: the bundled ERT space on dlib's example faces "
            "for a zcu104. Several machines share one study with the same --study and "
            "--storage; --resume continues a study after a crash without losing completed "
            "trials.")
        parser.add_argument("--space", metavar="YAML", default=None,
                            help="search space (default: the bundled ert_default.yaml: dlib's "
                                 "example faces, zcu104)")
        parser.add_argument("--out", default="explore_results", metavar="DIR",
                            help="results folder; holds study.db unless --storage is given "
                                 "(default explore_results)")
        parser.add_argument("--study", metavar="NAME", default=None,
                            help="study name (default: the space's name)")
        parser.add_argument("--storage", metavar="URL", default=None,
                            help="Optuna storage shared by several machines: sqlite:///FILE, "
                                 "postgresql://..., mysql://... or journal:FILE "
                                 "(default sqlite:///DIR/study.db)")
        parser.add_argument("--workers", type=int, default=None, metavar="N",
                            help="local worker processes (default: one per core, at most 2)")
        parser.add_argument("--trials", type=int, default=None, metavar="N",
                            help="target number of finished trials (default: the space's)")
        parser.add_argument("--resume", action="store_true",
                            help="continue the existing study (its stored space unless "
                                 "--space is given); trials of killed workers are retried")
        parser.add_argument("--heartbeat", type=int, default=5, metavar="S",
                            help="seconds between trial heartbeats; a trial silent for 3x this "
                                 "is failed and retried (default 5)")
        parser.add_argument("--threads", type=int, default=None, metavar="T",
                            help="BLAS/training threads per worker (default 1: the training's "
                                 "matrices are small; add workers, not threads)")
        parser.add_argument("--quiet", action="store_true", help="no progress bar")

    @staticmethod
    def run(args) -> int:
        from ..explore.run import default_workers, explore
        from ..explore.space import load_space

        if args.trials is not None and args.trials < 1:
            raise ConfigError(f"--trials must be at least 1, got {args.trials}")
        if args.threads is not None and args.threads < 1:
            raise ConfigError(f"--threads must be at least 1, got {args.threads}")
        space = load_space(args.space) if (args.space or not args.resume) else None
        workers = default_workers() if args.workers is None else args.workers
        result = explore(space, args.out, storage_url=args.storage, study_name=args.study,
                         workers=workers, resume=args.resume, heartbeat=args.heartbeat,
                         trials=args.trials, progress=not args.quiet, threads=args.threads)
        c = result.counts
        print(f"study {result.study_name}: {c['complete']} completed, {c['error']} failed with "
              f"an error (see the error column of trials.csv), {c['stale']} lost to killed "
              f"workers (retried), {c['running']} still running; {c['repeat']} repeated a "
              "measured configuration (not counted)")
        if result.stopped_early:
            print(f"stopped early: {result.stopped_early}")
        print(f"report -> {result.results_dir / 'report.html'} (and report.md, trials.csv, "
              "pareto.csv, plots)")
        return 1 if any(code != 0 for code in result.worker_codes) else 0
