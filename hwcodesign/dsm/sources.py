"""Where frames come from, each with its timestamp in seconds: a video file, a camera or a
folder of images.

- video (anything OpenCV's FFmpeg reads): the container's timestamp of each frame
  (``CAP_PROP_POS_MSEC``), or ``index / fps`` with ``fps`` given, or when the container gives
  none (a timestamp that does not increase is replaced by the previous one plus one frame at
  the container's rate);
- camera N: the time since the first frame (monotonic clock), or ``index / fps``;
- folder: the images (.png, .jpg, .jpeg, .bmp) in name order at ``fps`` (default 30).

A missing, empty, corrupt or zero-frame input is a :class:`~hwcodesign.errors.DatasetError`
(no camera: :class:`~hwcodesign.errors.ConfigError`), raised when the source is opened; a video
that stops decoding early ends there, and :attr:`FrameSource.warning` says so.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..data.pixel_budget import check_frame_budget, check_image_budget
from ..errors import ConfigError, DatasetError

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp")
DEFAULT_FOLDER_FPS = 30.0


@dataclass
class Frame:
    """One decoded frame: its index from 0, its time (s), the BGR image and its grey version
    (OpenCV's luma conversion; every landmark backend gets the same grey pixels)."""

    index: int
    t: float
    bgr: np.ndarray
    gray: np.ndarray


def _gray(bgr: np.ndarray) -> np.ndarray:
    import cv2

    if bgr.ndim == 2:
        return np.ascontiguousarray(bgr)
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)


class FrameSource:
    """Iterate to get :class:`Frame` objects; ``fps`` (nominal), ``size`` (width, height),
    ``frame_count`` (None when unknown), ``name`` and ``kind`` describe the input."""

    kind = "source"

    def __init__(self):
        self.warning: str | None = None
        self.fps: float | None = None
        self.size: tuple[int, int] = (0, 0)
        self.frame_count: int | None = None
        self.name = ""

    def __iter__(self) -> Iterator[Frame]:
        raise NotImplementedError

    def close(self) -> None:
        """Release the input."""

    def describe(self) -> dict:
        """The source for the session header."""
        return {"kind": self.kind, "name": self.name, "fps": self.fps,
                "width": self.size[0], "height": self.size[1], "frames": self.frame_count}


class VideoSource(FrameSource):
    """A video file read with OpenCV (see the module notes for the timestamps)."""

    kind = "video"

    def __init__(self, path: str | os.PathLike, fps: float | None = None,
                 max_frames: int | None = None):
        import cv2

        super().__init__()
        self.path = Path(path)
        self.name = str(self.path)
        if not self.path.is_file():
            raise DatasetError(f"video file not found: {self.path}")
        if self.path.stat().st_size == 0:
            raise DatasetError(f"video file is empty: {self.path}")
        self._cap = cv2.VideoCapture(str(self.path))
        if not self._cap.isOpened():
            raise DatasetError(f"cannot open video {self.path}: not a video OpenCV can decode "
                               "(corrupt, or no frames)")
        check_frame_budget(self._cap, self.path)  # frame size from the header, not decoded
        ok, first = self._cap.read()
        if not ok or first is None:
            self._cap.release()
            raise DatasetError(f"video {self.path} has no decodable frame (corrupt, truncated "
                               "or zero frames)")
        self._first = first
        self._forced_fps = fps
        container_fps = float(self._cap.get(cv2.CAP_PROP_FPS) or 0.0)
        self.fps = float(fps) if fps else (container_fps if container_fps > 0 else None)
        count = int(self._cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        self.frame_count = count if count > 0 else None
        self.size = (int(first.shape[1]), int(first.shape[0]))
        self.max_frames = max_frames

    def __iter__(self) -> Iterator[Frame]:
        import cv2

        step = 1.0 / self.fps if self.fps else 1.0 / 30.0
        index, last_t, image = 0, None, self._first
        while image is not None:
            if self.max_frames is not None and index >= self.max_frames:
                break
            if self._forced_fps:
                t = index / self._forced_fps
            else:
                t = float(self._cap.get(cv2.CAP_PROP_POS_MSEC)) / 1000.0
                if last_t is not None and not t > last_t:
                    t = last_t + step
            last_t = t
            yield Frame(index, t, image, _gray(image))
            index += 1
            ok, image = self._cap.read()
            if not ok:
                image = None
        # the container's count is an estimate (duration x rate): only a clear shortfall counts
        if self.frame_count and index < 0.9 * self.frame_count and (
                self.max_frames is None or index < self.max_frames):
            self.warning = (f"{self.path}: decoding stopped after {index} of about "
                            f"{self.frame_count} frames the container announces (truncated "
                            "or corrupt)")
        self.close()

    def close(self) -> None:
        self._cap.release()


class CameraSource(FrameSource):
    """Camera ``index`` through OpenCV; ConfigError when it cannot be opened."""

    kind = "camera"

    def __init__(self, index: int, fps: float | None = None, max_frames: int | None = None):
        import cv2

        super().__init__()
        self.name = f"camera {index}"
        level = cv2.utils.logging.getLogLevel()
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)  # our message instead
        try:
            self._cap = cv2.VideoCapture(int(index))
            ok, first = (self._cap.read() if self._cap.isOpened() else (False, None))
        finally:
            cv2.utils.logging.setLogLevel(level)
        if not ok or first is None:
            self._cap.release()
            raise ConfigError(f"camera {index} cannot be opened (no camera with that index, "
                              "or it is in use)")
        self._first, self._forced_fps, self.max_frames = first, fps, max_frames
        self.fps = float(fps) if fps else None
        self.size = (int(first.shape[1]), int(first.shape[0]))

    def __iter__(self) -> Iterator[Frame]:
        start, index, image = time.monotonic(), 0, self._first
        while image is not None and (self.max_frames is None or index < self.max_frames):
            t = index / self._forced_fps if self._forced_fps else time.monotonic() - start
            yield Frame(index, t, image, _gray(image))
            index += 1
            ok, image = self._cap.read()
            if not ok:
                self.warning = f"{self.name}: the camera stopped delivering frames"
                image = None
        self.close()

    def close(self) -> None:
        self._cap.release()


class FolderSource(FrameSource):
    """The images of a folder, in name order, at ``fps`` frames per second."""

    kind = "folder"

    def __init__(self, folder: str | os.PathLike, fps: float | None = None,
                 max_frames: int | None = None):
        super().__init__()
        self.folder = Path(folder)
        self.name = str(self.folder)
        self.files = sorted(p for p in self.folder.iterdir()
                            if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
        if not self.files:
            raise DatasetError(f"folder {self.folder} holds no images ("
                               f"{', '.join(IMAGE_SUFFIXES)})")
        if max_frames is not None:
            self.files = self.files[:max_frames]
        self.fps = float(fps) if fps else DEFAULT_FOLDER_FPS
        self.frame_count = len(self.files)
        first = self._read(self.files[0])
        self.size = (int(first.shape[1]), int(first.shape[0]))

    @staticmethod
    def _read(path: Path) -> np.ndarray:
        import cv2

        data = np.fromfile(path, dtype=np.uint8) if path.stat().st_size else np.zeros(0, np.uint8)
        check_image_budget(data.tobytes(), path)  # pixels from the header, before decoding
        image = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
        if image is None:
            raise DatasetError(f"cannot decode image {path}")
        return image

    def __iter__(self) -> Iterator[Frame]:
        for index, path in enumerate(self.files):
            image = self._read(path)
            yield Frame(index, index / self.fps, image, _gray(image))


def open_source(video: str | os.PathLike | None = None, *, camera: int | None = None,
                fps: float | None = None, max_frames: int | None = None) -> FrameSource:
    """The source of a session: ``camera`` N, or ``video`` (a video file or a folder of
    frames).  ``fps`` fixes the timestamps to ``index / fps``; ``max_frames`` stops early."""
    if fps is not None and not (fps > 0 and np.isfinite(fps)):
        raise ConfigError(f"--fps must be a number > 0, got {fps!r}")
    if max_frames is not None and max_frames < 1:
        raise ConfigError(f"--max-frames must be at least 1, got {max_frames!r}")
    if camera is not None:
        if video is not None:
            raise ConfigError("give a video (or folder) or --camera N, not both")
        return CameraSource(camera, fps, max_frames)
    if video is None:
        raise ConfigError("give a video file, a folder of frames or --camera N")
    path = Path(video)
    if path.is_dir():
        return FolderSource(path, fps, max_frames)
    return VideoSource(path, fps, max_frames)
