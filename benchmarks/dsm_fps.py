"""Frames per second of the driver-state monitor, side by side in one process with the
deliverable's UPAT pipeline (dlib HOG on every frame + dlib's 68-point predictor + EAR), on the
shared Pexels clip and single_face.mp4: every landmark backend at detection intervals
K = 1, 2, 5, and each backend writing the annotated video at K = 5, with the per-stage split
(decode, detect, track, landmarks, metrics, write; ms per frame) that shows what limits it.

Goals (issue 15): float at K = 5 >= 5x the UPAT pipeline's fps without video output and >= 2x
with the annotated video written; the fixed-point emulator backend >= 1x the UPAT pipeline.
Each backend is compared with a UPAT run measured just before it, by wall-clock fps and by
frames per CPU-second (steadier when other processes load the machine).

    python benchmarks/dsm_fps.py [--backends float fixed ...] [--max-frames N] [--json out.json]
"""

import argparse
import json

from _common import SHARED, require_dlib

from hwcodesign.dsm.backends import BACKENDS
from hwcodesign.dsm.bench import format_table, run_bench

CLIPS = ("WolfgangLanger_Pexels.mp4", "single_face.mp4")
GOALS = (("float", 5, False, 5.0), ("float", 5, True, 2.0), ("fixed", 5, False, 1.0))


def check_goals(rows) -> list[str]:
    """One line per goal: the measured ratio to the UPAT pipeline (run just before) and whether
    it is met."""
    lines = []
    for backend, k, video, goal in GOALS:
        row = next((r for r in rows if r.backend == backend and r.detect_every == k
                    and r.video == video), None)
        if row is None:
            continue
        ratio, cpu = row.ratio, row.cpu_ratio
        lines.append(f"  {row.name:30s} {ratio:5.2f}x UPAT wall-clock, {cpu:5.2f}x per "
                     f"CPU-second (goal >= {goal:.0f}x: {'met' if ratio >= goal else 'MISSED'} / "
                     f"{'met' if cpu >= goal else 'MISSED'})")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--backends", nargs="+", choices=BACKENDS, default=list(BACKENDS))
    parser.add_argument("--ks", nargs="+", type=int, default=[1, 2, 5])
    parser.add_argument("--max-frames", type=int, default=None)
    parser.add_argument("--json", default=None, help="write every row as JSON")
    args = parser.parse_args()
    require_dlib()
    out = {}
    for clip in CLIPS:
        path = SHARED / "videos" / clip
        print(f"== {clip}", flush=True)
        rows = run_bench(path, backends=args.backends, ks=args.ks, max_frames=args.max_frames,
                         with_video=True, detector="hog",
                         progress=lambda r: print(f"  {r.name}: {r.fps:.1f} fps", flush=True))
        print(format_table(rows))
        print("\n".join(check_goals(rows)) + "\n")
        out[clip] = [r.to_dict() for r in rows]
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
