"""The ``hwcodesign`` command: a thin layer over the package.

Errors a user can cause are printed as one line (``hwcodesign: error: ...``) with the error's
exit code (2; 3 when no face is found), never a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import fields
from pathlib import Path

import numpy as np

from . import __version__
from .errors import ConfigError, DatasetError, HwcodesignError


def _parse_box(text: str) -> tuple[int, int, int, int]:
    try:
        x, y, w, h = (int(v) for v in text.split(","))
    except ValueError:
        raise ConfigError(f"--box must be x,y,w,h in whole pixels, got {text!r}") from None
    if w < 1 or h < 1:
        raise ConfigError(f"--box width and height must be at least 1, got {text!r}")
    return (x, y, x + w - 1, y + h - 1)


def _load_predictor(spec: str):
    from .ert import ShapePredictor, load_dat
    from .resources import resolve_model

    return ShapePredictor(load_dat(resolve_model(spec)))


# --------------------------------------------------------------------------------- commands

def cmd_info(args) -> int:
    from .ert import load_dat
    from .resources import resolve_model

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

    from .data import load_rgb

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


def _predict_to_files(model: str, image: Path, boxes_arg, detector: str, out_dir: Path) -> dict:
    from ._io import atomic_write_bytes, atomic_write_text
    from .data import load_gray
    from .data.detect import detect_faces
    from .ert.metrics import round_like_dlib

    predictor = _load_predictor(model)
    gray = load_gray(image)
    if boxes_arg:
        boxes = np.array(boxes_arg, dtype=np.int64)
        how = "given"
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


def cmd_predict(args) -> int:
    boxes = [_parse_box(b) for b in args.box or []]
    _predict_to_files(args.model, Path(args.image), boxes, args.detector, Path(args.out))
    return 0


def cmd_demo(args) -> int:
    from .resources import bundled

    image = bundled("models") / "demo" / "faces.jpg"
    _predict_to_files(args.model, image, [], args.detector, Path(args.out))
    return 0


def cmd_test(args) -> int:
    from ._io import atomic_write_text
    from .data import group_by_image, load_gray, load_imglab
    from .ert.metrics import evaluate_landmarks, plot_ced

    predictor = _load_predictor(args.model)
    samples = [s for s in load_imglab(args.data, allow_outside=args.allow_outside) if not s.ignore]
    n = predictor.model.n_landmarks
    if not samples:
        raise DatasetError(f"{args.data}: no (non-ignored) faces to test on")
    for s in samples:
        if s.landmarks is None or len(s.landmarks) != n:
            got = 0 if s.landmarks is None else len(s.landmarks)
            raise DatasetError(f"{args.data}: {s.image_path.name} box {list(s.box)} has {got} "
                               f"landmarks, the model predicts {n}")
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


def _train_option_type(name: str):
    from .ert.trainer import TrainOptions

    kinds = {f.name: f.type for f in fields(TrainOptions)}
    kind = kinds["lambda_" if name == "lambda" else name]
    if kind in ("int", int):
        return int
    if kind in ("float", float):
        return float
    if kind in ("bool", bool):
        def boolean(text: str) -> bool:
            if text.lower() in ("true", "1", "yes", "on"):
                return True
            if text.lower() in ("false", "0", "no", "off"):
                return False
            raise argparse.ArgumentTypeError(f"expected true or false, got {text!r}")
        return boolean
    return lambda text: int(text) if text.lstrip("-").isdigit() else text  # random_seed


def cmd_train(args) -> int:
    import resource
    import time

    from .ert import save_dat
    from .ert.trainer import ERTTrainer, TrainOptions, load_train_config

    options = load_train_config(args.config) if args.config else {}
    for name in TrainOptions.option_names():
        value = getattr(args, "opt_" + name, None)
        if value is not None:
            options[name] = value
    options.setdefault("progress", not args.quiet)
    trainer = ERTTrainer.from_mapping(options, args.config or "options")
    start = time.perf_counter()
    model = trainer.fit(args.data, allow_outside=args.allow_outside)
    seconds = time.perf_counter() - start
    save_dat(model, args.out)
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"trained {model.n_cascades} cascades x {model.cascades[0].n_trees} trees of depth "
          f"{model.cascades[0].depth} in {seconds:.1f} s (peak RSS {peak_mb:.0f} MB) -> "
          f"{args.out}")
    return 0


def _add_train_parser(sub) -> None:
    from .ert.trainer import TrainOptions

    p = sub.add_parser("train", help="train an ERT shape predictor (Kazemi-Sullivan, as dlib)")
    p.add_argument("data", help="imglab/dlib XML with boxes and landmarks")
    p.add_argument("--out", required=True, help="model file to write (dlib .dat format)")
    p.add_argument("--config", metavar="YAML", help="training options as a YAML mapping; "
                   "options given on the command line override it")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--allow-outside", action="store_true",
                   help="allow image paths outside the XML's folder")
    defaults = TrainOptions()
    for name in TrainOptions.option_names():
        if name == "progress":
            continue
        default = getattr(defaults, "lambda_" if name == "lambda" else name)
        p.add_argument("--" + name.replace("_", "-"), dest="opt_" + name,
                       type=_train_option_type(name), metavar="VALUE",
                       help=f"(default {default})")
    p.set_defaults(func=cmd_train)


def _export_conv_hls(args) -> int:
    """``export hls CHECKPOINT.pt --layer NAME``: a codebook Conv2d of a stage-wise checkpoint."""
    from .cost import load_target
    from .quantize.fixed_conv import ConvQuantSpec
    from .verify.conv_project import export_checkpoint_layer, parse_input_size

    spec = ConvQuantSpec.load(args.quant) if args.quant else ConvQuantSpec()
    target = load_target(args.target)
    if target.kind != "fpga":
        raise ConfigError(f"target {target.name!r} is a {target.kind}; HLS export needs an FPGA "
                          "target")
    path, fixed = export_checkpoint_layer(
        args.model, args.out, layer=args.layer, spec=spec,
        input_size=parse_input_size(args.input_size), name=args.name, part=target.part,
        clock_mhz=float(args.clock_mhz or target.clock_mhz), target=target.name)
    h, w = parse_input_size(args.input_size)
    print(f"{fixed.method.upper()} codebook conv {fixed.in_channels}->{fixed.out_channels} "
          f"{fixed.kernel_size[0]}x{fixed.kernel_size[1]} on {h}x{w}: {fixed.macs(h, w):,} "
          f"multiplications per input (direct: {fixed.dense_macs(h, w):,})")
    print(f"HLS project -> {path}  (hwcodesign verify {path})")
    return 0


def cmd_export_hls(args) -> int:
    if str(args.model).endswith(".pt"):  # a stage-wise checkpoint: a codebook conv layer
        return _export_conv_hls(args)
    from .cost import HLSDesign, load_target
    from .ert import load_dat
    from .quantize import QuantSpec, quantize_ert
    from .resources import resolve_model
    from .verify.ert_project import export_verified

    spec = QuantSpec.load(args.quant) if args.quant else QuantSpec()
    target = load_target(args.target)
    if target.kind != "fpga":
        raise ConfigError(f"target {target.name!r} is a {target.kind}; HLS export needs an FPGA "
                          "target")
    design = HLSDesign(trees_in_parallel=args.trees_in_parallel,
                       leaf_storage=args.leaf_storage, clock_mhz=args.clock_mhz)
    fixed = quantize_ert(load_dat(resolve_model(args.model)), spec)
    faces = None
    if args.tb_data:
        from .data import group_by_image, load_gray, load_imglab

        faces = [(load_gray(path), np.array([s.box for s in group]))
                 for path, group in group_by_image(
                     s for s in load_imglab(args.tb_data, allow_outside=args.allow_outside)
                     if not s.ignore)]
    name = args.name or Path(args.model).stem
    path, est = export_verified(fixed, args.out, target=target, design=design, name=name,
                                ap_types=args.ap_types, tb_faces=faces)
    print(est.format_table())
    print(f"HLS project -> {path}  (hwcodesign verify {path})")
    return 0


def _export_ert_onnx(args) -> int:
    from .ert import load_dat
    from .resources import resolve_model

    try:
        from .emit.onnx_ert import export_ert_onnx
    except ImportError:
        raise ConfigError("ONNX export of ERT models is not available in this build "
                          "(hwcodesign.emit.onnx_ert is missing)") from None
    model = load_dat(resolve_model(args.model))
    if args.fixed or args.quant:
        from .quantize import QuantSpec, quantize_ert

        model = quantize_ert(model, QuantSpec.load(args.quant) if args.quant else QuantSpec())
    path = export_ert_onnx(model, args.out, opset=args.opset)
    print(f"ONNX model -> {path}  (hwcodesign verify {path} --target {args.target})")
    return 0


def cmd_export_onnx(args) -> int:
    from .resources import DLIB_MODELS

    if args.model in DLIB_MODELS or args.model.endswith(".dat"):
        return _export_ert_onnx(args)
    from .emit.onnx_cnn import ModelRecipe, read_metadata
    from .verify.onnx_check import export_onnx_verified

    if args.fixed or args.quant:
        raise ConfigError("--fixed/--quant apply to ERT models; CNNs take --int8 --calib DATA")
    shape = []
    if args.input_shape:
        try:
            shape = [int(v) for v in args.input_shape.replace("x", ",").split(",")]
        except ValueError:
            raise ConfigError(f"--input-shape must look like 3,96,320, got "
                              f"{args.input_shape!r}") from None
    compressed = None if args.compressed is None else str(Path(args.compressed).resolve())
    recipe = ModelRecipe(args.model, seed=args.seed, compressed=compressed,
                         accelerate=args.accelerate, method=args.method,
                         subspace_dim=args.subspace_dim, input_shape=shape)
    res = export_onnx_verified(recipe, args.out, target=args.target, batch=args.batch,
                               int8=args.int8, calib=args.calib)
    print(res.roofline.format_table(max_rows=args.rows))
    layers = read_metadata(res.proto).get("accelerated_layers", [])
    print(f"accelerated layers ({len(layers)}): {', '.join(layers) or 'none'}")
    print(f"MACs: graph {res.graph_macs:,} = PyTorch {res.torch_macs:,} x batch {args.batch}")
    print(f"onnxruntime vs PyTorch (float): relative error {res.float_error:.3g}")
    if res.int8_error is not None:
        from .verify.onnx_check import cpu_int8_support

        print(f"int8 (QDQ semantics, as TensorRT runs it) vs PyTorch float on the calibration "
              f"samples: relative error {res.int8_error:.4g}")
        print(f"onnxruntime's fused int8 CPU kernels vs PyTorch float: relative error "
              f"{res.int8_fused_error:.4g} (this machine: {cpu_int8_support()})")
    print(f"ONNX model -> {res.path}  (hwcodesign verify {res.path})")
    return 0


def cmd_verify_onnx(args) -> int:
    from .verify.onnx_check import verify_onnx
    from .verify.report import parse_budget

    latency = parse_budget(args.latency_budget_ms, "--latency-budget-ms")
    macs = parse_budget(args.mac_budget, "--mac-budget")
    report, roof = verify_onnx(args.project, target=args.target, latency_budget_ms=latency,
                               mac_budget=None if macs is None else int(macs))
    if roof is not None:
        print(roof.format_table())
    print(report.format_table())
    return 0 if report.passed else 1


def cmd_verify(args) -> int:
    from .verify.ert_project import verify_project
    from .verify.report import parse_budget

    if str(args.project).endswith(".onnx"):
        return cmd_verify_onnx(args)

    latency = parse_budget(args.latency_budget_ms, "--latency-budget-ms")
    macs = parse_budget(args.mac_budget, "--mac-budget")
    report = verify_project(args.project, target=args.target, latency_budget_ms=latency,
                            mac_budget=None if macs is None else int(macs))
    print(report.format_table())
    return 0 if report.passed else 1


def cmd_export_from_study(args) -> int:
    if getattr(args, "export_kind", None) is not None:
        raise ConfigError("export: give either a KIND (e.g. hls) or --from-study, not both")
    if not args.from_study:
        raise ConfigError("export: give a KIND (e.g. hls MODEL ...) or --from-study DIR")
    from .explore.cli import cmd_export_from_study as run

    return run(args)


def _add_export_parser(sub, model_help: str) -> None:
    export = sub.add_parser("export", help="export a model as an HLS project")
    export.add_argument("--from-study", metavar="DIR", help="export a point of an exploration "
                        "(the --out folder of hwcodesign explore) instead of a KIND")
    export.add_argument("--trial", metavar="ID|best", default="best",
                        help="with --from-study: trial number, or best (lowest fixed-point NME "
                             "within the budgets; default)")
    export.add_argument("--out", dest="study_out", metavar="DIR",
                        help="with --from-study: project folder to write")
    export.set_defaults(func=cmd_export_from_study)
    export_sub = export.add_subparsers(dest="export_kind", required=False, metavar="KIND")
    p = export_sub.add_parser("hls", help="Vitis HLS project of the fixed-point ERT kernel")
    p.add_argument("model", help=model_help)
    p.add_argument("--quant", metavar="YAML", help="quantization spec (default: QuantSpec())")
    p.add_argument("--target", required=True, help="target board (targets/*.yaml name or path)")
    p.add_argument("--out", required=True, help="project folder to write")
    p.add_argument("--name", help="kernel name (any text; made a safe C identifier)")
    p.add_argument("--trees-in-parallel", type=int, default=1, metavar="K")
    p.add_argument("--leaf-storage", choices=("auto", "bram", "uram", "ddr"), default="auto")
    p.add_argument("--clock-mhz", type=float, help="clock (default: the target's)")
    p.add_argument("--ap-types", action="store_true", help="emit ap_int/ap_uint storage types")
    p.add_argument("--tb-data", metavar="XML", help="imglab XML whose faces make the testbench "
                   "vectors (default: generated images)")
    p.add_argument("--allow-outside", action="store_true",
                   help="allow image paths outside the XML's folder")
    p.add_argument("--layer", metavar="NAME", help="for a stage-wise checkpoint (.pt): the "
                   "codebook Conv2d to export (--quant is then a ConvQuantSpec YAML)")
    p.add_argument("--input-size", metavar="H,W", help="for a checkpoint layer: the input size "
                   "the kernel is built for (default 16,16)")
    p.set_defaults(func=cmd_export_hls)

    p = export_sub.add_parser("onnx", help="ONNX model for Jetson GPUs (CNNs with their "
                              "accelerated layers kept as Conv + Gather + sums; ERT models)")
    p.add_argument("model", help="zoo CNN (squeezedet, mtcnn-pnet, ...), digits, or an ERT "
                   "model (.dat, dlib-68, dlib-5)")
    p.add_argument("--target", required=True, help="GPU target (jetson-orin-nano, ...)")
    p.add_argument("--out", required=True, help="model.onnx to write")
    p.add_argument("--compressed", metavar="STATE", help="stage-wise checkpoint (folder or "
                   "checkpoint.pt of hwcodesign compress --checkpoint) to export accelerated")
    p.add_argument("--accelerate", metavar="SPEC", help="fit codebooks at export, no "
                   "fine-tuning: KEY=RHO[,...] as in hwcodesign macs (e.g. targeted=10)")
    p.add_argument("--method", choices=("vq", "dl"), default="vq",
                   help="codebook for --accelerate (default vq)")
    p.add_argument("--subspace-dim", type=int, default=8, help="N' for --accelerate")
    p.add_argument("--int8", action="store_true", help="QDQ int8 model (TensorRT form)")
    p.add_argument("--calib", metavar="DATA", help="calibration inputs for --int8: .npy/.npz "
                   "(N, C, H, W) or 'digits'")
    p.add_argument("--input-shape", metavar="C,H,W", help="one sample's input shape (default: "
                   "the model's)")
    p.add_argument("--batch", type=int, default=1, help="static batch size (default 1)")
    p.add_argument("--seed", type=int, default=0, help="weights seed of random zoo models")
    p.add_argument("--opset", type=int, default=17, help="ONNX opset (ERT models)")
    p.add_argument("--fixed", action="store_true", help="ERT: export the fixed-point model")
    p.add_argument("--quant", metavar="YAML", help="ERT: quantization spec for --fixed")
    p.add_argument("--rows", type=int, default=25, help="roofline rows to print (slowest)")
    p.set_defaults(func=cmd_export_onnx)

    p = sub.add_parser("verify", help="check an exported project: csim vs emulator, budgets")
    p.add_argument("project", help="folder written by hwcodesign export hls, or a .onnx file "
                   "written by hwcodesign export onnx")
    p.add_argument("--latency-budget-ms", metavar="X", help="largest latency per face")
    p.add_argument("--mac-budget", metavar="N", help="largest multiply count per face")
    p.add_argument("--target", help="check resources against this target instead")
    p.set_defaults(func=cmd_verify)


# ----------------------------------------------------------------------------------- parser

def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hwcodesign",
        description="Hardware/software co-design of embedded perception models.")
    parser.add_argument("--version", action="version", version=f"hwcodesign {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    model_help = "a dlib .dat file, or dlib-68 / dlib-5 for dlib's trained models"

    p = sub.add_parser("info", help="print a model's structure and memory sizes")
    p.add_argument("model", help=model_help)
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=cmd_info)

    for name, helptext in (("predict", "predict landmarks on an image"),
                           ("demo", "predict on the bundled demo image (the main job)")):
        p = sub.add_parser(name, help=helptext)
        if name == "predict":
            p.add_argument("model", help=model_help)
            p.add_argument("image", help="image file (anything OpenCV reads)")
            p.add_argument("--box", action="append", metavar="X,Y,W,H",
                           help="face box; repeat for several faces (default: detect)")
        else:
            p.add_argument("--model", default="dlib-68", help=model_help + " (default dlib-68)")
        p.add_argument("--detector", choices=("auto", "haar", "hog"), default="auto",
                       help="face detector when no --box is given (auto: hog if dlib is "
                            "installed, else haar)")
        p.add_argument("--out", default="out", help="output folder for the PNG and JSON")
        p.set_defaults(func=cmd_predict if name == "predict" else cmd_demo)

    p = sub.add_parser("test", help="accuracy of a model on an imglab XML dataset")
    p.add_argument("model", help=model_help)
    p.add_argument("data", help="imglab/dlib XML with boxes and landmarks")
    p.add_argument("--plot", metavar="PNG", help="draw the CED curve")
    p.add_argument("--json", metavar="FILE", help="write the metrics as JSON")
    p.add_argument("--allow-outside", action="store_true",
                   help="allow image paths outside the XML's folder")
    p.add_argument("--decoder", choices=("opencv", "dlib"), default="opencv",
                   help="image decoder; 'dlib' decodes JPEGs exactly as dlib's tools do, for "
                        "results identical to dlib.test_shape_predictor")
    p.set_defaults(func=cmd_test)

    _add_train_parser(sub)
    _add_export_parser(sub, model_help)

    from .cnn.compress_cli import add_compress_arguments
    from .cnn.macs import add_macs_arguments
    from .ert.distill import add_distill_arguments

    add_macs_arguments(sub.add_parser(
        "macs", help="per-layer MACs of a zoo CNN and the acceleration of a per-layer ratio"))
    add_compress_arguments(sub.add_parser(
        "compress", help="stage-wise weight sharing (VQ or DL codebooks) with fine-tuning"))
    from .explore.cli import add_explore_arguments

    add_explore_arguments(sub.add_parser(
        "explore", help="design-space exploration: Pareto front of model variants "
                        "(accuracy, latency, resources) for a target"))

    data = sub.add_parser("data", help="dataset tools")
    data_sub = data.add_subparsers(dest="data_command", required=True, metavar="COMMAND")
    add_distill_arguments(data_sub.add_parser(
        "distill", help="label unlabelled face images with a teacher model (imglab XML)"))
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except HwcodesignError as exc:
        print(f"hwcodesign: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("hwcodesign: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
