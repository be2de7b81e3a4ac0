"""The per-section schema of a search space: which keys each section has and what values each
key allows.  A value is checked by building the real option object (``TrainOptions``,
``QuantSpec``, ``HLSDesign``) with it, so the allowed ranges are the toolchain's own and the
message names the key and its range.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from ..errors import ConfigError

LEAF_CODEBOOK_METHODS = ("none", "vq", "dl")
CNN_MODELS = ("digits",)


def _option_check(make: Callable[[str, Any], Any]):
    """A value check that builds the real option object and reports its error under the
    search-space key."""
    def check(name: str, value):
        if value is None or isinstance(value, (list, dict)):
            raise ConfigError(f"search space: {name} must be a scalar value here, got "
                              f"{value!r}")
        try:
            make(name.rsplit(".", 1)[-1], value)
        except ConfigError as exc:
            raise ConfigError(f"search space: {name}: {exc}") from None
        return value
    return check


def _train_schema() -> dict:
    from ..ert.trainer import TrainOptions

    names = [n for n in TrainOptions.option_names() if n not in ("progress",)]
    defaults = TrainOptions()
    check = _option_check(lambda key, v: TrainOptions.from_mapping({key: v}))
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


def coordinate_spec(bits) -> dict:
    """QuantSpec fields for ``coordinate_bits``: ``shape_bits = bits`` with ``shape_frac =
    bits - 4`` (the default 32 / 28 split: 2 integer bits of headroom, sign, guard)."""
    from ..quantize import QuantSpec

    if isinstance(bits, bool) or not isinstance(bits, int) or not 16 <= bits <= 32:
        raise ConfigError(f"coordinate_bits must be an integer in [16, 32], got {bits!r}")
    fields = {"shape_bits": bits, "shape_frac": bits - 4}
    QuantSpec(**fields)
    return fields


def _quant_schema() -> dict:
    from dataclasses import fields

    from ..quantize import QuantSpec

    check = _option_check(_quant_make)
    out = {"coordinate_bits": (check, True)}
    for f in fields(QuantSpec):
        out[f.name] = (check, f.type in ("int", int))
    return out


def _choice_check(allowed: tuple):
    def check(name: str, value):
        if value not in allowed:
            raise ConfigError(f"search space: {name} must be one of {', '.join(allowed)}, got "
                              f"{value!r}")
        return value
    return check


def _int_check(lo: int, hi: int):
    def check(name: str, value):
        if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
            raise ConfigError(f"search space: {name} = {value!r} is outside its allowed range "
                              f"[{lo}, {hi}] (integers)")
        return value
    return check


def _float_check(lo: float, hi: float, lo_open: bool = False):
    def check(name: str, value):
        ok = isinstance(value, (int, float)) and not isinstance(value, bool) and \
            math.isfinite(value) and (value > lo if lo_open else value >= lo) and value <= hi
        if not ok:
            raise ConfigError(f"search space: {name} = {value!r} is outside its allowed range "
                              f"{'(' if lo_open else '['}{lo}, {hi}]")
        return float(value)
    return check


def _leaf_codebook_schema() -> dict:
    return {"method": (_choice_check(LEAF_CODEBOOK_METHODS), False),
            "codewords": (_int_check(2, 65536), True),
            "atoms": (_int_check(1, 4096), True),
            "nonzeros": (_int_check(1, 32), True)}


def _hls_schema() -> dict:
    from dataclasses import fields

    from ..cost import HLSDesign

    check = _option_check(lambda key, v: HLSDesign.from_mapping({key: v}))
    out = {}
    for f in fields(HLSDesign):
        out[f.name] = (check, f.type in ("int", int))
    return out


def _cnn_schema() -> dict:
    return {"model": (_choice_check(CNN_MODELS), False),
            "method": (_choice_check(("vq", "dl")), False),
            "subspace_dim": (_int_check(1, 4096), True),
            "ratio": (_float_check(1.0, 1e6), False),
            "c": (_float_check(0.0, 1e3, lo_open=True), False),
            "alpha": (_int_check(1, 64), True),
            "finetune_epochs": (_int_check(0, 1000), True),
            "train_epochs": (_int_check(0, 1000), True),
            "lr": (_float_check(0.0, 10.0, lo_open=True), False),
            "seed": (_int_check(0, 2**31 - 1), True)}


#: section name -> a function building {key: (value check, integer?)}
SCHEMAS = {"train": _train_schema, "quant": _quant_schema,
           "leaf_codebook": _leaf_codebook_schema, "hls": _hls_schema, "cnn": _cnn_schema}
#: dimensions that only exist under a condition: name -> (other dimension, its values)
CONDITIONS = {"leaf_codebook.codewords": ("leaf_codebook.method", ("vq",)),
              "leaf_codebook.atoms": ("leaf_codebook.method", ("dl",)),
              "leaf_codebook.nonzeros": ("leaf_codebook.method", ("dl",)),
              "cnn.c": ("cnn.method", ("dl",)),
              "cnn.alpha": ("cnn.method", ("dl",))}
