"""How real numbers become the integers of a fixed-point spec: rounding to a number of
fractional bits, the most fractional bits that still fit a width, block floating point (a
mantissa and a shift per vector), and the two overflow rules (saturate, wrap).

Shared by the fixed-point ERT (:mod:`.fixed_ert`), its leaf codebooks (:mod:`.leaf_codebooks`)
and the fixed-point convolution (:mod:`.fixed_conv`); the emulators apply ``sat`` and ``wrap``
exactly as the kernels do.
"""

from __future__ import annotations

import numpy as np

__all__ = ["fits", "most_frac", "per_leaf_scales", "quantize", "sat", "to_fixed", "wrap"]


def sat(v: np.ndarray, bits: int) -> np.ndarray:
    """Clamp int64 values to the ``bits``-bit signed range."""
    lo, hi = -(1 << (bits - 1)), (1 << (bits - 1)) - 1
    return np.clip(v, lo, hi)


def wrap(v: np.ndarray, bits: int) -> np.ndarray:
    """Keep the low ``bits`` bits of int64 values, as a two's-complement ``bits``-bit integer."""
    if bits >= 64:
        return v
    half = np.int64(1) << np.int64(bits - 1)
    mask = (np.int64(1) << np.int64(bits)) - np.int64(1)
    return ((v + half) & mask) - half


def fits(v: np.ndarray, bits: int) -> bool:
    """Whether every value of ``v`` lies in the ``bits``-bit signed range."""
    lo, hi = -(1 << (bits - 1)), (1 << (bits - 1)) - 1
    return v.size == 0 or (int(v.min()) >= lo and int(v.max()) <= hi)


def quantize(x: np.ndarray, frac: int) -> np.ndarray:
    """round(x * 2^frac) to nearest, half to even, for ``frac`` >= 0."""
    return np.rint(np.asarray(x, dtype=np.float64) * float(1 << frac)).astype(np.int64)


def to_fixed(x: np.ndarray, frac: int) -> np.ndarray:
    """round(x * 2^frac) to nearest, half to even, also for frac < 0 (as :func:`quantize`)."""
    x = np.asarray(x, dtype=np.float64)
    if frac >= 0:
        return np.rint(x * float(1 << frac)).astype(np.int64)
    return np.rint(x / float(1 << -frac)).astype(np.int64)


def most_frac(values: np.ndarray, bits: int, start: int, stop: int) -> int:
    """The largest fraction in [stop, start] at which every value rounds into ``bits`` signed
    bits (``stop`` if none does)."""
    limit = (1 << (bits - 1)) - 1
    peak = float(np.abs(values).max()) if values.size else 0.0
    frac = start
    while frac > stop and peak * 2.0 ** frac > limit - 0.5:
        frac -= 1
    return frac


def per_leaf_scales(leaves: np.ndarray, spec) -> tuple[np.ndarray, np.ndarray, int]:
    """Block floating point for one cascade's leaves (T, L, 2N): the cascade's Q frac F and,
    per leaf vector, a mantissa of leaf_bits and a shift e < 2^leaf_exp_bits with value
    mantissa << e at Q F.  Each leaf gets the most fractional bits (F - e) that hold its own
    largest value; F is the most that every leaf can reach within the shift range, at most
    shape_frac."""
    limit = (1 << (spec.leaf_bits - 1)) - 1
    max_exp = (1 << spec.leaf_exp_bits) - 1
    peak = np.abs(leaves.astype(np.float64)).max(axis=2)                    # (T, L)
    with np.errstate(divide="ignore"):
        own = np.floor(np.log2((limit - 0.5) / peak))                    # +inf for zero leaves
    own = np.minimum(own, spec.shape_frac)
    # the float estimate may be off by one at a power of two: step down where it overflows
    while True:
        over = peak * np.exp2(own) > limit - 0.5
        if not over.any():
            break
        own[over] -= 1
    frac = int(min(spec.shape_frac, own.min() + max_exp)) if own.size else spec.shape_frac
    exp = (frac - np.minimum(own, frac)).astype(np.int64)                  # 0 .. max_exp
    mantissa = np.rint(leaves.astype(np.float64) * np.exp2(frac - exp)[:, :, None])
    return mantissa.astype(np.int64), exp, frac
