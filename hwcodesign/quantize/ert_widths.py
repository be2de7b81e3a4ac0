"""The width of every intermediate value of the fixed-point ERT's arithmetic (the steps of
:mod:`.fixed_ert`), proven from the spec's widths and the quantized model's own value ranges.

The spec computes every intermediate as a 64-bit two's-complement integer (modulo 2^64 where a
hostile box makes a product wrap).  Each width here bounds the exact value of one step for any
input: a product of an a-bit and a b-bit value needs a + b bits, a sum of k terms of at most b
bits needs b + ceil(log2 k), an arithmetic right shift by s removes s bits, a saturation to b
bits leaves b.  A width is capped at 64: where the bound passes 64 bits the spec wraps modulo
2^64, and so does a 64-bit register.  An integer of the width given therefore holds the spec's
value exactly -- which is why the HLS kernel built with ``ap_types`` declares its intermediates
at these widths (its multipliers are then exactly as wide as the cost model counts) and still
agrees with the emulator bit for bit.

The model facts the bounds need beyond the spec (the centred mean shape's and the reciprocal's
widths, the exact leaf-sum widths, the largest leaf shift, the DL L-vector's width) are
:func:`model_facts` of a :class:`~hwcodesign.quantize.FixedERT`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from ..bitwidth import signed_bits
from .leaf_codebooks import dl_preshift

#: the kernel's int arguments (box corners, image size) and a difference of two of them
COORD_BITS, BOX_BITS = 32, 33


def ceil_log2(count: int) -> int:
    """Bits a sum of ``count`` terms adds to the widest term: ceil(log2 count), 0 for 1."""
    return max(0, int(count) - 1).bit_length()


@dataclass(frozen=True)
class ModelFacts:
    """What the widths need of a quantized model beyond its spec (see :func:`model_facts`)."""

    fq_bits: int = 30            # the centred mean shape, Q mean_frac
    recip_bits: int = 40         # the unsigned reciprocal of sum |fq|^2
    leaf_sum_bits: int = 1       # widest exact leaf sum of a plain or VQ cascade
    max_leaf_shift: int = 0      # largest shape_frac - leaf_frac of a plain or VQ cascade
    code_sum_bits: int = 1       # widest DL L-vector entry
    max_atoms: int = 1           # most atoms of a DL cascade
    dl_preshift: int = 0         # left shift of DL products before the rounding shift
    dl: bool = False             # the leaves are DL codes (the increment is a decoded product)

    def to_dict(self) -> dict:
        return asdict(self)


def model_facts(fixed) -> ModelFacts:
    """The :class:`ModelFacts` of a FixedERT."""
    plain = [c for c in fixed.cascades if c.codebook is None or c.codebook.method == "vq"]
    dl = [c.codebook for c in fixed.cascades if c.codebook is not None
          and c.codebook.method == "dl"]
    return ModelFacts(
        fq_bits=signed_bits(fixed.fq), recip_bits=fixed.recip_bits,
        leaf_sum_bits=max((c.leaf_sum_bits for c in plain), default=1),
        max_leaf_shift=max((c.leaf_shift for c in plain), default=0),
        code_sum_bits=max((b.code_sum_bits for b in dl), default=1),
        max_atoms=max((b.size for b in dl), default=1),
        dl_preshift=dl_preshift(dl), dl=bool(dl))


@dataclass(frozen=True)
class DatapathWidths:
    """Signed widths, in bits, of the kernel's intermediates (names as in the kernel)."""

    sim_product: int    # fq * shape
    sim_dot: int        # dot_p, dot_q: the sum of 2N products
    sim_room: int       # dp, dq: dot >> mean_frac, clamped to 62 - recip_bits
    sim_scaled: int     # dp * recip
    rot_product: int    # p * dx
    rot: int            # p * dx - q * dy
    unit: int           # ux: the rotated offset >> feature shift, plus the anchor
    box_product: int    # w * ux
    scaled: int         # (left << S) + w * ux + 2^(S-1)
    pixel: int          # px, py: scaled >> S
    leaf_sum: int       # a cascade's exact leaf sum
    step: int           # leaf_sum << leaf_shift (DL: the rounded, shifted product)
    update: int         # shape + step, before the overflow rule
    lam: int            # a DL L-vector entry
    dl_product: int     # atom * lam
    dl_dot: int         # the dictionary product of one coordinate
    dl_round: int       # (dl_dot << dl_preshift) + its rounding constant
    out_product: int    # w * shape
    out_sum: int        # (left << S) + w * shape

    def to_dict(self) -> dict:
        return asdict(self)


def datapath_widths(spec, n_landmarks: int, facts: ModelFacts | None = None) -> DatapathWidths:
    """The widths of :class:`DatapathWidths` for a QuantSpec ``spec``, ``n_landmarks`` and the
    model's :class:`ModelFacts` (the defaults bound any model of the spec's ranges)."""
    f = facts or ModelFacts()
    s_bits, s_frac = spec.shape_bits, spec.shape_frac
    feature_shift = spec.coef_frac + spec.delta_frac - s_frac
    sim_product = f.fq_bits + s_bits
    sim_dot = min(64, sim_product + ceil_log2(2 * n_landmarks))
    sim_room = min(62 - f.recip_bits, max(1, sim_dot - spec.mean_frac))
    rot = spec.coef_bits + spec.delta_bits + 1
    unit = max(rot - feature_shift, s_bits) + 1
    box_product = min(64, BOX_BITS + unit)
    scaled = min(64, max(box_product, COORD_BITS + s_frac) + 2)
    dl_dot = min(64, spec.atom_bits + f.code_sum_bits + ceil_log2(f.max_atoms))
    dl_round = min(64, dl_dot + f.dl_preshift + 1)
    step = dl_round if f.dl else f.leaf_sum_bits + f.max_leaf_shift
    out_product = min(64, BOX_BITS + s_bits)
    return DatapathWidths(
        sim_product=sim_product, sim_dot=sim_dot, sim_room=sim_room,
        sim_scaled=sim_room + f.recip_bits + 1,
        rot_product=spec.coef_bits + spec.delta_bits, rot=rot, unit=unit,
        box_product=box_product, scaled=scaled, pixel=max(1, scaled - s_frac),
        leaf_sum=f.leaf_sum_bits, step=step, update=max(s_bits, step) + 1,
        lam=f.code_sum_bits, dl_product=spec.atom_bits + f.code_sum_bits, dl_dot=dl_dot,
        dl_round=dl_round, out_product=out_product,
        out_sum=min(64, max(out_product, COORD_BITS + s_frac) + 1))


def fixed_datapath_widths(fixed) -> DatapathWidths:
    """:func:`datapath_widths` of a FixedERT (its spec, landmarks and :func:`model_facts`)."""
    return datapath_widths(fixed.spec, fixed.n_landmarks, model_facts(fixed))
