"""What every spec dataclass of the quantize stage shares: range and choice validation with
messages that name the field and its allowed values, and YAML in and out (``read_yaml``'s
``safe_load``, atomic writes)."""

from __future__ import annotations

import os
from dataclasses import asdict, fields

import numpy as np

from .._io import atomic_write_text, read_yaml
from ..errors import ConfigError


class SpecFile:
    """Mixin of a frozen dataclass of spec fields; ``WHAT`` names the spec in messages."""

    WHAT = "spec"

    def check_fields(self, ranges: dict, choices: dict | None = None) -> None:
        """ConfigError unless every field of ``ranges`` is an integer in its inclusive
        (low, high) and every field of ``choices`` one of its values."""
        for name, (lo, hi) in ranges.items():
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise ConfigError(f"{self.WHAT}: {name} must be an integer in [{lo}, {hi}], "
                                  f"got {value!r}")
            if not lo <= value <= hi:
                raise ConfigError(f"{self.WHAT}: {name} = {value} is outside its allowed "
                                  f"range [{lo}, {hi}]")
        for name, allowed in (choices or {}).items():
            value = getattr(self, name)
            if value not in allowed:
                raise ConfigError(f"{self.WHAT}: {name} must be one of {', '.join(allowed)}, "
                                  f"got {value!r}")

    @classmethod
    def from_mapping(cls, values, source: str | None = None):
        """From a mapping (e.g. parsed YAML); unknown keys are refused with the known ones."""
        source = source or cls.WHAT
        if isinstance(values, cls):
            return values
        if values is None:
            values = {}
        if not isinstance(values, dict):
            raise ConfigError(f"{source}: expected a mapping of field: value")
        known = [f.name for f in fields(cls)]
        unknown = [k for k in values if k not in known]
        if unknown:
            raise ConfigError(f"{source}: unknown field {unknown[0]!r}; known fields: "
                              + ", ".join(known))
        try:
            return cls(**values)
        except ConfigError as exc:
            raise ConfigError(f"{source}: {exc}") from None

    @classmethod
    def load(cls, path: str | os.PathLike):
        """Read a spec from YAML (``yaml.safe_load``)."""
        return cls.from_mapping(read_yaml(path, cls.WHAT), str(path))

    def to_dict(self) -> dict:
        return asdict(self)

    def save(self, path: str | os.PathLike) -> None:
        """Write the spec as YAML, atomically."""
        import yaml

        atomic_write_text(path, yaml.safe_dump(self.to_dict(), sort_keys=False))
