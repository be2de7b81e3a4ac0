"""The inputs of the ERT kernel's cost model (:func:`hwcodesign.cost.ert_estimate`): the bit
widths (:class:`Widths`), the model's sizes (:class:`ModelDims`) and the kernel's design
choices (:class:`HLSDesign`), each validated with an error naming the field and its range."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields

from ..errors import ConfigError

LEAF_STORAGES = ("bram", "uram", "ddr", "auto")
IMAGE_STORAGES = ("ddr", "onchip")
TREE_SCHEDULES = ("sequential", "pipelined")
DDR_PORT_BITS = (32, 64, 128, 256, 512)


def check_int(where: str, name: str, value, low: int, high: int | None = None) -> int:
    """``value`` if it is an integer in [low, high] (no upper bound for None), else ConfigError."""
    rng = f"[{low}, {high}]" if high is not None else f">= {low}"
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{where}: {name} must be an integer {rng}, got {value!r}")
    if value < low or (high is not None and value > high):
        raise ConfigError(f"{where}: {name} = {value} is outside its allowed range {rng}")
    return value


def from_mapping(cls, values, where: str):
    """The dataclass ``cls`` from a mapping of its fields (an instance as is, None the defaults);
    an unknown field is a ConfigError naming the known ones."""
    if isinstance(values, cls):
        return values
    if values is None:
        return cls()
    if not isinstance(values, Mapping):
        raise ConfigError(f"{where}: expected a mapping of field: value, got {values!r}")
    known = [f.name for f in fields(cls)]
    for key in values:
        if key not in known:
            raise ConfigError(f"{where}: unknown field {key!r}; known fields: "
                              + ", ".join(known))
    return cls(**values)


@dataclass(frozen=True)
class Widths:
    """Bit widths the cost model needs (a :class:`~hwcodesign.quantize.QuantSpec` has them
    all): leaves, feature-pool deltas, split thresholds, the shape accumulator and the
    similarity coefficients.  Pixels are uint8."""

    leaf_bits: int = 16
    leaf_exponent_bits: int = 0     # per-leaf shifts (QuantSpec per_leaf scales); 0 = none
    delta_bits: int = 16
    threshold_bits: int = 9
    shape_bits: int = 32
    coef_bits: int = 18
    #: leaf codebooks only (QuantSpec fields of the same names)
    codeword_bits: int = 16
    atom_bits: int = 16
    code_bits: int = 16
    code_acc_bits: int = 32

    def __post_init__(self) -> None:
        for f in fields(self):
            low = 0 if f.name == "leaf_exponent_bits" else 1
            check_int("widths", f.name, getattr(self, f.name), low, 64)

    @classmethod
    def from_mapping(cls, values) -> Widths:
        return from_mapping(cls, values, "widths")

    @classmethod
    def of(cls, obj) -> Widths:
        """``obj`` as Widths: Widths, None (the defaults), a mapping of these five fields, or
        any object with them as attributes (a ``QuantSpec``)."""
        if obj is None or isinstance(obj, (cls, Mapping)):
            return cls.from_mapping(obj)
        names = [f.name for f in fields(cls)]
        missing = [n for n in names if not hasattr(obj, n) and n not in _CODEBOOK_WIDTHS]
        if missing:
            raise ConfigError(f"widths: {type(obj).__name__} has no {missing[0]!r}; give "
                              f"Widths, a QuantSpec or a mapping of {', '.join(names)}")
        return cls(**{n: getattr(obj, n) for n in names if hasattr(obj, n)})

    def to_dict(self) -> dict:
        return asdict(self)


_CODEBOOK_WIDTHS = ("codeword_bits", "atom_bits", "code_bits", "code_acc_bits")


@dataclass(frozen=True)
class ModelDims:
    """The sizes of an ERT model: N landmarks and (n_trees, depth, pool_size) per cascade,
    and, for leaf codebooks, per cascade ``("vq", K)`` or ``("dl", L, alpha)`` in
    ``codebooks`` (empty: plain leaves everywhere; None in it: a plain cascade)."""

    n_landmarks: int
    cascades: tuple = ()
    codebooks: tuple = ()

    def __post_init__(self) -> None:
        check_int("model dims", "n_landmarks", self.n_landmarks, 1)
        if isinstance(self.cascades, (str, bytes)) or not hasattr(self.cascades, "__iter__"):
            raise ConfigError("model dims: cascades must be a list of (n_trees, depth, "
                              f"pool_size), got {self.cascades!r}")
        out = []
        for c, cas in enumerate(self.cascades):
            if isinstance(cas, Mapping):
                try:
                    cas = (cas["n_trees"], cas["depth"], cas["pool_size"])
                except KeyError as exc:
                    raise ConfigError(f"model dims: cascade {c} lacks {exc.args[0]!r}") from None
            try:
                t, d, p = cas
            except (TypeError, ValueError):
                raise ConfigError(f"model dims: cascade {c} must be (n_trees, depth, "
                                  f"pool_size), got {cas!r}") from None
            where = f"model dims: cascade {c}"
            out.append((check_int(where, "n_trees", t, 1), check_int(where, "depth", d, 1, 24),
                        check_int(where, "pool_size", p, 1)))
        if not out:
            raise ConfigError("model dims: a model needs at least one cascade")
        object.__setattr__(self, "cascades", tuple(out))
        object.__setattr__(self, "codebooks", _codebook_dims(self.codebooks, len(out)))

    @classmethod
    def of(cls, obj) -> ModelDims:
        """``obj`` as ModelDims: ModelDims, an ``ERTModel`` or ``FixedERT`` (anything with
        ``n_landmarks`` and cascades having ``n_trees``, ``depth``, ``feature_pool_size``),
        a mapping ``{n_landmarks, cascades}`` or a pair ``(n_landmarks, cascades)``."""
        if isinstance(obj, cls):
            return obj
        if isinstance(obj, Mapping):
            unknown = [k for k in obj if k not in ("n_landmarks", "cascades", "codebooks")]
            if unknown or "n_landmarks" not in obj:
                raise ConfigError("model dims: expected the keys n_landmarks, cascades and "
                                  "codebooks, got " + ", ".join(map(repr, obj)))
            return cls(obj["n_landmarks"], obj.get("cascades", ()), obj.get("codebooks") or ())
        if hasattr(obj, "n_landmarks") and hasattr(obj, "cascades"):
            try:
                cas = [(c.n_trees, c.depth, c.feature_pool_size) for c in obj.cascades]
            except AttributeError:
                return cls(obj.n_landmarks, list(obj.cascades))
            codes = [getattr(c, "codebook", None) for c in obj.cascades]
            books = [None if b is None else (b.method, b.size) if b.method == "vq"
                     else (b.method, b.size, b.nonzeros) for b in codes]
            return cls(obj.n_landmarks, cas, books if any(codes) else ())
        if isinstance(obj, (tuple, list)) and len(obj) == 2:
            return cls(obj[0], obj[1])
        raise ConfigError(f"model dims: cannot read the sizes of {type(obj).__name__}")

    @property
    def n_cascades(self) -> int:
        return len(self.cascades)

    def leaf_values(self) -> int:
        """Leaf values of the whole model: sum of T * 2^d * 2N."""
        return sum(t * (1 << d) * 2 * self.n_landmarks for t, d, _ in self.cascades)

    def to_dict(self) -> dict:
        out = {"n_landmarks": self.n_landmarks, "cascades": [list(c) for c in self.cascades]}
        if self.codebooks:
            out["codebooks"] = [None if b is None else list(b) for b in self.codebooks]
        return out

    def codebook(self, cascade: int):
        """``("vq", K)``, ``("dl", L, alpha)`` or None (plain leaves) for a cascade."""
        return self.codebooks[cascade] if self.codebooks else None


def _codebook_dims(codebooks, n_cascades: int) -> tuple:
    """Validated ``codebooks`` of ModelDims: () or one entry per cascade."""
    if codebooks is None or (hasattr(codebooks, "__len__") and len(codebooks) == 0):
        return ()
    if isinstance(codebooks, (str, bytes)) or not hasattr(codebooks, "__iter__"):
        raise ConfigError(f"model dims: codebooks must be a list, got {codebooks!r}")
    books = list(codebooks)
    if len(books) != n_cascades:
        raise ConfigError(f"model dims: codebooks has {len(books)} entries for {n_cascades} "
                          "cascades")
    out = []
    for c, b in enumerate(books):
        where = f"model dims: cascade {c}'s codebook"
        if b is None:
            out.append(None)
        elif isinstance(b, (list, tuple)) and len(b) == 2 and b[0] == "vq":
            out.append(("vq", check_int(where, "codewords", b[1], 1)))
        elif isinstance(b, (list, tuple)) and len(b) == 3 and b[0] == "dl":
            size = check_int(where, "atoms", b[1], 1)
            out.append(("dl", size, check_int(where, "nonzeros", b[2], 1, size)))
        else:
            raise ConfigError(f"{where} must be ['vq', K], ['dl', L, alpha] or null, got {b!r}")
    return tuple(out)


@dataclass(frozen=True)
class HLSDesign:
    """The kernel's design choices (see ESTIMATOR.md for what each one changes).

    - ``trees_in_parallel``: tree lanes L, 1..T; the tree arrays are partitioned by L and
      every lane has its own copy of the feature pixels.
    - ``leaf_storage``: ``bram``, ``uram``, ``ddr`` or ``auto`` (on chip if it fits the target,
      UltraRAM first for big leaf tables on parts that have it, else DDR).
    - ``pixel_ports``: image reads issued per cycle in the feature stage, 1 or 2.
    - ``clock_mhz``: kernel clock; None takes the target's default.
    - ``tree_schedule``: ``sequential`` (the kernel template: walk all trees L at a time, one
      dependent level after another, then add the chosen leaves L trees at a time) or
      ``pipelined`` (tree walks pipelined at one level per cycle per lane, the leaf addition
      overlapping the next walk).
    - ``image_storage``: ``ddr`` (the template: single-pixel AXI reads of the image) or
      ``onchip`` (a buffer holding the face's pixels; filling it is not modelled).
    - ``share_datapath``: one transform/feature/tree datapath used by every cascade; False
      (the template) instantiates one per cascade.
    - ``transform_macs_per_cycle``: parallel MACs of the similarity fit (4 = one landmark per
      cycle, the template).
    - ``leaf_values_per_cycle``: leaf values each lane adds per cycle, 1..2N; None = 1 for the
      sequential schedule (the template's LEAF_ADD loop), 2N for the pipelined one.
    - ``ddr_share``: fraction of the target's peak DDR bandwidth the kernel gets (DRAM
      efficiency on short bursts and sharing with the CPU/other masters).
    - ``ddr_port_bits``: width of the AXI master that reads DDR leaves.
    - ``ddr_overlap``: pipelined schedule only: DDR leaf reads overlap the tree walks.
    """

    trees_in_parallel: int = 1
    leaf_storage: str = "auto"
    pixel_ports: int = 1
    clock_mhz: float | None = None
    tree_schedule: str = "sequential"
    image_storage: str = "ddr"
    share_datapath: bool = False
    transform_macs_per_cycle: int = 4
    leaf_values_per_cycle: int | None = None
    ddr_share: float = 0.5
    ddr_port_bits: int = 128
    ddr_overlap: bool = True

    def __post_init__(self) -> None:
        w = "HLS design"
        check_int(w, "trees_in_parallel", self.trees_in_parallel, 1)
        for name, choices in (("leaf_storage", LEAF_STORAGES), ("image_storage", IMAGE_STORAGES),
                              ("tree_schedule", TREE_SCHEDULES)):
            if getattr(self, name) not in choices:
                raise ConfigError(f"{w}: {name} must be one of {', '.join(choices)}, got "
                                  f"{getattr(self, name)!r}")
        if isinstance(self.pixel_ports, bool) or self.pixel_ports not in (1, 2):
            raise ConfigError(f"{w}: pixel_ports must be 1 or 2, got {self.pixel_ports!r}")
        if self.clock_mhz is not None:
            c = self.clock_mhz
            if isinstance(c, bool) or not isinstance(c, (int, float)) or not math.isfinite(c) \
                    or not 0 < c <= 1000:
                raise ConfigError(f"{w}: clock_mhz must be a number in (0, 1000] or None (the "
                                  f"target's default), got {c!r}")
        check_int(w, "transform_macs_per_cycle", self.transform_macs_per_cycle, 1, 256)
        if self.leaf_values_per_cycle is not None:
            check_int(w, "leaf_values_per_cycle", self.leaf_values_per_cycle, 1)
        s = self.ddr_share
        if isinstance(s, bool) or not isinstance(s, (int, float)) or not 0 < s <= 1:
            raise ConfigError(f"{w}: ddr_share must be a number in (0, 1], got {s!r}")
        if isinstance(self.ddr_port_bits, bool) or self.ddr_port_bits not in DDR_PORT_BITS:
            raise ConfigError(f"{w}: ddr_port_bits must be one of "
                              f"{', '.join(map(str, DDR_PORT_BITS))}, got {self.ddr_port_bits!r}")
        for name in ("ddr_overlap", "share_datapath"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"{w}: {name} must be true or false, got "
                                  f"{getattr(self, name)!r}")

    @classmethod
    def from_mapping(cls, values) -> HLSDesign:
        return from_mapping(cls, values, "HLS design")

    def values_per_cycle(self, n_landmarks: int) -> int:
        """Leaf values each lane adds per cycle (resolving None by the schedule)."""
        if self.leaf_values_per_cycle is not None:
            return self.leaf_values_per_cycle
        return 1 if self.tree_schedule == "sequential" else 2 * n_landmarks

    def to_dict(self) -> dict:
        return asdict(self)
