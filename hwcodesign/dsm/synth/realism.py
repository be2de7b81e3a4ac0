"""The realism check: before any figure from synthetic clips is trusted, the float 68-point
model must see the closures on every base face.

Per face, two still frames are rendered without head motion or camera noise: eyes open and
eyes fully closed.  The face is found by the monitor's detector and the landmarks predicted as
the tracker predicts them after a detection (again in the model's own box convention).  The
face passes when the predicted EAR of the closed frame is at most :data:`MAX_CLOSED_RATIO`
(0.7) of the open frame's: with the monitor's default threshold (EAR < 0.25 is closed) and an
open EAR around 0.3, a closure the model reports at 0.7 of the open EAR is at the threshold,
so a face above it cannot give blink figures.  Faces that fail are reported and excluded.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

MAX_CLOSED_RATIO = 0.7


@dataclass(frozen=True)
class RealismResult:
    """One base face: predicted EAR open and closed, their ratio, ground-truth EARs, and
    whether it passed (``reason`` says why not)."""

    face: str
    split: str
    open_ear: float | None
    closed_ear: float | None
    ratio: float | None
    truth_open_ear: float
    truth_closed_ear: float
    passed: bool
    reason: str = ""

    def to_dict(self) -> dict:
        """The result as plain numbers."""
        return {k: (round(v, 4) if isinstance(v, float) else v) for k, v in asdict(self).items()}


def check_face(face, model=None, *, max_ratio: float = MAX_CLOSED_RATIO, eye_px: float = 70.0,
               size=(480, 360), detector: str = "auto") -> RealismResult:
    """The realism check of one base face with ``model`` (a LandmarkModel; default
    dlib-68, float backend)."""
    import cv2

    from ..backends import make_backend
    from ..detectors import make_detector
    from ..metrics import face_metrics
    from ..models import load_model
    from ..tracking import FaceTracker
    from .faces import make_canvas
    from .render import FaceState, render

    model = model or load_model("dlib-68")
    canvas = make_canvas(face, eye_px)
    ears, truth = [], []
    for c in (0.0, 1.0):
        frame, points = render(canvas, FaceState(c, c), size)
        gray = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
        tracker = FaceTracker(make_detector(detector), make_backend("float", model),
                              model.ert.mean_shape)
        result = tracker.step(gray, frame)
        truth.append(face_metrics(points, *size).ear)
        ears.append(None if result.landmarks is None
                    else face_metrics(result.landmarks, *size).ear)
    if ears[0] is None or ears[1] is None:
        return RealismResult(face.name, face.split, ears[0], ears[1], None, truth[0], truth[1],
                             False, "no face detected")
    ratio = ears[1] / ears[0] if ears[0] > 0 else float("inf")
    passed = bool(ratio <= max_ratio)
    reason = "" if passed else f"closed EAR is {ratio:.2f} of open (> {max_ratio})"
    return RealismResult(face.name, face.split, ears[0], ears[1], float(ratio), truth[0],
                         truth[1], passed, reason)


def realism_check(faces, model=None, **kwargs) -> list[RealismResult]:
    """:func:`check_face` of every face."""
    from ..models import load_model

    model = model or load_model("dlib-68")
    return [check_face(f, model, **kwargs) for f in faces]


def format_realism(results) -> str:
    """The check as a small table."""
    lines = [f"{'face':<16} {'split':<8} {'open EAR':>9} {'closed EAR':>10} {'ratio':>6}  "
             f"{'truth open/closed':>17}  result"]
    for r in results:
        def num(v):
            return f"{v:.3f}" if v is not None and np.isfinite(v) else "-"
        lines.append(f"{r.face:<16} {r.split:<8} {num(r.open_ear):>9} {num(r.closed_ear):>10} "
                     f"{num(r.ratio):>6}  {r.truth_open_ear:8.3f}/{r.truth_closed_ear:.3f}  "
                     + ("pass" if r.passed else f"FAIL ({r.reason})"))
    return "\n".join(lines)
