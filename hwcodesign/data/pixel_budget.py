"""The cost of an image, bounded before it is decoded.

An image file's header says how many pixels it holds, and a small file can hold very many (a
730 KB all-zero PNG of 16000 x 16000 pixels cost 3.3 GB to decode and convert).  Before
decoding, :func:`check_image_budget` refuses a file over :data:`MAX_IMAGE_BYTES` or an image
whose header gives more than :data:`MAX_IMAGE_PIXELS` pixels (read with Pillow, which parses
headers without decoding; a format it does not know is left to OpenCV's own limit).
:func:`check_frame_budget` applies the same bound to a video's frames, from its header.
"""

from __future__ import annotations

import io
import os

from hwcodesign.errors import DatasetError

#: most pixels an image may have (8192 x 8192: a 64 MB grey image, 256 MB as BGRA)
MAX_IMAGE_PIXELS = 1 << 26
#: largest image file read
MAX_IMAGE_BYTES = 256 << 20


_PNG = b"\x89PNG\r\n\x1a\n"
#: JPEG start-of-frame markers (they carry the frame's size): C0-CF but DHT, JPG and DAC
_JPEG_SOF = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}


def _png_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) of a PNG's IHDR chunk, or None."""
    if len(data) < 24 or data[12:16] != b"IHDR":
        return None
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


def _jpeg_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) of a JPEG's first start-of-frame segment, or None."""
    i = 2
    while i + 4 <= len(data):
        if data[i] != 0xFF:
            return None
        marker = data[i + 1]
        if marker == 0xFF:           # fill byte
            i += 1
            continue
        if marker in (0x01, *range(0xD0, 0xD8)):  # no length field
            i += 2
            continue
        length = int.from_bytes(data[i + 2:i + 4], "big")
        if length < 2:
            return None
        if marker in _JPEG_SOF:
            if i + 9 > len(data):
                return None
            return (int.from_bytes(data[i + 7:i + 9], "big"),
                    int.from_bytes(data[i + 5:i + 7], "big"))
        if marker == 0xDA:           # the scan starts before any frame header: malformed
            return None
        i += 2 + length
    return None


def header_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) from an encoded image's header, or None when it cannot be told.  PNG
    and JPEG headers are read here (a few bytes; importing Pillow and its plugins cost a
    short training run 60 ms in every fresh process), any other format with Pillow."""
    if data.startswith(_PNG):
        return _png_size(data)
    if data.startswith(b"\xff\xd8"):
        size = _jpeg_size(data)
        if size is not None:
            return size
    try:
        import warnings

        from PIL import Image
    except ImportError:  # pragma: no cover - Pillow comes with matplotlib
        return None
    ceiling = Image.MAX_IMAGE_PIXELS
    try:
        Image.MAX_IMAGE_PIXELS = None  # Pillow's own bomb check: we judge the size ourselves
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with Image.open(io.BytesIO(data)) as im:  # parses the header only
                return int(im.size[0]), int(im.size[1])
    except Exception:  # not a format Pillow knows: OpenCV decides
        return None
    finally:
        Image.MAX_IMAGE_PIXELS = ceiling


def check_image_budget(data: bytes, source: str | os.PathLike) -> None:
    """DatasetError naming ``source`` when the encoded image ``data`` is over the budget."""
    if len(data) > MAX_IMAGE_BYTES:
        raise DatasetError(f"{source}: {len(data):,} bytes, more than the {MAX_IMAGE_BYTES:,} "
                           "an image file may have")
    size = header_size(data)
    if size is not None and size[0] * size[1] > MAX_IMAGE_PIXELS:
        raise DatasetError(f"{source}: {size[0]:,} x {size[1]:,} pixels, more than the "
                           f"{MAX_IMAGE_PIXELS:,} an image may have (scale it down first)")


def check_frame_budget(capture, source: str | os.PathLike) -> None:
    """DatasetError naming ``source`` when the frames of the opened OpenCV video ``capture``
    are, by its header, over :data:`MAX_IMAGE_PIXELS`; the capture is released first."""
    import cv2

    width = int(capture.get(cv2.CAP_PROP_FRAME_WIDTH) or 0)
    height = int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT) or 0)
    if width * height > MAX_IMAGE_PIXELS:
        capture.release()
        raise DatasetError(f"{source}: frames of {width:,} x {height:,} pixels, more than the "
                           f"{MAX_IMAGE_PIXELS:,} a frame may have (scale the video down first)")
