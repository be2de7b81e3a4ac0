"""Per-face prediction time: hwcodesign's batch predictor vs dlib.shape_predictor, same run.

The faces are the 43 of the shared dlib face set (train + test XML boxes), repeated to make a
batch; dlib predicts them one call per face (its API), we predict the batch in one call.

    python benchmarks/ert_predict_vs_dlib.py [--model dlib-68] [--batch 64] [--repeats 5]
"""

import argparse

from _common import best_of, require_dlib, shared_faces

from hwcodesign.ert import ShapePredictor, load_dat
from hwcodesign.resources import resolve_model


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default="dlib-68")
    parser.add_argument("--batch", type=int, nargs="+", default=[1, 8, 64, 256])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    dlib = require_dlib()
    path = resolve_model(args.model)
    sp = dlib.shape_predictor(str(path))
    model = load_dat(path)
    faces = shared_faces()
    print(f"model {args.model}: {model.n_cascades} cascades x "
          f"{model.cascades[0].n_trees} trees, depth {model.cascades[0].depth}")
    print(f"{'batch':>5} {'backend':>7} {'dlib ms/face':>13} {'ours ms/face':>13} {'ratio':>6}")
    for batch in args.batch:
        chosen = (faces * (batch // len(faces) + 1))[:batch]
        rects = [(g, dlib.rectangle(*[int(v) for v in b])) for g, b in chosen]
        items = [(g, [b]) for g, b in chosen]
        t_dlib = best_of(lambda: [sp(g, r) for g, r in rects], args.repeats) / batch
        for backend in ("c", "numpy"):
            predictor = ShapePredictor(model, backend=backend)
            t_ours = best_of(lambda: predictor.predict_many(items), args.repeats) / batch
            print(f"{batch:5d} {backend:>7} {t_dlib * 1e3:13.3f} {t_ours * 1e3:13.3f} "
                  f"{t_ours / t_dlib:6.2f}")


if __name__ == "__main__":
    main()
