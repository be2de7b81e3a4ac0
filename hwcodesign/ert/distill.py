"""Dataset distillation: label unlabelled face images with a teacher model.

:func:`distill` walks a folder of images, finds the faces with a detector, predicts each face's
landmarks with the teacher (an :class:`~hwcodesign.ert.ERTModel` or a dlib ``.dat`` file) and
writes an imglab XML dataset that dlib and :func:`hwcodesign.data.load_imglab` both read.
Optionally each image also yields augmented variants (:mod:`.augment`: flip, rotation, scale,
brightness, optionally blur, noise and a night look); their
labels are the teacher's landmarks on the original *transformed* with the image, not a new
prediction, so they carry no extra teacher error beyond the original's.

Paths in the XML: images inside the XML's folder are written relative to it, images elsewhere
with absolute paths.  dlib reads both; :func:`~hwcodesign.data.load_imglab` refuses paths that
leave the XML's folder unless it is called with ``allow_outside=True`` (``hwcodesign test
--allow-outside``).  Put the XML above the images folder to avoid that.

Conventions (the package's): boxes are dlib's inclusive ``(left, top, right, bottom)`` integer
rectangles and landmarks ``(x, y)`` with the origin at the centre of the top-left pixel, so a
horizontal flip maps ``x`` to ``W - 1 - x``.
"""

from __future__ import annotations

import numbers
import os
import re
import shutil
import sys
import tempfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..data import FaceSample, load_gray, save_imglab
from ..data.detect import DETECTORS, detect_faces
from ..errors import ConfigError, DatasetError, NoFaceError
from .augment import MIRROR_5, MIRROR_68, Augmentation, augment, mirror_permutation
from .model import ERTModel
from .predictor import ShapePredictor

__all__ = [
    "IMAGE_EXTENSIONS",
    "MIRROR_5",
    "MIRROR_68",
    "Augmentation",
    "DistillReport",
    "augment",
    "distill",
    "mirror_permutation",
]

#: File name extensions (compared case-insensitively) that :func:`distill` treats as images.
IMAGE_EXTENSIONS = (".jpg", ".jpeg", ".png", ".bmp")


# ------------------------------------------------------------------------------ distillation

@dataclass
class DistillReport:
    """What :func:`distill` did.

    * ``n_images``: image files read (faces found or not).
    * ``n_without_faces``: the *names* of the images in which the detector found no face
      (a list, as the field was specified; its count is ``len(report.n_without_faces)``).
    * ``n_faces``: faces found and labelled in the original images.
    * ``n_augmented``: augmented images written; ``n_augmented_faces`` the faces in them and
      ``n_dropped_faces`` the augmented faces left out because a landmark fell outside the image.
    * ``skipped``: names of entries in the folder that are not image files (by extension).
    * ``out_xml``: the dataset written; ``augmented_dir`` the folder of augmented images (None
      when there are none); ``source_dir`` the folder the images were read from.
    """

    n_images: int
    n_without_faces: list[str]
    n_faces: int
    n_augmented: int
    out_xml: Path
    n_augmented_faces: int = 0
    n_dropped_faces: int = 0
    skipped: list[str] = field(default_factory=list)
    augmented_dir: Path | None = None
    source_dir: Path | None = None

    def __str__(self) -> str:
        text = (f"{self.n_images} image(s), {len(self.n_without_faces)} without a face: "
                f"{self.n_faces} face(s) labelled")
        if self.n_augmented:
            text += (f", plus {self.n_augmented} augmented image(s) with "
                     f"{self.n_augmented_faces} face(s)")
            if self.n_dropped_faces:
                text += f" ({self.n_dropped_faces} augmented face(s) dropped at the border)"
        return text + f" -> {self.out_xml}"


_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")


def _sanitise(text: str) -> str:
    name = _UNSAFE.sub("_", text).strip("._") or "image"
    return name[:80]


def _unique_bases(paths: list[Path]) -> list[str]:
    """A file-name base per source image: its sanitised stem, made unique (case-insensitively,
    for case-insensitive file systems) by adding the extension and then a counter."""
    used: set[str] = set()
    bases = []
    for p in paths:
        candidates = [_sanitise(p.stem), _sanitise(f"{p.stem}_{p.suffix.lstrip('.')}")]
        base = next((c for c in candidates if c.lower() not in used), None)
        k = 2
        while base is None:
            c = f"{candidates[1]}_{k}"
            base = c if c.lower() not in used else None
            k += 1
        used.add(base.lower())
        bases.append(base)
    return bases


def _image_stream(seed: int, name: str) -> np.random.Generator:
    """Random stream of one image: depends on the seed and the file name only, so adding or
    removing other images does not change this image's variants."""
    return np.random.default_rng([seed, zlib.crc32(name.encode("utf-8", "surrogateescape"))])


def _as_predictor(teacher) -> tuple[ShapePredictor, str]:
    if isinstance(teacher, ShapePredictor):
        return teacher, "a ShapePredictor"
    if isinstance(teacher, ERTModel):
        return ShapePredictor(teacher), "an in-memory ERTModel"
    if isinstance(teacher, (str, os.PathLike)):
        from ..resources import resolve_model
        from .dat_format import load_dat

        path = resolve_model(os.fspath(teacher))
        return ShapePredictor(load_dat(path)), path.name
    raise ConfigError(f"teacher must be an ERTModel or a .dat path, got {type(teacher).__name__}")


def _inside(child: Path, parent: Path) -> bool:
    try:
        child.relative_to(parent)
        return True
    except ValueError:
        return False


def _encode_png(gray: np.ndarray) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".png", gray)
    if not ok:  # pragma: no cover - encoding a uint8 array does not fail
        raise DatasetError("OpenCV could not encode an augmented image as PNG")
    return buf.tobytes()


_augment = augment  # distill() has a parameter named 'augment'

#: File that marks a folder of augmented images as written by :func:`distill` (and so safe for
#: a later run to replace).
MARKER = ".hwcodesign-distill"
_MARKER_TEXT = ("Augmented images written by hwcodesign distill; this folder is replaced as a "
                "whole when the dataset is distilled again.\n")


def _all_inside(points: np.ndarray, w: int, h: int) -> bool:
    p = points[~np.isnan(points[:, 0])]
    return bool(np.all((p >= 0) & (p <= np.array([w - 1, h - 1]))))


def distill(teacher: ERTModel | ShapePredictor | str | os.PathLike, images_dir: str | os.PathLike,
            out_xml: str | os.PathLike, *, detector: str = "auto", augment: int = 0,
            aug: Augmentation | None = None, allow_empty: bool = False,
            progress: bool = True) -> DistillReport:
    """Label the faces in a folder of images with ``teacher`` and write an imglab XML dataset.

    ``teacher``: an :class:`ERTModel`, a :class:`ShapePredictor`, a ``.dat`` path or one of
    the names ``dlib-68`` / ``dlib-5``.  ``images_dir``: the files directly in it whose names
    end in .jpg/.jpeg/.png/.bmp (any case) are read in sorted name order; other entries and
    sub-folders are skipped (listed in the report).  Each image is detected with ``detector``
    (auto/haar/hog, see :mod:`hwcodesign.data.detect`); images without a face are counted and
    skipped.  Every face found becomes one sample, referencing the original image, labelled
    with the teacher's landmarks (rounded to whole pixels in the XML, as imglab stores them).

    With ``augment=K > 0`` each image that has faces also yields K variants drawn by
    :func:`augment` with ``aug`` (random stream per image from ``aug.seed`` and the file name),
    written as PNG files ``<base>_aug<k>.png`` into ``<out_xml folder>/<out_xml stem>_images/``
    and labelled by transforming the teacher's landmarks, not by predicting again.  A variant's
    face with a landmark outside the image is dropped; a variant left with no face is not
    written.  That folder belongs to the dataset and holds a marker file (:data:`MARKER`): a
    later run replaces it as a whole (and removes it when it writes no variant).  A folder of
    that name without the marker is never deleted: with ``augment > 0`` it is refused
    (ConfigError) unless empty, with ``augment=0`` it is left alone.

    Image paths inside the XML's folder are written relative to it, others absolute; load the
    XML with ``load_imglab(out_xml, allow_outside=True)`` when the images are not under the
    XML's folder (dlib reads both).

    All or nothing: on any error no XML is written or replaced and the images folder is left as
    it was.  Raises DatasetError when the folder is missing or holds no image (unless
    ``allow_empty``), NoFaceError when no image has a face (unless ``allow_empty``, which
    writes an empty dataset), ConfigError for bad options, DatasetError for an unreadable image.
    ``progress`` prints one line per image to stderr.
    """
    aug = Augmentation() if aug is None else aug
    augment = _check_options(detector, augment, aug)
    paths = _plan_paths(images_dir, out_xml, augment)
    predictor, teacher_name = _as_predictor(teacher)
    if augment and aug.flip_prob > 0:
        mirror_permutation(predictor.model.n_landmarks)  # fail before any work
    images, skipped = _list_images(paths.src_dir, allow_empty)
    run = _Labelling(predictor, detector, augment, aug, paths)
    bases = _unique_bases(images)
    try:
        for i, (path, base) in enumerate(zip(images, bases)):
            line = run.label_image(path, base)
            if progress:
                print(f"[{i + 1}/{len(images)}] {path.name}: {line}", file=sys.stderr)
        if run.n_faces == 0 and not allow_empty:
            raise NoFaceError(f"the {detector} detector found no face in any of the "
                              f"{len(images)} image(s) in {paths.src_dir}; nothing to label "
                              "(no dataset written)")
        comment = _comment(teacher_name, predictor.model.n_landmarks, detector, augment, aug)
        _commit(run.samples, paths.out_xml, run.tmp_dir,
                paths.aug_dir if paths.replace_old else None, paths.aug_dir, comment)
        run.tmp_dir = None
    finally:
        if run.tmp_dir is not None:
            shutil.rmtree(run.tmp_dir, ignore_errors=True)
    return DistillReport(len(images), run.without, run.n_faces, run.n_aug, paths.out_xml,
                         run.n_aug_faces, run.n_dropped, skipped,
                         paths.aug_dir if run.n_aug else None, paths.src_dir)


def _check_options(detector, augment, aug) -> int:
    """The number of variants per image, after checking the options of :func:`distill`."""
    if detector not in DETECTORS:
        raise ConfigError(f"detector must be one of {', '.join(DETECTORS)}, got {detector!r}")
    if isinstance(augment, (bool, np.bool_)) or not isinstance(augment, numbers.Integral) \
            or augment < 0:
        raise ConfigError(f"augment must be a non-negative integer, got {augment!r}")
    if not isinstance(aug, Augmentation):
        raise ConfigError(f"aug must be an Augmentation, got {type(aug).__name__}")
    return int(augment)


@dataclass(frozen=True)
class _Paths:
    """Where :func:`distill` reads and writes: the images folder, the XML, the folder of
    augmented images and whether an earlier one there is ours to replace."""

    src_dir: Path
    out_xml: Path
    aug_dir: Path
    replace_old: bool


def _plan_paths(images_dir, out_xml, augment: int) -> _Paths:
    """Check the input folder and the output names; refuse to replace a folder that an
    earlier run did not write."""
    src_dir = Path(os.path.abspath(images_dir))
    if not src_dir.is_dir():
        raise DatasetError(f"images folder not found: {images_dir}")
    out_xml = Path(os.path.abspath(out_xml))
    if out_xml.suffix == "" or out_xml.is_dir():
        raise ConfigError(f"the output must be an .xml file name, got {out_xml}")
    aug_dir = out_xml.parent / f"{_sanitise(out_xml.stem)}_images"
    if _inside(src_dir, aug_dir) or src_dir == aug_dir:
        raise ConfigError(f"the images folder {src_dir} is the augmented-images folder "
                          f"{aug_dir} of {out_xml.name} (or inside it); choose another --out")
    ours = aug_dir.is_dir() and (aug_dir / MARKER).is_file()
    empty = aug_dir.is_dir() and not any(aug_dir.iterdir())
    if augment and aug_dir.exists() and not (ours or empty):
        raise ConfigError(f"{aug_dir} exists and is not a folder of augmented images written by "
                          "an earlier distill run; remove it or choose another --out")
    return _Paths(src_dir, out_xml, aug_dir, ours or (bool(augment) and empty))


def _list_images(src_dir: Path, allow_empty: bool) -> tuple[list[Path], list[str]]:
    """(the image files directly in ``src_dir`` in name order, the names of the other
    entries); DatasetError for no image unless ``allow_empty``."""
    entries = sorted(src_dir.iterdir(), key=lambda p: p.name)
    images = [p for p in entries if p.is_file() and p.suffix.lower() in IMAGE_EXTENSIONS]
    skipped = [p.name for p in entries if p not in images]
    if not images and not allow_empty:
        raise DatasetError(f"no image files ({', '.join(IMAGE_EXTENSIONS)}) in {src_dir}")
    return images, skipped


class _Labelling:
    """The samples and counts of one :func:`distill` run, image by image; augmented images go
    to ``tmp_dir`` (made at the first one), which the caller moves into place or removes."""

    def __init__(self, predictor: ShapePredictor, detector: str, augment: int,
                 aug: Augmentation, paths: _Paths):
        self.predictor, self.detector, self.augment, self.aug = predictor, detector, augment, aug
        self.paths = paths
        self.samples: list[FaceSample] = []
        self.without: list[str] = []
        self.n_faces = self.n_aug = self.n_aug_faces = self.n_dropped = 0
        self.tmp_dir: Path | None = None

    def label_image(self, path: Path, base: str) -> str:
        """Detect, predict and augment one image; returns its progress line."""
        gray = load_gray(path)
        try:
            boxes = detect_faces(gray, self.detector, source=str(path))
        except NoFaceError:
            self.without.append(path.name)
            return "no face"
        points = self.predictor.predict(gray, boxes)
        self.samples += [FaceSample(path, tuple(b), p) for b, p in zip(boxes, points)]
        self.n_faces += len(boxes)
        if not self.augment:
            return f"{len(boxes)} face(s)"
        written = self._augment_image(path, base, gray, boxes, points)
        return f"{len(boxes)} face(s), {written} augmented"

    def _augment_image(self, path: Path, base: str, gray, boxes, points) -> int:
        """Write the image's variants that keep a face; returns how many were written."""
        rng = _image_stream(self.aug.seed, path.name)
        h, w = gray.shape
        written = 0
        for k in range(self.augment):
            g2, b2, p2 = _augment(gray, boxes, points, self.aug, rng)
            keep = [j for j in range(len(b2)) if _all_inside(p2[j], w, h)]
            self.n_dropped += len(b2) - len(keep)
            if not keep:
                continue
            name = f"{base}_aug{k:0{max(2, len(str(self.augment - 1)))}d}.png"
            (self._variants_dir() / name).write_bytes(_encode_png(g2))
            self.samples += [FaceSample(self.paths.aug_dir / name, tuple(b2[j]), p2[j])
                             for j in keep]
            self.n_aug += 1
            self.n_aug_faces += len(keep)
            written += 1
        return written

    def _variants_dir(self) -> Path:
        """The temporary folder of the augmented images (made, with its marker, at first use)."""
        if self.tmp_dir is None:
            parent = self.paths.out_xml.parent
            parent.mkdir(parents=True, exist_ok=True)
            self.tmp_dir = Path(tempfile.mkdtemp(dir=parent, prefix=f".{self.paths.aug_dir.name}.",
                                                 suffix=".tmp"))
            (self.tmp_dir / MARKER).write_text(_MARKER_TEXT, encoding="utf-8")
        return self.tmp_dir


def _comment(teacher_name: str, n_points: int, detector: str, augment: int,
             aug: Augmentation) -> str:
    """The XML's comment: who labelled the faces and how the variants were drawn."""
    comment = (f"landmarks by teacher {teacher_name} ({n_points} points), faces by the "
               f"{detector} detector")
    if augment:
        comment += f"; {augment} augmented variant(s) per image: {aug.describe()}"
    return comment + "; written by hwcodesign distill"


def _commit(samples, out_xml: Path, tmp_dir: Path | None, replace: Path | None, aug_dir: Path,
            comment: str) -> None:
    """Move the new images folder ``tmp_dir`` into place as ``aug_dir`` (the earlier one,
    ``replace``, set aside) and write the XML; roll back on failure."""
    old: Path | None = None
    if replace is not None and replace.exists():
        old = Path(tempfile.mkdtemp(dir=aug_dir.parent, prefix=f".{aug_dir.name}.old.",
                                    suffix=".tmp"))
        os.rmdir(old)
        os.rename(aug_dir, old)
    try:
        if tmp_dir is not None:
            os.rename(tmp_dir, aug_dir)
        try:
            save_imglab(samples, out_xml, comment=comment)
        except BaseException:
            if tmp_dir is not None:
                os.rename(aug_dir, tmp_dir)  # the caller removes it
            raise
    except BaseException:
        if old is not None:
            os.rename(old, aug_dir)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
