"""ERT training, hwcodesign vs dlib, side by side on the same data, options and threads.

Trains both on ../shared/data/dlib_faces/training_with_face_landmarks.xml with dlib's example
options (oversampling_amount 300, nu 0.05, tree_depth 2, other defaults, 2 threads), tests both
with dlib.test_shape_predictor on testing_with_face_landmarks.xml, over 3 seeds.  Each training
runs in a fresh child process so that its wall time and peak RSS are its own.  Memory is
reported as the whole peak RSS and as the training working set: peak RSS less the RSS after
importing the libraries (dlib; numpy + OpenCV + hwcodesign), before any data is read.  A second,
short run with ``--scale-oversampling`` samples (1 cascade, 20 trees) shows memory where the
training set, not the libraries, dominates.

    python benchmarks/ert_train_vs_dlib.py [--seeds 0 1 2] [--trees 500] [--cascades 10]
"""

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

from _common import FACES, require_dlib

CHILD = r"""
import json, resource, sys, time
impl, seed, out, cascades, trees, threads = sys.argv[1], sys.argv[2], sys.argv[3], \
    int(sys.argv[4]), int(sys.argv[5]), int(sys.argv[6])
train, test, oversampling = sys.argv[7], sys.argv[8], int(sys.argv[9])
rss = lambda: resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
import dlib
if impl == "ours":
    import cv2
    from hwcodesign.ert import save_dat
    from hwcodesign.ert.trainer import ERTTrainer
base = rss()
if impl == "dlib":
    o = dlib.shape_predictor_training_options()
    o.oversampling_amount, o.nu, o.tree_depth = oversampling, 0.05, 2
    o.cascade_depth, o.num_trees_per_cascade_level = cascades, trees
    o.random_seed, o.num_threads = seed, threads
    start = time.perf_counter()
    dlib.train_shape_predictor(train, out, o)
else:
    start = time.perf_counter()
    model = ERTTrainer(oversampling_amount=oversampling, nu=0.05, tree_depth=2,
                       cascade_depth=cascades,
                       num_trees_per_cascade_level=trees, random_seed=int(seed),
                       num_threads=threads).fit(train)
    save_dat(model, out)
seconds = time.perf_counter() - start
peak = rss()
print(json.dumps({"seconds": seconds, "peak_mb": peak, "work_mb": peak - base,
                  "test_error": dlib.test_shape_predictor(test, out)}))
"""


def run(impl: str, seed: int, args, cascades=None, trees=None, oversampling=300) -> dict:
    out = str(Path(tempfile.gettempdir()) / f"hwcodesign_bench_{impl}_{seed}.dat")
    cmd = [sys.executable, "-c", CHILD, impl, str(seed), out, str(cascades or args.cascades),
           str(trees or args.trees), str(args.threads),
           str(FACES / "training_with_face_landmarks.xml"),
           str(FACES / "testing_with_face_landmarks.xml"), str(oversampling)]
    result = subprocess.run(cmd, capture_output=True, text=True, check=True)
    return json.loads(result.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--cascades", type=int, default=10)
    parser.add_argument("--trees", type=int, default=500)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--scale-oversampling", type=int, default=3000,
                        help="oversampling of the memory-at-scale run (0: skip it)")
    args = parser.parse_args()
    require_dlib()
    header = (f"{'seed':>4} {'dlib s':>7} {'ours s':>7} {'time':>5} | {'dlib MB':>7} "
              f"{'ours MB':>7} {'mem':>5} | {'dlib ws':>7} {'ours ws':>7} {'ws':>5} | "
              f"{'dlib px':>7} {'ours px':>7} {'error':>5}")
    print(header)
    rows = []
    for seed in args.seeds:
        rows.append((run("dlib", seed, args), run("ours", seed, args)))
        print(_row(str(seed), *rows[-1]))
    def mean(i):
        return {k: sum(r[i][k] for r in rows) / len(rows) for k in rows[0][i]}

    print(_row("mean", mean(0), mean(1)))
    if args.scale_oversampling:
        print(f"\nmemory at scale: oversampling {args.scale_oversampling} "
              f"({18 * args.scale_oversampling} samples), 1 cascade x 20 trees")
        print(header)
        big = dict(cascades=1, trees=20, oversampling=args.scale_oversampling)
        print(_row("0", run("dlib", 0, args, **big), run("ours", 0, args, **big)))


def _row(label: str, d: dict, o: dict) -> str:
    return (f"{label:>4} {d['seconds']:7.1f} {o['seconds']:7.1f} "
            f"{o['seconds'] / d['seconds']:5.2f} | {d['peak_mb']:7.0f} {o['peak_mb']:7.0f} "
            f"{o['peak_mb'] / d['peak_mb']:5.2f} | {d['work_mb']:7.0f} {o['work_mb']:7.0f} "
            f"{o['work_mb'] / d['work_mb']:5.2f} | {d['test_error']:7.3f} "
            f"{o['test_error']:7.3f} {o['test_error'] / d['test_error']:5.3f}")


if __name__ == "__main__":
    main()
