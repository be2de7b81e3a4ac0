"""INT8 QDQ models in the form TensorRT's explicit quantization reads, and their calibration data.

:func:`quantize_int8` runs onnxruntime's static quantizer (``quantize_static``) on a float
graph from :mod:`hwcodesign.emit.onnx_cnn` with the settings TensorRT expects:

* ``QuantFormat.QDQ``: QuantizeLinear/DequantizeLinear pairs around the float ops (no
  QLinearConv and friends, which TensorRT does not read);
* signed int8 activations and weights, both symmetric: every zero point is 0;
* per-channel weight scales (axis 0 of a Conv weight, the output channels);
* float biases (``QuantizeBias=False``): TensorRT folds the bias itself;
* MinMax calibration on the given sample inputs.

onnxruntime's tool gives exactly this form, so no Q/DQ insertion is written here;
:func:`check_tensorrt_qdq` then checks the result (zero points, int8 types, per-channel weight
scales) and raises ExportError if any node breaks the form.  The accelerated layers' Gather,
Slice, Pad and ReduceSum nodes carry their input's scale through (onnxruntime's QDQ
"direct 8-bit" ops), their 1x1 convolution gets per-channel codeword scales.

Calibration data (:func:`load_calibration`): a ``.npy`` array (N, C, H, W) or a ``.npz`` with
one array, read with ``allow_pickle=False``, or ``digits`` for the digits net's training
images.
"""

from __future__ import annotations

import logging
import tempfile
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from ..errors import DatasetError, ExportError

__all__ = ["quantize_int8", "check_tensorrt_qdq", "load_calibration"]


def load_calibration(spec: str, input_shape: Iterable[int], *, limit: int = 64) -> np.ndarray:
    """Calibration inputs (N, *input_shape) float32 from ``spec`` (see the module notes); at
    most ``limit`` samples.  A shape that does not match is a DatasetError."""
    shape = tuple(int(d) for d in input_shape)
    if spec == "digits":
        from ..cnn.digits import digits_data

        data = digits_data()[0].numpy()
    else:
        path = Path(spec)
        if not path.is_file():
            raise DatasetError(f"--calib: no file {spec!r} (give a .npy/.npz array or "
                               "'digits')")
        try:
            loaded = np.load(path, allow_pickle=False)
        except (ValueError, OSError) as exc:
            raise DatasetError(f"{path}: not a numpy array file ({exc})") from None
        if isinstance(loaded, np.lib.npyio.NpzFile):
            with loaded:
                if len(loaded.files) != 1:
                    raise DatasetError(f"{path}: expected one array, found "
                                       f"{len(loaded.files)} ({', '.join(loaded.files)})")
                data = loaded[loaded.files[0]]
        else:
            data = loaded
    data = np.asarray(data)
    if data.shape[1:] != shape:
        raise DatasetError(f"--calib {spec}: samples have shape {data.shape[1:]}, the model "
                           f"takes {shape}")
    if not np.issubdtype(data.dtype, np.number) or not np.isfinite(data).all():
        raise DatasetError(f"--calib {spec}: samples must be finite numbers")
    if len(data) == 0:
        raise DatasetError(f"--calib {spec}: no samples")
    return np.ascontiguousarray(data[:limit], dtype=np.float32)


def _reader(input_name: str, samples: np.ndarray, batch: int):
    from onnxruntime.quantization import CalibrationDataReader

    class Reader(CalibrationDataReader):
        def __init__(self):  # whole batches of the exported size; a short tail is dropped
            full = len(samples) // batch * batch
            self._batches = iter([samples[i:i + batch] for i in range(0, full, batch)])

        def get_next(self):
            item = next(self._batches, None)
            return None if item is None else {input_name: item}

    return Reader()


def quantize_int8(float_model, samples: np.ndarray):
    """The QDQ int8 model of the float ``float_model`` (an ``onnx.ModelProto``), calibrated
    on ``samples`` (N, C, H, W); returns the checked ``onnx.ModelProto``."""
    import onnx
    from onnxruntime.quantization import QuantFormat, QuantType, quantize_static

    inp = float_model.graph.input[0]
    batch = inp.type.tensor_type.shape.dim[0].dim_value or 1
    if len(samples) < batch:
        raise DatasetError(f"calibration needs at least {batch} samples (the exported batch), "
                           f"got {len(samples)}")
    with tempfile.TemporaryDirectory(prefix="hwcodesign-int8-") as tmp:
        src, dst = Path(tmp) / "float.onnx", Path(tmp) / "int8.onnx"
        onnx.save(float_model, src)
        quiet = logging.getLogger()  # onnxruntime's tool warns on the root logger
        level = quiet.level
        quiet.setLevel(logging.ERROR)
        try:
            quantize_static(
                str(src), str(dst), _reader(inp.name, samples, batch),
                quant_format=QuantFormat.QDQ, activation_type=QuantType.QInt8,
                weight_type=QuantType.QInt8, per_channel=True,
                extra_options={"ActivationSymmetric": True, "WeightSymmetric": True,
                               "QuantizeBias": False})
        except Exception as exc:
            raise ExportError(f"int8 quantization failed: {type(exc).__name__}: "
                              f"{str(exc).splitlines()[0] if str(exc) else ''}") from None
        finally:
            quiet.setLevel(level)
        model = onnx.load(dst)
    for entry in float_model.metadata_props:
        if entry.key not in {e.key for e in model.metadata_props}:
            model.metadata_props.add(key=entry.key, value=entry.value)
    model = onnx.shape_inference.infer_shapes(model, strict_mode=True)
    onnx.checker.check_model(model, full_check=True)
    check_tensorrt_qdq(model)
    return model


def check_tensorrt_qdq(model) -> dict:
    """Check the QDQ form TensorRT reads; returns counts (Q, DQ, per-channel weights).

    Every Q/DQ zero point must be int8 and 0; every DequantizeLinear of a Conv/Gemm weight
    must have one scale per output channel.  Raises ExportError naming the first bad node.
    """
    from onnx import TensorProto, numpy_helper

    inits = {i.name: i for i in model.graph.initializer}
    counts = {"QuantizeLinear": 0, "DequantizeLinear": 0, "per_channel_weights": 0}
    dq_of = {}
    for node in model.graph.node:
        if node.op_type not in ("QuantizeLinear", "DequantizeLinear"):
            continue
        counts[node.op_type] += 1
        if len(node.input) < 3 or node.input[2] not in inits:
            raise ExportError(f"{node.name}: {node.op_type} without a constant zero point")
        zp = inits[node.input[2]]
        if zp.data_type != TensorProto.INT8 or np.any(numpy_helper.to_array(zp) != 0):
            raise ExportError(f"{node.name}: zero point must be int8 0 (symmetric), got "
                              f"{numpy_helper.to_array(zp).ravel()[:4]} of type "
                              f"{TensorProto.DataType.Name(zp.data_type)}")
        if node.op_type == "DequantizeLinear":
            dq_of[node.output[0]] = node
    for node in model.graph.node:
        if node.op_type not in ("Conv", "Gemm") or len(node.input) < 2:
            continue
        dq = dq_of.get(node.input[1])
        if dq is None:
            raise ExportError(f"{node.name}: weight is not dequantized from int8")
        if dq.input[0] not in inits:
            raise ExportError(f"{node.name}: weight is not a constant int8 tensor")
        weight = inits[dq.input[0]]
        scale = numpy_helper.to_array(inits[dq.input[1]])
        channels = weight.dims[0]
        if scale.size != channels:
            raise ExportError(f"{node.name}: weight has {scale.size} scale(s), expected one per "
                              f"output channel ({channels})")
        counts["per_channel_weights"] += 1
    if counts["QuantizeLinear"] == 0:
        raise ExportError("the int8 model has no QuantizeLinear node")
    return counts
