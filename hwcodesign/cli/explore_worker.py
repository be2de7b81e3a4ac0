"""One exploration worker process: ``python -m hwcodesign.cli.explore_worker --storage URL
--study NAME [--worker I] [--out DIR] [--heartbeat S] [--threads T] [--seed N]``.

``hwcodesign explore --workers N`` starts N of these; each opens the shared study, runs trials
until the study has its target number and exits (see
:func:`hwcodesign.explore.study.run_worker`).  It lives with the command line, which parses
arguments; the study's code stays free of argparse.
"""

from __future__ import annotations

import argparse
import sys

from ..errors import HwcodesignError


def main(argv: list[str] | None = None) -> int:
    """Run one worker with the command line ``argv``; its exit code."""
    p = argparse.ArgumentParser(prog="python -m hwcodesign.cli.explore_worker")
    p.add_argument("--storage", required=True)
    p.add_argument("--study", required=True)
    p.add_argument("--worker", type=int, default=0)
    p.add_argument("--out", default=None)
    p.add_argument("--heartbeat", type=int, default=5)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--seed", type=int, default=None,
                   help="the sampler's seed (default: from the host, process id and --worker)")
    args = p.parse_args(argv)
    try:
        from ..explore.study import open_study, run_worker

        study, space = open_study(None, args.storage, args.study, resume=True,
                                  heartbeat=args.heartbeat, worker=args.worker,
                                  seed=args.seed)
        if space.kind == "cnn":
            import torch

            torch.set_num_threads(max(1, args.threads))
        done = run_worker(study, space, out_dir=args.out, worker=args.worker,
                          num_threads=max(1, args.threads), heartbeat=args.heartbeat)
        print(f"worker {args.worker}: {done} trial(s)", flush=True)
        return 0
    except HwcodesignError as exc:
        print(f"hwcodesign explore worker: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
