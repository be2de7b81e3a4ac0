"""The record (``hwcodesign.yaml``) of an exported HLS project, read as untrusted input.

``verify`` compiles and runs what a project folder holds, so its record is checked before
anything is built: it is read with the bounded YAML reader (any size, alias or encoding problem
is a VerifyError, never a traceback), its ``kind`` must be the one asked for, and its
``identifier`` (which names the kernel's files and the compiled testbench) must be a plain C
identifier for every kind, ERT and conv alike: a tampered ``identifier: ../../../etc/x`` made
``verify`` compile outside the project.  A custom target the export recorded
(``target.file``, the YAML it came from, and ``target.spec``, its values) is loaded from the
record, so that ``verify`` needs nothing else.
"""

from __future__ import annotations

import re
from pathlib import Path

from ..errors import ConfigError, VerifyError

_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]{0,127}")


def load_record_file(project_dir) -> tuple[Path, object]:
    """(path, parsed content) of ``project_dir``'s ``hwcodesign.yaml``, whatever it holds;
    VerifyError when the folder has none or it cannot be read as YAML."""
    from .._io import read_yaml

    root = Path(project_dir)
    path = root / "hwcodesign.yaml"
    if not path.is_file():
        raise VerifyError(f"{root} is not an exported HLS project (no readable "
                          "hwcodesign.yaml)")
    try:
        return path, read_yaml(path, "project record")
    except ConfigError as exc:
        raise VerifyError(str(exc)) from None


def read_record(project_dir, kind: str, what: str) -> tuple[Path, dict]:
    """(root, parsed hwcodesign.yaml) of an exported project of ``kind``; VerifyError naming
    the file otherwise (see the module notes)."""
    root = Path(project_dir)
    path, config = load_record_file(root)
    if not isinstance(config, dict) or config.get("kind") != kind \
            or not isinstance(config.get("identifier"), str):
        raise VerifyError(f"{path}: not {what} written by hwcodesign export (kind: {kind})")
    if not _IDENTIFIER.fullmatch(config["identifier"]):
        raise VerifyError(f"{path}: identifier {config['identifier'][:80]!r} is not a C "
                          "identifier (letters, digits, '_'); the record was edited by hand "
                          "or is not ours")
    return root, config


def recorded_target(config: dict, override=None):
    """The target to verify against: ``override`` (``--target``) if given, else the one the
    export recorded: a bundled name, or a custom target's values kept in the record."""
    from ..cost import load_target
    from ..cost.targets import target_from_mapping

    if override is not None:
        return load_target(override)
    recorded = config.get("target") or {}
    spec = recorded.get("spec") if isinstance(recorded, dict) else None
    if isinstance(spec, dict):
        return target_from_mapping(spec, name=str(recorded.get("name", "target")),
                                   where="the target recorded in hwcodesign.yaml")
    return load_target(recorded["name"])


def target_record(target) -> dict:
    """What an export records of its target: the name of a bundled one, and a custom target's
    values as well (``spec``), so that :func:`recorded_target` finds it without the file."""
    from ..cost import load_target
    from ..cost.targets import list_targets

    if target.name in list_targets() and load_target(target.name) == target:
        return {"name": target.name}
    spec = {k: v for k, v in target.to_dict().items() if k != "name"}
    return {"name": target.name, "spec": spec}
