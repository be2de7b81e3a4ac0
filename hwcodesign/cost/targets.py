"""Target boards and GPUs: one YAML file per target in the bundled ``targets/`` folder.

A target file is read with ``yaml.safe_load`` and checked against a strict schema: every key
known, every required key present, every number of the right type and in range, and a source
document named for every figure.  Any problem is a :class:`~hwcodesign.errors.ConfigError`
that names the file and the key; nothing here raises anything else for a bad file.

FPGA file (``kind: fpga``)::

    kind: fpga
    part: xczu7ev-ffvc1156-2-e      # the Vivado part name
    clock_mhz: 300                  # default HLS target clock
    luts: 230400                    # CLB LUTs
    ffs: 460800                     # CLB flip-flops
    dsps: 1728                      # DSP48E2 slices
    bram18: 624                     # 18 Kb block RAMs (2 per BRAM36)
    uram: 96                        # 288 Kb UltraRAMs (0 where the part has none)
    ddr_bandwidth_gbps: 19.2        # peak GB/s of the DDR the PL reaches
    sources: {part: "...", clock_mhz: "...", ...}   # a document for every figure above
    description: "..."              # optional
    notes: "..."                    # optional

GPU file (``kind: gpu``): ``fp16_tflops``, ``int8_tops`` (dense; ``null`` where the GPU has no
fast INT8 path), ``memory_bandwidth_gbps``, ``memory_gb``, ``sources``, and the optional
``description`` and ``notes``.  The file stem is the target's name.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from .._io import read_yaml
from ..config import (
    Choice,
    Fields,
    Integer,
    Nullable,
    Real,
    String,
    check_value,
    expect_mapping,
    missing_field,
    validate_fields,
)
from ..errors import ConfigError
from ..resources import bundled

KINDS = ("fpga", "gpu")
_KIND = Choice(KINDS)

_POS_INT = Integer(0, None, closed="neither")
_NONNEG_INT = Integer(0, None)
_POS_NUM = Real(0, None, closed="neither", as_float=True)
_WORD = String(r"\S+", description="one word without spaces")
_TEXT = String()
_DOCUMENT = String(nonempty=True, description="a non-empty string naming the source document")

#: the constraint of each figure of each kind
_FIGURES = {
    "fpga": {
        "part": _WORD,
        "clock_mhz": _POS_NUM,
        "luts": _POS_INT,
        "ffs": _POS_INT,
        "dsps": _POS_INT,
        "bram18": _POS_INT,
        "uram": _NONNEG_INT,
        "ddr_bandwidth_gbps": _POS_NUM,
    },
    "gpu": {
        "fp16_tflops": _POS_NUM,
        "int8_tops": Nullable(_POS_NUM),
        "memory_bandwidth_gbps": _POS_NUM,
        "memory_gb": _POS_NUM,
    },
}
_OPTIONAL = ("description", "notes")
_SUFFIXES = (".yaml", ".yml")


@dataclass(frozen=True)
class Target:
    """What every target has: its name (the file stem), kind, the document behind each figure,
    and where it was loaded from."""

    name: str
    kind: str
    sources: dict = field(default_factory=dict, compare=False)
    description: str = ""
    notes: str = ""
    path: str = field(default="", compare=False)

    def to_dict(self) -> dict:
        """The target as plain data (the YAML fields plus ``name``), JSON/YAML-safe."""
        out = {"name": self.name, "kind": self.kind}
        for key in _FIGURES[self.kind]:
            out[key] = getattr(self, key)
        out["sources"] = dict(self.sources)
        if self.description:
            out["description"] = self.description
        if self.notes:
            out["notes"] = self.notes
        return out


@dataclass(frozen=True)
class FPGATarget(Target):
    """An FPGA board: its part, default HLS clock, PL capacity and DDR bandwidth."""

    part: str = ""
    clock_mhz: float = 0.0
    luts: int = 0
    ffs: int = 0
    dsps: int = 0
    bram18: int = 0
    uram: int = 0
    ddr_bandwidth_gbps: float = 0.0

    @property
    def bram_bits(self) -> int:
        """Capacity of all BRAM18s at widths of 9/18/36 bits (18,432 bits each)."""
        return self.bram18 * 18432

    @property
    def uram_bits(self) -> int:
        """Capacity of all UltraRAMs (4096 x 72 = 294,912 bits each)."""
        return self.uram * 294912


@dataclass(frozen=True)
class GPUTarget(Target):
    """A GPU module: dense peak rates and memory."""

    fp16_tflops: float = 0.0
    int8_tops: float | None = None
    memory_bandwidth_gbps: float = 0.0
    memory_gb: float = 0.0


def list_targets(kind: str | None = None) -> list[str]:
    """Names of the bundled targets (sorted), all of them or those of one ``kind``."""
    if kind is not None and kind not in KINDS:
        raise ConfigError(f"target kind must be one of {', '.join(KINDS)}, got {kind!r}")
    names = sorted(p.stem for p in bundled("targets").iterdir()
                   if p.suffix in _SUFFIXES and p.is_file())
    if kind is None:
        return names
    return [n for n in names if load_target(n).kind == kind]


def load_target(name_or_path: str | os.PathLike | Target) -> Target:
    """A bundled target by name (``"zcu104"``) or a target YAML file by path.

    A :class:`Target` is returned as it is.  Raises ConfigError for an unknown name, a missing
    or unreadable file, invalid YAML or any schema violation.
    """
    if isinstance(name_or_path, Target):
        return name_or_path
    if not isinstance(name_or_path, (str, os.PathLike)):
        raise ConfigError(f"a target is a bundled name or a YAML path, got {name_or_path!r}")
    spec = os.fspath(name_or_path)
    folder = bundled("targets")
    if isinstance(name_or_path, str) and spec and os.sep not in spec and "/" not in spec \
            and not spec.endswith(_SUFFIXES):
        for suffix in _SUFFIXES:
            path = folder / f"{spec}{suffix}"
            if path.is_file():
                return _load_file(path)
        if not Path(spec).is_file():
            raise ConfigError(f"unknown target {spec!r}; bundled targets: "
                              f"{', '.join(list_targets())} (or give a path to a .yaml file)")
    path = Path(spec)
    if not path.is_file():
        raise ConfigError(f"target file {spec!r} not found")
    return _load_file(path)


def _load_file(path: Path) -> Target:
    return target_from_mapping(read_yaml(path, "target file"), name=path.stem, where=str(path))


def _schema(kind: str) -> tuple[dict, list[str]]:
    """(constraint of every key, the required keys) of a target file of ``kind``."""
    figures = _FIGURES[kind]
    sources = Fields({k: _DOCUMENT for k in figures}, required=figures,
                     description="a mapping of figure: source document, one for every figure")
    schema = {"kind": _KIND, **figures, "sources": sources,
              **{key: _TEXT for key in _OPTIONAL}}
    return schema, ["kind", *figures, "sources"]


def target_from_mapping(data, name: str, where: str | None = None) -> Target:
    """Validate parsed YAML ``data`` and build its Target (``where`` names it in errors)."""
    where = where or f"target {name!r}"
    expect_mapping(where, data)
    if "kind" not in data:
        raise missing_field(where, "kind", _KIND)
    kind = check_value(where, "kind", data["kind"], _KIND)
    schema, required = _schema(kind)
    values = validate_fields(where, data, schema, required)
    sources = {k: doc.strip() for k, doc in values.pop("sources").items()}
    extra = {key: values.pop(key).strip() for key in _OPTIONAL if key in values}
    values.pop("kind")
    cls = FPGATarget if kind == "fpga" else GPUTarget
    return cls(name=name, kind=kind, sources=sources, path=str(where), **extra, **values)
