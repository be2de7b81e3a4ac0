"""ERT training, hwcodesign vs dlib, side by side on the same data, options and threads.

A grid of tree depth x oversampling amount (default {2, 4, 5} x {20, 300}), each cell run
quiet and then with one busy process on one core (started and stopped by this script: a Python
loop pinned to core 0), over 3 seeds.  Both train on
../shared/data/dlib_faces/training_with_face_landmarks.xml (or the bundled copy) with dlib's
other defaults (nu 0.1, pool 400, 20 test splits, lambda 0.1; 2 threads) and are tested with
dlib.test_shape_predictor on testing_with_face_landmarks.xml.  The cascade and tree counts
default to 5 x 100 to keep the grid within half an hour (dlib's own default is 10 x 500; pass
--cascades 10 --trees 500 for it).  Each training runs in a fresh child process, dlib and ours
alternating, so that wall time and peak RSS are its own.  A cell's ratios are ours / dlib's on
the means over the seeds; the goal is time <= 1.0 and test error <= 1.05 in every cell.

A second, short run with ``--scale-oversampling`` samples (1 cascade, 20 trees; 18 x 3000 =
54,000 samples) compares peak memory where the training set, not the libraries, dominates.
The machine's load average (``os.getloadavg``) is printed per cell: the machine may be shared.

    python benchmarks/ert_train_vs_dlib.py [--depths 2 4 5] [--oversampling 20 300]
        [--seeds 0 1 2] [--cascades 5] [--trees 100] [--loads quiet busy]
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from _common import FACES, ROOT, require_dlib

CHILD = r"""
import json, resource, sys, time
impl, seed, out, cascades, trees, threads = sys.argv[1], sys.argv[2], sys.argv[3], \
    int(sys.argv[4]), int(sys.argv[5]), int(sys.argv[6])
train, test, oversampling, depth = sys.argv[7], sys.argv[8], int(sys.argv[9]), int(sys.argv[10])
rss = lambda: resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
import dlib
if impl == "ours":
    import cv2
    from hwcodesign.ert import save_dat
    from hwcodesign.ert.trainer import ERTTrainer
base = rss()
if impl == "dlib":
    o = dlib.shape_predictor_training_options()
    o.oversampling_amount, o.tree_depth = oversampling, depth
    o.cascade_depth, o.num_trees_per_cascade_level = cascades, trees
    o.random_seed, o.num_threads = seed, threads
    start = time.perf_counter()
    dlib.train_shape_predictor(train, out, o)
else:
    start = time.perf_counter()
    model = ERTTrainer(oversampling_amount=oversampling, tree_depth=depth,
                       cascade_depth=cascades, num_trees_per_cascade_level=trees,
                       random_seed=int(seed), num_threads=threads).fit(train)
    save_dat(model, out)
seconds = time.perf_counter() - start
peak = rss()
print(json.dumps({"seconds": seconds, "peak_mb": peak, "work_mb": peak - base,
                  "test_error": dlib.test_shape_predictor(test, out)}))
"""

BUSY = "import os\nos.sched_setaffinity(0, {0})\nwhile True:\n    pass\n"


def faces_dir() -> Path:
    """The shared faces, else the copy the project carries."""
    return FACES if FACES.is_dir() else ROOT / "models" / "dlib_faces"


def run(impl: str, seed: int, args, *, depth: int, oversampling: int, cascades: int,
        trees: int) -> dict:
    """One training in a child process: seconds, peak and working-set MB, test error."""
    out = str(Path(tempfile.gettempdir()) / f"hwcodesign_bench_{impl}_{os.getpid()}.dat")
    faces = faces_dir()
    cmd = [sys.executable, "-c", CHILD, impl, str(seed), out, str(cascades), str(trees),
           str(args.threads), str(faces / "training_with_face_landmarks.xml"),
           str(faces / "testing_with_face_landmarks.xml"), str(oversampling), str(depth)]
    result = subprocess.run(cmd, capture_output=True, text=True, check=True)
    return json.loads(result.stdout.strip().splitlines()[-1])


class BusyCore:
    """One busy process pinned to core 0 while the block runs (``enabled`` False: nothing)."""

    def __init__(self, enabled: bool):
        self.enabled, self.proc = enabled, None

    def __enter__(self):
        if self.enabled:
            self.proc = subprocess.Popen([sys.executable, "-c", BUSY])
        return self

    def __exit__(self, *exc):
        if self.proc is not None:
            self.proc.kill()
            self.proc.wait()


def mean(rows: list[dict]) -> dict:
    return {k: sum(r[k] for r in rows) / len(rows) for k in rows[0]}


def cell(args, load: str, depth: int, oversampling: int) -> tuple[dict, dict]:
    """(dlib's means, ours) over the seeds of one grid cell, under ``load``."""
    options = dict(depth=depth, oversampling=oversampling, cascades=args.cascades,
                   trees=args.trees)
    dlib_rows, our_rows = [], []
    with BusyCore(load == "busy"):
        for seed in args.seeds:
            dlib_rows.append(run("dlib", seed, args, **options))
            our_rows.append(run("ours", seed, args, **options))
    return mean(dlib_rows), mean(our_rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--depths", type=int, nargs="+", default=[2, 4, 5])
    parser.add_argument("--oversampling", type=int, nargs="+", default=[20, 300])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--cascades", type=int, default=5)
    parser.add_argument("--trees", type=int, default=100)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--loads", nargs="+", default=["quiet", "busy"],
                        choices=["quiet", "busy"])
    parser.add_argument("--scale-oversampling", type=int, default=3000,
                        help="oversampling of the memory-at-scale run (0: skip it)")
    args = parser.parse_args()
    require_dlib()
    print(f"{len(args.seeds)} seeds, {args.cascades} cascades x {args.trees} trees, "
          f"{args.threads} threads, data {faces_dir()}")
    header = (f"{'load':>5} {'depth':>5} {'over':>4} | {'dlib s':>7} {'ours s':>7} {'time':>5} "
              f"| {'dlib MB':>7} {'ours MB':>7} {'mem':>5} | {'dlib px':>7} {'ours px':>7} "
              f"{'error':>5} | {'loadavg':>7}")
    print(header, flush=True)
    worst = {"time": 0.0, "error": 0.0}
    for load in args.loads:
        for depth in args.depths:
            for over in args.oversampling:
                d, o = cell(args, load, depth, over)
                worst["time"] = max(worst["time"], o["seconds"] / d["seconds"])
                worst["error"] = max(worst["error"], o["test_error"] / d["test_error"])
                print(f"{load:>5} {depth:5d} {over:4d} | " + _cols(d, o)
                      + f" | {os.getloadavg()[0]:7.2f}", flush=True)
    print(f"worst cell: time {worst['time']:.2f}x dlib's (goal <= 1.0), test error "
          f"{worst['error']:.3f}x (goal <= 1.05)")
    if args.scale_oversampling:
        n = 18 * args.scale_oversampling
        print(f"\nmemory at scale: oversampling {args.scale_oversampling} ({n} samples), "
              "depth 4, 1 cascade x 20 trees, quiet")
        big = dict(depth=4, oversampling=args.scale_oversampling, cascades=1, trees=20)
        d, o = run("dlib", 0, args, **big), run("ours", 0, args, **big)
        print(f"{'':>5} {4:5d} {args.scale_oversampling:4d} | " + _cols(d, o)
              + f" | working set dlib {d['work_mb']:.0f} MB, ours {o['work_mb']:.0f} MB")


def _cols(d: dict, o: dict) -> str:
    return (f"{d['seconds']:7.1f} {o['seconds']:7.1f} {o['seconds'] / d['seconds']:5.2f} | "
            f"{d['peak_mb']:7.0f} {o['peak_mb']:7.0f} {o['peak_mb'] / d['peak_mb']:5.2f} | "
            f"{d['test_error']:7.3f} {o['test_error']:7.3f} "
            f"{o['test_error'] / d['test_error']:5.3f}")


if __name__ == "__main__":
    main()
