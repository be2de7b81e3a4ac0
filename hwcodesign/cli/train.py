"""``hwcodesign train``: an ERT shape predictor trained as dlib trains it, written as a .dat."""

from __future__ import annotations

from dataclasses import fields

from ..errors import ConfigError
from .base import Command, boolean


def _option_type(name: str):
    """The argparse type of the training option ``name`` (from TrainOptions' field types)."""
    from ..ert.trainer import TrainOptions

    kinds = {f.name: f.type for f in fields(TrainOptions)}
    kind = kinds["lambda_" if name == "lambda" else name]
    if kind in ("int", int):
        return int
    if kind in ("float", float):
        return float
    if kind in ("bool", bool):
        return boolean
    return lambda text: int(text) if text.lstrip("-").isdigit() else text  # random_seed


class Train(Command):
    name = "train"
    help = "train an ERT shape predictor (Kazemi-Sullivan, as dlib)"

    @staticmethod
    def add_arguments(parser) -> None:
        from ..ert.trainer import TrainOptions

        parser.add_argument("data", help="imglab/dlib XML with boxes and landmarks")
        parser.add_argument("--out", required=True, help="model file to write (dlib .dat "
                            "format)")
        parser.add_argument("--config", metavar="YAML", help="training options as a YAML "
                            "mapping; options given on the command line override it")
        parser.add_argument("--quiet", action="store_true", help="no progress bars")
        parser.add_argument("--allow-outside", action="store_true",
                            help="allow image paths outside the XML's folder")
        parser.add_argument("--max-memory", type=float, metavar="GIB", default=None,
                            help="refuse, before training, options whose estimated memory "
                                 "(pair CDF, features, split search, leaves) is over this "
                                 "many GiB (default: 80%% of this machine's memory)")
        defaults = TrainOptions()
        for name in TrainOptions.option_names():
            if name == "progress":
                continue
            default = getattr(defaults, "lambda_" if name == "lambda" else name)
            parser.add_argument("--" + name.replace("_", "-"), dest="opt_" + name,
                                type=_option_type(name), metavar="VALUE",
                                help=f"(default {default})")

    @staticmethod
    def run(args) -> int:
        import resource
        import time

        from .._io import check_writable
        from ..ert import save_dat
        from ..ert.trainer import ERTTrainer, TrainOptions, load_train_config

        options = load_train_config(args.config) if args.config else {}
        for name in TrainOptions.option_names():
            value = getattr(args, "opt_" + name, None)
            if value is not None:
                options[name] = value
        options.setdefault("progress", not args.quiet)
        trainer = ERTTrainer.from_mapping(options, args.config)
        check_writable(args.out)  # before the training, not after it
        start = time.perf_counter()
        if args.max_memory is not None and not 0 < args.max_memory < 1 << 20:
            raise ConfigError(f"--max-memory must be a number of GiB > 0, got {args.max_memory}")
        budget = None if args.max_memory is None else int(args.max_memory * (1 << 30))
        model = trainer.fit(args.data, allow_outside=args.allow_outside, max_memory=budget)
        seconds = time.perf_counter() - start
        save_dat(model, args.out)
        peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        print(f"trained {model.n_cascades} cascades x {model.cascades[0].n_trees} trees of "
              f"depth {model.cascades[0].depth} in {seconds:.1f} s (peak RSS {peak_mb:.0f} MB) "
              f"-> {args.out}")
        return 0
