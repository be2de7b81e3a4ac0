"""Emit stage: generated hardware projects from quantized models.

- :func:`export_hls`: a Vitis HLS project (kernel, testbench, tb_data, build.tcl, README,
  hwcodesign.yaml) of a :class:`~hwcodesign.quantize.FixedERT`, bit-exact with the emulator;
- :func:`export_conv_hls` (:mod:`.hls_conv`): the same for a fixed-point codebook convolution;
- :mod:`.hls_project`: what both HLS writers share; :mod:`.tb_data`: the ERT testbench files;
- :mod:`.onnx_ert` (``export_ert_onnx``) and :mod:`.onnx_cnn` / :mod:`.onnx_int8`: ONNX files of
  ERT models and of dense or codebook CNNs (import them directly: they need onnx);
- :func:`c_identifier`, :func:`c_string_literal`, :func:`c_comment`: user strings made safe for
  generated C/C++.
"""

from .hls_conv import export_conv_hls
from .hls_ert import KERNEL_NAMES, LEAF_STORAGES, export_hls, kernel_identifier
from .hls_project import MARKER
from .identifiers import c_comment, c_identifier, c_string_literal
from .tb_data import default_tb_faces, read_landmarks

__all__ = ["KERNEL_NAMES", "LEAF_STORAGES", "MARKER", "c_comment", "c_identifier",
           "c_string_literal", "default_tb_faces", "export_conv_hls", "export_hls",
           "kernel_identifier", "read_landmarks"]
