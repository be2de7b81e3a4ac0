"""Which files of an earlier HLS export a new export to the same folder may replace.

An export folder holds the marker file ``.hwcodesign-export`` (its text names the exporter)
and ``hwcodesign.yaml``, whose ``files`` section records the kernel, header, data, testbench,
test data folder and build script it wrote.  Together they are the export's manifest: the
files it owns are the marker, ``hwcodesign.yaml``, ``README.md``, ``explore_trial.json``, the
shared headers it copies into ``firmware/``, the host program ``host/<identifier>_host.cpp``,
each file ``files`` names and every file of a folder ``files`` names.  (The manifest is read
from these, not kept as a list inside the marker: the marker's bytes are part of every
export's golden hashes.)

A new export replaces exactly the files the earlier one owns.  What the tools build inside
the folder survives: ``<name>_prj/`` (``vitis_hls -f build.tcl``), ``gpp_build/``
(``hwcodesign verify``), ``vitis_hls.log`` and ``.Xil/``.  Anything else (a user's notes) is
unknown content: the export is refused unless ``--force`` (:func:`forcing`), and even then it
is kept, not deleted.  A marker without a valid manifest (an empty marker file, or no
``hwcodesign.yaml`` with its ``files``) makes nothing replaceable.
"""

from __future__ import annotations

import contextlib
import contextvars
import fnmatch
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from ..errors import ExportError

MARKER = ".hwcodesign-export"
_MARKER_START = "This folder was written by hwcodesign."
#: files every export owns besides those its hwcodesign.yaml names
_ALWAYS_OWNED = (MARKER, "hwcodesign.yaml", "README.md", "explore_trial.json")
#: what the tools build in an export folder, kept by every new export (top-level names)
KEPT_BUILDS = ("*_prj", "gpp_build", "vitis_hls.log", ".Xil")

_force: contextvars.ContextVar[bool] = contextvars.ContextVar("hwcodesign_export_force",
                                                              default=False)


@contextlib.contextmanager
def forcing(force: bool = True) -> Iterator[None]:
    """Within the block, exports keep unknown content of an earlier export instead of refusing
    the folder (``export hls --force``)."""
    token = _force.set(bool(force))
    try:
        yield
    finally:
        _force.reset(token)


def _shared_headers() -> set[str]:
    """The headers exports copy unchanged into ``firmware/``: the shared ones and the ERT
    kernel's (``hls_kernels/*.h``, ``hls_kernels/ert/*.h``)."""
    from ..resources import bundled

    root = Path(bundled("hls_kernels"))
    return {f"firmware/{p.name}" for p in [*root.glob("*.h"), *(root / "ert").glob("*.h")]}


def _generated_unlisted(record: dict) -> set[str]:
    """Files an export writes that its ``files`` section does not name: the vitis flow's
    host program ``host/<identifier>_host.cpp``."""
    ident = record.get("identifier")
    return {f"host/{ident}_host.cpp"} if isinstance(ident, str) else set()


def owned_files(out: Path) -> set[str]:
    """The files (paths relative to ``out``, '/'-separated) the export at ``out`` wrote;
    ExportError when its marker has no valid manifest (see the module notes)."""
    from .._io import read_yaml
    from ..errors import ConfigError

    try:
        text = (out / MARKER).read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise ExportError(f"{out / MARKER}: cannot read the export marker ({exc})") from None
    invalid = f"{out} has a {MARKER} file but no valid export manifest"
    if not text.startswith(_MARKER_START):
        raise ExportError(f"{invalid} (the marker is not one hwcodesign writes); refusing "
                          "to replace it: remove it or choose another folder")
    try:
        record = read_yaml(out / "hwcodesign.yaml", "export record")
    except ConfigError as exc:
        raise ExportError(f"{invalid} ({exc}); refusing to replace it") from None
    files = record.get("files") if isinstance(record, dict) else None
    if not isinstance(files, dict) or not all(isinstance(v, str) for v in files.values()):
        raise ExportError(f"{invalid} (hwcodesign.yaml has no 'files' section); refusing to "
                          "replace it")
    owned = set(_ALWAYS_OWNED) | _shared_headers() | _generated_unlisted(record)
    root = out.resolve()
    for rel in files.values():
        path = (out / rel).resolve()
        if path != root and root not in path.parents:
            continue  # a record naming files outside the folder owns none of them
        if path.is_dir():
            owned |= {p.relative_to(root).as_posix() for p in path.rglob("*")
                      if p.is_file() or p.is_symlink()}
        else:
            owned.add(path.relative_to(root).as_posix())
    return owned


def _kept_build(rel: str) -> bool:
    top = rel.split("/", 1)[0]
    return any(fnmatch.fnmatchcase(top, pattern) for pattern in KEPT_BUILDS)


def _entries(out: Path) -> list[str]:
    """Every file and link under ``out`` (relative, '/'-separated), build folders as one."""
    found = []
    for dirpath, dirnames, filenames in os.walk(out):
        here = Path(dirpath).relative_to(out)
        for name in list(dirnames):
            rel = (here / name).as_posix()
            if _kept_build(rel) or (Path(dirpath) / name).is_symlink():
                found.append(rel)
                dirnames.remove(name)
        found += [(here / name).as_posix() for name in filenames]
    return found


def kept_entries(out: Path) -> list[str]:
    """What a new export must carry over from the earlier export at ``out``: its build
    folders and, under :func:`forcing`, its unknown content; ExportError naming the unknown
    content otherwise (or when the marker has no valid manifest)."""
    owned = owned_files(out)
    kept, unknown = [], []
    for rel in _entries(out):
        if rel in owned:
            continue
        (kept if _kept_build(rel) else unknown).append(rel)
    if unknown and not _force.get():
        shown = ", ".join(sorted(unknown)[:5]) + (", ..." if len(unknown) > 5 else "")
        raise ExportError(f"{out} holds files the earlier export did not write ({shown}); "
                          "refusing to replace it: move them, or pass --force to keep them "
                          "in the new export")
    return kept + unknown


def check_replaceable(out: Path) -> None:
    """ExportError unless an export may be written at ``out`` (see :func:`kept_entries`)."""
    if out.is_dir() and (out / MARKER).exists():
        kept_entries(out)


def replace_export(tmp: Path, out: Path) -> None:
    """Put the new export folder ``tmp`` at ``out``: an earlier export there is moved aside,
    the entries :func:`kept_entries` names move into the new folder (a new file of the same
    name wins), and only then are the rest of its files removed.  On any failure the earlier
    export is put back whole."""
    if not out.exists():
        os.rename(tmp, out)
        return
    kept = kept_entries(out) if (out / MARKER).exists() else _entries(out)
    old = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".old", dir=out.parent))
    os.rmdir(old)
    os.rename(out, old)
    moved: list[str] = []
    try:
        for rel in kept:
            if (tmp / rel).exists():
                continue
            (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
            os.rename(old / rel, tmp / rel)
            moved.append(rel)
        os.rename(tmp, out)
    except BaseException:
        for rel in reversed(moved):
            os.rename(tmp / rel, old / rel)
        os.rename(old, out)
        raise
    shutil.rmtree(old, ignore_errors=True)
