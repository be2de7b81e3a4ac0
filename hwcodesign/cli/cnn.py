"""The CNN weight-sharing commands: ``macs`` (per-layer MAC accounting and the acceleration of
per-layer ratios) and ``compress`` (stage-wise VQ/DL weight sharing with fine-tuning)."""

from __future__ import annotations

from ..cnn.macs import DECONV_CONVENTIONS, MODEL_NAMES
from ..errors import ConfigError
from .base import Command

#: models ``compress`` can train and accelerate
COMPRESS_MODELS = ("digits",)


class Macs(Command):
    name = "macs"
    help = "per-layer MACs of a zoo CNN and the acceleration of a per-layer ratio"

    @staticmethod
    def add_arguments(parser) -> None:
        parser.add_argument("model", metavar="MODEL",
                            help=f"zoo model: {', '.join(MODEL_NAMES)}")
        parser.add_argument("--accelerate", metavar="SPEC",
                            help="divide layers' MACs by rho: comma-separated KEY=RHO, KEY a "
                                 "layer name, an fnmatch pattern or 'targeted' (the layers the "
                                 "deliverable accelerates), e.g. 'targeted=10' or "
                                 "'conv*=10,fire*=8'; later keys win")
        parser.add_argument("--input-shape", metavar="C,H,W",
                            help="one sample's input shape (default: the model's, e.g. "
                                 "3,384,1248 for squeezedet)")
        parser.add_argument("--deconv", choices=DECONV_CONVENTIONS, default="input",
                            help="count a transposed conv by its input pixels (default, no "
                                 "multiplications by inserted zeros) or by its output pixels "
                                 "(thop's rule, the deliverable's)")
        parser.add_argument("--json", action="store_true", help="print JSON instead of text")

    @staticmethod
    def run(args) -> int:
        from ..cnn.macs import report_macs

        print(report_macs(args.model, args.accelerate, input_shape=args.input_shape,
                          deconv=args.deconv, as_json=args.json))
        return 0


def parse_stages(items) -> list[list[str]] | None:
    """``--stages L1,L2 L3 ...``: the layer names of each stage (None: one layer per stage)."""
    if not items:
        return None
    stages = []
    for item in items:
        names = [n.strip() for n in item.split(",")]
        if not all(names):
            raise ConfigError(f"stage {item!r} has an empty layer name (give NAME[,NAME...])")
        stages.append(names)
    return stages


class Compress(Command):
    name = "compress"
    help = "stage-wise weight sharing (VQ or DL codebooks) with fine-tuning"

    @staticmethod
    def add_arguments(parser) -> None:
        parser.add_argument("model", choices=COMPRESS_MODELS,
                            help="model to accelerate (digits: the scikit-learn digits "
                                 "classifier, trained first)")
        parser.add_argument("--method", choices=("vq", "dl"), default="dl")
        parser.add_argument("--ratio", type=float, default=10.0,
                            help="target acceleration ratio rho of every accelerated layer")
        parser.add_argument("--per-layer", metavar="SPEC", default=None,
                            help="per-layer ratios, NAME_OR_PATTERN=RHO[,...] (override "
                                 "--ratio)")
        parser.add_argument("--stages", nargs="+", metavar="L1[,L2...]", default=None,
                            help="layers of each stage, one argument per stage (default: one "
                                 "layer per stage)")
        parser.add_argument("--subspace-dim", type=int, default=8, help="N' (default 8)")
        parser.add_argument("--c", type=float, default=None, help="DL: K_dl / K_vq (default 2)")
        parser.add_argument("--alpha", type=int, default=None, help="DL sparsity (default 2)")
        parser.add_argument("--finetune-epochs", type=int, default=2)
        parser.add_argument("--lr", type=float, default=1e-3)
        parser.add_argument("--train-epochs", type=int, default=15,
                            help="epochs to train the digits model before accelerating")
        parser.add_argument("--seed", type=int, default=0)
        parser.add_argument("--checkpoint", metavar="DIR", default=None,
                            help="checkpoint directory (resumes a run written there)")
        parser.add_argument("--plot", metavar="PNG", default=None,
                            help="accuracy-vs-stage figure")
        parser.add_argument("--json", metavar="PATH", default=None,
                            help="write the report as JSON")
        parser.add_argument("--quiet", action="store_true", help="no per-stage progress lines")

    @staticmethod
    def run(args) -> int:
        """Train the model, accelerate it stage-wise, print the table."""
        from .._io import atomic_write_text, check_writable
        from ..cnn.digits import digits_loaders, evaluate, train_digits_net
        from ..cnn.macs import parse_accelerate_spec
        from ..cnn.stagewise import StagewiseCompressor

        if args.model not in COMPRESS_MODELS:
            raise ConfigError(f"compress supports {', '.join(COMPRESS_MODELS)}, got "
                              f"{args.model!r}")
        ratio: float | dict = args.ratio
        if args.per_layer:
            ratio = {"*": args.ratio, **parse_accelerate_spec(args.per_layer)}
        stages = parse_stages(args.stages)
        for path in (args.json, args.plot):  # before the training, not after it
            if path:
                check_writable(path)
        kwargs = {}
        if args.method == "dl":
            kwargs = {"c": args.c, "alpha": args.alpha}
        elif args.c is not None or args.alpha is not None:
            raise ConfigError("--c and --alpha apply to --method dl only")
        comp = StagewiseCompressor(args.method, ratio, subspace_dim=args.subspace_dim,
                                   finetune_epochs=args.finetune_epochs, lr=args.lr,
                                   seed=args.seed, checkpoint_dir=args.checkpoint,
                                   progress=not args.quiet, **kwargs)
        model, _ = train_digits_net(args.train_epochs, args.seed)
        train_loader, test_loader = digits_loaders(seed=args.seed)
        report = comp.run(model, stages, train_loader, lambda m: evaluate(m, test_loader))
        print(report.format_table())
        if args.json:
            atomic_write_text(args.json, report.to_json())
        if args.plot:
            report.plot(args.plot)
        return 0
