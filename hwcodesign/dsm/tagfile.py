"""Blink annotations in the Eyeblink8 / TalkingFace ``.tag`` format, read and written.

A ``.tag`` file has free header lines, a line ``#start``, one line per frame and a line
``#end``.  A frame line has 19 ``:``-separated fields::

    frame ID : blink ID : NF : LE_FC : LE_NV : RE_FC : RE_NV :
    F_X : F_Y : F_W : F_H : LE_LX : LE_LY : LE_RX : LE_RY : RE_LX : RE_LY : RE_RX : RE_RY

``blink ID`` is -1 outside a blink and the blink's number inside it (from the first closing
frame to the last frame before the eye is open again); ``NF`` is ``N`` for a non-frontal
face, ``LE_FC`` / ``RE_FC`` are ``C`` when that eye is fully closed, ``LE_NV`` / ``RE_NV``
``N`` when it is not visible, ``X`` otherwise; then the face box (x, y, width, height) and the
corners of each eye.  Files written here call LE the subject's left eye (landmarks 42-47) and
give frame IDs from 0.  The reader accepts any file of the format: missing trailing fields, no
``#end``, spaces around fields, frame IDs from any start.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DatasetError

FIELDS = ("frame", "blink_id", "nf", "le_fc", "le_nv", "re_fc", "re_nv", "f_x", "f_y", "f_w",
          "f_h", "le_lx", "le_ly", "le_rx", "le_ry", "re_lx", "re_ly", "re_rx", "re_ry")


@dataclass
class TagFile:
    """The frames of a ``.tag`` file: frame IDs, blink IDs (-1: none), and per frame whether
    the left / right eye is fully closed, not visible, and the face non-frontal."""

    frames: np.ndarray
    blink_ids: np.ndarray
    left_closed: np.ndarray
    right_closed: np.ndarray
    left_hidden: np.ndarray
    right_hidden: np.ndarray
    nonfrontal: np.ndarray

    @property
    def closed(self) -> np.ndarray:
        """Frames where both eyes are fully closed (``C`` on both)."""
        return self.left_closed & self.right_closed

    def blinks(self) -> list[tuple[int, int, int]]:
        """(blink ID, first frame ID, last frame ID) of each blink: a run of consecutive lines
        with one blink ID other than -1."""
        out = []
        run = None
        for frame, bid in zip(self.frames.tolist(), self.blink_ids.tolist()):
            if run is not None and (bid != run[0] or frame != run[2] + 1):
                out.append(tuple(run))
                run = None
            if bid != -1:
                run = [bid, frame, frame] if run is None else [run[0], run[1], frame]
        if run is not None:
            out.append(tuple(run))
        return out


def read_tag(path: str | os.PathLike) -> TagFile:
    """Read a ``.tag`` file (module notes); DatasetError with the line for a malformed one."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"tag file not found: {path}")
    lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    starts = [i for i, line in enumerate(lines) if line.strip() == "#start"]
    body = lines[starts[0] + 1:] if starts else lines
    rows = []
    for number, line in enumerate(body, start=(starts[0] + 2) if starts else 1):
        text = line.strip()
        if text == "#end":
            break
        if not text or text.startswith("#"):
            continue
        parts = [p.strip() for p in text.split(":")]
        if len(parts) < 7:
            raise DatasetError(f"{path}:{number}: a frame line needs at least 7 ':'-separated "
                               f"fields (frame, blink ID, NF, LE_FC, LE_NV, RE_FC, RE_NV), got "
                               f"{len(parts)}")
        try:
            frame, bid = int(parts[0]), int(parts[1])
        except ValueError:
            raise DatasetError(f"{path}:{number}: frame and blink IDs must be integers, got "
                               f"{parts[0]!r}, {parts[1]!r}") from None
        rows.append((frame, bid, *(p.upper() for p in parts[2:7])))
    if not rows:
        raise DatasetError(f"{path}: no frame lines (expected lines after #start)")
    rows.sort(key=lambda r: r[0])
    col = list(zip(*rows))
    return TagFile(np.array(col[0], np.int64), np.array(col[1], np.int64),
                   np.array([v == "C" for v in col[3]]), np.array([v == "C" for v in col[5]]),
                   np.array([v == "N" for v in col[4]]), np.array([v == "N" for v in col[6]]),
                   np.array([v == "N" for v in col[2]]))


def tag_line(frame: int, blink_id: int, left_closed: bool, right_closed: bool,
             landmarks: np.ndarray, nonfrontal: bool = False) -> str:
    """One frame line for a 68-point shape (module notes)."""
    lo, hi = landmarks.min(axis=0), landmarks.max(axis=0)
    box = [int(round(v)) for v in (lo[0], lo[1], hi[0] - lo[0], hi[1] - lo[1])]
    corners = [int(round(v)) for i in (42, 45, 36, 39) for v in landmarks[i]]
    flags = ["N" if nonfrontal else "X", "C" if left_closed else "X", "X",
             "C" if right_closed else "X", "X"]
    return ":".join([str(frame), str(blink_id), *flags, *map(str, box + corners)])


def write_tag(path: str | os.PathLike, lines: list[str], header: list[str]) -> None:
    """Write a ``.tag`` file of frame ``lines`` with ``#``-prefixed ``header`` lines
    (atomically)."""
    from .._io import atomic_write_text

    text = "\n".join([*(f"#{h}" for h in header), "#start", *lines, "#end"]) + "\n"
    atomic_write_text(path, text)
