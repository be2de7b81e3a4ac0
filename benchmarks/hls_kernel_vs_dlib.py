"""Per-face time of the exported fixed-point HLS kernel, compiled with g++ for this CPU, vs
dlib.shape_predictor in the same run; and the throughput of the numpy bit-exact emulator.

The kernel is the 68-point dlib model quantized with the default QuantSpec, exported with
export_hls (leaves behind the DDR port, as a 68-point model must be on an FPGA: its 32 MB of
leaves do not fit on chip; --bram also times the variant with leaves in on-chip RAMs, which
the kernel loads from tb_data/model.bin like every model memory) and compiled with -O2 into a
shared library (verify.csim's speed build: no operation counters); the faces are the 43 of
the shared dlib face set (train + test XML), one kernel call per face, as dlib.
Goals: kernel <= 0.25 x dlib per face; emulator >= 300 faces/s on the 68-point model and
>= 5000 faces/s on random_model(68 landmarks, 10 cascades, 100 trees, depth 4, pool 400).

    python benchmarks/hls_kernel_vs_dlib.py [--repeats 20] [--trees-in-parallel 1 8] [--native]
        [--clock wall|cpu]

--clock cpu times by this thread's CPU time instead of the wall clock (both the kernel and
dlib run in this one thread): on a machine shared with other work, the time the thread waits
for a core then counts for neither.

--native adds -O2 -march=native and -O3 -march=native builds (with 512-bit vectors on x86-64).
The peer is the installed dlib (the dlib-bin wheel, built by its packager for any CPU of its
kind); every "meets" line names the kernel build and the peer it compares, the default build
(leaves in DDR, trees_in_parallel=1, -O2, as ``export hls`` writes it) first, then the
fastest of the builds timed.  The emulator runs with numpy's BLAS pinned to
``--blas-threads`` threads (threadpoolctl; default 1), which the output says.
"""

import argparse
import platform
import tempfile
import time
from importlib import metadata
from pathlib import Path

import numpy as np
from _common import require_dlib, shared_images
from threadpoolctl import threadpool_info, threadpool_limits

from hwcodesign.emit import export_hls
from hwcodesign.errors import VerifyError
from hwcodesign.ert import load_dat
from hwcodesign.ert.model import random_model
from hwcodesign.quantize import QuantSpec, quantize_ert
from hwcodesign.resources import resolve_model
from hwcodesign.verify.csim import KernelLibrary
from hwcodesign.verify.ert_emulator import emulate

KERNEL_GOAL, EMU_GOALS = 0.25, {"dlib-68": 300.0, "random 68x10x100x4x400": 5000.0}
DEFAULT_BUILD = ("ddr", 1, ("-O2",))  # what export hls writes and verify compiles
# --native's fastest build: on x86-64, 512-bit vectors for the 136-wide leaf-row adds (GCC
# otherwise prefers 256-bit ones even where AVX-512 is there)
NATIVE_O3 = ("-O3", "-march=native") + (
    ("-mprefer-vector-width=512",) if platform.machine().lower() in ("x86_64", "amd64") else ())


CLOCKS = {"wall": time.perf_counter, "cpu": time.thread_time}


def best_of(fn, repeats: int, clock: str = "wall") -> float:
    """Smallest time of ``repeats`` calls of ``fn`` (seconds) on ``clock`` (a CLOCKS key)."""
    now = CLOCKS[clock]
    best = float("inf")
    for _ in range(repeats):
        t = now()
        fn()
        best = min(best, now() - t)
    return best


def emulator_rate(fixed, items, batch: int, repeats: int) -> float:
    """Faces per second of emulate() on a batch of ``batch`` faces (the shared ones repeated)."""
    faces = [(im, b[None]) for im, boxes in items for b in boxes]
    chosen = (faces * (batch // len(faces) + 1))[:batch]
    return batch / best_of(lambda: emulate(fixed, chosen), repeats)


def peer_name(dlib) -> str:
    """The installed dlib, as the benchmark's peer: version, wheel and its SIMD build."""
    try:
        wheel = f"dlib-bin {metadata.version('dlib-bin')} wheel"
    except metadata.PackageNotFoundError:
        wheel = "dlib (not the dlib-bin wheel)"
    simd = [name for name, flag in (("AVX", "USE_AVX_INSTRUCTIONS"),
                                    ("NEON", "USE_NEON_INSTRUCTIONS"))
            if getattr(dlib, flag, False)]
    return (f"dlib {dlib.__version__} shape_predictor ({wheel}, built by its packager"
            f"{' with ' + '/'.join(simd) if simd else ''})")


def build_label(storage: str, factor: int, flags) -> str:
    """How a kernel build is named in the output: leaf storage, lanes, compiler flags."""
    return f"{storage}, trees_in_parallel={factor}, {' '.join(flags)}"


def verdict(ratio: float) -> str:
    """Whether a kernel / dlib time ratio meets the goal, in words."""
    return ("meets" if ratio <= KERNEL_GOAL else f"misses (by {ratio / KERNEL_GOAL:.1f}x)") + \
        f" the goal of <= {KERNEL_GOAL} x dlib"


def blas_summary() -> str:
    """numpy's BLAS libraries and their thread counts, as threadpoolctl sees them now."""
    libs = [f"{i.get('internal_api')} {i.get('version') or ''}".strip()
            + f": {i.get('num_threads')} thread(s)"
            for i in threadpool_info() if i.get("user_api") == "blas"]
    return "; ".join(libs) or "no BLAS library found"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default="dlib-68")
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--trees-in-parallel", type=int, nargs="+", default=[1, 8])
    parser.add_argument("--native", action="store_true",
                        help="also time -O2 -march=native builds")
    parser.add_argument("--bram", action="store_true",
                        help="also time leaf_storage='bram' (leaves in on-chip RAMs)")
    parser.add_argument("--emulator-batch", type=int, default=256)
    parser.add_argument("--blas-threads", type=int, default=1,
                        help="numpy BLAS threads for the emulator (threadpoolctl; default 1)")
    parser.add_argument("--clock", choices=sorted(CLOCKS), default="wall",
                        help="time the kernel and dlib by the wall clock (default) or by this "
                        "thread's CPU time")
    args = parser.parse_args()
    dlib = require_dlib()

    path = resolve_model(args.model)
    items, _ = shared_images()
    n_faces = sum(len(b) for _, b in items)
    sp = dlib.shape_predictor(str(path))
    rects = [(im, [dlib.rectangle(*map(int, b)) for b in boxes]) for im, boxes in items]

    def time_dlib() -> float:
        return best_of(lambda: [sp(im, r) for im, rs in rects for r in rs], args.repeats,
                       args.clock) / n_faces

    model = load_dat(path)
    fixed = quantize_ert(model, QuantSpec())
    expected = emulate(fixed, items)
    print(f"model {args.model}: {model.n_landmarks} landmarks, {model.n_cascades} cascades x "
          f"{model.cascades[0].n_trees} trees of depth {model.cascades[0].depth}; "
          f"{n_faces} shared faces; default QuantSpec; {args.clock} clock")
    t_dlib = time_dlib()
    peer = peer_name(dlib)
    print(f"peer: {peer}: {t_dlib * 1e6:9.1f} us/face")
    print(f"{'kernel build':44s} {'us/face':>9s} {'x dlib':>7s}  bit-exact")
    flag_sets = [("-O2",)] + ([("-O2", "-march=native"), NATIVE_O3] if args.native else [])
    storages = ["ddr"] + (["bram"] if args.bram else [])
    factors = [1] + [f for f in args.trees_in_parallel if f != 1]  # the default build first
    results = {}
    with tempfile.TemporaryDirectory(prefix="hwc_bench_") as tmp:
        for storage in storages:
            for factor in factors:
                project = export_hls(fixed, Path(tmp) / f"{storage}_{factor}", name="dlib68",
                                     leaf_storage=storage, trees_in_parallel=factor,
                                     tb_faces=items, expected=expected)
                for flags in flag_sets:
                    try:
                        lib = KernelLibrary(project, opt_flags=flags)
                    except VerifyError as exc:  # a build g++ refuses is reported, not timed
                        print(f"{build_label(storage, factor, flags):44s} does not compile: "
                              f"{str(exc).splitlines()[-1][:100]}")
                        continue
                    exact = np.array_equal(lib.predict_many(items), expected)
                    t = best_of(lambda: lib.predict_many(items), args.repeats,
                                args.clock) / n_faces
                    results[(storage, factor, flags)] = (t, exact)
                    print(f"{build_label(storage, factor, flags):44s} {t * 1e6:9.1f} "
                          f"{t / t_dlib:7.3f}  {'yes' if exact else 'NO'}")
    t_dlib2 = time_dlib()
    if abs(t_dlib2 - t_dlib) > 0.1 * t_dlib:
        print(f"(dlib re-timed at the end: {t_dlib2 * 1e6:.1f} us/face; the machine is noisy)")
    t_peer = min(t_dlib, t_dlib2)
    print(f"ratios against the peer's better timing ({t_peer * 1e6:.1f} us/face): {peer}")
    if DEFAULT_BUILD in results:
        t_default, _ = results[DEFAULT_BUILD]
        print(f"default build ({build_label(*DEFAULT_BUILD)}): {t_default * 1e6:.1f} us/face = "
              f"{t_default / t_peer:.3f} x dlib; {verdict(t_default / t_peer)}")
    if not results:
        return
    best_key = min(results, key=lambda k: results[k][0])
    best_t, _ = results[best_key]
    print(f"fastest of the {len(results)} builds timed ({build_label(*best_key)}): "
          f"{best_t * 1e6:.1f} us/face = {best_t / t_peer:.3f} x dlib; "
          f"{verdict(best_t / t_peer)}")

    rand = quantize_ert(random_model(0, n_landmarks=68, n_cascades=10, n_trees=100, depth=4,
                                     pool_size=400))
    with threadpool_limits(limits=args.blas_threads, user_api="blas"):
        print(f"\nemulator (numpy, batched) faces/s, BLAS pinned to {args.blas_threads} "
              f"thread(s) with threadpoolctl ({blas_summary()}):")
        for label, f in ((args.model, fixed), ("random 68x10x100x4x400", rand)):
            t0 = time.perf_counter()
            rate = emulator_rate(f, items, args.emulator_batch, max(3, args.repeats // 4))
            goal = EMU_GOALS.get(label)
            note = ""
            if goal:
                note = ("meets" if rate >= goal else f"BELOW by {(1 - rate / goal) * 100:.0f}% "
                        f"({goal / rate:.1f}x short of)") + f" the goal of {goal:g}"
            print(f"  {label:26s} {rate:9.0f} faces/s (batch {args.emulator_batch}; "
                  f"{time.perf_counter() - t0:.1f} s)  {note}")


if __name__ == "__main__":
    main()
