"""The ONNX flows for GPUs: a CNN of a :class:`~hwcodesign.cnn.assembly.ModelRecipe` exported
(float, or int8 QDQ calibrated on sample data), run in onnxruntime against the PyTorch model,
with the checks recorded in the file's metadata; and an ERT model exported as a tree-walk graph.
``hwcodesign verify model.onnx`` re-runs the checks (:mod:`hwcodesign.verify.onnx_check`)."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

from ..errors import ConfigError, VerifyError
from ..verify.onnx_check import (
    FLOAT_TOLERANCE,
    compare_with_torch,
    cpu_int8_support,
    reference_inputs,
)

__all__ = ["OnnxVerifyResult", "export_ert_onnx_file", "export_onnx_verified"]


@dataclass
class OnnxVerifyResult:
    """What :func:`export_onnx_verified` wrote and measured."""

    path: Path
    proto: object
    float_error: float
    int8_error: float | None  # QDQ semantics (what TensorRT runs)
    int8_fused_error: float | None  # onnxruntime's fused int8 CPU kernels, on this CPU
    torch_macs: int
    graph_macs: int
    roofline: object


def export_onnx_verified(recipe, out_path: str | os.PathLike, *, target, batch: int = 1,
                         int8: bool = False, calib: str | None = None,
                         n_check: int = 4) -> OnnxVerifyResult:
    """Build ``recipe``'s model, export it to ``out_path`` (int8 QDQ with ``int8``, calibrated
    on ``calib``), check it against PyTorch and record the checks in its metadata."""
    from ..cnn.assembly import build_cnn_model
    from ..cnn.stagewise import model_macs
    from ..cost import load_target
    from ..cost.gpu_roofline import graph_macs, roofline_onnx
    from ..emit.onnx_cnn import METADATA_KEY, export_cnn_onnx, read_metadata, save_onnx

    t = load_target(target)
    if t.kind != "gpu":
        raise ConfigError(f"target {t.name!r} is a {t.kind}; ONNX export needs a GPU target "
                          "(jetson-*)")
    if int8 and not calib:
        raise ConfigError("--int8 needs --calib DATA (a .npy/.npz of sample inputs, or "
                          "'digits')")
    if calib and not int8:
        raise ConfigError("--calib applies to --int8 only")
    model, shape = build_cnn_model(recipe)
    total, per_layer = model_macs(model, shape)
    proto = export_cnn_onnx(model, shape, batch=batch, metadata={
        "recipe": recipe.to_dict(), "target": t.name, "torch_macs": per_layer,
        "torch_macs_total": total})
    counted = graph_macs(proto)
    if sum(counted.values()) != batch * total:
        raise VerifyError(f"graph MACs {sum(counted.values()):,} differ from the PyTorch "
                          f"model's {batch} x {total:,}")
    x = reference_inputs(recipe.name, shape, max(n_check // batch, 1) * batch, recipe.seed)
    float_error = compare_with_torch(proto, model, x)
    if not float_error <= FLOAT_TOLERANCE:
        raise VerifyError(f"onnxruntime differs from PyTorch by {float_error:.3g} (relative), "
                          f"more than {FLOAT_TOLERANCE:g}")
    int8_error = fused_error = None
    checks = {"float_relative_error": float_error}
    if int8:
        from ..emit.onnx_int8 import load_calibration, quantize_int8

        samples = load_calibration(calib, shape)
        proto = quantize_int8(proto, samples)
        n = len(samples) // batch * batch
        int8_error = compare_with_torch(proto, model, samples[:n], optimize=False)
        fused_error = compare_with_torch(proto, model, samples[:n])
        checks.update(int8_qdq_relative_error_on_calibration=int8_error,
                      int8_ort_fused_relative_error_on_calibration=fused_error,
                      int8_ort_fused_cpu=cpu_int8_support(),
                      int8_calibration=str(calib), int8_calibration_samples=int(len(samples)))
    meta = read_metadata(proto)
    meta["checks_at_export"] = checks
    for entry in proto.metadata_props:
        if entry.key == METADATA_KEY:
            entry.value = json.dumps(meta, sort_keys=True)
    path = save_onnx(proto, out_path)
    report = roofline_onnx(proto, t, precision="int8" if int8 else "fp16")
    return OnnxVerifyResult(path, proto, float_error, int8_error, fused_error, total,
                            sum(counted.values()), report)


def export_ert_onnx_file(model: str | os.PathLike, out_path: str | os.PathLike, *,
                         fixed: bool = False, quant=None, opset: int = 17) -> Path:
    """The ERT model file ``model`` (``.dat`` or ``dlib-68`` / ``dlib-5``) as an ONNX graph:
    the float predictor, or with ``fixed`` / ``quant`` (a QuantSpec YAML) the fixed-point
    model that the emulator computes."""
    from ..emit.onnx_ert import export_ert_onnx
    from ..ert import load_dat
    from ..resources import resolve_model

    ert = load_dat(resolve_model(model))
    if fixed or quant:
        from ..quantize import QuantSpec, quantize_ert

        ert = quantize_ert(ert, QuantSpec.load(quant) if quant else QuantSpec())
    return export_ert_onnx(ert, out_path, opset=opset)
