"""Face detection, to get boxes for images that come without them.

``haar``: OpenCV's bundled frontal-face Haar cascade (always available).  ``hog``: dlib's HOG
detector, the one dlib's 68-point model was trained with, so its boxes suit that model best
(needs ``dlib``).  ``auto`` picks ``hog`` when dlib is installed, else ``haar``.
Boxes are dlib's inclusive (left, top, right, bottom).
"""

from __future__ import annotations

import numpy as np

from ..errors import ConfigError, NoFaceError

DETECTORS = ("auto", "haar", "hog")
_cache: dict = {}


def _haar():
    if "haar" not in _cache:
        import cv2

        path = cv2.data.haarcascades + "haarcascade_frontalface_default.xml"
        cascade = cv2.CascadeClassifier(path)
        if cascade.empty():
            raise ConfigError(f"OpenCV's Haar cascade could not be loaded from {path}")
        _cache["haar"] = cascade
    return _cache["haar"]


def _hog():
    if "hog" not in _cache:
        try:
            import dlib
        except ImportError:
            raise ConfigError("the 'hog' detector needs dlib: pip install dlib-bin") from None
        _cache["hog"] = dlib.get_frontal_face_detector()
    return _cache["hog"]


def _dlib_available() -> bool:
    import importlib.util

    return importlib.util.find_spec("dlib") is not None


def detect_faces(gray: np.ndarray, method: str = "auto", *, source: str = "image",
                 upsample: int = 1) -> np.ndarray:
    """Boxes (n, 4) int64 of the faces in a uint8 grayscale image, largest first.

    ``upsample``: how often the HOG detector doubles the image first (1, dlib's examples'
    choice, finds faces down to about 40 pixels; 0 down to about 80 and is 4x faster).
    Raises :class:`NoFaceError` (naming ``source``) when none is found.
    """
    if method not in DETECTORS:
        raise ConfigError(f"detector must be one of {', '.join(DETECTORS)}, got {method!r}")
    if method == "auto":
        method = "hog" if _dlib_available() else "haar"
    if method == "haar":
        found = _haar().detectMultiScale(gray, scaleFactor=1.1, minNeighbors=5, minSize=(20, 20))
        boxes = np.array([(x, y, x + w - 1, y + h - 1) for x, y, w, h in found], dtype=np.int64)
    else:
        found = _hog()(gray, int(upsample))
        boxes = np.array([(r.left(), r.top(), r.right(), r.bottom()) for r in found],
                         dtype=np.int64)
    if len(boxes) == 0:
        raise NoFaceError(f"{source}: no face found by the {method} detector; give a box with "
                          "--box x,y,w,h")
    area = (boxes[:, 2] - boxes[:, 0] + 1) * (boxes[:, 3] - boxes[:, 1] + 1)
    return boxes.reshape(-1, 4)[np.argsort(-area, kind="stable")]
