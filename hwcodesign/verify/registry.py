"""``verify`` of any artifact hwcodesign writes, chosen by the kind the artifact records, not
by its file name: an HLS project folder records ``kind`` in its ``hwcodesign.yaml``
(``ert_hls``, ``conv_hls``); a file is checked as an ONNX model (``onnx``), which records its
own flavour (a CNN's recipe, an ERT graph's ``hwcodesign.kind``) for :func:`verify_onnx`.

:data:`VERIFIERS` maps a kind to its checks; :func:`register_verifier` adds one.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

from ..errors import VerifyError
from .conv_project import verify_conv_project
from .ert_project import verify_ert_project
from .project_record import load_record_file
from .report import VerifyReport

__all__ = ["VERIFIERS", "artifact_kind", "register_verifier", "verify_project"]


def _verify_onnx_file(path, **options) -> VerifyReport:
    from .onnx_check import verify_onnx

    report, roofline = verify_onnx(path, **options)
    if roofline is not None:
        report.tables.append(roofline.format_table())
    return report


#: kind -> function(path, *, target, latency_budget_ms, mac_budget) -> VerifyReport
VERIFIERS: dict[str, Callable[..., VerifyReport]] = {
    "ert_hls": verify_ert_project,
    "conv_hls": verify_conv_project,
    "onnx": _verify_onnx_file,
}


def register_verifier(kind: str, check: Callable[..., VerifyReport]) -> None:
    """Make ``check`` the verifier of artifacts that record ``kind``."""
    VERIFIERS[kind] = check


def artifact_kind(path: str | os.PathLike) -> str:
    """The kind ``path`` records: its ``hwcodesign.yaml``'s ``kind`` for a folder, ``onnx``
    for a file; VerifyError for anything else."""
    root = Path(path)
    if root.is_dir():
        config_path, config = load_record_file(root)
        kind = config.get("kind") if isinstance(config, dict) else None
        if not isinstance(kind, str) or kind not in VERIFIERS or kind == "onnx":
            known = ", ".join(k for k in VERIFIERS if k != "onnx")
            raise VerifyError(f"{config_path}: not a project written by hwcodesign export "
                              f"(kind {kind!r}; known kinds: {known})")
        return kind
    if root.is_file():
        return "onnx"
    raise VerifyError(f"{root}: no such project folder or ONNX file")


def verify_project(path: str | os.PathLike, *, target: str | None = None,
                   latency_budget_ms: float | None = None, mac_budget: int | None = None
                   ) -> VerifyReport:
    """Every check of the artifact at ``path`` (a project folder or an ONNX file), by the
    verifier of the kind it records; budgets not given are those the export recorded."""
    check = VERIFIERS[artifact_kind(path)]
    return check(path, target=target, latency_budget_ms=latency_budget_ms,
                 mac_budget=mac_budget)
