"""The inputs of the ERT kernel's cost model (:func:`hwcodesign.cost.ert_estimate`): the bit
widths (:class:`Widths`), the model's sizes (:class:`ModelDims`) and the kernel's design
choices (:class:`HLSDesign`), each validated with an error naming the field and its range."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields

from ..config import (
    KERNEL_CLOCK_MHZ,
    Boolean,
    Choice,
    Config,
    Integer,
    Nullable,
    check_value,
)
from ..errors import ConfigError

LEAF_STORAGES = ("bram", "uram", "ddr", "auto")
DDR_PORT_BITS = (32, 64, 128, 256, 512)

_POSITIVE = Integer(1, None)


@dataclass(frozen=True)
class Widths(Config):
    """Bit widths and fractions the cost model needs (a :class:`~hwcodesign.quantize.QuantSpec`
    has them all): leaves, feature-pool deltas, split thresholds, the shape accumulator and the
    similarity coefficients, and the fractional bits that set the kernel's intermediate widths
    (defaults: QuantSpec's).  Pixels are uint8."""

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
    #: fractional bits (QuantSpec fields of the same names)
    shape_frac: int = 28
    mean_frac: int = 24
    coef_frac: int = 16
    delta_frac: int = 22
    recip_frac: int = 24
    out_frac: int = 8

    WHAT = "widths"
    CONSTRAINTS = {**{name: Integer(0 if name == "leaf_exponent_bits" else 1, 64)
                      for name in ("leaf_bits", "leaf_exponent_bits", "delta_bits",
                                   "threshold_bits", "shape_bits", "coef_bits", "codeword_bits",
                                   "atom_bits", "code_bits", "code_acc_bits")},
                   **{name: Integer(0, 63) for name in ("shape_frac", "mean_frac", "coef_frac",
                                                        "delta_frac", "recip_frac", "out_frac")}}

    @classmethod
    def of(cls, obj) -> Widths:
        """``obj`` as Widths: Widths, None (the defaults), a mapping of these five fields, or
        any object with them as attributes (a ``QuantSpec``)."""
        if obj is None or isinstance(obj, (cls, Mapping)):
            return cls.from_mapping(obj)
        names = [f.name for f in fields(cls)]
        missing = [n for n in names if not hasattr(obj, n) and n not in _OPTIONAL_WIDTHS]
        if missing:
            raise ConfigError(f"widths: {type(obj).__name__} has no {missing[0]!r}; give "
                              f"Widths, a QuantSpec or a mapping of {', '.join(names)}")
        return cls(**{n: getattr(obj, n) for n in names if hasattr(obj, n)})


#: what an object given as widths may lack (the defaults are taken)
_OPTIONAL_WIDTHS = ("codeword_bits", "atom_bits", "code_bits", "code_acc_bits", "shape_frac",
                    "mean_frac", "coef_frac", "delta_frac", "recip_frac", "out_frac")


@dataclass(frozen=True)
class ModelDims:
    """The sizes of an ERT model: N landmarks and (n_trees, depth, pool_size) per cascade,
    and, for leaf codebooks, per cascade ``("vq", K)`` or ``("dl", L, alpha)`` in
    ``codebooks`` (empty: plain leaves everywhere; None in it: a plain cascade).  ``facts``
    (:class:`~hwcodesign.quantize.ert_widths.ModelFacts`, a quantized model's) set the widths of
    the kernel's intermediates; None bounds them by the spec's ranges.  They do not take part
    in comparisons: two models of the same sizes are the same dims."""

    n_landmarks: int
    cascades: tuple = ()
    codebooks: tuple = ()
    facts: object = field(default=None, compare=False)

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
        object.__setattr__(self, "facts", _facts(self.facts))

    @classmethod
    def of(cls, obj) -> ModelDims:
        """``obj`` as ModelDims: ModelDims, an ``ERTModel`` or ``FixedERT`` (anything with
        ``n_landmarks`` and cascades having ``n_trees``, ``depth``, ``feature_pool_size``),
        a mapping ``{n_landmarks, cascades}`` or a pair ``(n_landmarks, cascades)``."""
        if isinstance(obj, cls):
            return obj
        if isinstance(obj, Mapping):
            unknown = [k for k in obj if k not in ("n_landmarks", "cascades", "codebooks",
                                                   "facts")]
            if unknown or "n_landmarks" not in obj:
                raise ConfigError("model dims: expected the keys n_landmarks, cascades, "
                                  "codebooks and facts, got " + ", ".join(map(repr, obj)))
            return cls(obj["n_landmarks"], obj.get("cascades", ()), obj.get("codebooks") or (),
                       obj.get("facts"))
        if hasattr(obj, "n_landmarks") and hasattr(obj, "cascades"):
            try:
                cas = [(c.n_trees, c.depth, c.feature_pool_size) for c in obj.cascades]
            except AttributeError:
                return cls(obj.n_landmarks, list(obj.cascades))
            codes = [getattr(c, "codebook", None) for c in obj.cascades]
            books = [None if b is None else (b.method, b.size) if b.method == "vq"
                     else (b.method, b.size, b.nonzeros) for b in codes]
            facts = None
            if hasattr(obj, "recip_bits") and hasattr(obj, "fq"):   # a FixedERT
                from ..quantize.ert_widths import model_facts

                facts = model_facts(obj)
            return cls(obj.n_landmarks, cas, books if any(codes) else (), facts)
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
        if self.facts is not None:
            out["facts"] = self.facts.to_dict()
        return out

    def codebook(self, cascade: int):
        """``("vq", K)``, ``("dl", L, alpha)`` or None (plain leaves) for a cascade."""
        return self.codebooks[cascade] if self.codebooks else None


def _facts(facts):
    """ModelDims.facts as ModelFacts (or None), from ModelFacts or a mapping of its fields."""
    from ..quantize.ert_widths import ModelFacts

    if facts is None or isinstance(facts, ModelFacts):
        return facts
    if isinstance(facts, Mapping):
        known = set(ModelFacts.__dataclass_fields__)
        unknown = [k for k in facts if k not in known]
        if unknown:
            raise ConfigError(f"model dims: facts: unknown field {unknown[0]!r}; known fields: "
                              + ", ".join(known))
        return ModelFacts(**facts)
    raise ConfigError(f"model dims: facts must be a mapping of ModelFacts fields, got {facts!r}")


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


#: design fields of earlier versions that the emitted kernel has no choice of: the reason each
#: is refused (at every entry: HLSDesign.from_mapping, the explore schema, verify)
RETIRED_FIELDS = {
    "tree_schedule": "the kernel has one schedule: every tree walked, LANES at a time, one "
                     "tree per MAX_DEPTH cycles per lane, then the leaf sums",
    "image_storage": "the kernel reads the image from device memory, one pixel per read",
    "pixel_ports": "the kernel reads the image through one port",
    "share_datapath": "the kernel runs every cascade through one shared datapath",
    "transform_macs_per_cycle": "the similarity fit takes one landmark (4 MACs) a cycle",
    "ddr_share": "the share of the DDR bandwidth the kernel gets is the estimator's constant "
                 "DDR_SHARE (ESTIMATOR.md), not a design choice",
    "ddr_overlap": "DDR leaf rows stream into the adder as they arrive (always)",
}


@dataclass(frozen=True)
class HLSDesign(Config):
    """The kernel's design choices, each one a choice of the emitted kernel
    (``hls_kernels/ert``; ESTIMATOR.md has what each changes).

    - ``trees_in_parallel``: tree lanes L, 1..T: lane u walks trees u, u + L, ... of its own
      split bank on its own copy of the feature pixels, and the lanes' leaf words go through an
      adder tree.
    - ``leaf_storage``: ``bram``, ``uram`` (on-chip RAMs loaded with the model), ``ddr`` (leaf
      rows in device memory) or ``auto`` (on chip if every memory fits the target, UltraRAM
      first for big leaf tables on parts that have it, else DDR).
    - ``clock_mhz``: kernel clock; None takes the target's default.
    - ``leaf_values_per_cycle``: V, the leaf values of one on-chip leaf word, which a lane adds
      per cycle, 1..2N; None: as many as a 72-bit URAM word holds (four 16-bit leaves).  With
      ``ddr`` the leaves port's word sets it (leave it None).
    - ``ddr_port_bits``: width of the leaves port (``ddr``): 32 .. 512 bits.
    - ``ap_types``: storage and intermediate types as ``ap_int<W>`` at their widths (the build
      to synthesize: memories and multipliers exactly as wide as estimated), else the
      ``<cstdint>`` containers (a fast C++ build; memories are as wide as the containers).

    Fields of earlier versions that the kernel has no choice of (:data:`RETIRED_FIELDS`) are
    refused with the reason.
    """

    trees_in_parallel: int = 1
    leaf_storage: str = "auto"
    clock_mhz: float | None = None
    leaf_values_per_cycle: int | None = None
    ddr_port_bits: int = 128
    ap_types: bool = False

    WHAT = "HLS design"
    CONSTRAINTS = {
        "trees_in_parallel": _POSITIVE,
        "leaf_storage": Choice(LEAF_STORAGES),
        "clock_mhz": Nullable(KERNEL_CLOCK_MHZ, description=f"{KERNEL_CLOCK_MHZ.description} "
                                                            "or null (the target's default)"),
        "leaf_values_per_cycle": Nullable(_POSITIVE),
        "ddr_port_bits": Choice(DDR_PORT_BITS),
        "ap_types": Boolean(),
    }

    def check_rules(self) -> None:
        self.require(self.leaf_storage != "ddr" or self.leaf_values_per_cycle is None,
                     "leaf_values_per_cycle is set by the leaves port with leaf_storage "
                     "'ddr' (ddr_port_bits / the leaves' container bits): leave it null")

    @classmethod
    def from_mapping(cls, values, source: str | None = None):
        """:meth:`Config.from_mapping`, refusing a retired field with its reason."""
        if isinstance(values, Mapping):
            for key in values:
                if key in RETIRED_FIELDS:
                    raise ConfigError(retired_message(key, source or cls.WHAT))
        return super().from_mapping(values, source)


def retired_message(key: str, where: str = "HLS design") -> str:
    """The message refusing a retired HLSDesign field."""
    return (f"{where}: {key} is not a design choice of the emitted kernel "
            f"({RETIRED_FIELDS[key]}); remove it")
