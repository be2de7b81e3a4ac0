"""Exploration throughput: trials per hour of the default ERT space with 1 and 2 worker
processes, side by side in one run, and the time split of a trial.

Both runs evaluate the same configurations (drawn once from the default space with a seeded
random sampler and queued in each study), so the ratio compares the engines, not luck in the
sampled model sizes.  Wall time counts from starting the workers to the last trial's end
(process start-up included).  Every worker trains with one thread (the default).

    python benchmarks/explore_throughput.py              # 24 trials per run
    python benchmarks/explore_throughput.py --trials 40 --workers 1 2 4
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hwcodesign.explore.space import load_space
from hwcodesign.explore.study import default_storage_url, monitor, open_study, start_workers


def configurations(space, count: int, seed: int) -> list[dict]:
    """``count`` parameter sets of ``space`` drawn by a seeded random sampler."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.ERROR)
    draw = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=seed))
    out = []
    for _ in range(count):
        trial = draw.ask()
        out.append({k: v for k, v in space.sample(trial).items() if k in space.varied()})
        draw.tell(trial, 0.0)
    return out


def run(space, configs: list[dict], workers: int, root: Path) -> dict:
    """Run the queued configurations with ``workers`` processes; wall time and timings."""
    out = root / f"w{workers}"
    study, space = open_study(space, default_storage_url(out), f"bench-w{workers}",
                              trials=len(configs))
    for params in configs:
        study.enqueue_trial(params)
    start = time.perf_counter()
    procs = start_workers(workers, default_storage_url(out), study.study_name, out, 5)
    monitor(study, space, procs, progress=False)
    wall = time.perf_counter() - start
    done = [t for t in study.get_trials() if t.state.name == "COMPLETE"]
    split: dict[str, float] = {}
    for t in done:
        for k, v in t.user_attrs["result"]["timings"].items():
            split[k] = split.get(k, 0.0) + v
    per_trial = [(t.datetime_complete - t.datetime_start).total_seconds() for t in done]
    return {"workers": workers, "trials": len(done), "wall_s": wall,
            "trials_per_hour": 3600 * len(done) / wall,
            "split_s": {k: v / max(1, len(done)) for k, v in split.items()},
            "trial_s": sum(per_trial) / max(1, len(per_trial))}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--trials", type=int, default=24)
    p.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", help="also write the figures here")
    args = p.parse_args()
    space = load_space()
    configs = configurations(space, args.trials, args.seed)
    print(f"default space {space.name}: {args.trials} identical trials per run, "
          f"{os.cpu_count()} cores")
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for w in args.workers:
            r = run(space, configs, w, Path(tmp))
            results.append(r)
            split = r["split_s"]
            whole = sum(split.values()) or 1.0
            print(f"  {w} worker(s): {r['trials']} trials in {r['wall_s']:.1f} s = "
                  f"{r['trials_per_hour']:,.0f} trials/h; mean trial {r['trial_s']:.2f} s "
                  "(" + ", ".join(f"{k} {v:.3f} s {v / whole:.0%}" for k, v in split.items())
                  + ")")
    base = results[0]["trials_per_hour"]
    for r in results[1:]:
        print(f"  speed-up {r['workers']} vs {results[0]['workers']} worker(s): "
              f"{r['trials_per_hour'] / base:.2f}x (goal >= 1.7x for 2)")
        slower = r["trial_s"] / results[0]["trial_s"]
        if slower > 1.2:  # the same trials took longer each: the cores were not free
            print(f"    note: each trial took {slower:.2f}x as long with {r['workers']} workers; "
                  f"other processes held the cores ({os.getloadavg()[0]:.1f} load now), so "
                  "this ratio understates the engine's")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1) + "\n")


if __name__ == "__main__":
    main()
