"""The inputs of the ERT kernel's cost model (:func:`hwcodesign.cost.ert_estimate`): the bit
widths (:class:`Widths`), the model's sizes (:class:`ModelDims`) and the kernel's design
choices (:class:`HLSDesign`), each validated with an error naming the field and its range."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields

from ..config import (
    KERNEL_CLOCK_MHZ,
    Boolean,
    Choice,
    Config,
    Integer,
    Nullable,
    Real,
    check_value,
)
from ..errors import ConfigError

LEAF_STORAGES = ("bram", "uram", "ddr", "auto")
IMAGE_STORAGES = ("ddr", "onchip")
TREE_SCHEDULES = ("sequential", "pipelined")
DDR_PORT_BITS = (32, 64, 128, 256, 512)

_POSITIVE = Integer(1, None)


@dataclass(frozen=True)
class Widths(Config):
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

    WHAT = "widths"
    CONSTRAINTS = {name: Integer(0 if name == "leaf_exponent_bits" else 1, 64)
                   for name in ("leaf_bits", "leaf_exponent_bits", "delta_bits", "threshold_bits",
                                "shape_bits", "coef_bits", "codeword_bits", "atom_bits",
                                "code_bits", "code_acc_bits")}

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
        object.__setattr__(self, "n_landmarks", check_value("model dims", "n_landmarks",
                                                            self.n_landmarks, _POSITIVE))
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
            out.append((check_value(where, "n_trees", t, _POSITIVE),
                         check_value(where, "depth", d, Integer(1, 24)),
                         check_value(where, "pool_size", p, _POSITIVE)))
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
            out.append(("vq", check_value(where, "codewords", b[1], _POSITIVE)))
        elif isinstance(b, (list, tuple)) and len(b) == 3 and b[0] == "dl":
            size = check_value(where, "atoms", b[1], _POSITIVE)
            out.append(("dl", size, check_value(where, "nonzeros", b[2], Integer(1, size))))
        else:
            raise ConfigError(f"{where} must be ['vq', K], ['dl', L, alpha] or null, got {b!r}")
    return tuple(out)


@dataclass(frozen=True)
class HLSDesign(Config):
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

    WHAT = "HLS design"
    CONSTRAINTS = {
        "trees_in_parallel": _POSITIVE,
        "leaf_storage": Choice(LEAF_STORAGES),
        "pixel_ports": Choice((1, 2)),
        "clock_mhz": Nullable(KERNEL_CLOCK_MHZ, description=f"{KERNEL_CLOCK_MHZ.description} "
                                                            "or null (the target's default)"),
        "tree_schedule": Choice(TREE_SCHEDULES),
        "image_storage": Choice(IMAGE_STORAGES),
        "share_datapath": Boolean(),
        "transform_macs_per_cycle": Integer(1, 256),
        "leaf_values_per_cycle": Nullable(_POSITIVE),
        "ddr_share": Real(0, 1, closed="right"),
        "ddr_port_bits": Choice(DDR_PORT_BITS),
        "ddr_overlap": Boolean(),
    }

    def values_per_cycle(self, n_landmarks: int) -> int:
        """Leaf values each lane adds per cycle (resolving None by the schedule)."""
        if self.leaf_values_per_cycle is not None:
            return self.leaf_values_per_cycle
        return 1 if self.tree_schedule == "sequential" else 2 * n_landmarks
