"""Cost stage: target boards and GPUs (``targets/*.yaml``), the analytic latency/resource model
of the ERT kernel (its inputs in :mod:`.ert_design`, the FPGA building blocks it counts in
:mod:`.fpga_blocks`), a roofline for GPUs and its per-layer form over ONNX graphs
(:mod:`.gpu_roofline`).  Formulas and their limits: ``ESTIMATOR.md``."""

from ..bitwidth import index_bits, index_byte_count
from .conv_estimate import ConvDims, ConvEstimate, estimate_conv
from .ert_design import HLSDesign, ModelDims, Widths
from .ert_estimate import Estimate, choose_leaf_storage, estimate, operation_counts, roofline
from .fpga_blocks import bram18_for, dsp_for, uram_for
from .gpu_roofline import RooflineReport, graph_macs, roofline_onnx
from .targets import FPGATarget, GPUTarget, Target, list_targets, load_target

__all__ = ["ConvDims", "ConvEstimate", "Estimate", "FPGATarget", "GPUTarget", "HLSDesign",
           "ModelDims", "RooflineReport", "Target", "Widths", "bram18_for", "choose_leaf_storage",
           "dsp_for", "estimate", "estimate_conv", "graph_macs", "index_bits", "index_byte_count",
           "list_targets", "load_target", "operation_counts", "roofline", "roofline_onnx",
           "uram_for"]
