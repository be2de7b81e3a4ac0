"""Base faces of the synthetic clips: real photographs with 68 annotated landmarks.

The default faces are dlib's example faces (``models/dlib_faces``, bundled, so a bare clone has
them; ``../shared/data/dlib_faces`` holds the same files), those whose outer eye corners are at
least ``min_eye_px`` (35) pixels apart: smaller faces leave the eyelids a few pixels high, too
few to close convincingly.  The faces of ``training_with_face_landmarks.xml`` are the
development split (thresholds and settings may be tuned on them); those of
``testing_with_face_landmarks.xml`` are the held-out split, never used for tuning.  Any other
imglab XML with 68-point landmarks gives faces of its own split (``custom``).  Frames of a video
(the shared ``../shared/data/videos``) are an option too (:func:`video_faces`, split
``video``): their landmarks are the float dlib-68's own prediction, not a human annotation.

Each face is prepared once as a *canvas*: a square crop around it, scaled so that the outer eye
corners are ``eye_px`` apart, with what lies outside the head blurred away (so that no other
face of a group photo reaches the detector).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...errors import DatasetError

DEV_XML = "training_with_face_landmarks.xml"
HELDOUT_XML = "testing_with_face_landmarks.xml"
SPLITS = ("dev", "heldout", "all")


@dataclass(frozen=True)
class BaseFace:
    """One annotated face: a name (``<image stem>_<n>``), its split, the image path, the
    68 landmarks (68, 2) in image pixels."""

    name: str
    split: str
    image_path: Path
    landmarks: np.ndarray
    image: np.ndarray | None = None  # the BGR pixels when they are not read from image_path

    def describe(self) -> dict:
        """The face for the JSON sidecar."""
        return {"name": self.name, "split": self.split, "image": self.image_path.name}


@dataclass
class Canvas:
    """A face prepared for rendering: BGR uint8 image (S, S, 3) and its landmarks (68, 2)."""

    face: BaseFace
    image: np.ndarray
    landmarks: np.ndarray


def bundled_faces_dir() -> Path:
    """The project's copy of dlib's example faces."""
    from ...resources import bundled

    return bundled("models") / "dlib_faces"


def eye_distance(landmarks: np.ndarray) -> float:
    """Distance of the outer eye corners (points 36 and 45)."""
    return float(np.hypot(*(landmarks[45] - landmarks[36])))


def load_base_faces(xmls=None, *, split: str = "all", min_eye_px: float = 35.0) -> list:
    """The base faces (module notes): of the given imglab XMLs (default: the bundled dev and
    held-out XMLs), of ``split`` (dev, heldout or all); DatasetError when none qualifies."""
    from ...data import load_imglab

    if split not in SPLITS:
        raise DatasetError(f"face split must be one of {', '.join(SPLITS)}, got {split!r}")
    if xmls is None:
        root = bundled_faces_dir()
        xmls = [root / DEV_XML, root / HELDOUT_XML]
    faces = []
    for xml in xmls:
        xml = Path(xml)
        if not xml.is_file():
            raise DatasetError(f"faces XML not found: {xml}")
        which = {DEV_XML: "dev", HELDOUT_XML: "heldout"}.get(xml.name, "custom")
        counts: dict = {}
        for s in load_imglab(xml):
            if s.ignore or s.landmarks is None or len(s.landmarks) != 68 \
                    or not np.all(np.isfinite(s.landmarks)):
                continue
            stem = s.image_path.stem
            counts[stem] = counts.get(stem, -1) + 1
            if eye_distance(s.landmarks) < min_eye_px:
                continue
            if split != "all" and which not in (split, "custom"):
                continue
            faces.append(BaseFace(f"{stem}_{counts[stem]}", which, s.image_path,
                                  np.asarray(s.landmarks, dtype=np.float64)))
    if not faces:
        raise DatasetError(f"no base face (68 landmarks, outer eye corners >= {min_eye_px} px "
                           f"apart, split {split}) in {', '.join(map(os.fspath, xmls))}")
    return faces


def make_canvas(face: BaseFace, eye_px: float = 70.0) -> Canvas:
    """The face's canvas (module notes): side 4.5 eye distances, face centred."""
    import cv2

    image = face.image if face.image is not None else \
        cv2.imread(os.fspath(face.image_path), cv2.IMREAD_COLOR)
    if image is None:
        raise DatasetError(f"cannot read base face image {face.image_path}")
    lm = face.landmarks
    scale = eye_px / eye_distance(lm)
    side = int(round(4.5 * eye_px))
    centre = lm.mean(axis=0)
    m = np.array([[scale, 0, side / 2 - scale * centre[0]],
                  [0, scale, side / 2 - scale * centre[1]]])
    canvas = cv2.warpAffine(image, m, (side, side), flags=cv2.INTER_CUBIC,
                            borderMode=cv2.BORDER_REPLICATE)
    points = lm @ m[:, :2].T + m[:, 2]
    # keep the head: an ellipse around the landmarks, feathered; blur the rest
    lo, hi = points.min(axis=0), points.max(axis=0)
    c = (lo + hi) / 2
    axes = (hi - lo) / 2 * np.array([1.25, 1.45])
    yy, xx = np.mgrid[0:side, 0:side]
    r = np.sqrt(((xx - c[0]) / axes[0]) ** 2 + ((yy - (c[1] - 0.1 * axes[1])) / axes[1]) ** 2)
    keep = np.clip((1.25 - r) / 0.25, 0, 1)[..., None]
    blurred = cv2.GaussianBlur(canvas, (0, 0), sigmaX=side / 25)
    out = (canvas * keep + blurred * (1 - keep)).round().astype(np.uint8)
    return Canvas(face, out, points)


def video_faces(video: str | os.PathLike, *, count: int = 3, min_eye_px: float = 35.0,
                model=None) -> list:
    """Base faces from ``count`` frames spread over ``video``: the face the monitor's
    detector finds, landmarks by the float dlib-68 (split ``video``); DatasetError when no
    frame has a large enough face."""
    from ..backends import make_backend
    from ..detectors import make_detector
    from ..models import load_model
    from ..sources import open_source
    from ..tracking import FaceTracker

    model = model or load_model("dlib-68")
    source = open_source(video)
    total = source.frame_count or 0
    step = max(1, total // max(1, count)) if total else 30
    faces = []
    for frame in source:
        if frame.index % step or len(faces) >= count:
            continue
        tracker = FaceTracker(make_detector("auto"), make_backend("float", model),
                              model.ert.mean_shape)
        result = tracker.step(frame.gray, frame.bgr)
        if result.landmarks is None or eye_distance(result.landmarks) < min_eye_px:
            continue
        faces.append(BaseFace(f"{Path(video).stem}_f{frame.index}", "video", Path(video),
                              np.asarray(result.landmarks, np.float64), frame.bgr.copy()))
    source.close()
    if not faces:
        raise DatasetError(f"{video}: no frame with a face whose outer eye corners are >= "
                           f"{min_eye_px} px apart")
    return faces
