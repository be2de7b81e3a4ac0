"""An exploration worker process that stops before its K-th evaluation until told to go on, so
that a test knows where a worker is instead of polling for it and racing it.

    python tests/paused_worker.py K WORKER-ARGUMENTS...

runs ``python -m hwcodesign.cli.explore_worker WORKER-ARGUMENTS``, except that when the worker is
about to evaluate its K-th configuration (its trial is RUNNING, its parameters are sampled and
its heartbeat is going), it prints ``paused at K`` on stdout and waits for a line on stdin.  The
test then writes that line, or kills the process where it stands.
"""

from __future__ import annotations

import sys

from hwcodesign.cli import explore_worker as worker
from hwcodesign.explore import objectives


def pausing(make_evaluator, pause_at: int):
    """``make_evaluator`` whose evaluators wait on stdin before their ``pause_at``-th call."""

    def make(space, num_threads=1):
        evaluator = make_evaluator(space, num_threads)
        evaluate, calls = evaluator.evaluate, [0]

        def paused_evaluate(*args, **kwargs):
            calls[0] += 1
            if calls[0] == pause_at:
                print(f"paused at {pause_at}", flush=True)
                sys.stdin.readline()
            return evaluate(*args, **kwargs)

        evaluator.evaluate = paused_evaluate
        return evaluator

    return make


if __name__ == "__main__":
    # run_worker imports make_evaluator from the module when it starts: patch it there
    objectives.make_evaluator = pausing(objectives.make_evaluator, int(sys.argv[1]))
    sys.exit(worker.main(sys.argv[2:]))
