"""The search space of ``hwcodesign explore``: a schema-validated YAML file.

A space names what varies and what is measured::

    name: ert-default            # the study's default name
    kind: ert                    # ert (shape predictor) or cnn (weight sharing of a zoo CNN)
    target: zcu104               # targets/*.yaml name or path (an FPGA)
    data: {train: default, validation: default}   # imglab XMLs; default = dlib's example faces
    trials: 60                   # completed trials the study aims at
    sampler: nsga2               # grid | random | nsga2 | tpe
    seed: 0
    objectives: [nme_fixed, latency_ms, bram18]   # see METRICS for names and directions
    budgets: ["latency_ms <= 1.0", "bram18 <= target"]
    color_by: train.tree_depth   # the parameter that colours the Pareto plots
    pretrained:   {model: [none, dlib-68], cascades: [4, 6], trees_per_cascade: [10, 25],
                   refit_leaves: [false, true], refit_nu: 0.2}   # cuts of a trained model
    train:        {cascade_depth: [4, 6, 8], tree_depth: {low: 2, high: 5}, nu: 0.1, ...}
    quant:        {leaf_bits: [8, 12, 16], coordinate_bits: 32, threshold_bits: 9}
    leaf_codebook: {method: [none, vq, dl], codewords: [64, 256], atoms: [32], nonzeros: [2]}
    hls:          {trees_in_parallel: [1, 2, 4], leaf_storage: [bram, ddr]}

Every parameter is a scalar (fixed), a list (the choices) or a range ``{low, high}`` with an
optional ``step`` or ``log: true``.  Each key is checked against its section's schema and each
value (every choice, both ends of a range) against the allowed range of the option it sets: an
unknown key or a bad value is a ConfigError naming the key and what is allowed.

``pretrained``: a trial with ``model`` other than ``none`` does not train: it takes the first
``cascades`` cascades of that model (a ``.dat`` path, ``dlib-68`` or ``dlib-5``), each with its
first ``trees_per_cascade`` trees, optionally with every leaf re-fitted on the training data
(``refit_leaves``, shrinkage ``refit_nu``); the ``train`` parameters apply only to
``model: none`` trials.

``leaf_codebook``: ``method`` (none | vq | dl), ``codewords`` (VQ), ``atoms`` and ``nonzeros``
(DL), and the :class:`~hwcodesign.quantize.leaf_codebooks.LeafCodebookSpec` fields
``eye_weight``, ``finetune_target`` (residual | teacher | trajectory), ``finetune_ridge``,
``finetune_jitter`` and ``finetune_codes`` (DL only); every codebook is fine-tuned on the
trial's training faces.

``kind: cnn`` spaces have a ``cnn`` section instead of ``train``/``quant``/``leaf_codebook``/
``hls``: ``model`` (digits), ``method`` (vq | dl), ``subspace_dim`` (N'), ``ratio`` (rho: one
dimension, or a mapping of layer names / fnmatch patterns to dimensions, later keys winning),
``c`` and ``alpha`` (DL only), ``finetune_epochs``, ``train_epochs``, ``lr``, ``seed``.
The keys and ranges of each section are in :mod:`.schema`.
"""

from __future__ import annotations

import copy
import math
import os
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..config import (
    Boolean,
    Choice,
    Fields,
    Integer,
    Real,
    String,
    check_known,
    check_value,
    expect_mapping,
    unknown_field,
)
from ..errors import ConfigError
from .schema import CNN_MODELS, CONDITIONS, SCHEMAS, SECTION_CONDITIONS, coordinate_spec

#: metric name -> (direction, what it is); "minimize" unless noted
METRICS = {
    "ert": {
        "nme_float": ("minimize", "NME (outer-eye) of the float model on the validation set"),
        "nme_fixed": ("minimize", "NME (outer-eye) of the bit-exact fixed-point emulator"),
        "latency_ms": ("minimize", "estimated kernel latency per face at the target clock"),
        "faces_per_second": ("maximize", "estimated throughput, one face per call"),
        "bram18": ("minimize", "BRAM18 blocks"),
        "uram": ("minimize", "UltraRAM blocks"),
        "dsps": ("minimize", "DSP48E2 slices"),
        "luts": ("minimize", "LUTs (rough)"),
        "ffs": ("minimize", "flip-flops (rough)"),
        "model_bytes": ("minimize", "bytes of the model's constants (leaves, splits, pool, "
                                    "mean shape, codebooks)"),
        "macs": ("minimize", "multiplies per face (transform, features, output)"),
        "ops": ("minimize", "operations per face: MACs + comparisons + leaf additions"),
        # driver-state figures on the cached synthetic split (hwcodesign.dsm.split), computed
        # only when an objective or a budget names one
        "blink_f1": ("maximize", "blink F1 (any-overlap rule) of the fixed-point model on the "
                                 "synthetic DSM split"),
        "ear_rmse": ("minimize", "EAR RMSE against the synthetic ground truth"),
        "perclos_abs_err": ("minimize", "PERCLOS absolute error on the synthetic split"),
        "closed_agreement": ("maximize", "fraction of frames whose eyes-closed flag equals "
                                         "float dlib-68's"),
    },
    "cnn": {
        "error": ("minimize", "top-1 test error after stage-wise fine-tuning"),
        "accuracy": ("maximize", "top-1 test accuracy after stage-wise fine-tuning"),
        "macs": ("minimize", "multiply-accumulates per inference"),
        "acceleration": ("maximize", "original MACs / MACs"),
        "model_bytes": ("minimize", "float32 bytes of the weights and codebooks"),
    },
}
#: metrics a budget may compare with ``target`` (the target's capacity)
CAPACITY_METRICS = ("bram18", "uram", "dsps", "luts", "ffs")
SAMPLERS = ("grid", "random", "nsga2", "tpe")
KINDS = ("ert", "cnn")
DEFAULT_SPACE = "ert_default.yaml"

_TOP_KEYS = ("name", "kind", "target", "data", "trials", "sampler", "seed", "objectives",
             "budgets", "color_by", "pretrained", "train", "quant", "leaf_codebook", "hls",
             "cnn", "description")
_SECTIONS = {"ert": ("pretrained", "train", "quant", "leaf_codebook", "hls"), "cnn": ("cnn",)}
_STEP = Real(0, None, closed="neither")
#: most values of one grid dimension, and most points of a whole grid (Optuna lists them all)
MAX_GRID_VALUES, MAX_GRID_POINTS = 10_000, 100_000
_DESCRIPTION = String(r"(?s).{0,20000}", description="text of at most 20,000 characters")
_BUDGET = re.compile(r"^\s*([a-z_0-9]+)\s*(<=|>=|<|>)\s*(\S+)\s*$")


# ----------------------------------------------------------------------------- dimensions
@dataclass(frozen=True)
class Dimension:
    """One parameter: ``choices`` (a list; one value = fixed) or a range ``low..high``."""

    name: str
    choices: tuple | None = None
    low: float | None = None
    high: float | None = None
    step: float | None = None
    log: bool = False
    integer: bool = False

    @property
    def fixed(self) -> bool:
        return self.choices is not None and len(self.choices) == 1

    def grid_values(self) -> list:
        """Every value, for the grid sampler (a range needs an integer type or a step)."""
        if self.choices is not None:
            return list(self.choices)
        if self.step is None and not self.integer:
            raise ConfigError(f"search space: {self.name} is a continuous range; the grid "
                              "sampler needs choices or a step")
        step = self.step or 1
        count = int(math.floor((self.high - self.low) / step + 1e-9)) + 1
        if count > MAX_GRID_VALUES:
            raise ConfigError(f"search space: {self.name} has {count:,} grid values, more than "
                              f"the {MAX_GRID_VALUES:,} a grid may take per parameter")
        values = [self.low + i * step for i in range(count)]
        return [int(round(v)) for v in values] if self.integer else values

    def suggest(self, trial):
        """The value an Optuna trial picks for this dimension."""
        if self.choices is not None:
            if len(self.choices) == 1:
                return self.choices[0]
            return trial.suggest_categorical(self.name, list(self.choices))
        if self.integer:
            return trial.suggest_int(self.name, int(self.low), int(self.high),
                                     step=int(self.step or 1), log=self.log)
        return trial.suggest_float(self.name, self.low, self.high, step=self.step, log=self.log)

    def to_yaml(self):
        if self.choices is not None:
            return self.choices[0] if self.fixed else list(self.choices)
        out = {"low": self.low, "high": self.high}
        if self.step is not None:
            out["step"] = self.step
        if self.log:
            out["log"] = True
        return out


def _dimension(name: str, value, check: Callable[[str, Any], Any], integer: bool) -> Dimension:
    """A Dimension from its YAML value; ``check(name, v)`` validates (and may convert) one
    value."""
    if isinstance(value, dict):
        unknown = [k for k in value if k not in ("low", "high", "step", "log")]
        if unknown or "low" not in value or "high" not in value:
            raise ConfigError(f"search space: {name} as a range needs low and high (and "
                              f"optionally step or log), got keys {', '.join(map(str, value))}")
        low, high = check(name, value["low"]), check(name, value["high"])
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (low, high)):
            raise ConfigError(f"search space: {name} range ends must be numbers")
        if low > high:
            raise ConfigError(f"search space: {name} range has low {low} > high {high}")
        step = value.get("step")
        if step is not None:
            step = check_value("search space", f"{name}.step", step, _STEP)
        log = check_value("search space", f"{name}.log", value.get("log", False), Boolean())
        if log and (step is not None or low <= 0):
            raise ConfigError(f"search space: {name}.log needs low > 0 and no step")
        if integer and (step is not None and not float(step).is_integer()):
            raise ConfigError(f"search space: {name}.step must be an integer, got {step!r}")
        return Dimension(name, None, low, high, step, log, integer)
    values = value if isinstance(value, list) else [value]
    if not values:
        raise ConfigError(f"search space: {name} has an empty list of choices")
    checked = []
    for v in values:
        c = check(name, v)
        if c not in checked:
            checked.append(c)
    return Dimension(name, tuple(checked), integer=integer)


# ----------------------------------------------------------------------------- budgets
@dataclass(frozen=True)
class Budget:
    """``metric op bound``; ``bound`` None means the target's capacity of that resource."""

    metric: str
    op: str
    bound: float | None
    text: str

    def limit(self, capacity: dict) -> float:
        return float(capacity[self.metric]) if self.bound is None else self.bound

    def violation(self, value: float, capacity: dict) -> float:
        """<= 0 when met: how far ``value`` is past the bound (Optuna's constraint sign)."""
        bound = self.limit(capacity)
        return value - bound if self.op in ("<=", "<") else bound - value

    def met(self, value: float, capacity: dict) -> bool:
        bound = self.limit(capacity)
        return {"<=": value <= bound, "<": value < bound, ">=": value >= bound,
                ">": value > bound}[self.op]


def parse_budget(text, kind: str, where: str = "search space") -> Budget:
    """``"latency_ms <= 1.0"`` or ``"bram18 <= target"`` as a Budget; ConfigError otherwise."""
    m = _BUDGET.match(text) if isinstance(text, str) else None
    if not m:
        raise ConfigError(f"{where}: budget {text!r} must read 'METRIC <= NUMBER' (or >=, <, >; "
                          "'target' for a resource's capacity)")
    metric, op, bound = m.groups()
    if metric not in METRICS[kind]:
        raise ConfigError(f"{where}: budget {text!r} names an unknown metric {metric!r}; "
                          f"known: {', '.join(METRICS[kind])}")
    if bound == "target":
        if metric not in CAPACITY_METRICS or kind != "ert":
            raise ConfigError(f"{where}: budget {text!r}: 'target' is the capacity of "
                              f"{', '.join(CAPACITY_METRICS)} only")
        return Budget(metric, op, None, text)
    try:
        value = float(bound)
    except ValueError:
        raise ConfigError(f"{where}: budget {text!r}: {bound!r} is not a number or "
                          "'target'") from None
    if not math.isfinite(value):
        raise ConfigError(f"{where}: budget {text!r} needs a finite bound")
    return Budget(metric, op, value, text)


# ----------------------------------------------------------------------------- the space
@dataclass
class SearchSpace:
    """A validated search space (see the module notes)."""

    name: str
    kind: str
    target: str
    data: dict
    trials: int
    sampler: str
    seed: int
    objectives: list[str]
    budgets: list[Budget]
    dimensions: dict[str, Dimension]
    color_by: str | None = None
    description: str = ""
    source: str = "search space"
    raw: dict = field(default_factory=dict, repr=False)

    # -- sampling ------------------------------------------------------------------
    def active(self, name: str, chosen: dict) -> bool:
        """Whether dimension ``name`` applies given the values chosen so far (a condition is
        a tuple of values or a test of the other dimension's value, None when unchosen)."""
        cond = CONDITIONS.get(name) or SECTION_CONDITIONS.get(name.split(".", 1)[0])
        if cond is None:
            return True
        value = chosen.get(cond[0])
        return cond[1](value) if callable(cond[1]) else value in cond[1]

    def sample(self, trial) -> dict:
        """Concrete values ``{"section.key": value}`` for an Optuna trial."""
        chosen = {}
        for name, dim in self.dimensions.items():
            if self.active(name, chosen):
                chosen[name] = dim.suggest(trial)
        return chosen

    def complete(self, params: dict) -> dict:
        """Stored trial params plus the fixed values: the full concrete configuration."""
        chosen = {}
        for name, dim in self.dimensions.items():
            if not self.active(name, chosen):
                continue
            if name in params:
                chosen[name] = params[name]
            elif dim.fixed:
                chosen[name] = dim.choices[0]
            else:
                raise ConfigError(f"{self.source}: trial parameters lack {name!r}")
        return chosen

    def varied(self) -> list[str]:
        """Names of the dimensions that take more than one value."""
        return [n for n, d in self.dimensions.items() if not d.fixed]

    def grid(self) -> dict:
        """The grid sampler's search space: every varied dimension's values."""
        return {n: self.dimensions[n].grid_values() for n in self.varied()}

    def directions(self) -> list[str]:
        return [METRICS[self.kind][o][0] for o in self.objectives]

    def to_dict(self) -> dict:
        """The space as plain YAML-safe data (round-trips through :func:`space_from_mapping`)."""
        return copy.deepcopy(self.raw)


def section(config: dict, name: str) -> dict:
    """The values of one section of a concrete configuration, keyed without the prefix."""
    prefix = name + "."
    return {k[len(prefix):]: v for k, v in config.items() if k.startswith(prefix)}


def _need(cond: bool, msg: str) -> None:
    if not cond:
        raise ConfigError(msg)


#: the scalar top-level keys and their values
_SCALARS = {
    "name": String(r"[A-Za-z0-9_.\-]{1,64}",
                   description="1-64 letters, digits, '.', '_' or '-'"),
    "target": String(r"(?s).+", description="a target name or path"),
    "trials": Integer(1, 100_000),
    "sampler": Choice(SAMPLERS),
    "seed": Integer(0, 2**31, closed="left"),
}
_KIND = Choice(KINDS)
_DATA = Fields({k: String(r"(?s).+", description="an imglab XML path or 'default'")
                for k in ("train", "validation")})
_DEFAULT_OBJECTIVES = {"ert": ["nme_fixed", "latency_ms", "bram18"], "cnn": ["error", "macs"]}


def space_from_mapping(data, source: str = "search space") -> SearchSpace:
    """Validate a parsed YAML mapping as a :class:`SearchSpace`; ConfigError naming
    ``source`` and the key for anything the schema does not allow."""
    where = source
    expect_mapping(where, data)
    check_known(where, data, _TOP_KEYS)
    kind = check_value(where, "kind", data.get("kind", "ert"), _KIND)
    scalars = _scalars(data, kind, where)
    objectives = _objectives(data, kind, where)
    budgets = [parse_budget(b, kind, where) for b in _budget_texts(data, where)]
    data_cfg = _data_config(data, kind, where)
    dims = _dimensions(data, kind, where)
    _check_kind_dimensions(dims, kind, where)
    color_by = data.get("color_by")
    if color_by is not None:
        _need(color_by in dims, f"{where}: color_by {color_by!r} is not a parameter of the "
              "space; parameters: " + ", ".join(dims))
    if scalars["sampler"] == "grid":
        points = math.prod(len(dims[n].grid_values()) for n in dims)  # continuous: refused
        _need(points <= MAX_GRID_POINTS, f"{where}: the grid has {points:,} points, more than "
              f"the {MAX_GRID_POINTS:,} a grid sampler may list; use another sampler")
    description = _free_text(data.get("description"), where)
    raw = {k: copy.deepcopy(v) for k, v in data.items()}
    raw.update({"name": scalars["name"], "kind": kind, **scalars,
                "objectives": list(objectives), "budgets": [b.text for b in budgets]})
    if "description" in data:
        raw["description"] = description
    if kind == "ert":
        raw["data"] = data_cfg
    return SearchSpace(kind=kind, **scalars, data=data_cfg, objectives=list(objectives),
                       budgets=budgets, dimensions=dims, color_by=color_by,
                       description=description, source=source, raw=raw)


def _free_text(value, where: str) -> str:
    """``description`` as text: a number, date or boolean YAML typed is taken as its text, a
    list or mapping is refused (aliases in one made gigabytes)."""
    import datetime

    if value is None:
        return ""
    if isinstance(value, bool | int | float | datetime.date):
        value = str(value)
    return check_value(where, "description", value, _DESCRIPTION)


def _scalars(data, kind: str, where: str) -> dict:
    """name, target, trials, sampler and seed, checked, with their defaults."""
    defaults = {"name": f"{kind}-study", "target": "zcu104", "trials": 20, "sampler": "nsga2",
                "seed": 0}
    return {key: check_value(where, key, data.get(key, defaults[key]), c)
            for key, c in _SCALARS.items()}


def _objectives(data, kind: str, where: str) -> list:
    """The objectives: distinct metric names of ``kind`` (its default list if absent)."""
    objectives = data.get("objectives", _DEFAULT_OBJECTIVES[kind])
    _need(isinstance(objectives, list) and objectives and all(isinstance(o, str)
                                                              for o in objectives),
          f"{where}: objectives must be a non-empty list of metric names")
    for o in objectives:
        _need(o in METRICS[kind], f"{where}: objective {o!r} is not a {kind} metric; known: "
              + ", ".join(METRICS[kind]))
    _need(len(set(objectives)) == len(objectives), f"{where}: objectives repeat a metric")
    return objectives


def _budget_texts(data, where: str) -> list:
    budgets = data.get("budgets", []) or []
    _need(isinstance(budgets, list), f"{where}: budgets must be a list of "
          "'METRIC <= BOUND' strings")
    return budgets


def _data_config(data, kind: str, where: str) -> dict:
    """The train and validation datasets of an ert space ('default' unless given)."""
    data_cfg = data.get("data", {}) or {}
    if kind != "ert":
        _need(not data_cfg, f"{where}: data applies to kind ert only (the cnn model brings "
              "its data)")
        return data_cfg
    check_value(where, "data", data_cfg, _DATA)
    return {"train": data_cfg.get("train", "default"),
            "validation": data_cfg.get("validation", "default")}


def _dimensions(data, kind: str, where: str) -> dict[str, Dimension]:
    """The dimensions of every section present, in section order."""
    dims: dict[str, Dimension] = {}
    allowed_sections = _SECTIONS[kind]
    for sec in ("pretrained", "train", "quant", "leaf_codebook", "hls", "cnn"):
        if sec not in data:
            continue
        _need(sec in allowed_sections, f"{where}: section {sec!r} does not apply to kind "
              f"{kind} (sections: {', '.join(allowed_sections)})")
        values = expect_mapping(f"{where}: {sec}", data[sec] or {})
        dims.update(_section_dimensions(sec, values, where))
    return dims


def _section_dimensions(sec: str, values, where: str) -> dict[str, Dimension]:
    """The dimensions of one section, each key checked against the section's schema
    (``cnn.ratio`` may be a mapping of layer names / patterns to dimensions)."""
    schema = SCHEMAS[sec]()
    dims = {}
    for key, value in values.items():
        full = f"{sec}.{key}"
        if key not in schema:
            raise unknown_field(where, full, schema)
        check, integer = schema[key]
        if sec == "cnn" and key == "ratio" and isinstance(value, dict) and \
                not {"low", "high"} <= set(value):
            for layer, v in value.items():
                _need(isinstance(layer, str) and bool(layer),
                      f"{where}: cnn.ratio keys must be layer names or patterns")
                name = f"cnn.ratio.{layer}"
                dims[name] = _located(where, _dimension, name, v, check, integer)
            continue
        dims[full] = _located(where, _dimension, full, value, check, integer)
    return dims


def _check_kind_dimensions(dims: dict, kind: str, where: str) -> None:
    """ert: no leaf codebook unless chosen, and every quant combination a valid spec; cnn:
    the model, method and ratio given, c and alpha only with method dl."""
    if kind == "ert":
        dims.setdefault("leaf_codebook.method", Dimension("leaf_codebook.method", ("none",)))
        _check_quant_combinations(dims, where)
        return
    _need("cnn.model" in dims, f"{where}: cnn.model is required (one of "
          f"{', '.join(CNN_MODELS)})")
    _need("cnn.method" in dims, f"{where}: cnn.method is required (vq and/or dl)")
    methods = dims["cnn.method"].choices
    for key in ("c", "alpha"):
        _need(f"cnn.{key}" not in dims or "dl" in methods,
              f"{where}: cnn.{key} applies to method dl only")
    _need(any(k == "cnn.ratio" or k.startswith("cnn.ratio.") for k in dims),
          f"{where}: cnn.ratio is required")


def _located(where: str, fn, *args):
    """``fn(*args)`` with a ConfigError's message said of the file ``where``."""
    try:
        return fn(*args)
    except ConfigError as exc:
        msg = str(exc)
        prefix = "search space: "
        raise ConfigError(f"{where}: {msg[len(prefix):] if msg.startswith(prefix) else msg}") \
            from None


def _check_quant_combinations(dims: dict, where: str) -> None:
    """Every combination of the quant choices must make a valid QuantSpec (checked here, not
    at trial time, so a bad space fails before any training)."""
    import itertools

    from ..quantize import QuantSpec

    names = [n for n in dims if n.startswith("quant.")]
    lists = []
    for n in names:
        d = dims[n]
        lists.append(d.choices if d.choices is not None else (d.low, d.high))
    for combo in itertools.product(*lists):
        try:
            QuantSpec.from_mapping(quant_fields(dict(zip(names, combo))))
        except ConfigError as exc:
            raise ConfigError(f"{where}: the quant choices " + ", ".join(
                f"{n}={v}" for n, v in zip(names, combo)) + f" make no valid spec: {exc}") \
                from None


def quant_fields(config: dict) -> dict:
    """QuantSpec fields from a configuration's ``quant.*`` values (``coordinate_bits``
    expanded)."""
    q = section(config, "quant")
    bits = q.pop("coordinate_bits", None)
    if bits is not None:
        q = {**coordinate_spec(int(bits)), **q}
    return {k: (int(v) if isinstance(v, float) and v.is_integer() else v) for k, v in q.items()}


def load_space(path: str | os.PathLike | None = None) -> SearchSpace:
    """Read and validate a search-space YAML file; None loads the bundled default."""
    from .._io import read_yaml

    p = default_space_path() if path is None else Path(path)
    return space_from_mapping(read_yaml(p, "search space"), str(p))


def default_space_path() -> Path:
    """The bundled default space, ``models/explore/ert_default.yaml``."""
    from ..resources import bundled

    return bundled("models") / "explore" / DEFAULT_SPACE
