"""The flows a user runs, in one place: quantize -> export -> emulate -> record what ``verify``
checks, for ERT HLS projects (:mod:`.ert`), codebook-convolution HLS projects (:mod:`.conv`)
and ONNX files for GPUs (:mod:`.onnx`; onnx, onnxruntime and torch are imported when a flow
runs).  The CLI, ``explore`` and ``dsm`` call these; :mod:`hwcodesign.verify` holds the checks
only."""

from .conv import export_checkpoint_layer, export_verified_conv
from .ert import export_ert_project, export_verified, load_tb_faces
from .onnx import OnnxVerifyResult, export_ert_onnx_file, export_onnx_verified

__all__ = ["OnnxVerifyResult", "export_checkpoint_layer", "export_ert_onnx_file",
           "export_ert_project", "export_onnx_verified", "export_verified",
           "export_verified_conv", "load_tb_faces"]
