"""The per-section schema of a search space: which keys each section has and what values each
key allows.

Every value is checked against a :mod:`hwcodesign.config` constraint with the toolchain's own
messages (``"search space: train.nu must be a number in (0.0, 1.0], got 0.0"``).  For the
sections that set an option object (``TrainOptions``, ``QuantSpec``, ``HLSDesign``) the
constraint is the option's own, and the object is then built with the value, so that its
rules between fields (against the defaults of the others) are the toolchain's too.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from ..config import Boolean, Choice, Constraint, Integer, Real, String, check_value
from ..errors import ConfigError

LEAF_CODEBOOK_METHODS = ("none", "vq", "dl")
#: leaf_codebook keys that go to LeafCodebookSpec as they are (besides the sizes) -> the
#: methods they exist for
CODEBOOK_TUNING_KEYS = {"eye_weight": ("vq", "dl"), "finetune_target": ("vq", "dl"),
                        "finetune_codes": ("dl",), "finetune_ridge": ("vq", "dl"),
                        "finetune_jitter": ("vq", "dl")}
CNN_MODELS = ("digits",)
#: ``quant.coordinate_bits``: shape_bits with shape_frac = bits - 4
COORDINATE_BITS = Integer(16, 32)

WHAT = "search space"


def constraint_check(constraint: Constraint):
    """A value check ``check(name, value)`` of one key: the value as ``constraint`` stores it,
    or ConfigError ``"search space: <name> must be ..., got ..."``."""
    def check(name: str, value):
        return check_value(WHAT, name, value, constraint)
    return check


def _option_check(constraint_of: Callable[[str], Constraint], make: Callable[[str, Any], Any]):
    """A value check of a key that sets an option object: the option's constraint, then the
    object built by ``make(key, value)`` (its cross-field rules); the value is kept as it is."""
    def check(name: str, value):
        if value is None or isinstance(value, (list, dict)):
            raise ConfigError(f"{WHAT}: {name} must be a scalar value here, got {value!r}")
        key = name.rsplit(".", 1)[-1]
        check_value(WHAT, name, value, constraint_of(key))
        try:
            make(key, value)
        except ConfigError as exc:
            raise ConfigError(f"{WHAT}: {name}: {exc}") from None
        return value
    return check


def _train_schema() -> dict:
    from ..ert.trainer import TrainOptions

    names = [n for n in TrainOptions.option_names() if n not in ("progress",)]
    defaults = TrainOptions()
    check = _option_check(TrainOptions.constraint,
                          lambda key, v: TrainOptions.from_mapping({key: v}))
    out = {}
    for n in names:
        default = getattr(defaults, "lambda_" if n == "lambda" else n)
        out[n] = (check, isinstance(default, int) and not isinstance(default, bool))
    return out


def _quant_make(key: str, value):
    from ..quantize import QuantSpec

    if key == "coordinate_bits":
        return coordinate_spec(value)
    return QuantSpec(**{key: value})


def _quant_constraint(key: str) -> Constraint:
    from ..quantize import QuantSpec

    return COORDINATE_BITS if key == "coordinate_bits" else QuantSpec.constraint(key)


def coordinate_spec(bits) -> dict:
    """QuantSpec fields for ``coordinate_bits``: ``shape_bits = bits`` with ``shape_frac =
    bits - 4`` (the default 32 / 28 split: 2 integer bits of headroom, sign, guard)."""
    from ..quantize import QuantSpec

    bits = check_value(WHAT, "quant.coordinate_bits", bits, COORDINATE_BITS)
    fields = {"shape_bits": bits, "shape_frac": bits - 4}
    QuantSpec(**fields)
    return fields


def _quant_schema() -> dict:
    from dataclasses import fields

    from ..quantize import QuantSpec

    check = _option_check(_quant_constraint, _quant_make)
    out = {"coordinate_bits": (check, True)}
    for f in fields(QuantSpec):
        out[f.name] = (check, f.type in ("int", int))
    return out


def _leaf_codebook_schema() -> dict:
    from ..quantize.leaf_codebooks import LeafCodebookSpec

    # the spec's own ranges; "none" (no codebook) is a choice of the space only
    return {"method": (constraint_check(Choice(LEAF_CODEBOOK_METHODS)), False),
            **{key: (constraint_check(LeafCodebookSpec.constraint(key)), True)
               for key in ("codewords", "atoms", "nonzeros")},
            **{key: (constraint_check(LeafCodebookSpec.constraint(key)), False)
               for key in CODEBOOK_TUNING_KEYS}}


def _hls_schema() -> dict:
    """Every HLSDesign field (each a choice the emitted kernel implements); the retired fields
    are keys too, so that a space naming one is refused with the reason."""
    from dataclasses import fields

    from ..cost import RETIRED_FIELDS, HLSDesign
    from ..cost.ert_design import retired_message

    check = _option_check(HLSDesign.constraint, lambda key, v: HLSDesign.from_mapping({key: v}))
    out = {}
    for f in fields(HLSDesign):
        out[f.name] = (check, f.type in ("int", int))

    def retired(name: str, value):
        raise ConfigError(retired_message(name.rsplit(".", 1)[-1], WHAT))
    for name in RETIRED_FIELDS:
        out[name] = (retired, False)
    return out


#: the keys of the cnn section and their values
CNN_CONSTRAINTS = {
    "model": Choice(CNN_MODELS),
    "method": Choice(("vq", "dl")),
    "subspace_dim": Integer(1, 4096),
    "ratio": Real(1.0, 1e6, as_float=True),
    "c": Real(0.0, 1e3, closed="right", as_float=True),
    "alpha": Integer(1, 64),
    "finetune_epochs": Integer(0, 1000),
    "train_epochs": Integer(0, 1000),
    "lr": Real(0.0, 10.0, closed="right", as_float=True),
    "seed": Integer(0, 2**31 - 1),
}


def _cnn_schema() -> dict:
    return {key: (constraint_check(c), isinstance(c, Integer))
            for key, c in CNN_CONSTRAINTS.items()}


#: the keys of the pretrained section: a cut of a trained model instead of training
PRETRAINED_CONSTRAINTS = {
    "model": String(r"(?s).+", description="'none' (train) or a .dat path / dlib-68 / dlib-5"),
    "cascades": Integer(1, 1000),
    "trees_per_cascade": Integer(1, 100_000),
    "refit_leaves": Boolean(),
    "refit_nu": Real(0.0, 1.0, closed="right", as_float=True),
}


def _pretrained_schema() -> dict:
    return {key: (constraint_check(c), isinstance(c, Integer))
            for key, c in PRETRAINED_CONSTRAINTS.items()}


def trains_from_scratch(model) -> bool:
    """Whether a ``pretrained.model`` value (None when absent) means "train a model"."""
    return model is None or model == "none"


#: section name -> a function building {key: (value check, integer?)}
SCHEMAS = {"pretrained": _pretrained_schema, "train": _train_schema, "quant": _quant_schema,
           "leaf_codebook": _leaf_codebook_schema, "hls": _hls_schema, "cnn": _cnn_schema}
#: dimensions that only exist under a condition: name -> (other dimension, its values)
CONDITIONS = {"leaf_codebook.codewords": ("leaf_codebook.method", ("vq",)),
              "leaf_codebook.atoms": ("leaf_codebook.method", ("dl",)),
              "leaf_codebook.nonzeros": ("leaf_codebook.method", ("dl",)),
              **{f"leaf_codebook.{key}": ("leaf_codebook.method", methods)
                 for key, methods in CODEBOOK_TUNING_KEYS.items()},
              "cnn.c": ("cnn.method", ("dl",)),
              "cnn.alpha": ("cnn.method", ("dl",)),
              **{f"pretrained.{k}": ("pretrained.model", lambda v: not trains_from_scratch(v))
                 for k in ("cascades", "trees_per_cascade", "refit_leaves")},
              "pretrained.refit_nu": ("pretrained.refit_leaves", (True,))}
#: sections whose every dimension exists only under a condition (as CONDITIONS)
SECTION_CONDITIONS = {"train": ("pretrained.model", trains_from_scratch)}
