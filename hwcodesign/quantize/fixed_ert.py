"""The fixed-point ERT: an :class:`~hwcodesign.ert.ERTModel` as integers, and the arithmetic
that the emulator and the HLS kernel both perform, step by step.

Notation: S = shape_frac, M = mean_frac, C = coef_frac, R = recip_frac, D = delta_frac,
O = out_frac; ``>>`` is
an arithmetic right shift (floor division by a power of two, also on negatives); every
intermediate is a 64-bit signed integer, sized below so that none can overflow; ``sat(v, b)``
clamps to the b-bit signed range and ``wrap(v, b)`` keeps the low b bits, two's complement.
Constants are rounded to nearest (half to even) once, here, when quantizing.

Per face, with box (left, top, right, bottom), w = right - left, h = bottom - top, and the
shape ``cur`` (N points, Q S) starting at the mean shape ``mean_q``:

For each cascade:
  1. similarity (skipped for N == 1: p = 2^C, q = 0)::

        dot_p = sum_i fq_x[i] * cur_x[i] + fq_y[i] * cur_y[i]      (fq: centred mean, Q M)
        dot_q = sum_i fq_x[i] * cur_y[i] - fq_y[i] * cur_x[i]
        dp = sat(dot_p >> M, 62 - recip_bits)                      (Q S; the clamp only keeps
        dq = sat(dot_q >> M, 62 - recip_bits)                       the product in 64 bits)
        p = sat((dp * recip) >> (S + R - C), coef_bits)           (recip: 1/sum|fq|^2, Q R)
        q = sat((dq * recip) >> (S + R - C), coef_bits)

     (the centroid of ``cur`` drops out because sum_i fq[i] is 0 up to rounding);
  2. for each pool pixel j with anchor a and offset (dx, dy) (Q D), k = C + D - S::

        ux = ((p * dx - q * dy) >> k) + cur_x[a]                  (Q S)
        uy = ((q * dx + p * dy) >> k) + cur_y[a]
        px = ((left << S) + w * ux + 2^(S-1)) >> S                 (nearest pixel, ties up)
        py = ((top  << S) + h * uy + 2^(S-1)) >> S
        pixel[j] = image[py][px] if 0 <= px < width and 0 <= py < height else 0

  3. for each tree: from node 0, go to 2i+1 if pixel[idx1] - pixel[idx2] > thresh_q[i] else
     2i+2, for depth levels; its leaf is ``leaf_q << leaf_exp`` (Q leaf_frac; ``leaf_exp`` is 0
     except with per_leaf scales, where each leaf vector has its own).  Then, per coordinate,
     the chosen leaves of all the cascade's trees are summed exactly into ``leaf_sum``, an
     integer of ``leaf_sum_bits`` (no sum of one leaf per tree needs more, so the trees may be
     added in any order), and the shape takes the sum once::

        cur = acc_overflow(cur + (leaf_sum << leaf_shift), shape_bits)

  With leaf codebooks (``quantize_ert(..., leaf_codebook=)``, one codebook per cascade), step 3
  reads the leaves through codes:

  - VQ: a leaf holds the index of one of the cascade's K codewords (Q F, ``codeword_bits``,
    scaled as plain leaves are: per-codeword shifts with per_leaf); the leaf a tree adds is its
    codeword, ``codeword_q[index] << codeword_exp[index]``, and the rest is step 3 as above
    (``leaf_sum`` of ``leaf_sum_bits``, ``leaf_shift = S - F``).
  - DL: a leaf holds alpha pairs (atom a_k, coefficient c_k), c_k Q B in ``code_bits``; the
    cascade has a dictionary ``atom_q`` (2N, L) Q A in ``atom_bits``.  The reached leaves'
    coefficients are summed exactly into the L-vector::

        lam[a_k] += c_k          for every tree and slot k            (Q B; an integer of
                                                                       code_sum_bits <=
                                                                       code_acc_bits)

     (``code_sum_bits`` holds any sum of one leaf per tree, so the order does not matter;
     quantizing picks the largest B for which it is at most ``code_acc_bits``).  Then, once
     per cascade and coordinate j, with r = A + B - S (r <= 62; negative where 8-bit atoms
     and codes are together coarser than the shape)::

        dot_j = sum_l atom_q[j][l] * lam[l]                           (Q A + B, exact: |dot_j|
                                                                       < 2^62 since atom_bits +
                                                                       code_acc_bits + log2 L
                                                                       <= 64)
        step_j = (dot_j + (2^(r-1) if r > 0 else 0)) >> r             (Q S, half up)
                 (r < 0: dot_j << -r, exact: atom_bits + code_acc_bits + log2 L - r <= 64)
        cur_j = acc_overflow(cur_j + step_j, shape_bits).

     (The kernel computes both cases as ``((dot_j << P) + 2^(r+P-1)) >> (r + P)``, no rounding
     constant for r + P = 0, with P = ``leaf_codebooks.dl_preshift`` the model's most negative
     r negated, or 0: the same integer, and one shift per cascade in its table.)

Finally, in image pixels (Q O)::

        out_x = ((left << S) + w * cur_x) >> (S - O),  out_y likewise with top, h.

Why it is exact where it can be: a split compares an integer pixel difference with a float
threshold t, and ``diff > t`` equals ``diff > floor(t)``; the mean shape is a constant, so the
division of the least-squares fit becomes a multiply by a reciprocal computed here.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..bitwidth import signed_bits, unsigned_bits
from ..errors import ConfigError
from ..ert.model import ERTModel
from .scaling import fits, per_leaf_scales, quantize, sat
from .spec import QuantSpec


@dataclass
class FixedCascade:
    """One cascade in integers: pool (anchor, Q D offsets), splits, Q L_c leaves."""

    anchor_idx: np.ndarray      # (P,) int64
    deltas_q: np.ndarray        # (P, 2) int64, Q delta_frac
    split_idx: np.ndarray       # (T, S, 2) int64
    thresh_q: np.ndarray        # (T, S) int64, floor(t) clipped
    leaves_q: np.ndarray        # (T, L, 2N) int64, Q leaf_frac
    leaf_frac: int              # fractional bits of this cascade's leaves
    leaf_shift: int             # shape_frac - leaf_frac
    leaf_exp: np.ndarray | None = None  # (T, L) int64 per-leaf left shifts (per_leaf scales)
    #: the leaves' codebook form (leaf_codebooks.FixedVQLeaves / FixedDLLeaves), None for plain
    #: leaves.  A VQ cascade's leaves_q / leaf_exp are its codewords per leaf (the arithmetic
    #: of plain leaves); a DL cascade has no leaf vectors: leaves_q is (T, L, 0), leaf_shift 0.
    codebook: object = None

    @property
    def leaf_values(self) -> np.ndarray:
        """(T, L, 2N) the leaves at Q leaf_frac: ``leaves_q << leaf_exp`` (cached)."""
        if getattr(self, "_leaf_values", None) is None:
            self._leaf_values = (self.leaves_q if self.leaf_exp is None
                                 else self.leaves_q << self.leaf_exp[:, :, None])
        return self._leaf_values

    @property
    def leaf_bound(self) -> np.ndarray:
        """(2N,) per coordinate, the sum over trees of the largest leaf magnitude: no face's
        running sum over this cascade moves further (cached; the leaves are not changed)."""
        if getattr(self, "_leaf_bound", None) is None:
            self._leaf_bound = np.abs(self.leaf_values).max(axis=1).sum(axis=0)
        return self._leaf_bound

    @property
    def leaf_sum_bits(self) -> int:
        """Bits of the signed integer that holds, for every coordinate, any sum of one leaf per
        tree (Q leaf_frac): the kernel's per-cascade leaf accumulator, exact by construction."""
        bound = int(self.leaf_bound.max(initial=0))
        return signed_bits((-bound, bound))

    @property
    def n_trees(self) -> int:
        return int(self.split_idx.shape[0])

    @property
    def depth(self) -> int:
        return int(self.thresh_q.shape[1] + 1).bit_length() - 1

    @property
    def feature_pool_size(self) -> int:
        return int(self.anchor_idx.shape[0])


@dataclass
class FixedERT:
    """An ERT model in the integers of a :class:`QuantSpec` (see the module notes)."""

    spec: QuantSpec
    mean_q: np.ndarray          # (N, 2) int64, Q shape_frac
    fq: np.ndarray              # (N, 2) int64, mean minus its centroid, Q mean_frac
    recip: int                  # round(2^(R + 2M) / sum fq^2), Q recip_frac; 0 when N == 1

    @property
    def recip_bits(self) -> int:
        """Bits of the (unsigned) reciprocal; the similarity step clamps to 62 minus these."""
        return unsigned_bits(self.recip)
    cascades: list[FixedCascade] = field(default_factory=list)

    @property
    def n_landmarks(self) -> int:
        return int(self.mean_q.shape[0])

    @property
    def n_cascades(self) -> int:
        return len(self.cascades)


def leaf_fracs(model: ERTModel, spec: QuantSpec) -> list[int]:
    """Fractional bits of each cascade's leaves: the most for which the largest magnitude still
    fits ``leaf_bits`` (per cascade, or the smallest over cascades for ``per_model``), capped at
    ``shape_frac`` (the accumulator's resolution)."""
    limit = (1 << (spec.leaf_bits - 1)) - 1
    fracs = []
    for c in model.cascades:
        peak = float(np.abs(c.leaves).max()) if c.leaves.size else 0.0
        frac = spec.shape_frac
        while frac > -spec.shape_frac and peak * 2.0 ** frac > limit - 0.5:
            frac -= 1
        fracs.append(frac)
    if spec.leaf_scale == "per_model":
        fracs = [min(fracs)] * len(fracs)
    return fracs


def quantize_ert(model: ERTModel, spec: QuantSpec | None = None, *,
                 leaf_codebook=None) -> FixedERT:
    """Quantize a float model to the integers of ``spec``; raise ConfigError naming the field
    whose width cannot hold the model's values.  ``leaf_codebook`` (CompressedLeaves of
    ``model``, :func:`hwcodesign.quantize.leaf_codebooks.compress_leaves`) replaces every
    cascade's leaves by its VQ or DL codes (see the module notes)."""
    spec = spec or QuantSpec()
    model.validate()  # NaN or inf would become INT64_MIN in the kernel's data
    codes = _leaf_codes(model, leaf_codebook, spec)
    s = spec.shape_frac
    mean = model.mean_shape.astype(np.float64)
    mean_q = quantize(mean, s)
    fq = quantize(mean - mean.mean(axis=0), spec.mean_frac)
    if not fits(mean_q, spec.shape_bits):
        raise ConfigError(f"quant spec: the mean shape does not fit shape_bits = "
                          f"{spec.shape_bits} at shape_frac = {s}")
    recip = 0
    if model.n_landmarks > 1:
        norm = int((fq * fq).sum())
        if norm == 0:
            raise ConfigError("quant spec: the mean shape's landmarks coincide at shape_frac = "
                              f"{s}; no similarity transform can be fitted")
        recip = ((1 << (spec.recip_frac + 2 * spec.mean_frac)) + norm // 2) // norm
        if recip >= 1 << 40:
            raise ConfigError(f"quant spec: recip_frac = {spec.recip_frac} makes the "
                              "reciprocal wider than 40 bits for this mean shape")
    t_lo, t_hi = -(1 << (spec.threshold_bits - 1)), (1 << (spec.threshold_bits - 1)) - 1
    cascades = []
    for c, (cas, frac) in enumerate(zip(model.cascades, leaf_fracs(model, spec))):
        deltas_q = quantize(cas.deltas, spec.delta_frac)
        if not fits(deltas_q, spec.delta_bits):
            peak = float(np.abs(cas.deltas).max())
            raise ConfigError(f"quant spec: cascade {c} has a feature offset of {peak:.3f} box "
                              f"sizes, which delta_bits = {spec.delta_bits} at delta_frac = "
                              f"{spec.delta_frac} cannot hold")
        thresh = np.floor(cas.split_thresh.astype(np.float64))
        thresh = np.nan_to_num(thresh, nan=t_hi, posinf=t_hi, neginf=t_lo)
        # pixel differences lie in [-255, 255]: clipping to [-256, 255] keeps every decision
        thresh_q = np.clip(thresh, max(t_lo, -256), min(t_hi, 255)).astype(np.int64)
        leaf_exp, code = None, codes[c]
        if code is not None and code.method == "vq":
            leaves_q, leaf_exp, frac = code.leaves_q(), code.leaf_exp(), code.frac
        elif code is not None:   # DL: no leaf vectors; the increment arrives at Q S
            leaves_q, frac = np.zeros(cas.leaves.shape[:2] + (0,), np.int64), s
        elif spec.leaf_scale == "per_leaf":
            leaves_q, leaf_exp, frac = per_leaf_scales(cas.leaves, spec)
        elif frac >= 0:
            leaves_q = quantize(cas.leaves, frac)
        else:
            leaves_q = np.rint(cas.leaves.astype(np.float64) / float(1 << -frac)).astype(np.int64)
        cascades.append(FixedCascade(
            anchor_idx=cas.anchor_idx.astype(np.int64), deltas_q=deltas_q,
            split_idx=cas.split_idx.astype(np.int64), thresh_q=thresh_q,
            leaves_q=leaves_q if code is not None else sat(leaves_q, spec.leaf_bits),
            leaf_frac=frac, leaf_shift=s - frac, leaf_exp=leaf_exp, codebook=code))
        if cascades[-1].leaf_sum_bits + cascades[-1].leaf_shift > 62:
            raise ConfigError(f"quant spec: cascade {c}'s leaf sum << {s - frac} would need more "
                              "than 62 bits; lower shape_frac or leaf_bits")
    return FixedERT(spec, mean_q, fq, recip, cascades)


def _leaf_codes(model: ERTModel, leaf_codebook, spec: QuantSpec) -> list:
    """Per cascade, the integer codes of ``leaf_codebook`` (None everywhere without one)."""
    if leaf_codebook is None:
        return [None] * model.n_cascades
    from .leaf_codebooks import CompressedLeaves, quantize_leaf_codes

    if not isinstance(leaf_codebook, CompressedLeaves):
        raise ConfigError(f"leaf_codebook must be CompressedLeaves (compress_leaves), got "
                          f"{type(leaf_codebook).__name__}")
    source = leaf_codebook.model
    if source.n_cascades != model.n_cascades or any(
            a.leaves.shape != b.leaves.shape for a, b in zip(source.cascades, model.cascades)):
        raise ConfigError("leaf_codebook was fitted to another model (its cascades' leaf "
                          "tables differ in number or shape)")
    return quantize_leaf_codes(leaf_codebook, spec)
