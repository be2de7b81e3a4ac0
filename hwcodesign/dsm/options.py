"""Every threshold, window and setting of the driver-state monitor, with its documented default,
in one validated dataclass (:class:`DSMOptions`, a :class:`~hwcodesign.config.Config`).

Times are seconds of frame timestamps, never frame counts, so that results do not change with
the frame rate (the one exception, ``closed_alarm_frames``, exists for parity with the
deliverable's frame counter).  Angles are degrees; see :mod:`hwcodesign.dsm.metrics` for the
signs.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..config import Boolean, Choice, Config, Integer, Nullable, Real

_SECONDS = Real(0, None, closed="neither", as_float=True,
                description="a number of seconds > 0")
_DEGREES = Real(0, 90, closed="right", as_float=True, description="an angle in (0, 90] degrees")
_FRACTION = Real(0, 1, closed="neither", as_float=True, description="a number in (0, 1)")
_POSITIVE = Real(0, None, closed="neither", as_float=True, description="a number > 0")


@dataclass(frozen=True)
class DSMOptions(Config):
    """Thresholds and windows of the monitor (all times in seconds of video time).

    Eyes (EAR = eye aspect ratio, the mean of both eyes):

    - ``ear_closed`` 0.25: the eyes are closed when EAR < this (UPAT's threshold; the
      literature's 0.2 was too low in their tests); the EAR form of PERCLOS counts these.
    - ``closed_alarm_s`` 1.6: EYES_CLOSED alarm after this long closed without a break (the
      deliverable's 48 frames at 30 fps); ``closed_alarm_frames`` (None) replaces it by a count
      of consecutive closed frames, for parity with the deliverable's counter.
    - ``long_closure_s`` 0.5: a closure at least this long is a long closure, a shorter one
      (of at least ``blink_min_s`` 0.0) a blink.
    - ``reopen_min_s`` 0.4: a closure ends only when the eyes stay open this long (shorter
      open runs inside it are landmark flicker; the closure goes on through them).
    - ``calibrate_s`` 10: the driver's open-eye EAR is the ``open_ear_percentile`` (90th)
      percentile of the certain EAR values of the first ``calibrate_s`` seconds (``baseline``
      ``calibrate``), or of the last ``calibrate_s`` seconds at every frame (``rolling``).  The
      closure fraction is ``(open - EAR) / (open - closed_ear_ratio * open)`` clipped to [0, 1]
      (``closed_ear_ratio`` 0.3: a shut eye's EAR is about 0.3 of an open one's).
    - ``perclos_window_s`` 60: the moving window of PERCLOS (EAR form: time fraction with
      EAR < ``ear_closed``; P70 / P80: time fraction with closure fraction >= 0.7 / 0.8), and of
      the blink rate; both are "not yet valid" until the window has filled.
      ``perclos_alarm`` 0.15: DROWSY alarm while the valid EAR-form PERCLOS exceeds it.

    Mouth (MAR = inner-lip mouth aspect ratio):

    - a yawn opens when MAR > ``yawn_mar_open`` 0.6 and closes when MAR < ``yawn_mar_close``
      0.45 (hysteresis); it counts once it has lasted ``yawn_min_s`` 1.5.
    - ``yawn_break_count`` 3 yawns within ``yawn_break_window_s`` 600 (10 minutes) raise the
      BREAK_SUGGESTED alarm, which lasts ``break_alarm_s`` 10.

    Head (yaw > 0: the driver turns to his/her left; pitch > 0: looks up):

    - looking left / right: |yaw| > ``look_yaw_deg`` 20.
    - DISTRACTED alarm: |yaw| > ``distraction_yaw_deg`` 30 or |pitch| >
      ``distraction_pitch_deg`` 20 for ``distraction_s`` 2.0 without a break.
    - eye state "uncertain" (excluded from PERCLOS, never counted as closed) when |yaw| >
      ``uncertain_yaw_deg`` 30 or |pitch| > ``uncertain_pitch_deg`` 25.
    - NO_FACE alarm after ``no_face_s`` 1.0 without a face.

    Detection and tracking (see :mod:`hwcodesign.dsm.tracking`):

    - ``detect_every`` 5: run the face detector every K frames (the deliverable: "2 or 5");
      in between the box follows the previous shape.
    - ``detect_width`` 480: frames wider than this are shrunk for the detector only
      (landmarks always use the full frame).
    - with a track, ``roi_detect`` (true) detects in the region around it first: the box
      grown by ``roi_margin`` 0.25 of its side on every side, scaled so that the face is
      ``roi_face_px`` 120 pixels wide (dlib's HOG finds faces of 80 pixels and more).
    - a tracked shape is implausible, and a detection runs at once, when its box is smaller
      than ``min_face_px`` 40 (also the smallest face the Haar and MTCNN detectors look for,
      in pixels of the detector's frame), less than ``min_inside`` 0.6 of it lies in the
      frame, its centre moved more than ``max_jump`` 0.35 box widths or its size changed by
      more than ``max_scale_change`` 0.3 since the previous frame.
    - ``lost_after_misses`` 2: the track is dropped after this many detections in a row that
      found no face.
    """

    ear_closed: float = 0.25
    closed_alarm_s: float = 1.6
    closed_alarm_frames: int | None = None
    long_closure_s: float = 0.5
    blink_min_s: float = 0.0
    reopen_min_s: float = 0.4
    calibrate_s: float = 10.0
    baseline: str = "calibrate"
    open_ear_percentile: float = 90.0
    closed_ear_ratio: float = 0.3
    perclos_window_s: float = 60.0
    perclos_alarm: float = 0.15
    yawn_mar_open: float = 0.6
    yawn_mar_close: float = 0.45
    yawn_min_s: float = 1.5
    yawn_break_count: int = 3
    yawn_break_window_s: float = 600.0
    break_alarm_s: float = 10.0
    look_yaw_deg: float = 20.0
    distraction_yaw_deg: float = 30.0
    distraction_pitch_deg: float = 20.0
    distraction_s: float = 2.0
    uncertain_yaw_deg: float = 30.0
    uncertain_pitch_deg: float = 25.0
    no_face_s: float = 1.0
    detect_every: int = 5
    detect_width: int = 480
    roi_detect: bool = True
    roi_margin: float = 0.25
    roi_face_px: int = 120
    min_face_px: float = 40.0
    min_inside: float = 0.6
    max_jump: float = 0.35
    max_scale_change: float = 0.3
    lost_after_misses: int = 2

    WHAT = "dsm options"
    CONSTRAINTS = {
        "ear_closed": _POSITIVE,
        "closed_alarm_s": _SECONDS,
        "closed_alarm_frames": Nullable(Integer(1, None)),
        "long_closure_s": _SECONDS,
        "blink_min_s": Real(0, None, as_float=True, description="a number of seconds >= 0"),
        "reopen_min_s": Real(0, None, as_float=True, description="a number of seconds >= 0"),
        "calibrate_s": _SECONDS,
        "baseline": Choice(("calibrate", "rolling")),
        "open_ear_percentile": Real(50, 100, as_float=True),
        "closed_ear_ratio": _FRACTION,
        "perclos_window_s": _SECONDS,
        "perclos_alarm": _FRACTION,
        "yawn_mar_open": _POSITIVE,
        "yawn_mar_close": _POSITIVE,
        "yawn_min_s": Real(0, None, as_float=True, description="a number of seconds >= 0"),
        "yawn_break_count": Integer(1, None),
        "yawn_break_window_s": _SECONDS,
        "break_alarm_s": _SECONDS,
        "look_yaw_deg": _DEGREES,
        "distraction_yaw_deg": _DEGREES,
        "distraction_pitch_deg": _DEGREES,
        "distraction_s": _SECONDS,
        "uncertain_yaw_deg": _DEGREES,
        "uncertain_pitch_deg": _DEGREES,
        "no_face_s": _SECONDS,
        "detect_every": Integer(1, None),
        "detect_width": Integer(64, None),
        "roi_detect": Boolean(),
        "roi_margin": Real(0, 4, as_float=True),
        "roi_face_px": Integer(40, None),
        "min_face_px": _POSITIVE,
        "min_inside": Real(0, 1, as_float=True),
        "max_jump": _POSITIVE,
        "max_scale_change": _FRACTION,
        "lost_after_misses": Integer(1, None),
    }

    def check_rules(self) -> None:
        """The yawn hysteresis must open above where it closes."""
        self.require(self.yawn_mar_close < self.yawn_mar_open,
                     f"yawn_mar_close ({self.yawn_mar_close}) must be below yawn_mar_open "
                     f"({self.yawn_mar_open})")
