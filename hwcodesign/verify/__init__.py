"""Verify stage: the bit-exact emulators (ERT, codebook convolution), csim of exported kernels,
``verify`` of HLS projects and of ONNX files (:mod:`.onnx_check`, which needs onnxruntime)."""

from .conv_emulator import ConvCounters, emulate_conv
from .ert_emulator import COUNTER_KEYS, Counters, emulate, to_pixels
from .ert_project import export_verified, verify_project
from .report import Check, VerifyReport

__all__ = ["COUNTER_KEYS", "Check", "ConvCounters", "Counters", "VerifyReport", "emulate",
           "emulate_conv", "export_verified", "to_pixels", "verify_project"]
