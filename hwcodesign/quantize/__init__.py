"""Quantize stage: the fixed-point ERT and the spec of its widths and rounding; the fixed-point
codebook convolution (:mod:`.fixed_conv`)."""

from .fixed_conv import ConvQuantSpec, FixedConv, quantize_conv
from .fixed_ert import FixedCascade, FixedERT, leaf_fracs, quantize_ert
from .scaling import sat, wrap
from .spec import QuantSpec

__all__ = ["ConvQuantSpec", "FixedCascade", "FixedConv", "FixedERT", "QuantSpec", "leaf_fracs",
           "quantize_conv", "quantize_ert", "sat", "wrap"]
