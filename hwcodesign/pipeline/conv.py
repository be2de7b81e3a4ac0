"""The codebook-convolution flows: a fixed-point codebook Conv2d (or one layer of a stage-wise
checkpoint) exported as a Vitis HLS project with the emulator's golden outputs and
multiplication count recorded, ready for ``hwcodesign verify``."""

from __future__ import annotations

from pathlib import Path

from ..emit.hls_conv import default_tb_inputs, export_conv_hls
from ..quantize.fixed_conv import ConvQuantSpec, FixedConv, load_checkpoint_layer, quantize_conv
from ..verify.conv_emulator import ConvCounters, dense_fixed, emulate_conv, emulate_dense

__all__ = ["export_checkpoint_layer", "export_verified_conv"]


def export_verified_conv(fixed: FixedConv, out_dir, *, input_size, structure: str = "codebook",
                         name: str = "codebook_conv", part: str = "xczu9eg-ffvb1156-2-e",
                         clock_mhz: float = 300.0, tb_inputs=None,
                         extra_config: dict | None = None) -> Path:
    """Emulate the testbench inputs (default :func:`default_tb_inputs`), then export ``fixed``
    with those golden outputs and the emulator's counters recorded in ``hwcodesign.yaml``."""
    inputs = default_tb_inputs(fixed, tuple(input_size)) if tb_inputs is None else tb_inputs
    counters = ConvCounters()
    dense = None
    if structure == "direct":
        dense = dense_fixed(fixed)
        expected = emulate_dense(fixed, inputs, dense, counters)
    else:
        expected = emulate_conv(fixed, inputs, counters)
    counts = counters.per_input()
    extra = {"emulator_counts_per_input": counts, **(extra_config or {})}
    return export_conv_hls(fixed, out_dir, input_size=input_size, name=name,
                           structure=structure, part=part, clock_mhz=clock_mhz,
                           tb_inputs=inputs, expected=expected, extra_config=extra, dense=dense)


def export_checkpoint_layer(checkpoint, out_dir, *, layer: str | None = None,
                            spec: ConvQuantSpec | None = None, input_size=(16, 16),
                            name: str | None = None, part: str = "xczu9eg-ffvb1156-2-e",
                            clock_mhz: float = 300.0, target: str | None = None
                            ) -> tuple[Path, FixedConv]:
    """Quantize one codebook Conv2d of a stage-wise ``checkpoint.pt`` and export it verified
    (:func:`export_verified_conv`); return (project path, the FixedConv)."""
    layer, book, bias, geometry = load_checkpoint_layer(checkpoint, layer)
    fixed = quantize_conv(book, spec or ConvQuantSpec(), bias=bias,
                          stride=geometry.get("stride", 1), padding=geometry.get("padding", 0),
                          dilation=geometry.get("dilation", 1))
    path = export_verified_conv(fixed, out_dir, input_size=input_size, name=name or layer,
                                part=part, clock_mhz=clock_mhz,
                                extra_config={"source": {"checkpoint": str(checkpoint),
                                                         "layer": layer},
                                              **({"target": {"name": target}} if target
                                                 else {})})
    return path, fixed
