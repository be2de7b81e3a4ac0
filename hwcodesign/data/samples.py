"""The in-memory form of one annotated face, shared by every dataset loader.

Conventions (the same as dlib's, so that data round-trips through dlib unchanged):

* A box is ``(left, top, right, bottom)`` in integer pixels with *inclusive* right and bottom
  edges, like ``dlib.rectangle``: a box ``width`` pixels wide has ``right = left + width - 1``.
* Landmarks are a float64 ``(N, 2)`` array of ``(x, y)`` image coordinates with the origin at the
  centre of the top-left pixel.  A part that is not annotated is a row of NaN.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hwcodesign.errors import DatasetError

__all__ = [
    "Box",
    "FaceSample",
    "box_around_points",
    "box_from_xywh",
    "box_to_xywh",
    "find_image_beside",
    "group_by_image",
]

IMAGE_SUFFIXES = (".jpg", ".png", ".jpeg", ".JPG", ".PNG", ".JPEG")

Box = tuple[int, int, int, int]


def _as_int(value, what: str) -> int:
    if isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{what} must be an integer, got {value!r}")
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)) and float(value).is_integer():
        return int(value)
    raise ValueError(f"{what} must be an integer, got {value!r}")


def box_from_xywh(x: int, y: int, w: int, h: int) -> Box:
    """Convert imglab's ``left, top, width, height`` to an inclusive ``(l, t, r, b)`` box."""
    x, y, w, h = (_as_int(v, n) for v, n in zip((x, y, w, h), ("x", "y", "width", "height")))
    return (x, y, x + w - 1, y + h - 1)


def box_to_xywh(box: Box) -> tuple[int, int, int, int]:
    """Convert an inclusive ``(l, t, r, b)`` box back to ``(left, top, width, height)``."""
    left, top, right, bottom = box
    return (left, top, right - left + 1, bottom - top + 1)


def box_around_points(points: np.ndarray) -> Box:
    """The smallest inclusive integer box containing every present (non-NaN) point.

    Coordinates are rounded outward: ``left = floor(min x)``, ``right = ceil(max x)`` and the
    same for y.  Raises ``ValueError`` when no point is present.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    pts = pts[~np.isnan(pts).any(axis=1)]
    if len(pts) == 0:
        raise ValueError("no landmark is present, so no box can be derived from them")
    lo = pts.min(axis=0)
    hi = pts.max(axis=0)
    return (math.floor(lo[0]), math.floor(lo[1]), math.ceil(hi[0]), math.ceil(hi[1]))


@dataclass(frozen=True, eq=False)
class FaceSample:
    """One face: the image it is in, its box, and optionally its landmarks.

    ``box`` is ``(left, top, right, bottom)``, inclusive (see the module docstring).
    ``landmarks`` is ``None`` (box only) or a read-only float64 ``(N, 2)`` array of ``(x, y)``
    with NaN rows for parts that are not present.  ``ignore`` mirrors imglab's ``ignore='1'``
    (dlib's trainers and ``test_shape_predictor`` skip such boxes).

    Two samples compare equal when path, box, flag and landmarks (NaN equal to NaN) agree.
    """

    image_path: Path
    box: Box
    landmarks: np.ndarray | None = None
    ignore: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.image_path, (str, os.PathLike)):
            raise ValueError(f"image_path must be a path, got {type(self.image_path).__name__}")
        object.__setattr__(self, "image_path", Path(self.image_path))
        if len(self.box) != 4:
            raise ValueError(f"box must have 4 values (left, top, right, bottom), got {self.box!r}")
        box = tuple(_as_int(v, "box coordinate") for v in self.box)
        object.__setattr__(self, "box", box)
        object.__setattr__(self, "ignore", bool(self.ignore))
        if self.landmarks is not None:
            lm = np.array(self.landmarks, dtype=np.float64, copy=True)
            if lm.ndim != 2 or lm.shape[1] != 2:
                raise ValueError(f"landmarks must have shape (N, 2), got {lm.shape}")
            if np.isinf(lm).any():
                raise ValueError("landmarks must be finite or NaN (not present), found inf")
            lm[np.isnan(lm).any(axis=1)] = np.nan  # a part is present in both axes or in none
            lm.setflags(write=False)
            object.__setattr__(self, "landmarks", lm)

    @property
    def num_parts(self) -> int:
        """Number of landmark rows (present or not); 0 for a box-only sample."""
        return 0 if self.landmarks is None else int(self.landmarks.shape[0])

    @property
    def present(self) -> np.ndarray:
        """Boolean ``(N,)`` mask of the parts that are annotated."""
        if self.landmarks is None:
            return np.zeros(0, dtype=bool)
        return ~np.isnan(self.landmarks[:, 0])

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, FaceSample):
            return NotImplemented
        if (self.image_path, self.box, self.ignore) != (other.image_path, other.box, other.ignore):
            return False
        if self.landmarks is None or other.landmarks is None:
            return self.landmarks is None and other.landmarks is None
        return self.landmarks.shape == other.landmarks.shape and bool(
            np.array_equal(self.landmarks, other.landmarks, equal_nan=True)
        )

    __hash__ = None  # type: ignore[assignment]  # holds an array: not hashable

    def __repr__(self) -> str:
        lm = "None" if self.landmarks is None else f"<{self.num_parts} parts>"
        flag = ", ignore=True" if self.ignore else ""
        return f"FaceSample({str(self.image_path)!r}, box={self.box}, landmarks={lm}{flag})"


def group_by_image(samples: Iterable[FaceSample]) -> list[tuple[Path, list[FaceSample]]]:
    """Group samples by ``image_path``, keeping the order in which each image is first seen."""
    groups: dict[Path, list[FaceSample]] = {}
    for s in samples:
        groups.setdefault(s.image_path, []).append(s)
    return list(groups.items())


def find_image_beside(annotation_path: str | os.PathLike) -> Path:
    """The image next to an annotation file: same stem, first of .jpg/.png/.jpeg that exists.

    Raises DatasetError listing the names tried when there is none.
    """
    p = Path(annotation_path)
    tried = []
    for suffix in IMAGE_SUFFIXES:
        candidate = p.with_suffix(suffix)
        if candidate.is_file():
            return candidate
        tried.append(candidate.name)
    raise DatasetError(
        f"{p}: no image found beside the annotation (tried {', '.join(tried)}); "
        "pass image_path explicitly"
    )


def sample_from_points(annotation_path: str | os.PathLike, points: np.ndarray,
                       image_path: str | os.PathLike | None = None) -> FaceSample:
    """A FaceSample for landmarks read from a box-less annotation file (.pts, .ljson): its box
    is the landmarks' bounding box; its image ``image_path`` (which must exist) or the one
    found beside the annotation (:func:`find_image_beside`)."""
    path = Path(annotation_path)
    if image_path is None:
        image = find_image_beside(path)
    else:
        image = Path(image_path)
        if not image.is_file():
            raise DatasetError(f"{path}: image file not found: {image}")
    return FaceSample(image, box_around_points(points), points)


def read_annotation_text(path: Path) -> str:
    """The text of a landmark file (UTF-8, BOM allowed); DatasetError naming it otherwise."""
    try:
        return path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise DatasetError(f"landmark file not found: {path}") from None
    except UnicodeDecodeError:
        raise DatasetError(f"{path}: not a text file (invalid UTF-8)") from None
    except OSError as e:
        raise DatasetError(f"cannot read landmark file {path}: {e.strerror or e}") from None
