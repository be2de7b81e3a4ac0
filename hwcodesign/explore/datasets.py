"""The faces an ERT exploration trains and validates on.

``default`` resolves to dlib's example faces: ``$HWCODESIGN_DATA`` (a folder holding
``dlib_faces/`` or the faces themselves), then ``$HWCODESIGN_SHARED_DATA`` (the test suite's
variable), then ``../shared/data`` beside the repository, then the copy the project carries
(``models/dlib_faces``, installed as ``hwcodesign.models``), so that a bare clone runs.  A
variable that is set must name the faces: it is an override, never skipped silently.  The split
is fixed: dlib's ``training_with_face_landmarks.xml`` trains, ``testing_with_face_landmarks.xml``
validates.  When the shared videos and dlib's 68-point model are there, ``default`` is instead
the distilled set of :mod:`.default_data` (thousands of faces, validation held out by source).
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


def resolve_xmls(value: str, role: str, *, progress: bool = True) -> tuple[list[Path], str]:
    """A space's ``data.train`` / ``data.validation`` as XML paths and a description.

    ``default``: the distilled default data (:mod:`.default_data`; built and cached on first
    use) when the shared videos and dlib's 68-point model are available, else dlib's example
    faces (the bundled stills).  Anything else is one imglab XML path.
    """
    if value == "default":
        from .default_data import default_sets

        sets = default_sets(default_faces_dir(), progress=progress)
        if sets is not None:
            xmls = sets.train if role == "train" else sets.validation
            return list(xmls), _distilled_text(sets.manifest, role, sets.folder.name)
        path = default_faces_dir() / (TRAIN_XML if role == "train" else VALIDATION_XML)
        return [path], ("dlib's example faces (the bundled stills: the shared videos or dlib's "
                        "68-point model were not found)")
    path = Path(value).expanduser()
    if not path.is_file():
        raise DatasetError(f"search space data.{role}: {path} is not a file")
    return [path], str(path)


def _distilled_text(manifest: dict, role: str, folder: str) -> str:
    """One line on a side of the distilled data: sources and face count."""
    counts, sources = manifest["counts"], manifest["sources"]
    n = sum(c["faces"] + c["augmented"] for r, c in counts.items() if r.startswith(role))
    videos, stills = sources[f"{role}_video"], sources[f"{role}_stills"]
    what = ("faces distilled by dlib-68 (with augmentation)" if role == "train"
            else "held-out faces labelled by dlib-68")
    return (f"{n} {what} from {', '.join(videos)} and {len(stills)} still(s) "
            f"(cache {folder})")


def resolve_xml(value: str, role: str) -> Path:
    """A space's ``data.train`` / ``data.validation`` as one XML path (the first of
    :func:`resolve_xmls`)."""
    return resolve_xmls(value, role)[0][0]


@dataclass
class FaceSets:
    """Training samples, and the validation faces as (image, boxes) items with their truth;
    the XMLs they came from and a description of each side."""

    train: list
    items: list
    truth: np.ndarray
    train_xmls: list
    validation_xmls: list
    description: dict

    @property
    def n_validation(self) -> int:
        return int(self.truth.shape[0])


def _samples(xmls: list[Path]) -> list:
    from ..data import load_imglab

    return [s for x in xmls for s in load_imglab(x) if not s.ignore]


def load_face_sets(data: dict, *, progress: bool = True) -> FaceSets:
    """Load ``{"train": ..., "validation": ...}`` (paths or ``default``)."""
    from ..data import group_by_image, load_gray

    train_xmls, train_text = resolve_xmls(data.get("train", "default"), "train",
                                          progress=progress)
    valid_xmls, valid_text = resolve_xmls(data.get("validation", "default"), "validation",
                                          progress=progress)
    train, valid = _samples(train_xmls), _samples(valid_xmls)
    if not train or not valid:
        where = ", ".join(map(str, train_xmls if not train else valid_xmls))
        raise DatasetError(f"{where}: no (non-ignored) faces")
    n = {len(s.landmarks) if s.landmarks is not None else 0 for s in train + valid}
    if len(n) != 1 or 0 in n:
        raise DatasetError(", ".join(map(str, train_xmls + valid_xmls)) + ": every face needs "
                           f"the same number of landmarks, got counts {sorted(n)}")
    items, truth = [], []
    for path, group in group_by_image(valid):
        items.append((load_gray(path), np.array([s.box for s in group], dtype=np.int64)))
        truth += [s.landmarks for s in group]
    return FaceSets(train, items, np.stack(truth).astype(np.float64), train_xmls, valid_xmls,
                    {"train": train_text, "validation": valid_text})
