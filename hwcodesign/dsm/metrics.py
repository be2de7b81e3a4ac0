"""Per-frame measurements on a 68-point shape (the iBUG 300-W / dlib numbering, 0-based):
eye aspect ratio, mouth aspect ratio and head pose.

- EAR of one eye, points p1..p6 around it (p1, p4 the corners, p2, p3 on the upper lid, p5,
  p6 on the lower one): ``(|p2 - p6| + |p3 - p5|) / (2 |p1 - p4|)``.  The driver's right eye
  is points 36-41 (on the image's left), the left eye 42-47.
- MAR on the inner lips, points p1..p8 = 60..67 (p1, p5 the corners, p2-p4 upper, p6-p8 lower),
  the 68-point equivalent of the deliverable's formula:
  ``(|p2 - p8| + |p3 - p7| + |p4 - p6|) / (2 |p1 - p5|)``.
- Head pose: ``cv2.solvePnP`` of eight landmarks against :data:`FACE_3D`, a generic adult face
  (millimetres; see :data:`FACE_3D_POINTS`; not any one person), with a pinhole camera of focal
  length ``focal_px`` (default: the image width) centred on the image and no distortion.  The
  model's axes are the camera's for a face looking straight into it (x to the image's right, y
  down, z away from the camera), and the rotation is R = Ry(a) Rx(b) Rz(c).  Reported, in
  degrees:
  ``yaw = -a`` (> 0: the driver turns to his/her left, the nose moving toward the image's
  right in an unmirrored image), ``pitch = -b`` (> 0: looking up), ``roll = c`` (> 0: the head
  tilts clockwise in the image).

Landmarks must be sub-pixel (float) image coordinates: rounding them first distorts EAR by up to
a few hundredths on a small face, which is as much as a half-closed eye.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError

N_LANDMARKS = 68
RIGHT_EYE = np.arange(36, 42)
LEFT_EYE = np.arange(42, 48)
INNER_MOUTH = np.arange(60, 68)
JAW, NOSE = np.arange(0, 17), np.arange(27, 36)

#: (landmark index, x, y, z in mm) of the generic 3-D face the pose is solved against.  x and y
#: are the layout of dlib's 68-point mean shape (the average frontal face of its training set),
#: nose tip at the origin, scaled so that the outer eye corners are 90 mm apart (an adult's
#: average); z, the depth behind the nose tip, is from average adult proportions.  A face with
#: the mean shape's layout, seen from the front, thus has yaw = pitch = roll = 0.
FACE_3D_POINTS = (
    (30, 0.0, 0.0, 0.0),        # nose tip (pronasale)
    (27, 0.0, -38.0, 24.0),     # top of the nose, between the eyes (nasion)
    (33, 0.0, 13.6, 16.0),      # below the nose (subnasale)
    (36, -45.0, -36.4, 38.0),   # the driver's right eye, outer corner
    (45, 45.0, -36.4, 38.0),    # the driver's left eye, outer corner
    (48, -28.8, 32.1, 30.0),    # right mouth corner
    (54, 28.8, 32.1, 30.0),     # left mouth corner
    (8, 0.0, 82.2, 28.0),       # chin (menton)
)
POSE_INDEX = np.array([p[0] for p in FACE_3D_POINTS])
FACE_3D = np.array([p[1:] for p in FACE_3D_POINTS], dtype=np.float64)


def check_shape(points: np.ndarray) -> np.ndarray:
    """``points`` as a float64 (68, 2) array; ConfigError for any other shape."""
    p = np.asarray(points, dtype=np.float64)
    if p.shape != (N_LANDMARKS, 2):
        raise ConfigError(f"driver-state metrics need the 68-point landmark layout, got a shape "
                          f"of {p.shape[0] if p.ndim == 2 else p.shape} points")
    return p


def _dist(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.hypot(a[..., 0] - b[..., 0], a[..., 1] - b[..., 1])


def eye_aspect_ratio(eye: np.ndarray) -> float:
    """EAR of the six points (6, 2) of one eye in p1..p6 order; 0 for a degenerate eye (its
    corners coincide)."""
    width = float(_dist(eye[0], eye[3]))
    if width <= 0:
        return 0.0
    return float((_dist(eye[1], eye[5]) + _dist(eye[2], eye[4])) / (2.0 * width))


def mouth_aspect_ratio(mouth: np.ndarray) -> float:
    """MAR of the eight inner-lip points (8, 2) in p1..p8 order; 0 when the corners coincide."""
    width = float(_dist(mouth[0], mouth[4]))
    if width <= 0:
        return 0.0
    heights = _dist(mouth[1], mouth[7]) + _dist(mouth[2], mouth[6]) + _dist(mouth[3], mouth[5])
    return float(heights / (2.0 * width))


@dataclass(frozen=True)
class Pose:
    """Head pose in degrees (signs in the module notes) and the solver's rotation and
    translation (camera frame, mm)."""

    yaw: float
    pitch: float
    roll: float
    rvec: tuple = ()
    tvec: tuple = ()


def camera_matrix(width: int, height: int, focal_px: float | None = None) -> np.ndarray:
    """The pinhole camera (3, 3) the pose uses: focal length ``focal_px`` (default ``width``),
    principal point at the image centre."""
    f = float(focal_px or width)
    return np.array([[f, 0.0, width / 2.0], [0.0, f, height / 2.0], [0.0, 0.0, 1.0]])


def rotation_from_angles(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """The rotation (3, 3) of the module's convention for angles in degrees (the inverse of
    :func:`angles_from_rotation`)."""
    a, b, c = np.radians([-yaw, -pitch, roll])
    ry = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    rx = np.array([[1, 0, 0], [0, np.cos(b), -np.sin(b)], [0, np.sin(b), np.cos(b)]])
    rz = np.array([[np.cos(c), -np.sin(c), 0], [np.sin(c), np.cos(c), 0], [0, 0, 1]])
    return ry @ rx @ rz


def angles_from_rotation(r: np.ndarray) -> tuple[float, float, float]:
    """(yaw, pitch, roll) in degrees of a rotation R = Ry(a) Rx(b) Rz(c) (module notes)."""
    b = math.asin(min(1.0, max(-1.0, -float(r[1, 2]))))
    a = math.atan2(float(r[0, 2]), float(r[2, 2]))
    c = math.atan2(float(r[1, 0]), float(r[1, 1]))
    return -math.degrees(a), -math.degrees(b), math.degrees(c)


def head_pose(points: np.ndarray, width: int, height: int,
              focal_px: float | None = None) -> Pose | None:
    """Head pose of a 68-point shape in an image of ``width`` x ``height``; None when the solver
    finds no pose (degenerate points)."""
    import cv2

    image_points = np.ascontiguousarray(points[POSE_INDEX], dtype=np.float64)
    if not np.all(np.isfinite(image_points)):
        return None
    cam = camera_matrix(width, height, focal_px)
    try:
        ok, rvec, tvec = cv2.solvePnP(FACE_3D, image_points, cam, None,
                                      flags=cv2.SOLVEPNP_SQPNP)
    except cv2.error:
        return None
    if not ok:
        return None
    r, _ = cv2.Rodrigues(rvec)
    if tvec[2, 0] < 0:  # the face behind the camera: the mirror solution
        return None
    yaw, pitch, roll = angles_from_rotation(r)
    return Pose(yaw, pitch, roll, tuple(rvec.ravel().tolist()), tuple(tvec.ravel().tolist()))


@dataclass(frozen=True)
class FaceMetrics:
    """EAR (each eye and their mean), MAR and pose of one shape."""

    ear_left: float
    ear_right: float
    ear: float
    mar: float
    pose: Pose | None


_EYE_A, _EYE_B = [1, 2, 0], [5, 4, 3]
_MOUTH_A, _MOUTH_B = [1, 2, 3, 0], [7, 6, 5, 4]
#: the landmark pairs of every distance EAR and MAR use, in one gather: left eye (3),
#: right eye (3), mouth (4)
_FROM = np.concatenate([LEFT_EYE[_EYE_A], RIGHT_EYE[_EYE_A], INNER_MOUTH[_MOUTH_A]])
_TO = np.concatenate([LEFT_EYE[_EYE_B], RIGHT_EYE[_EYE_B], INNER_MOUTH[_MOUTH_B]])


def _ratio(heights: float, width: float, halves: float = 2.0) -> float:
    return float(heights / (halves * width)) if width > 0 else 0.0


def face_metrics(points: np.ndarray, width: int, height: int,
                 focal_px: float | None = None) -> FaceMetrics:
    """Every measurement of a 68-point float shape (see the module notes); the same values as
    :func:`eye_aspect_ratio` and :func:`mouth_aspect_ratio`, all distances in one gather."""
    p = check_shape(points)
    d = _dist(p[_FROM], p[_TO]).tolist()
    left, right = _ratio(d[0] + d[1], d[2]), _ratio(d[3] + d[4], d[5])
    return FaceMetrics(left, right, (left + right) / 2.0, _ratio(d[6] + d[7] + d[8], d[9]),
                       head_pose(p, width, height, focal_px))
