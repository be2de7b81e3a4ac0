"""The binary files of an ERT HLS project's ``tb_data/``, written and read here (all
little-endian):

- ``faces.bin``: ``b"HWCFACE1"``, u32 n_images, u32 n_faces, then per image u32 width, u32
  height, u32 n_boxes, n_boxes x 4 i32 (left, top, right, bottom), width*height u8 pixels.
- ``expected.bin`` / ``output.bin``: ``b"HWCLMRK1"``, u32 n_faces, u32 n_values (2N), then
  n_faces x n_values i32 (x0, y0, x1, y1, ... Q out_frac).
The model image ``model.bin`` and the leaf rows ``leaves.bin`` are :mod:`.ert_layout`'s.  Here
too: the testbench faces, :func:`default_tb_faces` (the bundled demo image's real faces and
synthetic edge cases), :func:`check_faces` of a user's, and :func:`read_faces`.
"""

from __future__ import annotations

import os
import struct
from pathlib import Path

import numpy as np

from ..errors import ExportError

FACES_MAGIC, LANDMARKS_MAGIC = b"HWCFACE1", b"HWCLMRK1"

_INT32 = (-(1 << 31), (1 << 31) - 1)


def write_faces(faces: list[tuple[np.ndarray, np.ndarray]]) -> bytes:
    """``faces.bin`` for a list of (uint8 (H, W) image, (B, 4) int boxes)."""
    parts = [FACES_MAGIC, struct.pack("<II", len(faces), sum(len(b) for _, b in faces))]
    for image, boxes in faces:
        h, w = image.shape
        parts.append(struct.pack("<III", w, h, len(boxes)))
        parts.append(np.ascontiguousarray(boxes, dtype="<i4").tobytes())
        parts.append(np.ascontiguousarray(image, dtype=np.uint8).tobytes())
    return b"".join(parts)


def read_faces(path: str | os.PathLike) -> list[tuple[np.ndarray, np.ndarray]]:
    """The (uint8 image, (B, 4) int64 boxes) pairs of a ``faces.bin`` file."""
    p = Path(path)
    data = p.read_bytes()
    if len(data) < 16 or data[:8] != FACES_MAGIC:
        raise ExportError(f"{p}: not a hwcodesign face file")
    n_images, _ = struct.unpack_from("<II", data, 8)
    pos, out = 16, []
    try:
        for _ in range(n_images):
            w, h, n_boxes = struct.unpack_from("<III", data, pos)
            pos += 12
            boxes = np.frombuffer(data, "<i4", 4 * n_boxes, pos).reshape(-1, 4)
            pos += 16 * n_boxes
            image = np.frombuffer(data, np.uint8, w * h, pos).reshape(h, w)
            pos += w * h
            out.append((image.copy(), boxes.astype(np.int64)))
    except (struct.error, ValueError):
        raise ExportError(f"{p}: truncated") from None
    if pos != len(data):
        raise ExportError(f"{p}: {len(data) - pos} bytes after the last image")
    return out


def write_landmarks(landmarks: np.ndarray) -> bytes:
    """``expected.bin`` for (F, N, 2) int32 landmarks."""
    lm = np.asarray(landmarks)
    f = lm.shape[0]
    flat = lm.reshape(f, -1)
    return (LANDMARKS_MAGIC + struct.pack("<II", f, flat.shape[1])
            + np.ascontiguousarray(flat, dtype="<i4").tobytes())


def read_landmarks(path: str | os.PathLike, n_landmarks: int | None = None) -> np.ndarray:
    """(F, N, 2) int32 landmarks from an ``expected.bin`` / ``output.bin`` file."""
    p = Path(path)
    data = p.read_bytes()
    if len(data) < 16 or data[:8] != LANDMARKS_MAGIC:
        raise ExportError(f"{p}: not a hwcodesign landmark file")
    f, n_values = struct.unpack_from("<II", data, 8)
    if n_values % 2 or len(data) != 16 + 4 * f * n_values:
        raise ExportError(f"{p}: truncated or inconsistent ({f} faces x {n_values} values)")
    if n_landmarks is not None and n_values != 2 * n_landmarks:
        raise ExportError(f"{p}: holds {n_values // 2} landmarks per face, expected "
                          f"{n_landmarks}")
    return np.frombuffer(data, dtype="<i4", offset=16).astype(np.int32).reshape(f, -1, 2)


#: the three faces of the bundled demo image (models/demo/faces.jpg, dlib's 2008_002506.jpg),
#: (left, top, right, bottom) as dlib's testing.xml boxes them
DEMO_FACES = ((329, 78, 437, 186), (224, 95, 314, 185), (125, 65, 214, 155))


def demo_faces() -> list[tuple[np.ndarray, np.ndarray]]:
    """The real faces of the bundled demo image: [(grey image, (3, 4) boxes)]."""
    from ..data import load_gray
    from ..resources import bundled

    image = load_gray(bundled("models") / "demo" / "faces.jpg")
    return [(image, np.array(DEMO_FACES, np.int64))]


def default_tb_faces(seed: int = 2024) -> list[tuple[np.ndarray, np.ndarray]]:
    """The default testbench: the real faces of the bundled demo image (:func:`demo_faces`),
    then deterministic edge cases -- random images with boxes inside, partly and wholly
    outside the image, huge and degenerate, and 1x1 and 2x2 images."""
    rng = np.random.default_rng(seed)
    big = rng.integers(0, 256, (40, 56), dtype=np.uint8)
    return demo_faces() + [
        (big, np.array([[8, 6, 40, 34], [-12, -9, 20, 25], [30, 20, 75, 60],
                        [100, 90, 140, 150], [-3000, -2000, 4000, 5000]], np.int64)),
        (rng.integers(0, 256, (1, 1), dtype=np.uint8), np.array([[0, 0, 0, 0], [-1, -1, 1, 1]])),
        (rng.integers(0, 256, (2, 2), dtype=np.uint8), np.array([[0, 0, 1, 1], [-3, 0, 5, 2]])),
    ]


def check_faces(tb_faces) -> list[tuple[np.ndarray, np.ndarray]]:
    if not isinstance(tb_faces, (list, tuple)):
        raise ExportError("tb_faces must be a list of (uint8 grey image, boxes) pairs, got "
                          f"{type(tb_faces).__name__}")
    out = []
    for i, item in enumerate(tb_faces):
        try:
            image, boxes = item
        except (TypeError, ValueError):
            raise ExportError(f"tb_faces[{i}] must be an (image, boxes) pair") from None
        image = np.asarray(image)
        if image.dtype != np.uint8 or image.ndim != 2:
            raise ExportError(f"tb_faces[{i}]: the image must be uint8 grey (H, W), got "
                              f"{image.dtype} {image.shape}")
        if max(image.shape) > _INT32[1]:
            raise ExportError(f"tb_faces[{i}]: the image is too large for int width/height")
        b = np.asarray(boxes)
        if b.size == 0:
            b = np.zeros((0, 4), np.int64)
        if b.dtype.kind not in "iu" or b.ndim not in (1, 2) or b.shape[-1] != 4:
            raise ExportError(f"tb_faces[{i}]: boxes must be integers (left, top, right, "
                              f"bottom), one box or (B, 4), got {b.dtype} {b.shape}")
        b = b.reshape(-1, 4)
        if b.size and (int(b.min()) < _INT32[0] or int(b.max()) > _INT32[1]):
            raise ExportError(f"tb_faces[{i}]: box coordinates must fit int32 (the kernel's "
                              "int arguments)")
        out.append((image, b.astype(np.int64)))
    if not sum(len(b) for _, b in out):
        raise ExportError("tb_faces holds no face: the testbench needs at least one box")
    return out
