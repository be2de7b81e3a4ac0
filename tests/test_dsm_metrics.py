"""DSM measurements on constructed shapes: EAR and MAR of known geometry, head pose recovered
from projected 3-D points, and why landmarks must stay sub-pixel."""

import numpy as np
import pytest

from hwcodesign.dsm.metrics import (
    FACE_3D,
    INNER_MOUTH,
    LEFT_EYE,
    POSE_INDEX,
    RIGHT_EYE,
    angles_from_rotation,
    camera_matrix,
    eye_aspect_ratio,
    face_metrics,
    head_pose,
    mouth_aspect_ratio,
    rotation_from_angles,
)
from hwcodesign.errors import ConfigError


def eye(width: float, height: float, cx: float = 0.0, cy: float = 0.0) -> np.ndarray:
    """Six points p1..p6 of an eye: corners at +-width/2, lids at x = +-width/6, +-height/2."""
    w, h = width / 2, height / 2
    return np.array([(-w, 0), (-w / 3, -h), (w / 3, -h), (w, 0), (w / 3, h), (-w / 3, h)]) \
        + (cx, cy)


def mouth(width: float, height: float) -> np.ndarray:
    """Eight inner-lip points p1..p8: corners, three upper and three lower lip points."""
    w, h = width / 2, height / 2
    xs = (-w / 2, 0.0, w / 2)
    upper = [(x, -h) for x in xs]
    lower = [(x, h) for x in reversed(xs)]
    return np.array([(-w, 0), *upper, (w, 0), *lower])


@pytest.mark.parametrize("width,height", [(30, 9), (30, 0), (12.5, 5), (100, 33)])
def test_ear_of_a_constructed_eye_is_height_over_width(width, height):
    assert eye_aspect_ratio(eye(width, height, 7, -3)) == pytest.approx(height / width,
                                                                        abs=1e-12)


def test_ear_is_invariant_to_rotation_scale_and_translation():
    pts = eye(30, 9)
    a = np.radians(37)
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    moved = 2.5 * pts @ rot.T + (100, 40)
    assert eye_aspect_ratio(moved) == pytest.approx(eye_aspect_ratio(pts), abs=1e-12)
    assert eye_aspect_ratio(np.zeros((6, 2))) == 0.0  # degenerate: corners coincide


@pytest.mark.parametrize("width,height", [(40, 0), (40, 10), (40, 30), (22, 30)])
def test_mar_of_a_constructed_mouth(width, height):
    # three equal heights over twice the width: the deliverable's formula
    assert mouth_aspect_ratio(mouth(width, height)) == pytest.approx(3 * height / (2 * width),
                                                                     abs=1e-12)


def shape_68(left_eye, right_eye, inner_mouth) -> np.ndarray:
    s = np.zeros((68, 2))
    s[POSE_INDEX] = FACE_3D[:, :2] + (320, 240)  # a frontal face for the pose
    s[LEFT_EYE], s[RIGHT_EYE], s[INNER_MOUTH] = left_eye, right_eye, inner_mouth
    return s


def test_face_metrics_uses_the_68_point_indices():
    # eyes 30 px wide whose outer corners (45, 36) are the generic face's
    y = 240 - 36.4
    s = shape_68(eye(30, 6, 320 + 30, y), eye(30, 12, 320 - 30, y), mouth(50, 20) + (320, 270))
    assert np.allclose(s[POSE_INDEX], FACE_3D[:, :2] + (320, 240))
    m = face_metrics(s, 640, 480)
    assert m.ear_left == pytest.approx(0.2) and m.ear_right == pytest.approx(0.4)
    assert m.ear == pytest.approx(0.3) and m.mar == pytest.approx(0.6)
    assert m.pose is not None and abs(m.pose.yaw) < 1 and abs(m.pose.roll) < 1
    with pytest.raises(ConfigError, match="68-point"):
        face_metrics(np.zeros((5, 2)), 640, 480)


def test_rounded_landmarks_distort_a_small_eye():
    """Why the backends hand over float landmarks: on an eye 20 px wide, rounding to whole
    pixels moves EAR by more than 0.02."""
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(200):
        pts = eye(20, 5.6, *rng.uniform(0, 1, 2))
        worst = max(worst, abs(eye_aspect_ratio(np.round(pts)) - eye_aspect_ratio(pts)))
    assert worst > 0.02


ANGLES = [(0, 0, 0), (25, -10, 5), (-40, 15, -20), (10, 30, 0), (-55, -5, 12), (5, -35, 30),
          (60, 20, -10), (-15, 5, 45)]


@pytest.mark.parametrize("yaw,pitch,roll", ANGLES)
def test_pose_is_recovered_from_projected_points(yaw, pitch, roll):
    """Noise-free projections of the generic face at known angles give them back within 0.5 deg
    (in fact to numerical precision)."""
    import cv2

    width, height = 640, 480
    rvec, _ = cv2.Rodrigues(rotation_from_angles(yaw, pitch, roll))
    for tvec in ((0.0, 0.0, 600.0), (60.0, -40.0, 450.0)):
        pts, _ = cv2.projectPoints(FACE_3D, rvec, np.array(tvec), camera_matrix(width, height),
                                   None)
        shape = np.zeros((68, 2))
        shape[POSE_INDEX] = pts[:, 0]
        pose = head_pose(shape, width, height)
        assert pose is not None
        assert abs(pose.yaw - yaw) < 0.5 and abs(pose.pitch - pitch) < 0.5 \
            and abs(pose.roll - roll) < 0.5


def test_angle_conventions():
    """yaw > 0: the face turns to the driver's left (the nose toward the image's right);
    pitch > 0: looking up (the nose tip rises above the eyes' line less than the chin drops);
    roll > 0: clockwise in the image.  And the two conversions are inverse."""
    for angles in ANGLES:
        assert np.allclose(angles_from_rotation(rotation_from_angles(*angles)), angles)
    nose = FACE_3D[0] - (0, 0, 50)  # a point in front of the nose tip
    turned_left = rotation_from_angles(30, 0, 0) @ nose
    assert turned_left[0] > 0  # moves to the image's right
    up = rotation_from_angles(0, 30, 0) @ nose
    assert up[1] < 0  # moves up the image (y grows downward)
    clockwise = rotation_from_angles(0, 0, 30) @ np.array([100.0, 0, 0])
    assert clockwise[1] > 0  # the right side of the face goes down: clockwise on screen


def test_degenerate_shapes_have_no_pose():
    assert head_pose(np.full((68, 2), np.nan), 640, 480) is None
    assert head_pose(np.zeros((68, 2)), 640, 480) is None
