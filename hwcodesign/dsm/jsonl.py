"""The session as JSON Lines: the session header, one object per frame, the summary; written to a
temporary file beside the target and renamed over it when the session ends, so that a failed
session leaves no half-written file (and an earlier file of that name untouched)."""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path

from ..errors import ConfigError


class JsonlSink:
    """A session sink writing ``path`` (see the module notes)."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        if self.path.is_dir():
            raise ConfigError(f"--jsonl {self.path} is a folder; give a file path")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=self.path.parent, prefix=f".{self.path.name}.",
                                   suffix=".tmp")
        self._tmp = Path(tmp)
        self._file = os.fdopen(fd, "w", encoding="utf-8")
        set_default_mode(self._tmp)

    def _write(self, record: dict) -> None:
        self._file.write(json.dumps(record, separators=(",", ":"), allow_nan=False) + "\n")

    def header(self, record: dict) -> None:
        """Write the session header."""
        self._write(record)

    def frame(self, record: dict, frame, track, metrics) -> None:
        """Write one frame."""
        self._write(record)

    def close(self, summary: dict) -> None:
        """Write the summary and put the file in place."""
        self._write(summary)
        self._file.flush()
        os.fsync(self._file.fileno())
        self._file.close()
        os.replace(self._tmp, self.path)

    def abort(self) -> None:
        """Drop the temporary file."""
        with contextlib.suppress(OSError):
            self._file.close()
        with contextlib.suppress(FileNotFoundError):
            self._tmp.unlink()


def set_default_mode(path: Path) -> None:
    """Give a temporary file (created 0600) the mode a new file gets (0666 less the umask)."""
    umask = os.umask(0)
    os.umask(umask)
    with contextlib.suppress(OSError):
        os.chmod(path, 0o666 & ~umask)


def read_jsonl(path: str | os.PathLike) -> list[dict]:
    """The records of a session file, in order."""
    with open(path, encoding="utf-8") as f:
        return [json.loads(line) for line in f if line.strip()]
