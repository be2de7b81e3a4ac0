"""``hwcodesign export KIND``: ``hls`` (a Vitis HLS project of an ERT model or of one codebook
layer of a stage-wise checkpoint), ``onnx`` (an ONNX file of a CNN or of an ERT model) and
``study`` (a point of an exploration).  What the model argument is comes from the model itself
(:func:`hwcodesign.pipeline.sources.model_source`), not from its file name.

``export --from-study DIR`` is the older spelling of ``export study DIR`` and still works.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import ConfigError
from .base import MODEL_HELP, Command, fpga_target, int_in, parse_input_size


def _run_hls(args) -> int:
    from ..pipeline.sources import model_source

    _one_kind(args)
    source = model_source(args.model)
    if source == "checkpoint":
        return _export_checkpoint_layer(args)
    if source == "zoo":
        raise ConfigError(f"{args.model}: a zoo CNN has no HLS kernel of its own; compress it "
                          "(hwcodesign compress --checkpoint DIR) and export a codebook layer of "
                          "the checkpoint with --layer")
    from ..cost import HLSDesign
    from ..pipeline import export_ert_project

    target = fpga_target(args.target)
    design = HLSDesign(trees_in_parallel=args.trees_in_parallel,
                       leaf_storage=args.leaf_storage, clock_mhz=args.clock_mhz,
                       leaf_values_per_cycle=args.leaf_values_per_cycle,
                       ddr_port_bits=args.ddr_port_bits, ap_types=args.ap_types)
    path, est = export_ert_project(args.model, args.out, target=target, design=design,
                                   quant=args.quant, name=args.name or Path(args.model).stem,
                                   flow=args.flow, tb_xml=args.tb_data,
                                   allow_outside=args.allow_outside)
    print(est.format_table())
    print(f"HLS project -> {path}  (hwcodesign verify {path})")
    return 0


def _export_checkpoint_layer(args) -> int:
    """``export hls CHECKPOINT --layer NAME``: a codebook Conv2d of a stage-wise checkpoint."""
    from ..pipeline import export_checkpoint_layer
    from ..quantize.fixed_conv import ConvQuantSpec

    spec = ConvQuantSpec.load(args.quant) if args.quant else ConvQuantSpec()
    target = fpga_target(args.target)
    size = parse_input_size(args.input_size)
    path, fixed = export_checkpoint_layer(
        args.model, args.out, layer=args.layer, spec=spec, input_size=size, name=args.name,
        part=target.part, clock_mhz=float(args.clock_mhz or target.clock_mhz),
        target=target.name)
    h, w = size
    print(f"{fixed.method.upper()} codebook conv {fixed.in_channels}->{fixed.out_channels} "
          f"{fixed.kernel_size[0]}x{fixed.kernel_size[1]} on {h}x{w}: {fixed.macs(h, w):,} "
          f"multiplications per input (direct: {fixed.dense_macs(h, w):,})")
    print(f"HLS project -> {path}  (hwcodesign verify {path})")
    return 0


def _run_onnx(args) -> int:
    from ..pipeline.sources import model_source

    _one_kind(args)
    if model_source(args.model) != "zoo":
        return _export_ert_onnx(args)
    from ..cnn.assembly import ModelRecipe
    from ..emit.onnx_cnn import read_metadata
    from ..pipeline import export_onnx_verified
    from ..verify.onnx_check import cpu_int8_support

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
        print(f"int8 (QDQ semantics, as TensorRT runs it) vs PyTorch float on the calibration "
              f"samples: relative error {res.int8_error:.4g}")
        print(f"onnxruntime's fused int8 CPU kernels vs PyTorch float: relative error "
              f"{res.int8_fused_error:.4g} (this machine: {cpu_int8_support()})")
    print(f"ONNX model -> {res.path}  (hwcodesign verify {res.path})")
    return 0


def _export_ert_onnx(args) -> int:
    from ..pipeline import export_ert_onnx_file

    path = export_ert_onnx_file(args.model, args.out, fixed=args.fixed, quant=args.quant,
                                opset=args.opset)
    print(f"ONNX model -> {path}  (hwcodesign verify {path} --target {args.target})")
    return 0


def _export_study(study_dir, trial: str, out) -> int:
    from ..explore.export import export_trial

    _, summary = export_trial(study_dir, trial, out)
    print(summary)
    return 0


def _run_study(args) -> int:
    _one_kind(args)
    return _export_study(args.study_dir, args.trial, args.out)


def _run_from_study(args) -> int:
    """``export`` with no KIND: the older ``export --from-study DIR`` spelling."""
    if not args.from_study:
        raise ConfigError("export: give a KIND (hls MODEL ..., onnx MODEL ..., study DIR ...) "
                          "or --from-study DIR")
    return _export_study(args.from_study, args.trial, args.study_out)


def _one_kind(args) -> None:
    if getattr(args, "from_study", None):
        raise ConfigError("export: give either a KIND (hls, onnx, study) or --from-study, not "
                          "both")


def _forced(run):
    """``run`` under ``--force``: an earlier export's unknown files are kept, not refused
    (:mod:`hwcodesign.emit.manifest`)."""
    def forced(args) -> int:
        from ..emit.manifest import forcing

        with forcing(getattr(args, "force", False)):
            return run(args)

    return forced


def _add_force(p) -> None:
    p.add_argument("--force", action="store_true",
                   help="re-export into a folder that holds files the earlier export did not "
                        "write (they are kept; *_prj/ and gpp_build/ always are)")


def _add_hls(sub) -> None:
    p = sub.add_parser("hls", help="Vitis HLS project of the fixed-point ERT kernel (or of a "
                                   "codebook conv layer of a stage-wise checkpoint)")
    p.add_argument("model", help=MODEL_HELP + "; or a stage-wise checkpoint (with --layer)")
    p.add_argument("--quant", metavar="YAML", help="quantization spec (default: QuantSpec())")
    p.add_argument("--target", required=True, help="target board (targets/*.yaml name or path)")
    p.add_argument("--out", required=True, help="project folder to write")
    p.add_argument("--name", help="kernel name (any text; made a safe C identifier)")
    p.add_argument("--trees-in-parallel", type=int, default=1, metavar="K")
    p.add_argument("--leaf-storage", choices=("auto", "bram", "uram", "ddr"), default="auto")
    p.add_argument("--clock-mhz", type=float, help="clock (default: the target's)")
    p.add_argument("--ap-types", action="store_true", help="emit ap_int/ap_uint types at their "
                   "widths (the build to synthesize; compiling it needs ap_int.h)")
    p.add_argument("--flow", choices=("vitis", "vivado"), default="vitis",
                   help="ERT kernel: vitis (an XRT kernel .xo and its host program; default) "
                        "or vivado (an IP catalog core)")
    p.add_argument("--ddr-port-bits", type=int, default=128, metavar="BITS",
                   help="ERT kernel, leaves in DDR: width of the leaves port (32..512)")
    p.add_argument("--leaf-values-per-cycle", type=int, metavar="V",
                   help="ERT kernel, leaves on chip: leaf values of one leaf word (default: "
                        "as many as a 72-bit URAM word holds)")
    p.add_argument("--tb-data", metavar="XML", help="imglab XML whose faces make the testbench "
                   "vectors (default: generated images)")
    p.add_argument("--allow-outside", action="store_true",
                   help="allow image paths outside the XML's folder")
    p.add_argument("--layer", metavar="NAME", help="for a stage-wise checkpoint: the codebook "
                   "Conv2d to export (--quant is then a ConvQuantSpec YAML)")
    p.add_argument("--input-size", metavar="H,W", help="for a checkpoint layer: the input size "
                   "the kernel is built for (default 16,16)")
    _add_force(p)
    p.set_defaults(func=_forced(_run_hls))


def _add_onnx(sub) -> None:
    p = sub.add_parser("onnx", help="ONNX model for Jetson GPUs (CNNs with their accelerated "
                                    "layers kept as Conv + Gather + sums; ERT models)")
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
    p.add_argument("--batch", type=int_in(1, 256, " (a static batch)"), default=1,
                   help="static batch size, 1-256 (default 1)")
    p.add_argument("--seed", type=int_in(0, 2**32 - 1), default=0,
                   help="weights seed of random zoo models")
    p.add_argument("--opset", type=int, default=17, help="ONNX opset (ERT models)")
    p.add_argument("--fixed", action="store_true", help="ERT: export the fixed-point model")
    p.add_argument("--quant", metavar="YAML", help="ERT: quantization spec for --fixed")
    p.add_argument("--rows", type=int, default=25, help="roofline rows to print (slowest)")
    p.set_defaults(func=_run_onnx)


def _add_study(sub) -> None:
    p = sub.add_parser("study", help="a point of an exploration (the --out folder of "
                                     "hwcodesign explore) as an HLS project")
    p.add_argument("study_dir", metavar="DIR", help="the --out folder of hwcodesign explore")
    p.add_argument("--trial", metavar="ID|best", default="best",
                   help="trial number, or best (lowest fixed-point NME within the budgets; "
                        "default)")
    p.add_argument("--out", required=True, metavar="DIR", help="project folder to write")
    _add_force(p)
    p.set_defaults(func=_forced(_run_study))


class Export(Command):
    name = "export"
    help = ("export a model: an HLS project (hls), an ONNX file (onnx) or a point of an "
            "exploration (study)")

    @staticmethod
    def add_arguments(parser) -> None:
        parser.add_argument("--from-study", metavar="DIR", help="older spelling of "
                            "'export study DIR': export a point of an exploration")
        parser.add_argument("--trial", metavar="ID|best", default="best",
                            help="with --from-study: trial number, or best (default)")
        parser.add_argument("--out", dest="study_out", metavar="DIR",
                            help="with --from-study: project folder to write")
        parser.set_defaults(func=_run_from_study)
        sub = parser.add_subparsers(dest="export_kind", required=False, metavar="KIND")
        _add_hls(sub)
        _add_onnx(sub)
        _add_study(sub)

    run = staticmethod(_run_from_study)
