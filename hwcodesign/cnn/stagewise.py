"""Stage-wise acceleration with fine-tuning (Section 4.7.1 of the reference).

Each stage replaces one or more dense layers (Conv2d, ConvTranspose2d, Linear) by codebook
layers (:mod:`hwcodesign.cnn.layers`), freezes them, fine-tunes the remaining *original* layers
and measures accuracy and MACs.  The next stage starts from the accelerated, fine-tuned model of
the previous one.

MACs: dense layers are counted by :func:`hwcodesign.cnn.macs.layer_table`; a codebook layer
counts its ``count_multiplications`` on the input it actually receives (batch of one).  For a
stride-1 'same' convolution the input and output positions coincide, so a VQ layer's count is
exactly the dense count divided by rho_vq = P M / K_vq (eq. 13).

Checkpoints (``checkpoint_dir``): after every stage ``checkpoint.pt`` (the model's state dict,
each codebook's arrays as tensors and a JSON string of metadata -- loadable with
``torch.load(weights_only=True)``) and ``report.json`` are written atomically.  A run with the
same directory and configuration resumes after the last completed stage; the codebook layers
are rebuilt from the stored arrays and the dense layers' geometry.
"""

from __future__ import annotations

import fnmatch
import io
import json
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn

from .._io import atomic_write_bytes, atomic_write_text
from ..config import Integer, Real, check_value
from ..errors import ConfigError, ModelFormatError
from .codebooks import Codebook, CodebookParams, select_parameters
from .layers import (
    _CodebookLayer,
    codebook_class,
    replace_module,
)
from .macs import _check_rho, layer_table

__all__ = ["StageRow", "StageReport", "StagewiseCompressor", "model_macs", "default_stages",
           "plot_reports", "read_checkpoint", "checkpoint_codebook",
           "load_checkpoint"]

CHECKPOINT_VERSION = 1
_CODEBOOK_FIELDS = ("assignments", "codewords", "atoms", "lam_index", "lam_value")


def _layer_dims(layer: nn.Module) -> tuple[int, int, tuple[int, int]]:
    """(M, N, kernel) of a dense layer in the canonical sense."""
    if isinstance(layer, nn.Linear):
        return layer.out_features, layer.in_features, (1, 1)
    if isinstance(layer, nn.ConvTranspose2d):
        return layer.out_channels, layer.in_channels, tuple(layer.kernel_size)
    return layer.out_channels, layer.in_channels, tuple(layer.kernel_size)


# ----------------------------------------------------------------------------- MACs
def model_macs(model: nn.Module, input_shape: Sequence[int]) -> tuple[int, dict[str, int]]:
    """Total multiplications of one forward (batch of one) and the count per layer.

    Dense layers as :func:`layer_table` counts them; codebook layers by their
    ``count_multiplications`` on the input they receive.
    """
    per_layer = {r.name: r.macs for r in layer_table(model, tuple(input_shape))}
    counts: dict[str, int] = {}
    handles = []

    def hook_for(name):
        def hook(module, inputs, output):
            key = name if name not in counts else f"{name}#2"
            counts[key] = int(module.count_multiplications(tuple(inputs[0].shape)))
        return hook

    for name, module in model.named_modules():
        if isinstance(module, _CodebookLayer):
            handles.append(module.register_forward_hook(hook_for(name)))
    if handles:
        param = next(iter(model.parameters()))
        was_training = model.training
        try:
            model.eval()
            with torch.no_grad():
                model(torch.zeros((1, *input_shape), dtype=param.dtype, device=param.device))
        finally:
            for h in handles:
                h.remove()
            model.train(was_training)
    per_layer.update(counts)
    return int(sum(per_layer.values())), per_layer


# ----------------------------------------------------------------------------- report
@dataclass
class StageRow:
    """One stage: its layers, the test accuracy after fine-tuning and the model's MACs.

    Stage 0 is the original model.  ``acceleration`` = original MACs / MACs now.
    """

    stage: int
    layers: list[str]
    accuracy: float
    macs: int
    acceleration: float
    layer_macs_before: dict[str, int] = field(default_factory=dict)
    layer_macs_after: dict[str, int] = field(default_factory=dict)
    rho: dict[str, float] = field(default_factory=dict)


@dataclass
class StageReport:
    """The rows of a stage-wise run, the configuration and the skipped layers."""

    method: str
    config: dict
    rows: list[StageRow] = field(default_factory=list)
    skipped: dict[str, str] = field(default_factory=dict)
    resumed_stages: int = 0

    @property
    def original(self) -> StageRow:
        return self.rows[0]

    @property
    def final(self) -> StageRow:
        return self.rows[-1]

    def to_dict(self) -> dict:
        return {"method": self.method, "config": self.config,
                "rows": [asdict(r) for r in self.rows], "skipped": self.skipped,
                "resumed_stages": self.resumed_stages}

    @classmethod
    def from_dict(cls, data: Mapping) -> StageReport:
        return cls(method=data["method"], config=dict(data["config"]),
                   rows=[StageRow(**r) for r in data["rows"]],
                   skipped=dict(data.get("skipped", {})),
                   resumed_stages=int(data.get("resumed_stages", 0)))

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)

    def format_table(self) -> str:
        """stage | layers | accuracy | MACs | acceleration so far (x and % fewer MACs)."""
        head = ["stage", "layers", "accuracy", "MACs", "acceleration"]
        rows = []
        for r in self.rows:
            layers = ", ".join(r.layers) if r.layers else "(original)"
            red = 100.0 * (1.0 - 1.0 / r.acceleration) if r.acceleration else 0.0
            rows.append([str(r.stage), layers, f"{100 * r.accuracy:.2f}%", f"{r.macs:,}",
                         f"{r.acceleration:.3f}x ({red:.1f}% fewer)"])
        widths = [max(len(x[c]) for x in [head, *rows]) for c in range(len(head))]
        right = {0, 2, 3, 4}

        def fmt(row):
            return "  ".join(v.rjust(w) if c in right else v.ljust(w)
                             for c, (v, w) in enumerate(zip(row, widths))).rstrip()

        lines = [f"{self.method.upper()} stage-wise acceleration "
                 f"(ratio {self.config.get('ratio')}, N'={self.config.get('subspace_dim')}, "
                 f"{self.config.get('finetune_epochs')} fine-tuning epochs per stage)",
                 fmt(head), fmt(["-" * w for w in widths]), *map(fmt, rows)]
        if self.skipped:
            lines.append("skipped: " + "; ".join(f"{k} ({v})" for k, v in self.skipped.items()))
        return "\n".join(lines)

    def plot(self, path) -> None:
        """Accuracy vs stage (as Figure 36), written atomically as PNG to ``path``."""
        plot_reports([self], path)


def plot_reports(reports: Sequence[StageReport], path, title: str | None = None) -> None:
    """Accuracy vs stage of several reports in one figure (matplotlib Agg, atomic write)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    try:
        for rep in reports:
            xs = [r.stage for r in rep.rows]
            ys = [100 * r.accuracy for r in rep.rows]
            ax.plot(xs, ys, marker="o",
                    label=f"{rep.method.upper()} (rho={rep.config.get('ratio')})")
        ax.set_xlabel("acceleration stage")
        ax.set_ylabel("test accuracy (%)")
        ax.set_title(title or "stage-wise acceleration")
        ax.grid(True, alpha=0.3)
        ax.legend()
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=100, bbox_inches="tight")
    finally:
        plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


# ----------------------------------------------------------------------------- stages
def default_stages(model: nn.Module, subspace_dim: int, *, params_check=None
                   ) -> tuple[list[list[str]], dict[str, str]]:
    """One Conv2d / Linear layer per stage, in module order; and the skipped layers with why.

    A layer is skipped when it is grouped, its in_channels is not divisible by N' or smaller
    than N', or (``params_check(name, layer)`` raising ConfigError) no codebook fits it.
    """
    stages, skipped = [], {}
    for name, layer in model.named_modules():
        if isinstance(layer, _CodebookLayer) or not isinstance(layer, (nn.Conv2d, nn.Linear)):
            continue
        if isinstance(layer, nn.ConvTranspose2d):
            continue
        _, n, _ = _layer_dims(layer)
        if getattr(layer, "groups", 1) != 1:
            skipped[name] = f"grouped (groups={layer.groups})"
        elif n < subspace_dim:
            skipped[name] = f"in_channels {n} < N'={subspace_dim}"
        elif n % subspace_dim:
            skipped[name] = f"in_channels {n} not divisible by N'={subspace_dim}"
        else:
            if params_check is not None:
                try:
                    params_check(name, layer)
                except ConfigError as exc:
                    skipped[name] = str(exc)
                    continue
            stages.append([name])
    return stages, skipped


def _jsonable(x):
    if isinstance(x, Mapping):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    return x


class StagewiseCompressor:
    """Stage-wise replacement of dense layers by codebook layers, with fine-tuning.

    ``ratio`` is one target rho for every layer or a dict of layer names / fnmatch patterns ->
    rho (later keys win; a stage layer no key matches is a ConfigError).  ``c`` and ``alpha``
    are the DL parameters (defaults 2 and 2).  ``finetune_epochs`` epochs of Adam (``lr``) on
    ``loss_fn`` (cross-entropy by default) train the parameters that are not frozen.
    """

    def __init__(self, method: str = "vq", ratio: float | Mapping[str, float] = 10.0, *,
                 subspace_dim: int = 8, c: float | None = None, alpha: int | None = None,
                 finetune_epochs: int = 1, lr: float = 1e-3, seed: int = 0,
                 checkpoint_dir=None, progress: bool = True,
                 loss_fn: Callable | None = None, n_init: int = 3, max_iter: int = 50):
        if method not in ("vq", "dl"):
            raise ConfigError(f"method must be 'vq' or 'dl', got {method!r}")
        if method == "vq" and (c is not None or alpha is not None):
            raise ConfigError("c and alpha apply to the 'dl' method only")
        if isinstance(ratio, Mapping):
            if not ratio:
                raise ConfigError("empty per-layer ratio dict")
            self.ratio = {str(k): _check_rho(str(k), v) for k, v in ratio.items()}
        else:
            self.ratio = _check_rho("every layer", ratio)
        subspace_dim = check_value("compress", "subspace_dim", subspace_dim, Integer(1, None))
        lr = check_value("compress", "lr", lr, Real(0, None, closed="neither"))
        seed = check_value("compress", "seed", seed, Integer(0, 2**32, closed="left"))
        if isinstance(finetune_epochs, bool) or not isinstance(finetune_epochs, int) \
                or finetune_epochs < 0:
            raise ConfigError(f"finetune_epochs must be an integer >= 0, got {finetune_epochs!r}")
        self.method = method
        self.subspace_dim = int(subspace_dim)
        self.c, self.alpha = c, alpha
        self.finetune_epochs, self.lr, self.seed = finetune_epochs, float(lr), int(seed)
        self.checkpoint_dir = None if checkpoint_dir is None else Path(checkpoint_dir)
        self.progress = progress
        self.loss_fn = loss_fn or nn.CrossEntropyLoss()
        self.n_init, self.max_iter = n_init, max_iter

    # -- configuration ----------------------------------------------------------------
    def ratio_for(self, name: str) -> float:
        if not isinstance(self.ratio, dict):
            return self.ratio
        rho = None
        for key, value in self.ratio.items():
            if fnmatch.fnmatchcase(name, key):
                rho = value
        if rho is None:
            raise ConfigError(f"no per-layer ratio matches layer {name!r} "
                              f"(keys: {', '.join(self.ratio)}); add one or a '*' default")
        return rho

    def _params(self, name: str, layer: nn.Module) -> CodebookParams:
        m, n, kernel = _layer_dims(layer)
        return select_parameters(m, n, kernel, self.method, ratio=self.ratio_for(name),
                                 c=self.c, alpha=self.alpha, subspace_dim=self.subspace_dim)

    def config(self, stages) -> dict:
        return {"method": self.method, "ratio": _jsonable(self.ratio),
                "subspace_dim": self.subspace_dim, "c": self.c, "alpha": self.alpha,
                "finetune_epochs": self.finetune_epochs, "lr": self.lr, "seed": self.seed,
                "stages": [list(s) for s in stages]}

    def _log(self, msg: str) -> None:
        if self.progress:
            print(msg, file=sys.stderr, flush=True)

    def _check_patterns(self, model: nn.Module) -> None:
        if not isinstance(self.ratio, dict):
            return
        names = [n for n, mod in model.named_modules() if codebook_class(mod)]
        for key in self.ratio:
            if key != "*" and not any(fnmatch.fnmatchcase(n, key) for n in names):
                raise ConfigError(f"per-layer ratio {key!r} matches no layer of the model "
                                  f"(layers: {', '.join(names[:12])}"
                                  f"{', ...' if len(names) > 12 else ''})")

    def resolve_stages(self, model: nn.Module, stages) -> tuple[list[list[str]], dict[str, str]]:
        """Validate ``stages`` (or build the default); ConfigError naming any bad entry, or a
        per-layer pattern that matches no layer of ``model``."""
        self._check_patterns(model)
        if stages is None:
            stages, skipped = default_stages(model, self.subspace_dim,
                                             params_check=self._params)
            if not stages:
                raise ConfigError("no layer of the model can be accelerated with "
                                  f"N'={self.subspace_dim}")
            return stages, skipped
        if isinstance(stages, (str, bytes)) or not isinstance(stages, Sequence) or not stages:
            raise ConfigError("stages must be a non-empty list of lists of layer names")
        modules = dict(model.named_modules())
        seen: set[str] = set()
        out = []
        for i, stage in enumerate(stages, 1):
            if isinstance(stage, str):
                stage = [stage]
            if not isinstance(stage, Sequence) or not stage:
                raise ConfigError(f"stage {i} is empty: give at least one layer name")
            for name in stage:
                if not isinstance(name, str) or name not in modules or not name:
                    dense = [n for n, mod in modules.items() if codebook_class(mod)]
                    raise ConfigError(f"stage {i}: no layer named {name!r} in the model "
                                      f"(layers: {', '.join(dense[:12])}"
                                      f"{', ...' if len(dense) > 12 else ''})")
                if name in seen:
                    raise ConfigError(f"stage {i}: layer {name!r} appears in more than one "
                                      "stage")
                layer = modules[name]
                if codebook_class(layer) is None:
                    raise ConfigError(f"stage {i}: {name!r} is a {type(layer).__name__}, not "
                                      "a Conv2d, ConvTranspose2d or Linear layer")
                try:
                    self._params(name, layer)
                except ConfigError as exc:
                    raise ConfigError(f"stage {i}, layer {name!r}: {exc}") from None
                seen.add(name)
            out.append(list(stage))
        return out, {}

    # -- checkpoints ------------------------------------------------------------------
    def _save(self, model: nn.Module, report: StageReport, books: dict[str, dict]) -> None:
        if self.checkpoint_dir is None:
            return
        meta = {"version": CHECKPOINT_VERSION, "report": report.to_dict(),
                "codebooks": {k: v["meta"] for k, v in books.items()}}
        state = {"model": {k: v.detach().cpu().clone() for k, v in model.state_dict().items()},
                 "codebooks": {k: v["arrays"] for k, v in books.items()},
                 "meta": json.dumps(meta)}
        buf = io.BytesIO()
        torch.save(state, buf)
        # the report first: if the checkpoint's write then fails, a rerun resumes from the
        # previous checkpoint, redoes the stage and rewrites both (the other order left
        # report.json a stage behind for good)
        atomic_write_text(self.checkpoint_dir / "report.json", report.to_json())
        atomic_write_bytes(self.checkpoint_dir / "checkpoint.pt", buf.getvalue())

    def _load(self) -> dict | None:
        if self.checkpoint_dir is None or not (self.checkpoint_dir / "checkpoint.pt").exists():
            return None
        return read_checkpoint(self.checkpoint_dir / "checkpoint.pt")

    @staticmethod
    def _book_record(layer: _CodebookLayer, geometry: dict) -> dict:
        book = layer.codebook
        arrays = {f: torch.from_numpy(np.ascontiguousarray(getattr(book, f)))
                  for f in _CODEBOOK_FIELDS if getattr(book, f) is not None}
        p = asdict(book.params)
        p["kernel_size"] = list(p["kernel_size"])
        return {"arrays": arrays, "meta": {"params": p, "geometry": _jsonable(geometry)}}

    @staticmethod
    def _rebuild(dense: nn.Module, record_meta: dict, arrays: dict) -> _CodebookLayer:
        book = checkpoint_codebook(record_meta, arrays)
        cls = codebook_class(dense)
        bias = None if dense.bias is None else dense.bias.detach()
        return cls(book, bias, dtype=dense.weight.dtype, **cls._geometry(dense))

    # -- the run ----------------------------------------------------------------------
    def _finetune(self, model: nn.Module, loader, stage: int) -> None:
        params = [p for p in model.parameters() if p.requires_grad]
        if not params or self.finetune_epochs == 0:
            return
        torch.manual_seed(self.seed * 1000 + stage)
        gen = getattr(loader, "generator", None)
        if gen is not None:
            gen.manual_seed(self.seed * 1000 + stage)
        opt = torch.optim.Adam(params, lr=self.lr)
        model.train()
        for _ in range(self.finetune_epochs):
            for x, y in loader:
                opt.zero_grad()
                self.loss_fn(model(x), y).backward()
                opt.step()
        model.eval()

    def run(self, model: nn.Module, stages: Sequence[Sequence[str]] | None = None,
            train_loader=None, eval_fn: Callable[[nn.Module], float] | None = None, *,
            input_shape: Sequence[int] | None = None,
            max_stages: int | None = None) -> StageReport:
        """Accelerate ``model`` in place, stage by stage; returns the :class:`StageReport`.

        ``eval_fn(model)`` returns the accuracy (0..1).  ``input_shape`` (one sample) for the
        MAC counts defaults to the first training batch's.  ``max_stages`` stops after that
        many completed stages (counting resumed ones), leaving the checkpoint to resume from.
        """
        if train_loader is None or eval_fn is None:
            raise ConfigError("run needs a train_loader and an eval_fn")
        stages, skipped = self.resolve_stages(model, stages)
        for name, why in skipped.items():
            self._log(f"skipping {name}: {why}")
        if input_shape is None:
            input_shape = tuple(next(iter(train_loader))[0].shape[1:])
        input_shape = tuple(int(d) for d in input_shape)
        config = self.config(stages)
        books: dict[str, dict] = {}
        state = self._load()
        if state is not None:
            report = self._resume(model, state, config, skipped, books)
        else:
            model.eval()
            macs, _ = model_macs(model, input_shape)
            report = StageReport(self.method, config, skipped=skipped)
            report.rows.append(StageRow(0, [], float(eval_fn(model)), macs, 1.0))
            self._log(f"stage 0 (original): accuracy {report.rows[0].accuracy:.4f}, "
                      f"MACs {macs:,}")

        bar = None
        if self.progress:
            from tqdm import tqdm

            bar = tqdm(total=len(stages), initial=len(report.rows) - 1, desc="stages",
                       unit="stage", file=sys.stderr)
        for index in range(len(report.rows), len(stages) + 1):
            if max_stages is not None and index > max_stages:
                break
            row = self._stage(model, index, stages[index - 1], books, train_loader, eval_fn,
                              input_shape, report.rows[0].macs)
            report.rows.append(row)
            self._log(f"stage {index}/{len(stages)} ({', '.join(row.layers)}): accuracy "
                      f"{row.accuracy:.4f}, MACs {row.macs:,} ({row.acceleration:.3f}x)")
            self._save(model, report, books)
            if bar is not None:
                bar.set_postfix_str(f"accuracy {row.accuracy:.3f}, {row.acceleration:.2f}x")
                bar.update(1)
        if bar is not None:
            bar.close()
        return report

    def _resume(self, model: nn.Module, state: dict, config: dict, skipped: dict,
                books: dict) -> StageReport:
        """Put the checkpoint's codebook layers and weights into ``model`` (recording them in
        ``books``); the report of the stages done.  ConfigError if the checkpoint was written
        by another configuration."""
        meta = state["meta"]
        report = StageReport.from_dict(meta["report"])
        done = len(report.rows) - 1
        old = dict(report.config)
        new = dict(config)
        old_stages, new_stages = old.pop("stages"), new.pop("stages")
        if old != new or old_stages[:done] != new_stages[:done]:
            raise ConfigError(f"{self.checkpoint_dir}: the checkpoint was written by a "
                              f"different configuration ({old}, stages {old_stages[:done]})"
                              "; use another checkpoint directory")
        modules = dict(model.named_modules())
        for name, rec in meta["codebooks"].items():
            if name not in modules:
                raise ModelFormatError(f"checkpoint codebook layer {name!r} is not in the "
                                       "model")
            layer = self._rebuild(modules[name], rec, state["codebooks"][name])
            replace_module(model, name, layer)
            books[name] = {"arrays": state["codebooks"][name], "meta": rec}
        try:
            model.load_state_dict(state["model"])
        except RuntimeError as exc:
            raise ModelFormatError(f"checkpoint does not fit the model: {exc}") from None
        for name in books:
            model.get_submodule(name).requires_grad_(False)
        report.config = config
        report.skipped = skipped
        report.resumed_stages = done
        self._log(f"resumed after stage {done} from {self.checkpoint_dir}")
        return report

    def _stage(self, model: nn.Module, index: int, names: Sequence[str], books: dict,
               train_loader, eval_fn, input_shape, original_macs: int) -> StageRow:
        """Stage ``index``: replace the layers ``names`` by codebook layers (frozen), fine-tune
        the rest, measure; the stage's row."""
        _, before = model_macs(model, input_shape)
        rhos = {}
        for j, name in enumerate(names):
            dense = model.get_submodule(name)
            cls = codebook_class(dense)
            rho = self.ratio_for(name)
            extra = {} if self.method == "vq" else {"c": self.c, "alpha": self.alpha}
            layer = cls.from_dense(dense, self.method, ratio=rho,
                                   subspace_dim=self.subspace_dim,
                                   seed=self.seed + 7919 * index + j, n_init=self.n_init,
                                   max_iter=self.max_iter, **extra)
            layer.requires_grad_(False)
            replace_module(model, name, layer)
            books[name] = self._book_record(layer, cls._geometry(dense))
            rhos[name] = float(layer.params.rho)
        self._finetune(model, train_loader, index)
        macs, after = model_macs(model, input_shape)
        return StageRow(index, list(names), float(eval_fn(model)), macs, original_macs / macs,
                        layer_macs_before={n: before[n] for n in names},
                        layer_macs_after={n: after[n] for n in names}, rho=rhos)


# ----------------------------------------------------------------------------- checkpoints


def read_checkpoint(path) -> dict:
    """A stage-wise ``checkpoint.pt`` (``torch.load(weights_only=True)``): ``model`` (state
    dict), ``codebooks`` (layer -> arrays) and ``meta`` (parsed: version, report, per layer
    the codebook params and the dense layer's geometry).  ModelFormatError if unreadable."""
    path = Path(path)
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
        meta = json.loads(state["meta"])
    except Exception as exc:
        raise ModelFormatError(f"{path}: not a readable stage-wise checkpoint "
                               f"({type(exc).__name__}: {exc})") from None
    if not isinstance(meta, dict) or meta.get("version") != CHECKPOINT_VERSION:
        version = meta.get("version") if isinstance(meta, dict) else None
        raise ModelFormatError(f"{path}: checkpoint version {version!r}, expected "
                               f"{CHECKPOINT_VERSION}")
    state["meta"] = meta
    return state


def checkpoint_codebook(record_meta: Mapping, arrays: Mapping) -> Codebook:
    """The :class:`Codebook` of one layer of a checkpoint (its ``meta["codebooks"][name]`` and
    ``codebooks[name]``)."""
    p = dict(record_meta["params"])
    p["kernel_size"] = tuple(p["kernel_size"])
    return Codebook(params=CodebookParams(**p), **{f: arrays[f].numpy() for f in arrays})


def load_checkpoint(model: nn.Module, path) -> nn.Module:
    """Put the codebook layers and weights of a stage-wise checkpoint (``checkpoint.pt`` or the
    folder holding it) into ``model``, the dense architecture it was compressed from, in place;
    return it in eval mode.  ModelFormatError if the checkpoint does not fit the model."""
    path = Path(path)
    if path.is_dir():
        path = path / "checkpoint.pt"
    if not path.is_file():
        raise ConfigError(f"no stage-wise checkpoint at {path}")
    state = read_checkpoint(path)
    modules = dict(model.named_modules())
    try:
        for name, rec in state["meta"]["codebooks"].items():
            if name not in modules:
                raise ModelFormatError(f"{path}: codebook layer {name!r} is not in the model")
            replace_module(model, name, StagewiseCompressor._rebuild(
                modules[name], rec, state["codebooks"][name]))
        model.load_state_dict(state["model"])
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        raise ModelFormatError(f"{path} does not fit the model: "
                               f"{' '.join(str(exc).split())[:300]}") from None
    return model.eval()
