"""The quantization spec: every width, fractional-bit count and overflow rule of the fixed-point
ERT, in one validated dataclass that loads from and saves to YAML.

Fixed-point numbers are two's-complement integers v standing for v / 2^frac.  The spec is the
single source of truth for the emulator (:mod:`hwcodesign.verify.ert_emulator`) and the HLS kernel
(:mod:`hwcodesign.emit`), which must agree bit for bit; see :mod:`hwcodesign.quantize.fixed_ert`
for the arithmetic itself.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..config import Choice, Config, Integer

#: allowed range (inclusive) of every integer field
_RANGES = {
    "shape_bits": (16, 32),
    "shape_frac": (8, 29),
    "mean_frac": (8, 28),
    "coef_bits": (8, 32),
    "coef_frac": (4, 28),
    "recip_frac": (8, 30),
    "delta_bits": (4, 24),
    "delta_frac": (2, 22),
    "leaf_bits": (4, 24),
    "leaf_exp_bits": (1, 5),
    "codeword_bits": (4, 24),
    "atom_bits": (4, 24),
    "code_bits": (4, 24),
    "code_acc_bits": (8, 40),
    "threshold_bits": (9, 16),
    "out_frac": (0, 16),
}
_CHOICES = {
    "leaf_scale": ("per_leaf", "per_cascade", "per_model"),
    "acc_overflow": ("saturate", "wrap"),
}


@dataclass(frozen=True)
class QuantSpec(Config):
    """Widths (``*_bits``, signed) and fractional bits (``*_frac``) of the fixed-point ERT.

    - ``shape_*``: landmark coordinates in unit-box units (mean shape, current shape and the
      shape accumulator, which overflows by ``acc_overflow``: saturate or wrap).
    - ``mean_frac``: the centred mean shape that the similarity fit correlates with.
    - ``coef_*``: the similarity-transform coefficients p, q (saturated to ``coef_bits``).
    - ``recip_frac``: the precomputed reciprocal 1 / sum |mean - centroid|^2 (unsigned).
    - ``delta_*``: feature-pool offsets from their anchor landmark.
    - ``leaf_bits``: leaf values; their fractional bits are chosen per cascade or per model
      (``leaf_scale``) as the most that hold the largest leaf, at most ``shape_frac``.  With
      ``per_leaf`` (block floating point) every leaf vector also stores a left shift of
      ``leaf_exp_bits`` (unsigned) to its cascade's scale, so that small leaves keep all
      ``leaf_bits`` significant bits; the kernel shifts a leaf as it adds it.
    - ``threshold_bits``: split thresholds, stored as the integer floor(t) (exact: pixel
      differences are integers) clipped to the pixel-difference range.
    - leaf codebooks (``quantize_ert(..., leaf_codebook=)``, unused otherwise):
      ``codeword_bits``: VQ codewords, scaled like plain leaves (``leaf_scale``, per-codeword
      shifts of ``leaf_exp_bits`` with ``per_leaf``); ``atom_bits``: DL dictionary entries;
      ``code_bits``: DL coefficients; ``code_acc_bits``: the most bits a DL cascade's sum of
      coefficients (its L-vector) may need -- the coefficients' scale is chosen to fit it.
    - ``out_frac``: fractional bits of the output landmarks in image pixels (int32).
    Pixels are uint8.  The defaults fit DSP48 multipliers (27 x 18 bits: the feature offsets
    take the 24-bit side, p and q the 18-bit one) and keep the sample positions as precise as
    dlib's float32 (a coarser shape_frac or delta_frac flips pixel reads that lie within a
    rounding error of a pixel boundary; ERT amplifies each flip).  16-bit leaves with per-leaf
    shifts keep dlib's 68-point model within 0.019 px (mean) of the float model on the shared
    faces (fidelity, not accuracy: ``benchmarks/quant_cost.py``).
    """

    shape_bits: int = 32
    shape_frac: int = 28
    mean_frac: int = 24
    coef_bits: int = 18
    coef_frac: int = 16
    recip_frac: int = 24
    delta_bits: int = 24
    delta_frac: int = 22
    leaf_bits: int = 16
    leaf_scale: str = "per_leaf"
    leaf_exp_bits: int = 4
    threshold_bits: int = 9
    codeword_bits: int = 16
    atom_bits: int = 16
    code_bits: int = 16
    code_acc_bits: int = 32
    acc_overflow: str = "saturate"
    out_frac: int = 8

    WHAT = "quant spec"
    CONSTRAINTS = {**{name: Integer(lo, hi) for name, (lo, hi) in _RANGES.items()},
                   **{name: Choice(options) for name, options in _CHOICES.items()}}

    def check_rules(self) -> None:
        """The widths must leave the arithmetic its headroom (see the class notes)."""
        self.require(self.shape_frac < self.shape_bits - 2,
                     f"shape_frac ({self.shape_frac}) must leave at least 2 integer bits in "
                     f"shape_bits ({self.shape_bits})")
        self.require(self.coef_frac < self.coef_bits, f"coef_frac ({self.coef_frac}) must be "
                     f"less than coef_bits ({self.coef_bits})")
        self.require(self.delta_frac < self.delta_bits, f"delta_frac ({self.delta_frac}) must "
                     f"be less than delta_bits ({self.delta_bits})")
        self.require(self.coef_frac + self.delta_frac >= self.shape_frac,
                     f"coef_frac + delta_frac ({self.coef_frac} + {self.delta_frac}) must be "
                     f"at least shape_frac ({self.shape_frac})")
        self.require(self.shape_frac + self.recip_frac >= self.coef_frac,
                     f"shape_frac + recip_frac ({self.shape_frac} + {self.recip_frac}) must be "
                     f"at least coef_frac ({self.coef_frac})")
        self.require(self.out_frac <= self.shape_frac, f"out_frac ({self.out_frac}) must not "
                     f"exceed shape_frac ({self.shape_frac})")

    @property
    def leaf_exponent_bits(self) -> int:
        """Bits of each leaf's shift: ``leaf_exp_bits`` with ``per_leaf`` scales, else 0."""
        return self.leaf_exp_bits if self.leaf_scale == "per_leaf" else 0
