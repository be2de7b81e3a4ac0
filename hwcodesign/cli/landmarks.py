"""The landmark commands: ``info``, ``predict``, ``demo`` and ``test`` of ERT models."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..errors import ConfigError, DatasetError, HwcodesignError
from .base import MODEL_HELP, Command, parse_box, warn_degenerate_boxes

_DETECTOR_HELP = ("face detector when no --box is given (auto: hog if dlib is installed, else "
                  "haar)")


def _load_predictor(spec: str):
    from ..ert import ShapePredictor, load_dat
    from ..resources import resolve_model

    return ShapePredictor(load_dat(resolve_model(spec)))


class Info(Command):
    name = "info"
    help = "print a model's structure and memory sizes"

    @staticmethod
    def add_arguments(parser) -> None:
        parser.add_argument("model", help=MODEL_HELP)
        parser.add_argument("--json", action="store_true", help="print JSON instead of a table")

    @staticmethod
    def run(args) -> int:
        from ..ert import load_dat
        from ..resources import resolve_model

        path = resolve_model(args.model)
        summary = load_dat(path).summary()
        if args.json:
            print(json.dumps({"model": str(path), **summary}, indent=2))
            return 0
        b = summary["bytes"]
        rows = [
            ("model", str(path)),
            ("landmarks", summary["landmarks"]),
            ("cascades", summary["cascades"]),
            ("trees per cascade", summary["trees_per_cascade"]),
            ("tree depth", summary["tree_depth"]),
            ("feature pool size", summary["feature_pool_size"]),
            ("splits", f"{summary['splits']:,}"),
            ("leaves", f"{summary['leaves']:,}"),
            ("bytes: splits", f"{b['splits']:,}  (2 pool indices + float32 threshold each)"),
            ("bytes: leaves", f"{b['leaves']:,}  ({2 * summary['landmarks']} float32 each)"),
            ("bytes: pool", f"{b['pool']:,}  (landmark index + 2 float32 deltas each)"),
            ("bytes: mean shape", f"{b['mean_shape']:,}"),
            ("bytes: total", f"{b['total']:,}"),
        ]
        width = max(len(k) for k, _ in rows)
        for key, value in rows:
            print(f"{key:<{width}}  {value}")
        return 0


def _annotate(image_path: Path, boxes: np.ndarray, landmarks: np.ndarray) -> bytes:
    import cv2

    from ..data import load_rgb

    canvas = cv2.cvtColor(load_rgb(image_path), cv2.COLOR_RGB2BGR)
    for box, points in zip(boxes, landmarks):
        left, top, right, bottom = (int(v) for v in box)
        size = max(right - left, bottom - top)
        cv2.rectangle(canvas, (left, top), (right, bottom), (0, 200, 0), max(1, size // 100))
        for x, y in np.floor(points + 0.5).astype(int):
            cv2.circle(canvas, (int(x), int(y)), max(1, size // 60), (0, 0, 255), -1)
    ok, png = cv2.imencode(".png", canvas)
    if not ok:
        raise HwcodesignError(f"{image_path}: could not encode the annotated image")
    return png.tobytes()


def predict_to_files(model: str, image: Path, boxes_arg, detector: str, out_dir: Path) -> dict:
    """Landmarks of ``model`` on ``image`` (the given boxes, or those ``detector`` finds),
    written as ``<stem>_landmarks.png`` and ``.json`` into ``out_dir``; the JSON's content."""
    from .._io import atomic_write_bytes, atomic_write_text
    from ..data import load_gray
    from ..data.detect import detect_faces
    from ..ert.metrics import round_like_dlib

    predictor = _load_predictor(model)
    gray = load_gray(image)
    if boxes_arg:
        boxes = np.array(boxes_arg, dtype=np.int64)
        how = "given"
        warn_degenerate_boxes(boxes, gray.shape, str(image))
    else:
        boxes = detect_faces(gray, detector, source=str(image))
        how = detector
    landmarks = predictor.predict(gray, boxes)
    result = {
        "model": model,
        "image": str(image),
        "image_size": {"width": int(gray.shape[1]), "height": int(gray.shape[0])},
        "boxes_from": how,
        "box_convention": "inclusive left, top, right, bottom (dlib rectangle)",
        "faces": [{"box": [int(v) for v in box],
                   "landmarks": np.round(points, 4).tolist(),
                   "landmarks_dlib": round_like_dlib(points).astype(int).tolist()}
                  for box, points in zip(boxes, landmarks)],
    }
    stem = image.stem
    png_path, json_path = out_dir / f"{stem}_landmarks.png", out_dir / f"{stem}_landmarks.json"
    png = _annotate(image, boxes, landmarks)
    atomic_write_bytes(png_path, png)
    atomic_write_text(json_path, json.dumps(result, indent=1) + "\n")
    print(f"{len(boxes)} face(s), {predictor.model.n_landmarks} landmarks each -> "
          f"{png_path}, {json_path}")
    return result


def _add_detector_and_out(parser) -> None:
    parser.add_argument("--detector", choices=("auto", "haar", "hog"), default="auto",
                        help=_DETECTOR_HELP)
    parser.add_argument("--out", default="out", help="output folder for the PNG and JSON")


class Predict(Command):
    name = "predict"
    help = "predict landmarks on an image"

    @staticmethod
    def add_arguments(parser) -> None:
        parser.add_argument("model", help=MODEL_HELP)
        parser.add_argument("image", help="image file (anything OpenCV reads)")
        parser.add_argument("--box", action="append", metavar="X,Y,W,H",
                            help="face box; repeat for several faces (default: detect)")
        _add_detector_and_out(parser)

    @staticmethod
    def run(args) -> int:
        boxes = [parse_box(b) for b in args.box or []]
        predict_to_files(args.model, Path(args.image), boxes, args.detector, Path(args.out))
        return 0


class Demo(Command):
    name = "demo"
    help = "predict on the bundled demo image (the main job)"

    @staticmethod
    def add_arguments(parser) -> None:
        parser.add_argument("--model", default="dlib-68", help=MODEL_HELP + " (default dlib-68)")
        _add_detector_and_out(parser)

    @staticmethod
    def run(args) -> int:
        from ..resources import bundled

        image = bundled("models") / "demo" / "faces.jpg"
        predict_to_files(args.model, image, [], args.detector, Path(args.out))
        return 0


class Test(Command):
    name = "test"
    help = "accuracy of a model on an imglab XML dataset"

    @staticmethod
    def add_arguments(parser) -> None:
        parser.add_argument("model", help=MODEL_HELP)
        parser.add_argument("data", help="imglab/dlib XML with boxes and landmarks")
        parser.add_argument("--plot", metavar="PNG", help="draw the CED curve")
        parser.add_argument("--json", metavar="FILE", help="write the metrics as JSON")
        parser.add_argument("--allow-outside", action="store_true",
                            help="allow image paths outside the XML's folder")
        parser.add_argument("--decoder", choices=("opencv", "dlib"), default="opencv",
                            help="image decoder; 'dlib' decodes JPEGs exactly as dlib's tools "
                                 "do, for results identical to dlib.test_shape_predictor")

    @staticmethod
    def run(args) -> int:
        from .._io import atomic_write_text
        from ..data import group_by_image, load_gray, load_imglab
        from ..ert.metrics import evaluate_landmarks, plot_ced

        predictor = _load_predictor(args.model)
        samples = [s for s in load_imglab(args.data, allow_outside=args.allow_outside)
                   if not s.ignore]
        n = predictor.model.n_landmarks
        if not samples:
            raise DatasetError(f"{args.data}: no (non-ignored) faces to test on")
        for s in samples:
            if s.landmarks is None or len(s.landmarks) != n:
                got = 0 if s.landmarks is None else len(s.landmarks)
                raise DatasetError(f"{args.data}: {s.image_path.name} box {list(s.box)} has "
                                   f"{got} landmarks, the model predicts {n}")
        items, truth = [], []
        for path, group in group_by_image(samples):
            items.append((load_gray(path, args.decoder), [s.box for s in group]))
            truth += [s.landmarks for s in group]
        metrics = evaluate_landmarks(predictor.predict_many(items), np.stack(truth))
        print(metrics.format_table())
        if args.json:
            atomic_write_text(args.json, json.dumps(metrics.to_dict(), indent=1) + "\n")
        if args.plot:
            if metrics.nme_outer_eye is None:
                raise ConfigError("--plot needs NME, which is defined for 68-point models only")
            plot_ced({Path(args.model).stem: metrics.per_face_nme_outer_eye}, args.plot)
            print(f"CED curve -> {args.plot}")
        return 0
