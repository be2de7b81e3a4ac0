"""Variants of a pretrained model as design points: a cut (its first cascades, each with its
first trees) of dlib's 68-point model or any ``.dat``, optionally with its leaves re-fitted on
the exploration's training faces (:func:`hwcodesign.ert.refit.refit_leaves`).

dlib's 68-point model was trained on iBUG 300-W, which is not reachable here; its cuts carry
that training, so a design point can be a cut of the real model as well as a model trained
from scratch on the distilled data.
"""

from __future__ import annotations

from ..errors import ConfigError

#: the shrinkage of a re-fit when the space does not set ``refit_nu`` (measured best of 0.1,
#: 0.2, 0.4 on cuts of dlib-68 over the distilled default data)
DEFAULT_REFIT_NU = 0.2


def load_pretrained(name: str, loaded: dict):
    """The model ``name`` (a ``.dat`` path, ``dlib-68`` or ``dlib-5``), read once per
    ``loaded`` cache."""
    if name not in loaded:
        from ..ert import load_dat
        from ..resources import resolve_model

        loaded[name] = load_dat(resolve_model(name))
    return loaded[name]


def pretrained_variant(pre: dict, train_samples, loaded: dict):
    """The float model of a trial's ``pretrained`` values (``model``, ``cascades``,
    ``trees_per_cascade``, ``refit_leaves``, ``refit_nu``); ConfigError when the cut asks for
    more cascades or trees than the model has."""
    model = load_pretrained(str(pre["model"]), loaded)
    try:
        cut = model.cut(pre.get("cascades"), pre.get("trees_per_cascade"))
    except ConfigError as exc:
        raise ConfigError(f"pretrained {pre['model']}: {exc}") from None
    if pre.get("refit_leaves"):
        from ..ert.refit import refit_leaves

        cut = refit_leaves(cut, train_samples, nu=float(pre.get("refit_nu", DEFAULT_REFIT_NU)))
    return cut


def describe(config: dict) -> str:
    """How a trial's model was made, in a few words (``trained 8x50 depth 4`` or
    ``dlib-68 6x25 refit``: cascades x trees per cascade)."""
    model = config.get("pretrained.model")
    if model is None or model == "none":
        return (f"trained {config.get('train.cascade_depth', '?')}x"
                f"{config.get('train.num_trees_per_cascade_level', '?')} depth "
                f"{config.get('train.tree_depth', '?')}")
    text = f"{model} {config.get('pretrained.cascades', 'all')}x" \
           f"{config.get('pretrained.trees_per_cascade', 'all')}"
    return text + (" refit" if config.get("pretrained.refit_leaves") else "")
