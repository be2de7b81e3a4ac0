"""Image loading that reproduces the pixels dlib's Python loaders give.

dlib turns colour into grey with the integer mean of the three channels, ``(r + g + b) // 3``
(no luma weights), and composites an alpha channel onto black.  These rules were measured
against ``dlib.load_grayscale_image`` / ``dlib.load_rgb_image`` (dlib 20.0) and are exact:

* RGB -> grey: ``(r + g + b) // 3``.
* RGBA -> grey: ``((r + g + b) // 3) * a // 255``.
* RGBA -> RGB: each channel ``c`` if ``a == 255`` else ``(c * a) >> 8``.
* grey + alpha PNG: the alpha channel is ignored.
* 16-bit grey: clamped to 255.  16-bit colour: only the low byte of each channel is kept (a
  dlib quirk, reproduced so that both tools see the same pixels).
* No EXIF orientation is applied.

Decoding is OpenCV's.  PNG decodes identically; JPEG decoders can differ (OpenCV uses
libjpeg-turbo, dlib its own libjpeg): on 4:4:4 JPEGs a handful of pixels differ by 1, on
chroma-subsampled (4:2:0) JPEGs the chroma upsampling differs and grey pixels differ by a few
levels (about 0.1-0.2 on average).  The grey conversion itself is exact.  Where the very
pixels dlib sees matter (reproducing ``dlib.test_shape_predictor`` to the last bit on
subsampled JPEGs), ``decoder="dlib"`` decodes with dlib's own loader, dlib being installed.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from hwcodesign.data.pixel_budget import check_image_budget
from hwcodesign.errors import ConfigError, DatasetError

__all__ = ["DECODERS", "load_gray", "load_rgb", "to_gray", "to_rgb"]

#: Image decoders: OpenCV (the default), or dlib's own loader for its exact JPEG pixels.
DECODERS = ("opencv", "dlib")

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PNG_GRAY_ALPHA = 4  # IHDR colour type


def _cv2():
    try:
        import cv2
    except ImportError as e:  # pragma: no cover - opencv is a hard dependency
        raise DatasetError(f"OpenCV (cv2) is needed to read images: {e}") from e
    return cv2


def _decode(path: str | os.PathLike) -> np.ndarray:
    """Decode ``path`` to a uint8 array: (H, W) grey, (H, W, 3) BGR or (H, W, 4) BGRA."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise DatasetError(f"image file not found: {p}") from None
    except OSError as e:
        raise DatasetError(f"cannot read image {p}: {e.strerror or e}") from None
    if not data:
        raise DatasetError(f"image file is empty: {p}")
    check_image_budget(data, p)  # pixels from the header, before decoding
    cv2 = _cv2()
    img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise DatasetError(f"cannot decode image {p}: not a supported or intact image file")
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[:, :, 0]
    gray_alpha = (
        data.startswith(_PNG_SIGNATURE) and len(data) > 25 and data[25] == _PNG_GRAY_ALPHA
    )
    if img.dtype == np.uint16:
        if img.ndim == 2 or gray_alpha:
            plane = img if img.ndim == 2 else img[:, :, 0]
            return np.minimum(plane, 255).astype(np.uint8)
        img = (img & 0xFF).astype(np.uint8)
    elif img.dtype != np.uint8:
        raise DatasetError(f"unsupported pixel type {img.dtype} in image {p} (8 or 16 bit only)")
    if gray_alpha and img.ndim == 3:
        return np.ascontiguousarray(img[:, :, 0])
    if img.ndim == 3 and img.shape[2] not in (3, 4):
        raise DatasetError(f"unsupported channel count {img.shape[2]} in image {p}")
    return img


def _check_array(image: np.ndarray) -> np.ndarray:
    a = np.asarray(image)
    if a.dtype != np.uint8:
        raise DatasetError(f"expected a uint8 image array, got dtype {a.dtype}")
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[:, :, 0]
    if not (a.ndim == 2 or (a.ndim == 3 and a.shape[2] in (3, 4))):
        raise DatasetError(f"expected an (H, W), (H, W, 3) or (H, W, 4) image, got shape {a.shape}")
    return a


def to_gray(image: np.ndarray) -> np.ndarray:
    """Convert an in-memory uint8 image to grey with dlib's rule.

    Accepts (H, W) grey, (H, W, 3) colour or (H, W, 4) colour + alpha (alpha last).  The
    rule is symmetric in the colour channels, so RGB and BGR (OpenCV) order give the same
    result.  Returns a new C-contiguous (H, W) uint8 array.
    """
    a = _check_array(image)
    if a.ndim == 2:
        return np.array(a, dtype=np.uint8, copy=True, order="C")
    out = np.empty(a.shape[:2], dtype=np.uint8)
    rows = max(1, (1 << 20) // max(1, a.shape[1]))  # a block of rows at a time: the wide
    for r in range(0, a.shape[0], rows):            # temporaries stay ~1 M pixels
        block = a[r:r + rows]
        c = block[:, :, :3].astype(np.uint16)
        mean = (c[:, :, 0] + c[:, :, 1] + c[:, :, 2]) // 3
        if a.shape[2] == 4:
            alpha = block[:, :, 3].astype(np.uint32)
            mean = mean.astype(np.uint32) * alpha // 255
        out[r:r + rows] = mean
    return out


def to_rgb(image: np.ndarray, *, bgr: bool = False) -> np.ndarray:
    """Convert an in-memory uint8 image to (H, W, 3) RGB with dlib's rules.

    Grey is replicated; alpha (4th channel) is composited onto black as dlib does.  Pass
    ``bgr=True`` for OpenCV channel order (BGR / BGRA); the default is RGB / RGBA.
    """
    a = _check_array(image)
    if a.ndim == 2:
        return np.repeat(a[:, :, None], 3, axis=2)
    rgb = a[:, :, 2::-1] if bgr else a[:, :, :3]
    if a.shape[2] == 4:
        alpha = a[:, :, 3:4].astype(np.uint16)
        blended = ((rgb.astype(np.uint16) * alpha) >> 8).astype(np.uint8)
        rgb = np.where(alpha == 255, rgb, blended)
    return np.ascontiguousarray(rgb, dtype=np.uint8)


def _decode_with_dlib(path: str | os.PathLike) -> np.ndarray:
    """RGB pixels exactly as dlib's loader decodes them (dlib must be installed)."""
    try:
        import dlib
    except ImportError:
        raise ConfigError("decoder 'dlib' needs dlib: pip install dlib-bin") from None
    p = Path(path)
    if not p.is_file():
        raise DatasetError(f"image file not found: {p}")
    try:
        return np.asarray(dlib.load_rgb_image(str(p)))
    except RuntimeError as e:
        raise DatasetError(f"cannot decode image {p}: {e}") from None


def _check_decoder(decoder: str) -> None:
    if decoder not in DECODERS:
        raise ConfigError(f"image decoder must be one of {', '.join(DECODERS)}, got {decoder!r}")


def load_gray(path: str | os.PathLike, decoder: str = "opencv") -> np.ndarray:
    """Load an image as (H, W) uint8 grey, the pixels ``dlib.load_grayscale_image`` gives
    (exactly so with ``decoder="dlib"``; see the module notes on JPEG decoders).

    Raises DatasetError naming the path when the file is missing or cannot be decoded.
    """
    _check_decoder(decoder)
    if decoder == "dlib":
        return to_gray(_decode_with_dlib(path))
    return to_gray(_decode(path))


def load_rgb(path: str | os.PathLike, decoder: str = "opencv") -> np.ndarray:
    """Load an image as (H, W, 3) uint8 RGB, the pixels ``dlib.load_rgb_image`` gives
    (exactly so with ``decoder="dlib"``).

    Raises DatasetError naming the path when the file is missing or cannot be decoded.
    """
    _check_decoder(decoder)
    if decoder == "dlib":
        return to_rgb(_decode_with_dlib(path))
    return to_rgb(_decode(path), bgr=True)
