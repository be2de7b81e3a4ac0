"""Thin-plate spline warps of an image region, applied with ``cv2.remap``.

A warp is given by control points: each moves from where it is in the source image (``src``)
to where it is in the result (``dst``); a fixed point has ``src == dst``.  ``cv2.remap`` needs,
for every result pixel, where to sample the source, so the spline is fitted in the inverse
direction (``f(dst_i) = src_i``, no smoothing): it interpolates the control points exactly, so
that a fixed point stays in place and a moved one lands where it was sent.

Only a window (``x0, y0, x1, y1``) is resampled; the displacement is faded to zero over the
window's outer ``feather`` pixels, so that the warped window joins the untouched image without
a seam (the control points that matter lie well inside the window).
"""

from __future__ import annotations

import numpy as np


def _kernel(r2: np.ndarray) -> np.ndarray:
    """The thin-plate radial basis U = r^2 log r^2 (0 at r = 0)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        out = r2 * np.log(r2)
    return np.nan_to_num(out, nan=0.0, posinf=0.0, neginf=0.0)


class ThinPlateSpline:
    """The 2-D thin-plate spline with ``f(points[i]) = values[i]`` exactly (points (n, 2)
    distinct, values (n, 2)); :meth:`__call__` evaluates it at (m, 2) points."""

    def __init__(self, points: np.ndarray, values: np.ndarray):
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        v = np.asarray(values, dtype=np.float64).reshape(-1, 2)
        n = len(p)
        # centre and scale for conditioning (the spline is affine-invariant in its input)
        self._c = p.mean(axis=0)
        self._s = float(np.abs(p - self._c).max()) or 1.0
        q = (p - self._c) / self._s
        a = np.zeros((n + 3, n + 3))
        a[:n, :n] = _kernel(((q[:, None, :] - q[None, :, :]) ** 2).sum(-1))
        a[:n, n] = a[n, :n] = 1.0
        a[:n, n + 1:] = q
        a[n + 1:, :n] = q.T
        b = np.zeros((n + 3, 2))
        b[:n] = v
        self._coef = np.linalg.solve(a, b)
        self._q = q

    def __call__(self, xy: np.ndarray) -> np.ndarray:
        """f at the points ``xy`` (m, 2) -> (m, 2)."""
        q = (np.asarray(xy, dtype=np.float64).reshape(-1, 2) - self._c) / self._s
        n = len(self._q)
        d2 = ((q * q).sum(1)[:, None] + (self._q * self._q).sum(1)[None, :]
              - 2.0 * q @ self._q.T)
        return _kernel(np.maximum(d2, 0.0)) @ self._coef[:n] + self._coef[n] \
            + q @ self._coef[n + 1:]


def warp_window(image: np.ndarray, src: np.ndarray, dst: np.ndarray, window,
                feather: float = 6.0, step: int = 3) -> np.ndarray:
    """``image`` with the window ``(x0, y0, x1, y1)`` (inclusive, clipped to the image)
    resampled so that every control point ``src[i]`` appears at ``dst[i]`` (see the module
    notes; the spline is evaluated every ``step`` pixels and interpolated between);
    returns a new image, the input is not changed."""
    import cv2

    h, w = image.shape[:2]
    x0, y0 = max(0, int(np.floor(window[0]))), max(0, int(np.floor(window[1])))
    x1, y1 = min(w - 1, int(np.ceil(window[2]))), min(h - 1, int(np.ceil(window[3])))
    out = image.copy()
    if x1 <= x0 or y1 <= y0:
        return out
    spline = ThinPlateSpline(dst, src)
    # the spline is smooth: evaluate it every ``step`` pixels, interpolate bilinearly between
    gx = np.arange(x0, x1 + step, step, dtype=np.float64)
    gy = np.arange(y0, y1 + step, step, dtype=np.float64)
    cx, cy = np.meshgrid(gx, gy)
    coarse = np.stack([cx.ravel(), cy.ravel()], axis=1)
    disp = (spline(coarse) - coarse).reshape(len(gy), len(gx), 2).astype(np.float32)
    ys, xs = np.mgrid[y0:y1 + 1, x0:x1 + 1].astype(np.float32)
    fx, fy = (xs - x0) / step, (ys - y0) / step
    dx = cv2.remap(disp[..., 0], fx, fy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    dy = cv2.remap(disp[..., 1], fx, fy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    edge = np.minimum(np.minimum(xs - x0, x1 - xs), np.minimum(ys - y0, y1 - ys))
    fade = np.clip(edge / max(feather, 1e-9), 0.0, 1.0)
    fade = fade * fade * (3 - 2 * fade)  # smoothstep
    map_x = xs + dx * fade
    map_y = ys + dy * fade
    # the maps hold source coordinates of the whole image: the window may pull pixels from
    # outside itself (the lid skin above the eye)
    patch = cv2.remap(image, map_x, map_y, interpolation=cv2.INTER_LINEAR,
                      borderMode=cv2.BORDER_REFLECT)
    out[y0:y1 + 1, x0:x1 + 1] = patch
    return out


def ellipse_ring(centre, rx: float, ry: float, count: int = 12) -> np.ndarray:
    """``count`` points (count, 2) on the ellipse of half-axes ``rx``, ``ry`` around
    ``centre``: a ring of fixed control points that confines a warp."""
    a = np.linspace(0.0, 2 * np.pi, count, endpoint=False)
    return np.stack([centre[0] + rx * np.cos(a), centre[1] + ry * np.sin(a)], axis=1)
