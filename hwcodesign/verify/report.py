"""The result of ``verify``: one :class:`Check` per row (a name, pass or fail, what was
measured), gathered in a :class:`VerifyReport` that prints as the command's table; and
:func:`parse_budget`, the budgets' command-line form.  Every kind of artifact (ERT and conv HLS
projects, ONNX files) reports through these."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ConfigError

__all__ = ["Check", "VerifyReport", "parse_budget"]


@dataclass
class Check:
    """One row of a report: ``name``, whether it ``passed``, and the ``detail`` measured."""

    name: str
    passed: bool
    detail: str


@dataclass
class VerifyReport:
    """The checks of one artifact; ``passed`` when every check passed."""

    project: Path
    checks: list[Check] = field(default_factory=list)
    estimate: object = None
    #: text printed before the checks (an ONNX file's per-layer roofline)
    tables: list[str] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return all(c.passed for c in self.checks)

    def format_table(self) -> str:
        width = max(len(c.name) for c in self.checks)
        lines = [*self.tables, f"verify {self.project}"]
        lines += [f"  {'PASS' if c.passed else 'FAIL'}  {c.name:<{width}}  {c.detail}"
                  for c in self.checks]
        lines.append("result: " + ("all checks passed" if self.passed else "FAILED"))
        return "\n".join(lines)


def parse_budget(text: str | None, what: str) -> float | None:
    """A positive number from the command line, or None."""
    if text is None:
        return None
    try:
        value = float(text)
    except ValueError:
        raise ConfigError(f"{what} must be a number, got {text!r}") from None
    if not value > 0 or not np.isfinite(value):
        raise ConfigError(f"{what} must be positive, got {text!r}")
    return value
