"""Distillation from video: faces found in the frames (detection, optionally tracking), labelled
by a teacher model, near-duplicates skipped, augmented, written as one imglab XML dataset.

Per video, frame by frame (every ``every``-th frame):

* **faces**: without tracking, the detector runs on every frame used.  With tracking it runs on
  every ``redetect_every``-th frame used; in between, each face's box is carried from its
  landmarks in the previous frame (the box-to-landmarks relation measured at the face's last
  detection) and the teacher predicts again.  A tracked stretch is kept only when the next
  detection finds the face again (box overlap), so frames after a face left are never labelled.
* **crop**: each face is cut out with ``margin`` box sizes on every side (clipped to the frame)
  and scaled down so its box is ``face_size`` pixels wide (never up); the teacher labels the
  crop itself, so the label is made from exactly the pixels a student trains on.
* **near-duplicates**: a face whose appearance (its box at 16 x 16, normalised) and shape (its
  landmarks in box units) both lie within ``dedupe_pixels`` / ``dedupe_shape`` of a face kept
  earlier in the run is skipped (consecutive frames, and videos that share footage).
* **augmentation**: ``augment`` variants of each kept crop by :func:`~hwcodesign.ert.augment.
  augment` (labels transformed, not predicted again), from a stream per crop.

Everything is written at the end, all or nothing: the crops as PNG files in
``<out stem>_images/`` (with the distill marker: a later run replaces the folder whole) and the
XML beside it.  The same inputs and options give the same bytes.
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..config import Boolean, Config, Integer, Real
from ..data import FaceSample
from ..data.detect import DETECTORS, detect_faces
from ..data.video import list_videos, read_frames
from ..errors import ConfigError, NoFaceError
from .augment import Augmentation, augment, mirror_permutation
from .distill import MARKER, _as_predictor, _commit, _encode_png, _sanitise

__all__ = ["VideoDistillReport", "VideoOptions", "distill_video"]


@dataclass(frozen=True)
class VideoOptions(Config):
    """How :func:`distill_video` reads the videos and which faces it keeps (see the module).

    * ``every``: use every k-th frame (1 = all); ``max_frames``: frames read per video (0 = all).
    * ``track``: track faces between detections; ``redetect_every``: with tracking, detect on
      every n-th frame used.  ``upsample``: HOG detector upsampling (0 finds faces of 80 px and
      more, each step halves the smallest size and quadruples the time).
    * ``face_size``: box width in the written crops (pixels; larger faces are scaled down);
      ``margin``: crop margin per side in box sizes.
    * ``dedupe_pixels`` (mean absolute difference of the normalised 16 x 16 faces) and
      ``dedupe_shape`` (mean landmark distance in box widths): a face within both of a kept
      face is a near-duplicate; 0 keeps every face.
    """

    every: int = 1
    max_frames: int = 0
    track: bool = False
    redetect_every: int = 5
    upsample: int = 0
    face_size: int = 150
    margin: float = 0.5
    dedupe_pixels: float = 0.12
    dedupe_shape: float = 0.012

    WHAT = "video distillation"
    CONSTRAINTS = {
        "every": Integer(1, 100_000),
        "max_frames": Integer(0, None),
        "track": Boolean(),
        "redetect_every": Integer(1, 100_000),
        "upsample": Integer(0, 3),
        "face_size": Integer(40, 4096),
        "margin": Real(0.0, 3.0, as_float=True),
        "dedupe_pixels": Real(0.0, 10.0, as_float=True),
        "dedupe_shape": Real(0.0, 1.0, as_float=True),
    }


@dataclass
class VideoDistillReport:
    """What :func:`distill_video` did: counts over all videos and per video (``per_video``:
    name -> counts), the XML and the images folder."""

    out_xml: Path
    images_dir: Path | None
    videos: list[str] = field(default_factory=list)
    frames: int = 0
    frames_with_faces: int = 0
    detections: int = 0
    tracked: int = 0
    lost: int = 0
    faces: int = 0
    near_duplicates: int = 0
    augmented: int = 0
    dropped: int = 0
    per_video: dict = field(default_factory=dict)

    def __str__(self) -> str:
        text = (f"{len(self.videos)} video(s), {self.frames} frame(s) read, "
                f"{self.frames_with_faces} with a face: {self.faces} face(s) labelled "
                f"({self.detections} detected, {self.tracked} tracked, {self.lost} tracked "
                f"but not confirmed, {self.near_duplicates} near-duplicate(s) skipped)")
        if self.augmented:
            text += f", plus {self.augmented} augmented face(s)"
            if self.dropped:
                text += f" ({self.dropped} dropped at the border)"
        return text + f" -> {self.out_xml}"


def distill_video(teacher, videos, out_xml: str | os.PathLike, *,
                  options: VideoOptions | None = None, detector: str = "auto", augment: int = 0,
                  aug: Augmentation | None = None, allow_empty: bool = False,
                  progress: bool = True) -> VideoDistillReport:
    """Label the faces of one or more videos with ``teacher`` and write an imglab XML dataset.

    ``teacher``: an ERTModel, a ShapePredictor, a ``.dat`` path or ``dlib-68`` / ``dlib-5``.
    ``videos``: a video file, a folder of videos, or a list of those.  ``options``: a
    :class:`VideoOptions`; ``detector``: auto/haar/hog; ``augment`` variants per kept face drawn
    with ``aug`` (an :class:`Augmentation`; its seed and each crop's name seed the variants).

    Crops are ``<video stem>_f<frame>_<face>.png`` (and ``..._aug<k>.png``) in
    ``<out_xml folder>/<out_xml stem>_images/``, which the XML names relative to itself.  All
    or nothing: on any error nothing is written or replaced.  NoFaceError when no face is found
    (unless ``allow_empty``: an empty dataset), DatasetError for a missing or unreadable video,
    ConfigError for bad options.  ``progress`` prints one line per video to stderr.
    """
    options = VideoOptions() if options is None else options
    aug = Augmentation() if aug is None else aug
    _check(options, detector, augment, aug)
    paths = [v for item in (videos if isinstance(videos, (list, tuple)) else [videos])
             for v in list_videos(item)]
    out_xml = Path(os.path.abspath(out_xml))
    if out_xml.suffix == "" or out_xml.is_dir():
        raise ConfigError(f"the output must be an .xml file name, got {out_xml}")
    images_dir = out_xml.parent / f"{_sanitise(out_xml.stem)}_images"
    if images_dir.exists() and not (images_dir / MARKER).is_file() and any(images_dir.iterdir()):
        raise ConfigError(f"{images_dir} exists and was not written by distill; remove it or "
                          "choose another --out")
    predictor, teacher_name = _as_predictor(teacher)
    if augment and aug.flip_prob > 0:
        mirror_permutation(predictor.model.n_landmarks)
    out_xml.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out_xml.parent, prefix=f".{images_dir.name}.", suffix=".tmp"))
    try:
        (tmp / MARKER).write_text("Face crops written by hwcodesign distill from video; this "
                                  "folder is replaced as a whole when distilled again.\n",
                                  encoding="utf-8")
        run = _Run(predictor, detector, options, augment, aug, tmp, images_dir)
        for path in paths:
            counts = run.video(path)
            if progress:
                print(f"{path.name}: {counts['frames']} frame(s), {counts['faces']} face(s) kept, "
                      f"{counts['near_duplicates']} near-duplicate(s)", file=sys.stderr)
        if not run.samples and not allow_empty:
            raise NoFaceError(f"no face found in {len(paths)} video(s): "
                              + ", ".join(p.name for p in paths) + " (no dataset written)")
        comment = (f"landmarks by teacher {teacher_name} ({predictor.model.n_landmarks} points) "
                   f"on face crops from {len(paths)} video(s), faces by the {detector} detector"
                   f"{' and tracking' if options.track else ''}, every {options.every} frame(s)"
                   + (f"; {augment} augmented variant(s) per face: {aug.describe()}"
                      if augment else "") + "; written by hwcodesign distill")
        _commit(run.samples, out_xml, tmp, images_dir if images_dir.exists() else None,
                images_dir, comment)
        tmp = None
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    report = run.report
    report.out_xml, report.images_dir = out_xml, images_dir if run.samples else None
    report.videos = [p.name for p in paths]
    return report


def _check(options, detector, augment, aug) -> None:
    if not isinstance(options, VideoOptions):
        raise ConfigError(f"options must be VideoOptions, got {type(options).__name__}")
    if detector not in DETECTORS:
        raise ConfigError(f"detector must be one of {', '.join(DETECTORS)}, got {detector!r}")
    if isinstance(augment, bool) or not isinstance(augment, (int, np.integer)) or augment < 0:
        raise ConfigError(f"augment must be a non-negative integer, got {augment!r}")
    if not isinstance(aug, Augmentation):
        raise ConfigError(f"aug must be an Augmentation, got {type(aug).__name__}")


# ------------------------------------------------------------------------------ one run
class _Run:
    """The samples, near-duplicate index and counts of one :func:`distill_video` run."""

    def __init__(self, predictor, detector, options: VideoOptions, augment: int,
                 aug: Augmentation, tmp: Path, images_dir: Path):
        self.predictor, self.detector, self.o = predictor, detector, options
        self.augment, self.aug, self.tmp, self.images_dir = augment, aug, tmp, images_dir
        self.samples: list[FaceSample] = []
        self.kept_looks: list[np.ndarray] = []
        self.kept_shapes: list[np.ndarray] = []
        self.report = VideoDistillReport(Path(), None)
        self.used_bases: set[str] = set()

    def video(self, path: Path) -> dict:
        """Read one video, label and keep its faces; returns its counts."""
        counts = dict.fromkeys(("frames", "frames_with_faces", "detections", "tracked", "lost",
                                "faces", "near_duplicates", "augmented", "dropped"), 0)
        base = self._base(path)
        faces = _FaceFinder(self._label, self.detector, self.o, counts)
        for frame in read_frames(path, every=self.o.every, stop=self.o.max_frames or None):
            counts["frames"] += 1
            for index, found in faces.step(frame):
                counts["frames_with_faces"] += 1
                for j, face in enumerate(found):
                    self._keep(f"{base}_f{index:05d}_{j}", face, counts)
        faces.finish()
        self.report.per_video[path.name] = counts
        for key, value in counts.items():
            setattr(self.report, key, getattr(self.report, key) + value)
        return counts

    def _label(self, gray, box) -> _Face:
        """Crop the face and label the crop with the teacher (landmarks also in frame
        coordinates, for tracking)."""
        crop, cbox, scale, origin = _crop(gray, box, self.o)
        label = self.predictor.predict(crop, [cbox])[0]
        return _Face(box, crop, cbox, label, (label + 0.5) / scale - 0.5 + origin)

    def _base(self, path: Path) -> str:
        base = _sanitise(path.stem)
        k, name = 2, base
        while name.lower() in self.used_bases:
            name, k = f"{base}_{k}", k + 1
        self.used_bases.add(name.lower())
        return name

    def _keep(self, name: str, face: _Face, counts: dict) -> None:
        """Check one labelled face for a near-duplicate, write it and its variants."""
        crop, cbox, label = face.crop, face.cbox, face.label
        if self._near_duplicate(crop, cbox, label):
            counts["near_duplicates"] += 1
            return
        self._write(name, crop, cbox, label)
        counts["faces"] += 1
        if not self.augment:
            return
        rng = np.random.default_rng([self.aug.seed, zlib.crc32(name.encode())])
        h, w = crop.shape
        for k in range(self.augment):
            g2, b2, p2 = augment(crop, cbox[None], label[None], self.aug, rng)
            if not np.all((p2[0] >= 0) & (p2[0] <= [w - 1, h - 1])):
                counts["dropped"] += 1
                continue
            self._write(f"{name}_aug{k:02d}", g2, b2[0], p2[0])
            counts["augmented"] += 1

    def _write(self, name: str, gray, box, points) -> None:
        (self.tmp / f"{name}.png").write_bytes(_encode_png(gray))
        self.samples.append(FaceSample(self.images_dir / f"{name}.png",
                                       tuple(int(v) for v in box), points))

    def _near_duplicate(self, crop, box, points) -> bool:
        """Whether the face is within both thresholds of a kept face (then it is not kept);
        otherwise it joins the kept faces."""
        look, shape = _look(crop, box), _shape(points, box)
        if self.kept_looks and (self.o.dedupe_pixels > 0 or self.o.dedupe_shape > 0):
            looks, shapes = np.stack(self.kept_looks), np.stack(self.kept_shapes)
            d_look = np.abs(looks - look).mean(axis=1)
            d_shape = np.linalg.norm(shapes - shape, axis=2).mean(axis=1)
            if np.any((d_look < self.o.dedupe_pixels) & (d_shape < self.o.dedupe_shape)):
                return True
        self.kept_looks.append(look)
        self.kept_shapes.append(shape)
        return False


def _crop(gray: np.ndarray, box, o: VideoOptions):
    """(crop, its box, scale, origin): the face's crop (margin, clipped, scaled so the box is
    at most ``face_size`` wide), the box in it, the scale factor and the crop's top-left corner
    in the frame (frame = (crop + 0.5) / scale - 0.5 + origin)."""
    import cv2

    left, top, right, bottom = (int(v) for v in box)
    bw, bh = right - left + 1, bottom - top + 1
    h, w = gray.shape
    x0, y0 = max(0, int(left - o.margin * bw)), max(0, int(top - o.margin * bh))
    x1, y1 = min(w, int(right + 1 + o.margin * bw)), min(h, int(bottom + 1 + o.margin * bh))
    crop = gray[y0:y1, x0:x1]
    scale = min(1.0, o.face_size / bw)
    b = np.array([left - x0, top - y0, right - x0, bottom - y0], dtype=np.float64)
    if scale < 1.0:
        size = (max(1, round((x1 - x0) * scale)), max(1, round((y1 - y0) * scale)))
        crop = cv2.resize(crop, size, interpolation=cv2.INTER_AREA)
        b = (b + 0.5) * scale - 0.5
    return (np.ascontiguousarray(crop), np.floor(b + 0.5).astype(np.int64), scale,
            np.array([x0, y0], dtype=np.float64))


def _look(crop, box) -> np.ndarray:
    """The face's appearance: its box at 16 x 16, zero mean, unit deviation."""
    import cv2

    left, top, right, bottom = (int(v) for v in box)
    h, w = crop.shape
    patch = crop[max(0, top):min(h, bottom + 1), max(0, left):min(w, right + 1)]
    v = cv2.resize(patch, (16, 16), interpolation=cv2.INTER_AREA).astype(np.float64).ravel()
    return (v - v.mean()) / (v.std() + 1e-6)


def _shape(points, box) -> np.ndarray:
    left, top, right, _ = (float(v) for v in box)
    return (np.asarray(points, dtype=np.float64) - [left, top]) / max(1.0, right - left)


@dataclass
class _Face:
    """One labelled face: its box in the frame, its crop and box there, the teacher's
    landmarks on the crop and the same landmarks in frame coordinates."""

    box: tuple
    crop: np.ndarray
    cbox: np.ndarray
    label: np.ndarray
    points: np.ndarray


class _FaceFinder:
    """Faces frame by frame: detection, or tracking confirmed by the next detection.

    :meth:`step` returns the frames whose faces are settled, as (frame index, [_Face]): at
    once without tracking, else when a detection confirms (or ends) the tracked frames before
    it; :meth:`finish` drops the tracked frames after the last detection (unconfirmed).
    ``label(gray, box)`` crops and labels one face.
    """

    def __init__(self, label, detector: str, o: VideoOptions, counts: dict):
        self.label, self.detector, self.o, self.counts = label, detector, o, counts
        self.used = 0
        self.tracks: list[dict] = []  # per face: the box-from-landmarks relation, landmarks
        self.pending: list[tuple[int, list]] = []

    def _detect(self, gray) -> list:
        try:
            boxes = detect_faces(gray, self.detector, upsample=self.o.upsample)
        except NoFaceError:
            return []
        return [self.label(gray, tuple(int(v) for v in b)) for b in boxes]

    def step(self, frame) -> list:
        gray = frame.gray
        detect_now = not self.o.track or self.used % self.o.redetect_every == 0 \
            or not self.tracks
        self.used += 1
        if detect_now:
            found = self._detect(gray)
            self.counts["detections"] += len(found)
            settled = self._settle(found)
            self.tracks = [_track_of(f.box, f.points) for f in found] if self.o.track else []
            return settled + ([(frame.index, found)] if found else [])
        tracked, alive = [], []
        for t in self.tracks:
            box = _box_from(t, gray.shape)
            if box is None:  # the face left the frame: its track ends
                continue
            face = self.label(gray, box)
            t["points"] = face.points
            tracked.append(face)
            alive.append(t)
        self.tracks = alive
        if tracked:
            self.pending.append((frame.index, tracked))
        return []

    def _settle(self, found) -> list:
        """The pending tracked frames, kept when a new detection overlaps the tracked boxes."""
        pending, self.pending = self.pending, []
        boxes = [f.box for f in found]
        settled = []
        for index, faces in pending:
            kept = [f for f in faces if any(_iou(f.box, d) > 0.3 for d in boxes)]
            self.counts["lost"] += len(faces) - len(kept)
            self.counts["tracked"] += len(kept)
            if kept:
                settled.append((index, kept))
        return settled

    def finish(self) -> None:
        self.counts["lost"] += sum(len(f) for _, f in self.pending)
        self.pending = []


def _track_of(box, points) -> dict:
    """A face's track: the relation between its detected box and its landmarks' extent
    (centre offset and size, in units of the landmarks' width)."""
    lo, hi = np.nanmin(points, axis=0), np.nanmax(points, axis=0)
    width = max(1.0, float(hi[0] - lo[0]))
    centre = (lo + hi) / 2
    b = np.asarray(box, dtype=np.float64)
    bc = np.array([(b[0] + b[2]) / 2, (b[1] + b[3]) / 2])
    return {"offset": (bc - centre) / width, "size": (b[2] - b[0] + 1) / width, "points": points}


def _box_from(track: dict, shape) -> tuple | None:
    """The box for the next frame from the track's last landmarks; None once the face has
    left the frame."""
    points = track["points"]
    lo, hi = np.nanmin(points, axis=0), np.nanmax(points, axis=0)
    width = max(1.0, float(hi[0] - lo[0]))
    c = (lo + hi) / 2 + track["offset"] * width
    half = track["size"] * width / 2
    left, top = int(np.floor(c[0] - half + 0.5)), int(np.floor(c[1] - half + 0.5))
    size = int(np.floor(2 * half + 0.5))
    h, w = shape
    if left < 0 or top < 0 or left + size > w or top + size > h or size < 20:
        return None
    return (left, top, left + size - 1, top + size - 1)


def _iou(a, b) -> float:
    ix = max(0, min(a[2], b[2]) - max(a[0], b[0]) + 1)
    iy = max(0, min(a[3], b[3]) - max(a[1], b[1]) + 1)
    inter = ix * iy
    area = (a[2] - a[0] + 1) * (a[3] - a[1] + 1) + (b[2] - b[0] + 1) * (b[3] - b[1] + 1)
    return inter / max(1, area - inter)
