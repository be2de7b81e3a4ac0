"""Video frames as grey images: OpenCV decodes, dlib's grey rule converts.

A video argument is a file or a folder; a folder means the video files directly in it (by
extension, any case, sorted by name).  A still image named as a file is a video of one frame.
Frames are numbered from 0 in decoding order and carry their time in seconds (the container's
timestamp, or ``index / fps`` when it has none).
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hwcodesign.data.images import load_gray, to_gray
from hwcodesign.data.pixel_budget import check_frame_budget
from hwcodesign.errors import ConfigError, DatasetError

#: File name extensions (compared case-insensitively) read as videos.
VIDEO_EXTENSIONS = (".mp4", ".mov", ".avi", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg")
#: Extensions of still images, read as one frame each.
STILL_EXTENSIONS = (".jpg", ".jpeg", ".png", ".bmp")


@dataclass(frozen=True)
class Frame:
    """One decoded frame: its number in the video, its time (s) and its grey pixels."""

    index: int
    time_s: float
    gray: np.ndarray


def list_videos(path: str | os.PathLike) -> list[Path]:
    """The videos a ``--video`` argument names: the file itself, or the video files directly
    in a folder in name order.  DatasetError when the path is missing or holds no video."""
    p = Path(path)
    if p.is_file():
        return [p]
    if not p.is_dir():
        raise DatasetError(f"video not found: {path}")
    videos = sorted((q for q in p.iterdir()
                     if q.is_file() and q.suffix.lower() in VIDEO_EXTENSIONS),
                    key=lambda q: q.name)
    if not videos:
        raise DatasetError(f"no video files ({', '.join(VIDEO_EXTENSIONS)}) in {p}")
    return videos


def video_info(path: str | os.PathLike) -> dict:
    """``{"frames", "fps", "width", "height"}`` as the container states them (frames may be
    an estimate); DatasetError when OpenCV cannot open the file."""
    cap = _open(path)
    try:
        import cv2

        return {"frames": int(cap.get(cv2.CAP_PROP_FRAME_COUNT)),
                "fps": float(cap.get(cv2.CAP_PROP_FPS)),
                "width": int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)),
                "height": int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))}
    finally:
        cap.release()


def read_frames(path: str | os.PathLike, *, every: int = 1, start: int = 0,
                stop: int | None = None) -> Iterator[Frame]:
    """The frames ``start, start + every, ...`` before ``stop`` (None: to the end) as grey
    :class:`Frame` objects.  Every frame is decoded (seeking is not exact in every container),
    only the chosen ones are converted.  DatasetError when the file cannot be opened or a frame
    fails to decode before the stream says it ended; ConfigError for bad numbers."""
    for name, value, low in (("every", every, 1), ("start", start, 0)):
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise ConfigError(f"{name} must be an integer >= {low}, got {value!r}")
    if stop is not None and (isinstance(stop, bool) or not isinstance(stop, int) or stop < 0):
        raise ConfigError(f"stop must be a non-negative integer or None, got {stop!r}")
    if Path(path).suffix.lower() in STILL_EXTENSIONS:
        if start == 0 and stop != 0:
            yield Frame(0, 0.0, load_gray(path))
        return
    import cv2

    cap = _open(path)
    fps = float(cap.get(cv2.CAP_PROP_FPS)) or 0.0
    try:
        index = 0
        while stop is None or index < stop:
            if not cap.grab():
                break
            if index >= start and (index - start) % every == 0:
                ok, bgr = cap.retrieve()
                if not ok or bgr is None:
                    raise DatasetError(f"{path}: frame {index} could not be decoded")
                ms = float(cap.get(cv2.CAP_PROP_POS_MSEC))
                time_s = ms / 1000.0 if ms > 0 or index == 0 else (index / fps if fps else 0.0)
                yield Frame(index, time_s, to_gray(bgr))
            index += 1
    finally:
        cap.release()


def _open(path):
    import cv2

    if not Path(path).is_file():
        raise DatasetError(f"video not found: {path}")
    cap = cv2.VideoCapture(os.fspath(path))
    if not cap.isOpened():
        cap.release()
        raise DatasetError(f"{path}: OpenCV cannot open this video (unknown format or codec)")
    check_frame_budget(cap, path)  # frame size from the header, before any decoding
    return cap
