"""The annotated video (``--video``): every frame with its face box, the landmarks, the eye and
mouth hulls, the measured values and a red banner with the alarms that are on.

Written with OpenCV's ``VideoWriter`` (``mp4v`` for .mp4/.mov/.m4v, ``MJPG`` for .avi) at the
source's frame rate, to a temporary file beside the target that replaces it when the session
ends; a failed session removes it.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

import numpy as np

from ..errors import ConfigError, ExportError
from .jsonl import set_default_mode
from .metrics import INNER_MOUTH, LEFT_EYE, RIGHT_EYE

_CODECS = {".mp4": "mp4v", ".mov": "mp4v", ".m4v": "mp4v", ".avi": "MJPG"}
GREEN, RED, YELLOW, WHITE, CYAN = (0, 200, 0), (0, 0, 230), (0, 220, 255), (255, 255, 255), \
    (255, 220, 0)


def draw(image: np.ndarray, record: dict, landmarks: np.ndarray | None) -> np.ndarray:
    """``image`` (BGR, drawn on in place and returned) with the frame's annotations."""
    import cv2

    height, width = image.shape[:2]
    thick = max(1, width // 640)
    if record["box"] is not None:
        left, top, right, bottom = record["box"]
        cv2.rectangle(image, (left, top), (right, bottom), GREEN, thick)
    if landmarks is not None:
        pts = np.round(landmarks).astype(np.int32)
        for x, y in pts:
            cv2.circle(image, (int(x), int(y)), thick, CYAN, -1, cv2.LINE_AA)
        for index, color in ((LEFT_EYE, YELLOW), (RIGHT_EYE, YELLOW), (INNER_MOUTH, GREEN)):
            hull = cv2.convexHull(pts[index])
            cv2.polylines(image, [hull], True, color, thick, cv2.LINE_AA)
    scale = 0.45 * max(1.0, width / 640)

    def fmt(v, f):
        return "-" if v is None else format(v, f)

    p = record["perclos"]
    lines = [f"t {record['t']:.2f}s  faces {record['faces']}  eyes {record['eye_state']}",
             f"EAR {fmt(record['ear'], '.3f')}  MAR {fmt(record['mar'], '.3f')}",
             f"yaw {fmt(record['yaw'], '+.0f')}  pitch {fmt(record['pitch'], '+.0f')}  "
             f"roll {fmt(record['roll'], '+.0f')}",
             f"PERCLOS {fmt(p['ear'] and 100 * p['ear'], '.1f')}%"
             f"{'' if p['valid'] else ' (filling)'}  blinks {record['blinks']}  "
             f"yawns {record['yawns']}"]
    y = int(22 * scale / 0.45)
    for line in lines:
        cv2.putText(image, line, (8, y), cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0),
                    thick + 2, cv2.LINE_AA)
        cv2.putText(image, line, (8, y), cv2.FONT_HERSHEY_SIMPLEX, scale, WHITE, thick,
                    cv2.LINE_AA)
        y += int(20 * scale / 0.45)
    if record["alarms"]:
        bar = int(34 * scale / 0.45)
        cv2.rectangle(image, (0, height - bar), (width, height), RED, -1)
        cv2.putText(image, "ALERT: " + ", ".join(record["alarms"]), (8, height - bar // 3),
                    cv2.FONT_HERSHEY_SIMPLEX, scale * 1.3, WHITE, thick + 1, cv2.LINE_AA)
    return image


class VideoSink:
    """A session sink writing the annotated video ``path`` (see the module notes)."""

    def __init__(self, path: str | os.PathLike, fps: float | None, size: tuple[int, int]):
        import cv2

        self.path = Path(path)
        codec = _CODECS.get(self.path.suffix.lower())
        if codec is None:
            raise ConfigError(f"--video {self.path}: give a .mp4, .mov, .m4v or .avi file")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=self.path.parent, prefix=f".{self.path.stem}.",
                                   suffix=self.path.suffix)  # the suffix picks the container
        os.close(fd)
        self._tmp = Path(tmp)
        set_default_mode(self._tmp)
        self._writer = cv2.VideoWriter(str(self._tmp), cv2.VideoWriter_fourcc(*codec),
                                       float(fps or 30.0), tuple(size))
        if not self._writer.isOpened():
            self._tmp.unlink(missing_ok=True)
            raise ExportError(f"cannot write video {self.path} (OpenCV has no {codec} encoder "
                              "here)")
        self.size = tuple(size)

    def header(self, record: dict) -> None:
        """Nothing: the video starts with the first frame."""

    def frame(self, record: dict, frame, track, metrics) -> None:
        """Annotate a copy of the frame and append it."""
        import cv2

        image = frame.bgr.copy() if frame.bgr.ndim == 3 else cv2.cvtColor(frame.bgr,
                                                                          cv2.COLOR_GRAY2BGR)
        if (image.shape[1], image.shape[0]) != self.size:
            image = cv2.resize(image, self.size)
        self._writer.write(draw(image, record, track.landmarks))

    def close(self, summary: dict) -> None:
        """Finish the file and put it in place."""
        self._writer.release()
        os.replace(self._tmp, self.path)

    def abort(self) -> None:
        """Drop the temporary file."""
        self._writer.release()
        with contextlib.suppress(FileNotFoundError):
            self._tmp.unlink()
