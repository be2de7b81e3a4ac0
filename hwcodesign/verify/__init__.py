"""Verify stage, checks only: the bit-exact emulators (ERT, codebook convolution), csim of
exported kernels, and ``verify`` of every artifact by the kind it records
(:mod:`.registry`: ERT and conv HLS projects, ONNX files through :mod:`.onnx_check`, which
needs onnxruntime)."""

from .conv_emulator import ConvCounters, emulate_conv
from .ert_emulator import COUNTER_KEYS, Counters, emulate, to_pixels
from .registry import VERIFIERS, artifact_kind, register_verifier, verify_project
from .report import Check, VerifyReport

__all__ = ["COUNTER_KEYS", "VERIFIERS", "Check", "ConvCounters", "Counters", "VerifyReport",
           "artifact_kind", "emulate", "emulate_conv", "register_verifier", "to_pixels",
           "verify_project"]
