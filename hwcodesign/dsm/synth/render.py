"""One synthetic frame: close the eyelids and open the mouth of a face canvas by thin-plate
spline warps, then move the head and degrade the image like a cabin camera.

Eyes (68-point numbering; per eye p1..p6 as in :mod:`hwcodesign.dsm.metrics`): at closure c
the upper-lid points p2, p3 move toward the lower-lid points p6, p5 by ``0.87 c`` of their
distance and the lower-lid points rise by ``0.10 c`` of it, so that a fully closed eye keeps 3 %
of its opening (its EAR is 0.03 of the open one).  The corners, the eyebrows, the nose and a
ring around each eye stay fixed.  What the lid now covers is darkened and a lash line is drawn
along the closed lid.

Mouth: at opening m the lower lips, the chin and the jaw move down (a yawn opens the inner lips
to about the mouth's width), the mouth cavity is darkened; a smile s pulls the corners out and
up.  The nose and a wide ring around mouth and chin stay fixed.

The ground-truth landmarks are the moved control points, carried through the same head motion
(a similarity: roll, scale, translation) as the image, so the ground-truth EAR and MAR are those
of exactly the landmarks the image shows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..metrics import INNER_MOUTH, LEFT_EYE, RIGHT_EYE
from .warp import ellipse_ring, warp_window

UPPER_CLOSE, LOWER_RISE = 0.87, 0.10
_BROWS_NOSE = np.r_[17:31]
_LOWER_FACE = np.r_[3:14, 48:68]
_JAW_WEIGHT = {3: 0.15, 4: 0.3, 5: 0.5, 6: 0.75, 7: 0.92, 8: 1.0, 9: 0.92, 10: 0.75, 11: 0.5,
               12: 0.3, 13: 0.15}


@dataclass(frozen=True)
class FaceState:
    """What one frame shows: closure of each eye (the driver's left, right), mouth opening,
    smile, and the head's similarity (roll in degrees, scale, shift in frame pixels)."""

    closure_left: float = 0.0
    closure_right: float = 0.0
    mouth: float = 0.0
    smile: float = 0.0
    roll: float = 0.0
    scale: float = 1.0
    dx: float = 0.0
    dy: float = 0.0


def close_eye(points: np.ndarray, eye: np.ndarray, c: float) -> np.ndarray:
    """``points`` (68, 2) with the eye ``eye`` (its six indices) closed by ``c`` (module
    notes); a new array."""
    out = points.copy()
    for up, low in ((eye[1], eye[5]), (eye[2], eye[4])):
        d = points[up] - points[low]
        out[up] = points[up] - UPPER_CLOSE * c * d
        out[low] = points[low] + LOWER_RISE * c * d
    return out


def open_mouth(points: np.ndarray, m: float, smile: float) -> np.ndarray:
    """``points`` (68, 2) with the mouth opened by ``m`` and smiling by ``smile``."""
    out = points.copy()
    width = float(np.hypot(*(points[54] - points[48])))
    drop = 0.62 * width * m
    for i in (55, 56, 57, 58, 59, 65, 66, 67):
        out[i, 1] += drop
    for i in (60, 64):
        out[i, 1] += 0.45 * drop
    for i in (61, 62, 63):
        out[i, 1] -= 0.05 * drop
    for i in (48, 54):
        out[i, 1] += 0.4 * drop
    for i, w in _JAW_WEIGHT.items():
        out[i, 1] += 0.8 * drop * w
    if smile > 0:
        pull = 0.08 * width * smile
        out[48] += (-pull, -0.6 * pull)
        out[54] += (pull, -0.6 * pull)
        out[60] += (-0.6 * pull, -0.4 * pull)
        out[64] += (0.6 * pull, -0.4 * pull)
    return out


def _curve(points: np.ndarray, order, s: np.ndarray) -> np.ndarray:
    """Points at parameters ``s`` in [0, 1] of the polyline through ``points[order]`` (four
    points, each segment a third of the parameter)."""
    p = points[list(order)]
    seg = np.minimum((s * 3).astype(int), 2)
    u = (s * 3 - seg)[:, None]
    return p[seg] * (1 - u) + p[seg + 1] * u


_LID_S = np.array([1, 2, 3, 4, 5]) / 6.0  # 1/3 and 2/3 are the landmarks p2/p6 and p3/p5


def eye_controls(points: np.ndarray, eye: np.ndarray, c: float) -> tuple:
    """(src, dst) control points of one eye closed by ``c``: the corners and a ring (fixed),
    and five columns across the eye, each with a fixed point above and below the eye and
    the lids, the middle of the gap and the skin between them moved together, so that the
    spline follows a fold-free stretch of the lid over the eye (a bare pair of lid points
    would make it overshoot into rings)."""
    e = points[eye]
    w = float(np.hypot(*(e[3] - e[0])))
    axis = (e[3] - e[0]) / max(w, 1e-9)
    up = np.array([axis[1], -axis[0]])  # perpendicular, toward the brow
    upper = _curve(e, (0, 1, 2, 3), _LID_S)
    lower = _curve(e, (0, 5, 4, 3), _LID_S)
    gap = upper - lower
    upper2, lower2 = upper - UPPER_CLOSE * c * gap, lower + LOWER_RISE * c * gap
    top, bottom = upper + 0.35 * w * up, lower - 0.3 * w * up
    src = [top, (top + upper) / 2, upper, (upper + lower) / 2, lower, (lower + bottom) / 2,
           bottom]
    dst = [top, (top + upper2) / 2, upper2, (upper2 + lower2) / 2, lower2,
           (lower2 + bottom) / 2, bottom]
    ring = ellipse_ring(e.mean(axis=0), 0.95 * w, 0.6 * w, 14)
    fixed = np.concatenate([e[[0, 3]], ring])
    return np.concatenate([*src, fixed]), np.concatenate([*dst, fixed]), ring


def _mouth_ring(points: np.ndarray) -> np.ndarray:
    region = points[_LOWER_FACE]
    lo, hi = region.min(axis=0), region.max(axis=0)
    c = (lo + hi) / 2
    half = (hi - lo) / 2
    return ellipse_ring(c + (0, 0.35 * half[1]), 1.35 * half[0], 2.1 * half[1], 20)


def _window(points: np.ndarray, pad: float) -> tuple:
    lo, hi = points.min(axis=0) - pad, points.max(axis=0) + pad
    return (lo[0], lo[1], hi[0], hi[1])


def _shade(image: np.ndarray, polygon: np.ndarray, strength: float, sigma: float,
           closed: bool = True, thickness: int = 1) -> None:
    """Darken ``image`` (in place) by ``strength`` inside the polygon (or along the polyline
    when ``closed`` is False), edges softened by a Gaussian of ``sigma``; only the polygon's
    neighbourhood is touched."""
    import cv2

    pad = int(np.ceil(3 * sigma)) + thickness + 2
    h, w = image.shape[:2]
    x0, y0 = np.maximum(np.floor(polygon.min(axis=0)).astype(int) - pad, 0)
    x1, y1 = np.minimum(np.ceil(polygon.max(axis=0)).astype(int) + pad, (w - 1, h - 1))
    if x1 <= x0 or y1 <= y0:
        return
    mask = np.zeros((y1 - y0 + 1, x1 - x0 + 1), np.uint8)
    pts = [(polygon - (x0, y0)).round().astype(np.int32)]
    if closed:
        cv2.fillPoly(mask, pts, 255)
    else:
        cv2.polylines(mask, pts, False, 255, thickness, cv2.LINE_AA)
    soft = cv2.GaussianBlur(mask, (0, 0), sigma).astype(np.float32)[..., None] / 255.0
    part = image[y0:y1 + 1, x0:x1 + 1]
    part[:] = (part * (1 - strength * soft)).round().astype(np.uint8)


def _darken_lids(image: np.ndarray, before: np.ndarray, after: np.ndarray,
                 closure: tuple) -> None:
    """Darken what each closed lid now covers and draw its lash line (in place)."""
    for eye, c in zip((LEFT_EYE, RIGHT_EYE), closure):
        if c <= 0.02:
            continue
        b, a = before[eye], after[eye]
        _shade(image, np.concatenate([b[[0, 1, 2, 3]], a[[2, 1]]]), 0.06 * c, 1.0)
        width = float(np.hypot(*(b[3] - b[0])))
        slit = np.stack([a[0], (a[1] + a[5]) / 2, (a[2] + a[4]) / 2, a[3]])
        _shade(image, slit, 0.5 * c * c, 0.7, closed=False,
               thickness=max(1, int(round(width / 14))))


def _mouth_cavity(image: np.ndarray, points: np.ndarray, m: float) -> None:
    if m > 0.02:
        _shade(image, points[INNER_MOUTH], 0.75 * min(1.0, 1.5 * m), 1.2)


def deform(image: np.ndarray, points: np.ndarray, state: FaceState):
    """(image, landmarks) of the canvas with the eyes and mouth of ``state`` (before the head
    motion); the fixed control points stay where they are."""
    cl, cr = state.closure_left, state.closure_right
    moved = close_eye(close_eye(points, LEFT_EYE, cl), RIGHT_EYE, cr)
    out = image
    if max(cl, cr) > 1e-3:
        src, dst, rings = [points[_BROWS_NOSE]], [points[_BROWS_NOSE]], []
        for eye, c in ((LEFT_EYE, cl), (RIGHT_EYE, cr)):
            s_, d_, ring = eye_controls(points, eye, c)
            src.append(s_)
            dst.append(d_)
            rings.append(ring)
        out = warp_window(out, np.concatenate(src), np.concatenate(dst),
                          _window(np.concatenate(rings), 4.0))
        _darken_lids(out, points, moved, (cl, cr))
    if state.mouth > 1e-3 or state.smile > 1e-3:
        after = open_mouth(moved, state.mouth, state.smile)
        ring = _mouth_ring(points)
        idx = np.r_[_LOWER_FACE, 31:36]
        src = np.concatenate([moved[idx], ring])
        dst = np.concatenate([after[idx], ring])
        out = warp_window(out, src, dst, _window(ring, 4.0))
        _mouth_cavity(out, after, state.mouth)
        moved = after
    return out, moved


def head_matrix(canvas_side: int, frame_size: tuple, state: FaceState) -> np.ndarray:
    """The 2x3 similarity from canvas to frame: roll and scale about the canvas centre, which
    lands at the frame centre plus the shift."""
    import cv2

    w, h = frame_size
    m = cv2.getRotationMatrix2D((canvas_side / 2, canvas_side / 2), -state.roll, state.scale)
    m[:, 2] += (w / 2 + state.dx - canvas_side / 2, h / 2 + state.dy - canvas_side / 2)
    return m


def render(canvas, state: FaceState, frame_size: tuple):
    """(BGR frame, ground-truth landmarks (68, 2) in frame pixels) of ``state``."""
    import cv2

    image, points = deform(canvas.image, canvas.landmarks, state)
    m = head_matrix(canvas.image.shape[0], frame_size, state)
    frame = cv2.warpAffine(image, m, frame_size, flags=cv2.INTER_LINEAR,
                           borderMode=cv2.BORDER_REPLICATE)
    return frame, points @ m[:, :2].T + m[:, 2]


@dataclass(frozen=True)
class Look:
    """Camera and light of a clip: noise sigma, blur sigma, gamma, and the grey low-contrast
    night (near-infrared) look."""

    noise: float = 2.0
    blur: float = 0.0
    gamma: float = 1.0
    night: bool = False


def degrade(frame: np.ndarray, look: Look, rng: np.random.Generator) -> np.ndarray:
    """``frame`` through the clip's camera (module :class:`Look`)."""
    import cv2

    img = frame.astype(np.float32)
    if look.night:
        grey = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY).astype(np.float32)
        grey = 70.0 + 0.45 * (grey - 128.0) + 40.0
        img = np.repeat(grey[..., None], 3, axis=2)
    if look.blur > 0.05:
        img = cv2.GaussianBlur(img, (0, 0), look.blur)
    if abs(look.gamma - 1.0) > 1e-3:
        img = 255.0 * (np.clip(img, 0, 255) / 255.0) ** look.gamma
    if look.noise > 0:
        noise = rng.normal(0.0, look.noise, img.shape[:2]).astype(np.float32)
        img = img + noise[..., None]
    return np.clip(img + 0.5, 0, 255).astype(np.uint8)
