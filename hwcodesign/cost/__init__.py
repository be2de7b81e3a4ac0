"""Cost stage: target boards and GPUs (``targets/*.yaml``), the analytic latency/resource model
of the ERT kernel (its inputs in :mod:`.ert_design`, its structure in :mod:`.ert_structure`,
how that structure is priced in :mod:`.ert_kernel`, the FPGA building blocks it counts in
:mod:`.fpga_blocks`, calibration from synthesis reports in :mod:`.calibration`), a roofline for
GPUs and its per-layer form over ONNX graphs (:mod:`.gpu_roofline`).  Formulas, their limits
and the uncalibrated constants: ``ESTIMATOR.md``."""

from ..bitwidth import index_bits, index_byte_count
from .conv_estimate import ConvDims, ConvEstimate, estimate_conv
from .ert_design import RETIRED_FIELDS, HLSDesign, ModelDims, Widths
from .ert_estimate import Estimate, choose_leaf_storage, estimate, operation_counts, roofline
from .ert_structure import KernelStructure, kernel_structure
from .fpga_blocks import bram18_for, dsp_for, uram_for
from .gpu_roofline import RooflineReport, graph_macs, roofline_onnx
from .targets import FPGATarget, GPUTarget, Target, list_targets, load_target

__all__ = ["RETIRED_FIELDS", "ConvDims", "ConvEstimate", "Estimate", "FPGATarget", "GPUTarget",
           "HLSDesign", "KernelStructure", "ModelDims", "RooflineReport", "Target", "Widths",
           "bram18_for", "choose_leaf_storage", "dsp_for", "estimate", "estimate_conv",
           "graph_macs", "index_bits", "index_byte_count", "kernel_structure", "list_targets",
           "load_target", "operation_counts", "roofline", "roofline_onnx", "uram_for"]
