"""How far the fixed-point ERT can land from the float predictor, derived from the widths of a
:class:`~hwcodesign.quantize.QuantSpec` alone (not from the integers ``quantize_ert`` makes).

The float reference is :class:`hwcodesign.ert.ShapePredictor` (dlib's float32 arithmetic); the
fixed side is the arithmetic documented in :mod:`hwcodesign.quantize.fixed_ert`.  Per face, with
S, M, C, R, D, O the spec's shape, mean, coef, recip, delta and out fractions, and u = 2^-24
(float32 rounding), cascade by cascade:

- the shapes start ``E = 2^-(S+1)`` apart per coordinate (the mean shape rounded to Q S);
- p, q: the fixed fit uses the centred mean rounded to Q M (each coordinate within 2^-(M+1),
  so its norm within (2|f| + d) d, d = sqrt(2N) 2^-(M+1)), the current shape E away, the
  reciprocal rounded to Q R, and two floors (Q S, Q C); the float fit is rounded to float32;
- each sample point: the offset p dx - q dy with dx rounded to Q D (2^-(D+1)), one floor at
  Q S, the anchor landmark E away, and the float side's three float32 roundings; in pixels
  that is w times as much (h for y).  A read can differ only where the float sample point lies
  within that error of a pixel boundary (x.5 before rounding): such a face is *flip-possible*;
- elsewhere every read, so every split and every leaf, is the same, and the shapes move apart
  only by the leaves' rounding (half a leaf's step: 2^-S, or 2 peak / (2^(leaf_bits-1) - 1.5)
  for per-cascade / per-model scales with the cascade's (model's) peak, and for per-leaf
  scales the leaf's own peak, or the cascade's peak / 2^(2^leaf_exp_bits - 1)) plus the float
  side's float32 additions (u times the partial sum, per tree);
- the output floors to Q O: landmarks differ by at most w E + 2^-O pixels (h E for y).

The preconditions (no saturation of p, q and the shape, no clamp of the fit) are checked; where
one fails the bound does not apply and :func:`fixed_float_bound` raises AssertionError.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hwcodesign.ert import ShapePredictor, similarity_to
from hwcodesign.ert.predictor import FaceBatch

U32 = 2.0 ** -24    # float32 unit roundoff
SLACK = 1e-9        # float64 evaluation of the bound and of the float predictor's pixel maths


class _RecordingBatch(FaceBatch):
    """A FaceBatch that keeps the float shape each cascade starts from."""

    def features(self, mean, current, anchor_idx, deltas, chunk=256):
        self.starts.append(np.array(current, dtype=np.float32, copy=True))
        return super().features(mean, current, anchor_idx, deltas, chunk)


@dataclass
class FloatTrace:
    """The float predictor's landmarks (B, N, 2) float64 pixels and, per cascade, the float32
    unit-box shape (B, N, 2) it started from."""

    landmarks: np.ndarray
    starts: list


def trace_float(model, image, boxes) -> FloatTrace:
    """Run :class:`ShapePredictor` (numpy backend) on ``boxes`` of ``image``, recording the shape
    at the start of every cascade."""
    batch = _RecordingBatch.from_items([(image, boxes)])
    batch.starts = []
    landmarks = ShapePredictor(model, backend="numpy").predict_batch(batch)
    return FloatTrace(landmarks, batch.starts)


@dataclass
class Bound:
    """Per face: ``pixels`` (B, N, 2), the most the fixed landmarks can differ from the float
    ones where no read can flip; ``flip_possible`` (B,), faces with a sample point within its
    error of a pixel boundary; ``reads_near_boundary``, how many reads those are in all."""

    pixels: np.ndarray
    flip_possible: np.ndarray
    reads_near_boundary: int
    float_landmarks: np.ndarray


def leaf_rounding(model, spec) -> list[np.ndarray]:
    """Per cascade, (N, 2): the sum over trees of the largest rounding error of a leaf of that
    tree, per coordinate, implied by the spec's leaf widths (see the module notes)."""
    limit = (1 << (spec.leaf_bits - 1)) - 1.5
    floor_step = 2.0 ** -spec.shape_frac
    peaks = [float(np.abs(c.leaves).max()) for c in model.cascades]
    out = []
    for cas, peak in zip(model.cascades, peaks):
        leaves = np.abs(cas.leaves.astype(np.float64))                  # (T, L, 2N)
        if spec.leaf_scale == "per_leaf":
            own = leaves.max(axis=2, keepdims=True)                      # each leaf's peak
            coarsest = 2 * peak / (limit * 2.0 ** ((1 << spec.leaf_exp_bits) - 1))
            step = np.maximum(np.maximum(2 * own / limit, coarsest), floor_step)
        else:
            top = max(peaks) if spec.leaf_scale == "per_model" else peak
            step = np.full(leaves.shape[:2] + (1,), max(2 * top / limit, floor_step))
        worst = np.broadcast_to(step / 2, leaves.shape).max(axis=1)     # (T, 2N)
        out.append(worst.sum(axis=0).reshape(-1, 2))
    return out


def _fit_error(f, cur, err, spec):
    """|p_fixed - p_float| and |q_fixed - q_float| (B,) bounds, and the float p, q (B,)."""
    s, m, c, r = spec.shape_frac, spec.mean_frac, spec.coef_frac, spec.recip_frac
    fx, fy = f[:, 0], f[:, 1]
    f2 = float((f * f).sum())
    d = np.sqrt(f.size) * 2.0 ** -(m + 1)
    norm_err = (2 * np.sqrt(f2) + d) * d
    fq2_lo = (np.sqrt(f2) - d) ** 2
    assert fq2_lo > 0, "bound: the mean shape's landmarks coincide at mean_frac"
    t = cur - cur.mean(axis=1, keepdims=True)
    p_real = (t[:, :, 0] @ fx + t[:, :, 1] @ fy) / f2
    q_real = (t[:, :, 1] @ fx - t[:, :, 0] @ fy) / f2
    ex, ey = err[:, :, 0], err[:, :, 1]
    mean_rounding = 2.0 ** -(m + 1) * (np.abs(cur) + err).sum(axis=(1, 2)) / fq2_lo
    out = []
    for real, shape_err in ((p_real, ex @ np.abs(fx) + ey @ np.abs(fy)),
                            (q_real, ey @ np.abs(fx) + ex @ np.abs(fy))):
        tau = mean_rounding + shape_err / fq2_lo + np.abs(real) * norm_err / fq2_lo
        dot = (np.abs(real) + tau) * (f2 + norm_err)          # |dot| / 2^(M+S)
        floors = dot * 2.0 ** -(r + 1) + 2.0 ** -s * (1 / fq2_lo + 2.0 ** -(r + 1)) + 2.0 ** -c
        total = tau + floors + U32 * np.abs(real) * (1 + 1e-6) + SLACK
        assert (np.abs(real) + total < 2.0 ** (spec.coef_bits - 1 - c) - 2.0 ** -c).all(), \
            "bound: p or q may saturate coef_bits"
        recip_bits = int(np.ceil(np.log2(2.0 ** r / fq2_lo + 1))) + 1
        assert (dot * 2.0 ** s < 2.0 ** (61 - recip_bits)).all(), "bound: the fit may clamp"
        out.append(total)
    return out[0], out[1]


def fixed_float_bound(model, spec, image, boxes) -> Bound:
    """The bound of the module notes for the faces ``boxes`` (B, 4) of ``image``."""
    s, d_frac = spec.shape_frac, spec.delta_frac
    trace = trace_float(model, image, boxes)
    box = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    left, top = box[:, 0:1], box[:, 1:2]
    w, h = box[:, 2:3] - left, box[:, 3:4] - top
    mean = model.mean_shape.astype(np.float64)
    f = mean - mean.mean(axis=0)
    n = model.n_landmarks
    err = np.full((len(box), n, 2), 2.0 ** -(s + 1))                # mean shape at Q S
    flip = np.zeros(len(box), bool)
    near = 0
    room = 2.0 ** (spec.shape_bits - 1 - s)
    for cas, start, leaf_err in zip(model.cascades, trace.starts, leaf_rounding(model, spec)):
        cur = start.astype(np.float64)
        tform = similarity_to(model.mean_shape, start).astype(np.float64)
        pf, qf = tform[:, 0, 0][:, None], tform[:, 1, 0][:, None]
        if n > 1:
            dp, dq = (e[:, None] for e in _fit_error(f, cur, err, spec))
        else:  # both sides use the identity
            dp = dq = np.zeros((len(box), 1))
        d0, d1 = (cas.deltas[:, k].astype(np.float64) for k in range(2))
        half_d = 2.0 ** -(d_frac + 1)
        anchor = cur[:, cas.anchor_idx, :]
        anchor_err = err[:, cas.anchor_idx, :]
        for axis, (a, b, da, db, scale, origin) in enumerate((
                (pf * d0, -qf * d1, dp, dq, w, left), (qf * d0, pf * d1, dq, dp, h, top))):
            u = a + b + anchor[:, :, axis]
            rounding32 = U32 * (2 * (np.abs(a) + np.abs(b)) + np.abs(u)) * (1 + 1e-6)
            du = (da * (np.abs(d0) + half_d) + db * (np.abs(d1) + half_d)
                  + (np.abs(pf) + np.abs(qf)) * half_d + 2.0 ** -s + anchor_err[:, :, axis]
                  + rounding32)
            z = scale * u + origin + 0.5
            e = scale * du + SLACK * (1 + np.abs(z))
            at_edge = np.floor(z - e) != np.floor(z + e)
            near += int(at_edge.sum())
            flip |= at_edge.any(axis=1)
        peaks = np.abs(cas.leaves.astype(np.float64)).max(axis=1).sum(axis=0).reshape(n, 2)
        assert (np.abs(cur) + err + peaks + leaf_err < room).all(), \
            "bound: the shape may overflow shape_bits"
        err = err + leaf_err + cas.n_trees * U32 * (np.abs(cur) + peaks) * (1 + 1e-6)
    scale = np.stack([w, h], axis=2)                                   # (B, 1, 2)
    pixels = scale * err + 2.0 ** -spec.out_frac + SLACK * (1 + np.abs(trace.landmarks))
    return Bound(pixels, flip, near, trace.landmarks)
