"""Atomic writes (only regular files replaced, links written through, the umask honoured,
nothing left on failure) and bounded YAML reads (hwcodesign._io)."""

from __future__ import annotations

import os
import stat
import time

import pytest

from hwcodesign._io import (
    MAX_YAML_BYTES,
    MAX_YAML_NODES,
    atomic_write_bytes,
    atomic_write_text,
    parse_yaml,
    read_yaml,
)
from hwcodesign.errors import ConfigError, ExportError


def _leftovers(folder):
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


def test_a_link_is_written_through_and_kept(tmp_path):
    real = tmp_path / "real.txt"
    real.write_text("old")
    link = tmp_path / "link.txt"
    link.symlink_to(real)
    atomic_write_text(link, "new")
    assert link.is_symlink() and real.read_text() == "new"


def test_devices_fifos_and_folders_are_refused(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    with pytest.raises(ExportError, match="not a regular file"):
        atomic_write_bytes(fifo, b"x")
    assert stat.S_ISFIFO(fifo.stat().st_mode)
    with pytest.raises(ExportError, match="is a folder"):
        atomic_write_text(tmp_path, "x")
    link = tmp_path / "to_pipe"
    link.symlink_to(fifo)
    with pytest.raises(ExportError, match="not a regular file"):
        atomic_write_text(link, "x")
    (tmp_path / "file").write_text("f")
    with pytest.raises(ExportError, match="cannot write"):  # its parent is a file
        atomic_write_text(tmp_path / "file" / "child.txt", "x")
    assert _leftovers(tmp_path) == []


def test_new_files_follow_the_umask_and_replaced_files_keep_their_mode(tmp_path):
    old = os.umask(0o027)
    try:
        atomic_write_text(tmp_path / "new.txt", "x")
        assert stat.S_IMODE((tmp_path / "new.txt").stat().st_mode) == 0o640
        kept = tmp_path / "kept.txt"
        kept.write_text("x")
        kept.chmod(0o604)
        atomic_write_text(kept, "y")
        assert stat.S_IMODE(kept.stat().st_mode) == 0o604
    finally:
        os.umask(old)


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    path = tmp_path / "model.bin"
    path.write_bytes(b"old")

    def full(fd):
        raise OSError("disk full")

    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(OSError, match="disk full"):
        atomic_write_bytes(path, b"new")
    assert path.read_bytes() == b"old" and _leftovers(tmp_path) == []


def test_yaml_aliases_cannot_expand_the_cost(tmp_path):
    assert parse_yaml("base: &b {x: 1}\nuse: *b\n", "s") == {"base": {"x": 1}, "use": {"x": 1}}
    # nine levels of ten aliases: 10^9 values once expanded, in under 1 kB of text
    lines = ["l0: &l0 [a, a, a, a, a, a, a, a, a, a]"]
    lines += [f"l{i}: &l{i} [{', '.join([f'*l{i - 1}'] * 10)}]" for i in range(1, 9)]
    bomb = "\n".join(lines) + "\n"
    assert len(bomb) < 1000
    start = time.perf_counter()
    with pytest.raises(ConfigError, match=f"more than {MAX_YAML_NODES:,} values"):
        parse_yaml(bomb, "bomb.yaml")
    assert time.perf_counter() - start < 2.0
    with pytest.raises(ConfigError, match="bomb.yaml"):  # a recursive alias
        parse_yaml("a: &a [*a]\n", "bomb.yaml")
    with pytest.raises(ConfigError, match="characters of YAML"):
        parse_yaml("x" * (MAX_YAML_BYTES + 1), "big.yaml")
    big = tmp_path / "big.yaml"
    big.write_bytes(b"a: " + b"x" * MAX_YAML_BYTES)
    with pytest.raises(ConfigError, match="characters of YAML"):
        read_yaml(big, "space")
    with pytest.raises(ConfigError, match="not a file"):
        read_yaml(tmp_path, "space")
    with pytest.raises(ConfigError, match="no such space file"):
        read_yaml(tmp_path / "missing.yaml", "space")
