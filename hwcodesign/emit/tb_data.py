"""The binary files of an ERT HLS project's ``tb_data/``, written and read here (all
little-endian):

- ``faces.bin``: ``b"HWCFACE1"``, u32 n_images, u32 n_faces, then per image u32 width, u32
  height, u32 n_boxes, n_boxes x 4 i32 (left, top, right, bottom), width*height u8 pixels.
- ``expected.bin`` / ``output.bin``: ``b"HWCLMRK1"``, u32 n_faces, u32 n_values (2N), then
  n_faces x n_values i32 (x0, y0, x1, y1, ... Q out_frac).
- ``leaves.bin``: ``b"HWCLEAF1"``, u32 bytes per value (1, 2 or 4), u32 count, then count
  signed values: every cascade's leaves in order, leaf-major (leaf l of every tree, then leaf
  l + 1), tree, coordinate.  Leaf-major puts the rows that one cascade reads in fewer memory
  pages than tree-major (each tree's leaf rows side by side) would: on dlib's 68-point model
  and the shared faces, a cascade's 500 rows touch 342 4-KiB pages on average instead of 449.

and the testbench faces: :func:`default_tb_faces`, and :func:`check_faces` of a user's.
"""

from __future__ import annotations

import os
import struct
from pathlib import Path

import numpy as np

from ..bitwidth import container_bytes
from ..errors import ExportError
from ..quantize.fixed_ert import FixedERT
from .tree_padding import padded_cascade
from .tree_padding import padded_trees as padded_trees  # re-exported: the kernel's tree count

FACES_MAGIC, LANDMARKS_MAGIC, LEAVES_MAGIC = b"HWCFACE1", b"HWCLMRK1", b"HWCLEAF1"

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


def leaf_table(fixed: FixedERT, trees_in_parallel: int = 1) -> np.ndarray:
    """Every cascade's leaves (padded to ``trees_in_parallel``) as one flat int64 array:
    cascade, leaf, tree, coordinate (leaf-major; the kernel reads the row of tree t's leaf l of
    a cascade at ``C<c>_LEAF_OFFSET + (l * TREES + t) * 2N``)."""
    return np.concatenate([padded_cascade(c, trees_in_parallel)[2].transpose(1, 0, 2).reshape(-1)
                           for c in fixed.cascades]).astype(np.int64)


def write_leaves(fixed: FixedERT, trees_in_parallel: int = 1) -> bytes:
    """``leaves.bin``: the leaf table a 'ddr' kernel reads through its ``leaves`` port."""
    size = container_bytes(fixed.spec.leaf_bits)  # leaf_bits <= 24: 1, 2 or 4
    table = leaf_table(fixed, trees_in_parallel)
    return (LEAVES_MAGIC + struct.pack("<II", size, len(table))
            + table.astype(f"<i{size}").tobytes())


def read_leaves(path: str | os.PathLike) -> np.ndarray:
    """The int64 leaf table of a ``leaves.bin`` file."""
    p = Path(path)
    data = p.read_bytes()
    if len(data) < 16 or data[:8] != LEAVES_MAGIC:
        raise ExportError(f"{p}: not a hwcodesign leaf table")
    size, count = struct.unpack_from("<II", data, 8)
    if size not in (1, 2, 4) or len(data) != 16 + size * count:
        raise ExportError(f"{p}: truncated or inconsistent leaf table")
    return np.frombuffer(data, dtype=f"<i{size}", offset=16).astype(np.int64)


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
