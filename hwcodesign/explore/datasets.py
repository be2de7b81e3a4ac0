"""The faces an ERT exploration trains and validates on.

``default`` resolves to dlib's example faces: ``$HWCODESIGN_DATA`` (a folder holding
``dlib_faces/`` or the faces themselves), then ``$HWCODESIGN_SHARED_DATA`` (the test suite's
variable), then ``../shared/data`` beside the repository, then the copy the project carries
(``models/dlib_faces``, installed as ``hwcodesign.models``), so that a bare clone runs.  A
variable that is set must name the faces: it is an override, never skipped silently.  The split
is fixed: dlib's ``training_with_face_landmarks.xml`` trains, ``testing_with_face_landmarks.xml``
validates.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DatasetError

TRAIN_XML = "training_with_face_landmarks.xml"
VALIDATION_XML = "testing_with_face_landmarks.xml"


def default_faces_dir() -> Path:
    """The folder of dlib's example faces (see the module notes); DatasetError when a variable
    is set but names no such folder."""
    tried = []
    for var in ("HWCODESIGN_DATA", "HWCODESIGN_SHARED_DATA"):
        value = os.environ.get(var)
        if value:
            for cand in (Path(value) / "dlib_faces", Path(value)):
                tried.append(f"{cand} (${var})")
                if (cand / TRAIN_XML).is_file():
                    return cand
    if tried:
        raise DatasetError("the default exploration data (dlib's example faces with "
                           f"{TRAIN_XML}) was not found; looked in " + ", ".join(tried)
                           + ". Set HWCODESIGN_DATA to the folder, or name data.train and "
                           "data.validation in the search space")
    repo = Path(__file__).resolve().parents[2]
    cand = repo.parent / "shared" / "data" / "dlib_faces"
    if (cand / TRAIN_XML).is_file():
        return cand
    return bundled_faces_dir()


def bundled_faces_dir() -> Path:
    """dlib's example faces as the project carries them (``models/dlib_faces``)."""
    from ..resources import bundled

    return bundled("models") / "dlib_faces"


def resolve_xml(value: str, role: str) -> Path:
    """A space's ``data.train`` / ``data.validation`` as an XML path."""
    if value == "default":
        return default_faces_dir() / (TRAIN_XML if role == "train" else VALIDATION_XML)
    path = Path(value).expanduser()
    if not path.is_file():
        raise DatasetError(f"search space data.{role}: {path} is not a file")
    return path


@dataclass
class FaceSets:
    """Training samples, and the validation faces as (image, boxes) items with their truth."""

    train: list
    items: list
    truth: np.ndarray
    train_xml: Path
    validation_xml: Path

    @property
    def n_validation(self) -> int:
        return int(self.truth.shape[0])


def load_face_sets(data: dict) -> FaceSets:
    """Load ``{"train": ..., "validation": ...}`` (paths or ``default``)."""
    from ..data import group_by_image, load_gray, load_imglab

    train_xml = resolve_xml(data.get("train", "default"), "train")
    valid_xml = resolve_xml(data.get("validation", "default"), "validation")
    train = [s for s in load_imglab(train_xml) if not s.ignore]
    valid = [s for s in load_imglab(valid_xml) if not s.ignore]
    if not train or not valid:
        raise DatasetError(f"{train_xml if not train else valid_xml}: no (non-ignored) faces")
    n = {len(s.landmarks) if s.landmarks is not None else 0 for s in train + valid}
    if len(n) != 1 or 0 in n:
        raise DatasetError(f"{train_xml}, {valid_xml}: every face needs the same number of "
                           f"landmarks, got counts {sorted(n)}")
    items, truth = [], []
    for path, group in group_by_image(valid):
        items.append((load_gray(path), np.array([s.box for s in group], dtype=np.int64)))
        truth += [s.landmarks for s in group]
    return FaceSets(train, items, np.stack(truth).astype(np.float64), train_xml, valid_xml)
