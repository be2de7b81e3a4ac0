"""Models as recipes: how a CNN of the zoo (or the digits net) was built -- weights seed,
pretrained files, a stage-wise checkpoint, layers accelerated at build time -- so that it can be
built again, e.g. by ``verify`` of an exported ONNX file, which records its recipe.

:func:`build_cnn_model` builds the model a :class:`ModelRecipe` describes;
:func:`accelerate_layers` replaces chosen dense layers by codebook layers fitted to their
weights (no fine-tuning; :mod:`.stagewise` fine-tunes).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from ..errors import ConfigError

__all__ = ["ModelRecipe", "accelerate_layers", "build_cnn_model", "input_shape_of",
           "load_compressed"]


@dataclass
class ModelRecipe:
    """How a model was built, so that ``verify`` can rebuild the PyTorch reference."""

    name: str
    seed: int = 0
    pretrained: bool = True
    compressed: str | None = None
    accelerate: str | None = None
    method: str = "vq"
    subspace_dim: int = 8
    train_epochs: int = 5
    input_shape: list[int] = field(default_factory=list)

    def __post_init__(self) -> None:
        # a recipe may come from a file's metadata: check every field's type
        for key, kinds in (("name", str), ("seed", int), ("pretrained", bool),
                           ("compressed", (str, type(None))),
                           ("accelerate", (str, type(None))), ("method", str),
                           ("subspace_dim", int), ("train_epochs", int),
                           ("input_shape", (list, tuple))):
            value = getattr(self, key)
            if not isinstance(value, kinds) or (kinds is int and isinstance(value, bool)):
                raise ConfigError(f"model recipe: {key} has the wrong type ({value!r})")
        if self.method not in ("vq", "dl"):
            raise ConfigError(f"model recipe: method must be vq or dl, got {self.method!r}")
        if not all(isinstance(d, int) and not isinstance(d, bool) and d > 0
                   for d in self.input_shape):
            raise ConfigError(f"model recipe: input_shape must be positive whole numbers, got "
                              f"{self.input_shape!r}")
        self.input_shape = list(self.input_shape)

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def input_shape_of(name: str) -> tuple[int, ...]:
    """Default one-sample input shape of a model name (zoo entry or ``digits``)."""
    if name == "digits":
        from .digits import INPUT_SHAPE

        return tuple(INPUT_SHAPE)
    from .zoo import get_entry

    return tuple(get_entry(name).input_shape)


def load_compressed(model, path: str | os.PathLike):
    """Put the codebook layers and weights of a stage-wise ``checkpoint.pt`` (or the folder
    holding it) into ``model`` (the dense architecture it was compressed from), in place."""
    from .stagewise import load_checkpoint

    try:
        return load_checkpoint(model, path)
    except ConfigError as exc:
        raise ConfigError(f"--compressed: {exc}") from None


def accelerate_layers(model, spec: str, input_shape: Sequence[int], *, method: str = "vq",
                      subspace_dim: int = 8, seed: int = 0, n_init: int = 1,
                      max_iter: int = 25, targeted: Sequence[str] = (),
                      skipped: dict | None = None) -> dict[str, float]:
    """Replace the layers ``spec`` selects (``hwcodesign macs --accelerate`` syntax, e.g.
    ``targeted=10`` or ``fire*.expand3x3=8``) by codebook layers fitted to their weights,
    without fine-tuning; returns layer name -> rho.  Layers that cannot be accelerated
    (grouped, in_channels not a multiple of N', no codebook of that ratio fits) are left
    dense, with the reason in ``skipped`` if given."""
    from torch import nn

    from .layers import codebook_class, replace_module
    from .macs import layer_table, parse_accelerate_spec, resolve_ratios

    ratios = parse_accelerate_spec(spec)
    table = layer_table(model, tuple(int(d) for d in input_shape))
    by_layer = resolve_ratios(table, ratios, targeted=targeted)
    done: dict[str, float] = {}
    why = {} if skipped is None else skipped
    for i, (name, rho) in enumerate(by_layer.items()):
        base = name.split("#")[0]
        layer = model.get_submodule(base)
        n = layer.in_features if isinstance(layer, nn.Linear) else layer.in_channels
        if base in done:
            continue
        if getattr(layer, "groups", 1) != 1 or n % subspace_dim:
            why[base] = f"in_channels {n} is not a multiple of N'={subspace_dim}" \
                if n % subspace_dim else "grouped convolution"
            continue
        try:
            new = codebook_class(layer).from_dense(layer, method, ratio=rho,
                                                    subspace_dim=subspace_dim, seed=seed + i,
                                                    n_init=n_init, max_iter=max_iter)
        except ConfigError as exc:
            why[base] = str(exc)
            continue
        replace_module(model, base, new)
        done[base] = float(new.params.rho)
    return done


def build_cnn_model(recipe: ModelRecipe | Mapping):
    """The PyTorch model a recipe describes: a zoo model (seeded random weights; MTCNN with
    its pretrained weights when ``pretrained`` and the files exist), or the digits net
    (trained ``train_epochs`` epochs, or from a ``compressed`` checkpoint), then optionally
    accelerated by ``accelerate``.  Returns ``(model, input_shape)``."""
    import torch

    r = recipe if isinstance(recipe, ModelRecipe) else ModelRecipe(**dict(recipe))
    shape = tuple(r.input_shape) or input_shape_of(r.name)
    state = torch.random.get_rng_state()
    try:
        torch.manual_seed(r.seed)
        if r.name == "digits":
            from .digits import digits_net, train_digits_net

            if r.compressed:
                model = digits_net(r.seed)
            else:  # one thread: the same weights whatever the machine's thread count
                threads = torch.get_num_threads()
                torch.set_num_threads(1)
                try:
                    model = train_digits_net(r.train_epochs, r.seed)[0]
                finally:
                    torch.set_num_threads(threads)
            targeted: tuple[str, ...] = ("fire*",)
        else:
            from .zoo import get_entry, load_mtcnn, mtcnn_weights_path

            entry = get_entry(r.name)
            targeted = entry.targeted
            if entry.name.startswith("mtcnn-") and r.pretrained and \
                    mtcnn_weights_path(entry.name).is_file():
                model = load_mtcnn(entry.name)
            else:
                model = entry.build()
    finally:
        torch.random.set_rng_state(state)
    model.eval()
    if r.compressed:
        load_compressed(model, r.compressed)
    if r.accelerate:
        accelerate_layers(model, r.accelerate, shape, method=r.method,
                          subspace_dim=r.subspace_dim, seed=r.seed, targeted=targeted)
    return model.eval(), shape
