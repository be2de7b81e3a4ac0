"""Exploration throughput: trials per hour of the default ERT space with 1, 2 and 4 worker
processes on SQLite and on PostgreSQL, side by side in one run, and the time split of a trial.

Both runs evaluate the same configurations (drawn once from the default space with a seeded
random sampler and queued in each study), so the ratio compares the engines, not luck in the
sampled model sizes.  Wall time counts from starting the workers to the last trial's end
(process start-up included).  Every worker trains with one thread (the default).

    python benchmarks/explore_throughput.py              # 24 trials per run
    python benchmarks/explore_throughput.py --trials 40 --workers 1 2 4
    python benchmarks/explore_throughput.py --storage postgresql --postgres-url URL

PostgreSQL: ``--postgres-url`` (a database the benchmark may fill), else a throw-away cluster
started here as the tests start theirs (``tests/pg_cluster.py``: needs PostgreSQL's server
installed); without either the PostgreSQL column says why it is empty.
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


def run(space, configs: list[dict], workers: int, root: Path, url: str | None = None,
        label: str = "sqlite") -> dict:
    """Run the queued configurations with ``workers`` processes on storage ``url`` (default:
    the results folder's SQLite file); wall time and timings."""
    out = root / f"{label}-w{workers}"
    url = url or default_storage_url(out)
    study, space = open_study(space, url, f"bench-{label}-w{workers}", trials=len(configs))
    for params in configs:
        study.enqueue_trial(params)
    start = time.perf_counter()
    procs = start_workers(workers, url, study.study_name, out, 5)
    monitor(study, space, procs, progress=False)
    wall = time.perf_counter() - start
    done = [t for t in study.get_trials() if t.state.name == "COMPLETE"]
    split: dict[str, float] = {}
    for t in done:
        for k, v in t.user_attrs["result"]["timings"].items():
            split[k] = split.get(k, 0.0) + v
    per_trial = [(t.datetime_complete - t.datetime_start).total_seconds() for t in done]
    return {"storage": label, "workers": workers, "trials": len(done), "wall_s": wall,
            "trials_per_hour": 3600 * len(done) / wall,
            "split_s": {k: v / max(1, len(done)) for k, v in split.items()},
            "trial_s": sum(per_trial) / max(1, len(per_trial))}


def postgres_urls(given: str | None):
    """(a function workers -> database URL, a cleanup function), or (None, reason)."""
    if given:
        return (lambda workers: given), (lambda: None)
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from pg_cluster import ClusterUnavailable, start_cluster

    try:
        cluster = start_cluster()
    except ClusterUnavailable as exc:
        return None, str(exc)
    return (lambda workers: cluster.create_database(f"bench_w{workers}")), cluster.stop


def report(r: dict) -> None:
    split = r["split_s"]
    whole = sum(split.values()) or 1.0
    print(f"  {r['storage']:<10} {r['workers']} worker(s): {r['trials']} trials in "
          f"{r['wall_s']:.1f} s = {r['trials_per_hour']:,.0f} trials/h; mean trial "
          f"{r['trial_s']:.2f} s (" + ", ".join(f"{k} {v:.3f} s {v / whole:.0%}"
                                                for k, v in split.items()) + ")")


def table(results: list[dict], workers: list[int], storages: list[str], why: dict) -> None:
    """Trials per hour, one row per worker count, one column per storage."""
    print("\n| workers | " + " | ".join(f"{s} trials/h" for s in storages) + " |")
    print("|---|" + "---|" * len(storages))
    for w in workers:
        cells = []
        for s in storages:
            r = [x for x in results if x["storage"] == s and x["workers"] == w]
            cells.append(f"{r[0]['trials_per_hour']:,.0f}" if r else f"- ({why.get(s, '')})")
        print(f"| {w} | " + " | ".join(cells) + " |")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--trials", type=int, default=24)
    p.add_argument("--workers", type=int, nargs="+", default=[1, 2, 4])
    p.add_argument("--storage", nargs="+", choices=["sqlite", "postgresql"],
                   default=["sqlite", "postgresql"])
    p.add_argument("--postgres-url", default=None,
                   help="a PostgreSQL database to use (default: a throw-away cluster)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", help="also write the figures here")
    args = p.parse_args()
    space = load_space()
    configs = configurations(space, args.trials, args.seed)
    print(f"default space {space.name}: {args.trials} identical trials per run, "
          f"{os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}")
    results, why, cleanup = [], {}, (lambda: None)
    urls = {"sqlite": lambda workers: None}
    if "postgresql" in args.storage:
        make, cleanup_or_reason = postgres_urls(args.postgres_url)
        if make is None:
            why["postgresql"] = cleanup_or_reason
            print(f"  postgresql: not measured ({cleanup_or_reason})")
        else:
            urls["postgresql"], cleanup = make, cleanup_or_reason
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for storage in args.storage:
                if storage not in urls:
                    continue
                for w in args.workers:
                    r = run(space, configs, w, Path(tmp), urls[storage](w), storage)
                    results.append(r)
                    report(r)
    finally:
        cleanup()
    for storage in args.storage:
        rows = [r for r in results if r["storage"] == storage]
        for r in rows[1:]:
            print(f"  {storage}: speed-up {r['workers']} vs {rows[0]['workers']} worker(s): "
                  f"{r['trials_per_hour'] / rows[0]['trials_per_hour']:.2f}x")
            slower = r["trial_s"] / rows[0]["trial_s"]
            if slower > 1.2:  # the same trials took longer each: the cores were not free
                print(f"    note: each trial took {slower:.2f}x as long with {r['workers']} "
                      f"workers; the cores were shared ({os.cpu_count()} cores, load "
                      f"{os.getloadavg()[0]:.1f} now), so this ratio understates the engine's")
    table(results, args.workers, args.storage, why)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1) + "\n")


if __name__ == "__main__":
    main()
