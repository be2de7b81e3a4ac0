"""Face detectors for the monitor, one interface: ``detect(gray, bgr) -> boxes`` (n, 4) int64,
dlib's inclusive (left, top, right, bottom), largest first, empty when there is no face.

- ``haar``: OpenCV's bundled frontal-face Haar cascade (always there);
- ``hog``: dlib's HOG detector, the one dlib's 68-point model was trained with (needs dlib);
- ``mtcnn``: :class:`~hwcodesign.dsm.mtcnn.MtcnnDetector` (needs torch and the MTCNN weights;
  any stage may be a codebook-compressed checkpoint);
- ``auto``: ``hog`` when dlib is installed, else ``haar``.

Haar and MTCNN ignore faces smaller than ``min_face`` pixels (of the image they are given), which
also keeps them fast: a driver's face fills a good part of the frame; HOG finds faces of 80
pixels and more.
"""

from __future__ import annotations

import importlib.util

import numpy as np

from ..errors import ConfigError

DETECTORS = ("auto", "haar", "hog", "mtcnn")


def _largest_first(boxes: np.ndarray) -> np.ndarray:
    boxes = np.asarray(boxes, dtype=np.int64).reshape(-1, 4)
    area = (boxes[:, 2] - boxes[:, 0] + 1) * (boxes[:, 3] - boxes[:, 1] + 1)
    return boxes[np.argsort(-area, kind="stable")]


class HaarDetector:
    """OpenCV's frontal-face Haar cascade."""

    name = "haar"

    def __init__(self, min_face: float = 40.0):
        import cv2

        path = cv2.data.haarcascades + "haarcascade_frontalface_default.xml"
        self._cascade = cv2.CascadeClassifier(path)
        if self._cascade.empty():
            raise ConfigError(f"OpenCV's Haar cascade could not be loaded from {path}")
        self.min_face = max(20, int(min_face))

    def describe(self) -> dict:
        """The detector for the session header."""
        return {"name": self.name, "min_face": self.min_face}

    def detect(self, gray: np.ndarray, bgr: np.ndarray | None = None) -> np.ndarray:
        """Boxes of the faces in ``gray`` (module notes)."""
        found = self._cascade.detectMultiScale(gray, scaleFactor=1.1, minNeighbors=5,
                                               minSize=(self.min_face, self.min_face))
        return _largest_first([(x, y, x + w - 1, y + h - 1) for x, y, w, h in found])


class HogDetector:
    """dlib's HOG face detector; with ``upsample`` 0 (the default) it finds faces of about 80
    pixels and more, each upsampling halves that and costs about 4x the time."""

    name = "hog"

    def __init__(self, upsample: int = 0):
        try:
            import dlib
        except ImportError:
            raise ConfigError("the 'hog' detector needs dlib: pip install dlib-bin") from None
        self._detector = dlib.get_frontal_face_detector()
        self.upsample = int(upsample)

    def describe(self) -> dict:
        """The detector for the session header."""
        return {"name": self.name, "upsample": self.upsample}

    def detect(self, gray: np.ndarray, bgr: np.ndarray | None = None) -> np.ndarray:
        """Boxes of the faces in ``gray`` (module notes)."""
        found = self._detector(gray, self.upsample)
        return _largest_first([(r.left(), r.top(), r.right(), r.bottom()) for r in found])


def make_detector(name: str = "auto", *, min_face: float = 40.0, mtcnn_weights=None,
                  mtcnn_checkpoints=None):
    """The detector ``name`` (one of :data:`DETECTORS`) for faces of at least ``min_face``
    pixels; ``mtcnn_weights`` / ``mtcnn_checkpoints`` as :class:`MtcnnDetector` takes them."""
    if name not in DETECTORS:
        raise ConfigError(f"detector must be one of {', '.join(DETECTORS)}, got {name!r}")
    if mtcnn_checkpoints and name != "mtcnn":
        raise ConfigError("MTCNN checkpoints need --detector mtcnn")
    if name == "auto":
        name = "hog" if importlib.util.find_spec("dlib") is not None else "haar"
    if name == "haar":
        return HaarDetector(min_face)
    if name == "hog":
        return HogDetector()
    from .mtcnn import MtcnnDetector

    return MtcnnDetector(weights_dir=mtcnn_weights, checkpoints=mtcnn_checkpoints,
                         min_face=max(12.0, min_face))
