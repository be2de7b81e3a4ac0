"""Faces per second of the exported ONNX ERT graph on onnxruntime (CPU) beside our predictor
(C and numpy backends) and dlib.shape_predictor, same run; the fixed-point graph beside the
emulator.

The faces are the 43 of the shared dlib face set (train + test XML boxes), repeated to make a
batch.  The graph takes one image and its boxes, so a batch is run as one call per image in it;
dlib predicts one call per face (its API); our predictor takes the whole batch in one call.
onnxruntime gets one thread (``--threads``) like the others, and so does numpy's BLAS (the
emulator's leaf sums are small matrix products).

    python benchmarks/onnx_ert.py [--model dlib-68] [--batch 1 8 64 256] [--repeats 3]
"""

import argparse
import tempfile
from pathlib import Path

import numpy as np
from _common import best_of, require_dlib, shared_faces

from hwcodesign.emit.onnx_ert import export_ert_onnx
from hwcodesign.ert import ShapePredictor, load_dat
from hwcodesign.quantize import quantize_ert
from hwcodesign.resources import resolve_model
from hwcodesign.verify import emulate


def by_image(chosen):
    """[(image, boxes (k, 4) int64)] of a list of (image, box): one entry per image, as a
    caller with several faces in one image would run the graph."""
    groups = {}
    for image, box in chosen:
        groups.setdefault(id(image), (image, []))[1].append(box)
    return [(image, np.array(boxes, np.int64)) for image, boxes in groups.values()]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default="dlib-68")
    parser.add_argument("--batch", type=int, nargs="+", default=[1, 8, 64, 256])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1, help="onnxruntime intra-op threads")
    args = parser.parse_args()
    dlib = require_dlib()
    import onnxruntime as ort

    path = resolve_model(args.model)
    sp = dlib.shape_predictor(str(path))
    model = load_dat(path)
    fixed = quantize_ert(model)
    faces = shared_faces()
    options = ort.SessionOptions()
    options.intra_op_num_threads = args.threads
    with tempfile.TemporaryDirectory() as tmp:
        sessions = {kind: ort.InferenceSession(
            str(export_ert_onnx(m, Path(tmp) / f"{kind}.onnx")), options,
            providers=["CPUExecutionProvider"]) for kind, m in (("float", model),
                                                                  ("fixed", fixed))}

    def onnx_run(kind, groups):
        return [sessions[kind].run(None, {"image": g, "boxes": b})[0] for g, b in groups]

    print(f"model {args.model}: {model.n_cascades} cascades x {model.cascades[0].n_trees} "
          f"trees, depth {model.cascades[0].depth}; onnxruntime {ort.__version__}, "
          f"{args.threads} thread(s)")
    print(f"{'batch':>5} {'dlib':>9} {'ours C':>9} {'numpy':>9} {'onnx':>9} {'emulator':>9} "
          f"{'onnx-fx':>9}   faces/s; onnx/dlib onnx/numpy onnx-fx/emulator")
    c_pred, np_pred = ShapePredictor(model, backend="c"), ShapePredictor(model, backend="numpy")
    for batch in args.batch:
        chosen = (faces * (batch // len(faces) + 1))[:batch]
        groups = by_image(chosen)
        rects = [(g, dlib.rectangle(*[int(v) for v in b])) for g, b in chosen]
        items = [(g, [b]) for g, b in chosen]
        times = {
            "dlib": best_of(lambda: [sp(g, r) for g, r in rects], args.repeats),
            "c": best_of(lambda: c_pred.predict_many(items), args.repeats),
            "numpy": best_of(lambda: np_pred.predict_many(items), args.repeats),
            "onnx": best_of(lambda: onnx_run("float", groups), args.repeats),
            "emulator": best_of(lambda: [emulate(fixed, g, b) for g, b in groups], args.repeats),
            "onnx-fx": best_of(lambda: onnx_run("fixed", groups), args.repeats),
        }
        rate = {k: batch / v for k, v in times.items()}
        print(f"{batch:5d} " + " ".join(f"{rate[k]:9.0f}" for k in times)
              + f"   {rate['onnx'] / rate['dlib']:5.2f} {rate['onnx'] / rate['numpy']:9.2f} "
              f"{rate['onnx-fx'] / rate['emulator']:11.2f}")


if __name__ == "__main__":
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        main()
    else:
        with threadpool_limits(limits=1, user_api="blas"):
            main()
