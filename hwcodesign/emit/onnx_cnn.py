"""ONNX export of CNNs, accelerated layers kept as weight-sharing structure (Jetson targets).

The dense part of a network goes through PyTorch's TorchScript-based exporter
(``torch.onnx.export(..., dynamo=False)``).  Why not the default dynamo exporter of torch 2.13:
it needs ``onnxscript``, which is not a dependency here, and it names nodes by ATen op rather
than by module, while the TorchScript exporter names every node by its module path
(``/fire2/expand3x3/Conv``) -- which is how the per-layer roofline and the MAC cross-check
find a layer -- and folds eval-mode batch norms into the preceding convolutions.

Codebook layers (:mod:`hwcodesign.cnn.layers`) are *not* traced: tracing their forward pass
records dozens of dynamic-shape ops (Shape, Gather on shapes, Concat) around each reshape.
Each one is exported as a placeholder node and then replaced by a subgraph written here with
``onnx.helper``, node for node what the layer's forward pass computes:

1. ``Conv`` (1x1, ``group = S``) of the input with the codewords (VQ) or atoms (DL):
   the subspace responses, (B, S*K, H, W) or (B, S*L, H, W);
2. DL only, for each of the alpha slots ``a``: ``Gather`` (axis 1) of the atom responses by
   ``lam_index[a]``, ``Mul`` by ``lam_value[a]``, then ``Add`` over the slots: the K_dl
   representative responses;
3. ``Pad`` with zeros (the layer's padding; a transposed conv first dilates the responses
   by its stride with ``Reshape`` + ``Pad`` + ``Reshape`` + ``Slice``);
4. for each kernel position (u, v): ``Slice`` of the shifted, strided window, ``Gather``
   (axis 1) by Gamma's indices of that position into S x M channels and ``Split`` into the
   S subspace maps (B, M, h, w); one ``Sum`` adds all positions' and subspaces' maps and the
   bias (onnxruntime runs a ``ReduceSum`` over the subspace axis 4x slower than this).  The
   Slice and the Gather commute (rows/columns vs channels); the exporter puts first the one
   that leaves less data to move (the Gather, when S x M channels of the padded map are fewer
   elements than the S x K responses of every window -- the common case for DL).

No dense M x N x kh x kw weight exists in the graph for an accelerated layer, so the MAC
saving survives export: the graph's multiplications are the 1x1 convolution's and, for DL,
the alpha ``Mul``s -- exactly the layer's ``count_multiplications``.  Node names start with the
layer's module path (``/fire2/expand3x3/...``), initializers are called
``<layer>.codewords`` / ``<layer>.atoms`` / ``<layer>.lam_value.<a>`` / ``<layer>.plug_index.<p>``.

Graphs have static shapes (a fixed batch, 1 by default: what TensorRT builds fastest), opset
17, pass ``onnx.checker.check_model(full_check=True)`` and carry inferred shapes for every
value.  :func:`export_cnn_onnx` records in the model's metadata (``hwcodesign``, a JSON string)
the input shape, the accelerated layers and, when given, how to rebuild the PyTorch reference
(:class:`hwcodesign.cnn.assembly.ModelRecipe`), which ``hwcodesign verify model.onnx``
uses.
"""

from __future__ import annotations

import copy
import io
import json
import os
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._io import atomic_write_bytes
from ..errors import ConfigError, ExportError, ModelFormatError

__all__ = ["METADATA_KEY", "OPSET", "export_cnn_onnx", "read_metadata", "save_onnx"]

#: The lowest opset written (the issue's minimum; TensorRT 8.5+ on JetPack 5/6 parses it).
OPSET = 17
#: Key of the JSON metadata entry (``ModelProto.metadata_props``) written by the exporter.
METADATA_KEY = "hwcodesign"
_STUB_DOMAIN = "hwcodesign.stub"
_STUB_OP = "CodebookLayer"


# ----------------------------------------------------------------------------- graph helper
class _Subgraph:
    """Nodes and initializers of one codebook layer, named under the layer's module path."""

    def __init__(self, name: str) -> None:
        self.prefix = "/" + name.replace(".", "/")
        self.layer = name
        self.nodes: list = []
        self.initializers: list = []
        self._count: dict[str, int] = {}

    def const(self, suffix: str, array: np.ndarray) -> str:
        from onnx import numpy_helper

        name = f"{self.layer}.{suffix}"
        self.initializers.append(numpy_helper.from_array(np.ascontiguousarray(array), name))
        return name

    def _node_name(self, what: str) -> str:
        n = self._count.get(what, 0)
        self._count[what] = n + 1
        return f"{self.prefix}/{what}" + (f"_{n}" if n else "")

    def node(self, op: str, inputs: Sequence[str], what: str, *, output: str | None = None,
             **attrs) -> str:
        from onnx import helper

        node_name = self._node_name(what)
        out = output or f"{node_name}_output_0"
        self.nodes.append(helper.make_node(op, list(inputs), [out], name=node_name, **attrs))
        return out

    def split(self, src: str, parts: int, size: int, what: str, position: int) -> list[str]:
        """``Split`` of ``src`` along axis 1 into ``parts`` pieces of ``size`` channels."""
        from onnx import helper

        sizes = self.ints(f"split_sizes.{position}", [size] * parts)
        node_name = self._node_name(what)
        outs = [f"{node_name}_output_{i}" for i in range(parts)]
        self.nodes.append(helper.make_node("Split", [src, sizes], outs, name=node_name, axis=1))
        return outs

    def ints(self, suffix: str, values: Sequence[int]) -> str:
        return self.const(suffix, np.asarray(values, dtype=np.int64))


def _to_numpy(t, dtype=None) -> np.ndarray:
    a = t.detach().cpu().numpy()
    return a if dtype is None else a.astype(dtype)


def _responses(g: _Subgraph, layer, x: str, float_dtype) -> str:
    """Steps 1-2 of the module notes: (B, N, H, W) -> (B, S*K, H, W)."""
    s = layer.n_subspaces
    if layer.method == "vq":
        w = g.const("codewords", _to_numpy(layer.codewords, float_dtype))
        return g.node("Conv", [x, w], "SubspaceConv", group=s, kernel_shape=[1, 1])
    w = g.const("atoms", _to_numpy(layer.atoms, float_dtype))
    y = g.node("Conv", [x, w], "SubspaceConv", group=s, kernel_shape=[1, 1])
    r = None
    for a in range(layer.lam_index.shape[0]):
        idx = g.const(f"lam_index.{a}", _to_numpy(layer.lam_index[a], np.int64))
        val = g.const(f"lam_value.{a}",
                      _to_numpy(layer.lam_value[a], float_dtype).reshape(1, -1, 1, 1))
        picked = g.node("Gather", [y, idx], "LambdaGather", axis=1)
        term = g.node("Mul", [picked, val], "LambdaMul")
        r = term if r is None else g.node("Add", [r, term], "LambdaAdd")
    return r


def _position_term(g: _Subgraph, layer, r: str, position: int, starts, ends, steps,
                   gather_first: bool) -> list[str]:
    """One kernel position: the shifted, strided window of the responses, gathered by Gamma
    into S x M channels and split into the S subspace maps (B, M, h, w) that the final sum
    adds.  Gather (channels) and Slice (rows, columns) commute; ``gather_first`` picks the
    order that moves fewer elements."""
    idx = g.const(f"plug_index.{position}", _to_numpy(layer.plug_index[position], np.int64))
    if gather_first:
        picked = g.node("Gather", [r, idx], "PlugGather", axis=1)
        picked = _window(g, picked, starts, ends, steps, position)
    else:
        win = _window(g, r, starts, ends, steps, position)
        picked = g.node("Gather", [win, idx], "PlugGather", axis=1)
    if layer.n_subspaces == 1:
        return [picked]
    return g.split(picked, layer.n_subspaces, layer.out_channels, "SubspaceSplit", position)


def _gather_first(layer, rows: int, padded: tuple[int, int], out: tuple[int, int]) -> bool:
    """True when gathering the S*M plugged channels of the whole padded map moves fewer
    elements than slicing the ``rows`` response channels at every position first."""
    s_m = layer.n_subspaces * layer.out_channels
    return s_m * padded[0] * padded[1] < rows * out[0] * out[1]


def _window(g: _Subgraph, src: str, starts, ends, steps, position: int) -> str:
    return g.node("Slice", [src, g.ints(f"window_start.{position}", starts),
                            g.ints(f"window_end.{position}", ends),
                            g.ints(f"window_axes.{position}", [2, 3]),
                            g.ints(f"window_step.{position}", steps)], "Window")


def _pad(g: _Subgraph, src: str, top: int, bottom: int, left: int, right: int,
         what: str) -> str:
    if not any((top, bottom, left, right)):
        return src
    pads = g.ints(f"{what.lower()}_pads", [0, 0, top, left, 0, 0, bottom, right])
    return g.node("Pad", [src, pads], what, mode="constant")


def _plug_and_sum(g: _Subgraph, layer, r: str, windows, rows: int, padded, out_shape,
                  output: str, float_dtype) -> None:
    """Steps 4-5: plug the responses ``r`` (B, rows, *padded) into the M output channels at
    every kernel position's window and sum.

    Gathering first (one ``Gather`` of all P x S x M plugged channels, one ``ReduceSum`` over
    the S subspaces, then each position's ``Slice`` of its M channels and window) moves fewer
    elements when P S M x padded map < P x rows x output map; otherwise each position slices
    its window of the responses first, then gathers and splits it by subspace."""
    b, ho, wo = out_shape
    s, m, positions = layer.n_subspaces, layer.out_channels, len(windows)
    if not _gather_first(layer, rows, padded, (ho, wo)):
        terms = []
        for p, (starts, ends, steps) in enumerate(windows):
            terms += _position_term(g, layer, r, p, starts, ends, steps, False)
        _sum(g, layer, terms, float_dtype, (1, -1, 1, 1), output)
        return
    index = _to_numpy(layer.plug_index, np.int64).reshape(-1)  # (P, S, M) flattened
    picked = g.node("Gather", [r, g.const("plug_index", index)], "PlugGather", axis=1)
    hp, wp = padded
    if s > 1:
        picked = g.node("Reshape", [picked, g.ints("subspace_split",
                                                   [b * positions, s, m * hp * wp])],
                        "SubspaceSplit")
        picked = g.node("ReduceSum", [picked, g.ints("subspace_axis", [1])], "SubspaceSum",
                        keepdims=0)
        picked = g.node("Reshape", [picked, g.ints("position_maps",
                                                   [b, positions * m, hp, wp])],
                        "PositionMaps")
    terms = []
    for p, (starts, ends, steps) in enumerate(windows):
        terms.append(g.node("Slice", [picked, g.ints(f"window_start.{p}", [p * m, *starts]),
                                      g.ints(f"window_end.{p}", [(p + 1) * m, *ends]),
                                      g.ints(f"window_axes.{p}", [1, 2, 3]),
                                      g.ints(f"window_step.{p}", [1, *steps])], "Window"))
    _sum(g, layer, terms, float_dtype, (1, -1, 1, 1), output)


def _sum(g: _Subgraph, layer, terms: list[str], float_dtype, shape, output: str) -> str:
    """One ``Sum`` of every position's and subspace's plugged map and the bias."""
    if layer.bias is not None:
        terms = [*terms, g.const("bias", _to_numpy(layer.bias, float_dtype).reshape(shape))]
    if len(terms) == 1:
        return g.node("Identity", terms, "Output", output=output)
    return g.node("Sum", terms, "ShiftedSum", output=output)


def _conv2d_nodes(g: _Subgraph, layer, x: str, in_shape, output: str, float_dtype) -> None:
    b, _, h, w = in_shape
    ho, wo = layer.output_size(h, w)
    top, bottom, left, right = layer._pad
    r = _pad(g, _responses(g, layer, x, float_dtype), top, bottom, left, right, "Pad")
    (kh, kw), (sh, sw), (dh, dw) = layer.kernel_size, layer.stride, layer.dilation
    windows = [([u * dh, v * dw], [u * dh + sh * (ho - 1) + 1, v * dw + sw * (wo - 1) + 1],
                [sh, sw]) for u in range(kh) for v in range(kw)]
    _plug_and_sum(g, layer, r, windows, layer.n_subspaces * layer.params.k,
                  (h + top + bottom, w + left + right), (b, ho, wo), output, float_dtype)


def _dilate(g: _Subgraph, r: str, b: int, c: int, h: int, w: int, sh: int, sw: int) -> str:
    """Insert sh-1 / sw-1 zero rows / columns between the responses (no multiplications)."""
    if sh == 1 and sw == 1:
        return r
    r = g.node("Reshape", [r, g.ints("dilate_split", [b, c, h, 1, w, 1])], "DilateSplit")
    pads = g.ints("dilate_pads", [0, 0, 0, 0, 0, 0, 0, 0, 0, sh - 1, 0, sw - 1])
    r = g.node("Pad", [r, pads], "DilatePad", mode="constant")
    r = g.node("Reshape", [r, g.ints("dilate_merge", [b, c, h * sh, w * sw])], "DilateMerge")
    return g.node("Slice", [r, g.ints("dilate_start", [0, 0]),
                            g.ints("dilate_end", [(h - 1) * sh + 1, (w - 1) * sw + 1]),
                            g.ints("dilate_axes", [2, 3])], "DilateCrop")


def _conv_transpose_nodes(g: _Subgraph, layer, x: str, in_shape, output: str,
                          float_dtype) -> None:
    b, _, h, w = in_shape
    ho, wo = layer.output_size(h, w)
    (kh, kw), (sh, sw), (dh, dw) = layer.kernel_size, layer.stride, layer.dilation
    (ph, pw), (oh, ow) = layer.padding, layer.output_padding
    rows = layer.n_subspaces * layer.params.k
    r = _dilate(g, _responses(g, layer, x, float_dtype), b, rows, h, w, sh, sw)
    eh, ew = dh * (kh - 1), dw * (kw - 1)
    r = _pad(g, r, eh, eh + oh, ew, ew + ow, "Pad")
    padded = ((h - 1) * sh + 1 + 2 * eh + oh, (w - 1) * sw + 1 + 2 * ew + ow)
    windows = []
    for u in range(kh):
        top = ph + (kh - 1 - u) * dh
        for v in range(kw):
            left = pw + (kw - 1 - v) * dw
            windows.append(([top, left], [top + ho, left + wo], [1, 1]))
    _plug_and_sum(g, layer, r, windows, rows, padded, (b, ho, wo), output, float_dtype)


def _linear_nodes(g: _Subgraph, layer, x: str, in_shape, output: str, float_dtype) -> None:
    lead = tuple(in_shape[:-1])
    rows = int(np.prod(lead, dtype=np.int64)) if lead else 1
    x4 = g.node("Reshape", [x, g.ints("rows_shape", [rows, in_shape[-1], 1, 1])], "RowsAsImage")
    r = _responses(g, layer, x4, float_dtype)
    idx = g.const("plug_index.0", _to_numpy(layer.plug_index[0], np.int64))
    picked = g.node("Gather", [r, idx], "PlugGather", axis=1)
    terms = [picked] if layer.n_subspaces == 1 else \
        g.split(picked, layer.n_subspaces, layer.out_channels, "SubspaceSplit", 0)
    out = g.node("Sum", terms, "SubspaceSum") if len(terms) > 1 else picked
    out = g.node("Reshape", [out, g.ints("out_shape", [*lead, layer.out_channels])],
                 "OutputShape")
    if layer.bias is None:
        g.node("Identity", [out], "Output", output=output)
    else:
        g.node("Add", [out, g.const("bias", _to_numpy(layer.bias, float_dtype))], "BiasAdd",
               output=output)


# ----------------------------------------------------------------------------- tracing stub
@dataclass
class _Call:
    name: str
    layer: object
    in_shape: tuple[int, ...] = ()
    out_shape: tuple[int, ...] = ()


def _stub_function():
    import torch

    class CodebookStub(torch.autograd.Function):
        """Runs the codebook layer; exports as one placeholder node replaced afterwards."""

        @staticmethod
        def forward(ctx, x, index, calls):
            call = calls[index]
            # the layer's own ops must not enter the trace: the stub is all the tracer sees
            tracing = torch._C._get_tracing_state()
            torch._C._set_tracing_state(None)
            try:
                out = call.layer(x)
            finally:
                torch._C._set_tracing_state(tracing)
            call.in_shape, call.out_shape = tuple(x.shape), tuple(out.shape)
            return out

        @staticmethod
        def symbolic(g, x, index, calls):
            out = g.op(f"{_STUB_DOMAIN}::{_STUB_OP}", x, call_i=index)
            out.setType(x.type().with_sizes(list(calls[index].out_shape)))
            return out

    return CodebookStub


def _stub_module(stub, call_index: int, calls: list):
    from torch import nn

    class CodebookExport(nn.Module):
        def forward(self, x):
            return stub.apply(x, call_index, calls)

    return CodebookExport()


def _replace_codebook_layers(model, calls: list) -> list[str]:
    """Swap every codebook layer of ``model`` (a copy) for an export stub; their names."""
    from ..cnn.layers import _CodebookLayer

    stub = _stub_function()
    names = []
    for name, module in list(model.named_modules()):
        if isinstance(module, _CodebookLayer):
            module.requires_grad_(False)  # no autograd graph through the stub
            calls.append(_Call(name, module))
            parent_name, _, leaf = name.rpartition(".")
            parent = model.get_submodule(parent_name) if parent_name else model
            if not leaf:
                raise ConfigError("a bare codebook layer cannot be exported; wrap it in a "
                                  "module")
            setattr(parent, leaf, _stub_module(stub, len(calls) - 1, calls))
            names.append(name)
    return names


def _layer_nodes(call: _Call, x: str, output: str, float_dtype) -> _Subgraph:
    from ..cnn.layers import CodebookConv2d, CodebookConvTranspose2d, CodebookLinear

    g = _Subgraph(call.name)
    layer = call.layer
    if isinstance(layer, CodebookConvTranspose2d):
        _conv_transpose_nodes(g, layer, x, call.in_shape, output, float_dtype)
    elif isinstance(layer, CodebookConv2d):
        if len(call.in_shape) != 4:
            raise ExportError(f"{call.name}: export needs a batched (B, N, H, W) input, got "
                              f"{call.in_shape}")
        _conv2d_nodes(g, layer, x, call.in_shape, output, float_dtype)
    elif isinstance(layer, CodebookLinear):
        _linear_nodes(g, layer, x, call.in_shape, output, float_dtype)
    else:  # pragma: no cover -- _replace_codebook_layers only collects these
        raise ExportError(f"{call.name}: no ONNX form for {type(layer).__name__}")
    return g


def _splice(proto, calls: list, float_dtype) -> None:
    """Replace the placeholder nodes by the layers' subgraphs, in place, in graph order."""
    graph = proto.graph
    nodes = list(graph.node)
    del graph.node[:]
    used = set()
    for node in nodes:
        if node.domain != _STUB_DOMAIN:
            graph.node.append(node)
            continue
        index = next(a.i for a in node.attribute if a.name == "call")
        if index in used:
            raise ExportError(f"{calls[index].name}: a codebook layer called more than once "
                              "cannot be exported (give each call its own layer)")
        used.add(index)
        sub = _layer_nodes(calls[index], node.input[0], node.output[0], float_dtype)
        graph.node.extend(sub.nodes)
        graph.initializer.extend(sub.initializers)
    kept = [op for op in proto.opset_import if op.domain != _STUB_DOMAIN]
    del proto.opset_import[:]
    proto.opset_import.extend(kept)
    del graph.value_info[:]  # the exporter's symbolic dims for the placeholders


#: nodes a constant subgraph may be made of (the exporter's pad-amount arithmetic for
#: ``nn.ZeroPad2d``, for instance); anything else is never evaluated at export
_FOLDABLE = {"Constant", "ConstantOfShape", "Concat", "Reshape", "Slice", "Transpose", "Cast",
             "Unsqueeze", "Squeeze", "Gather", "Shape", "Add", "Sub", "Mul", "Div", "Neg",
             "Range", "Expand", "Identity"}
_FOLD_MAX_ELEMENTS = 1 << 16


def _fold_constants(proto) -> None:
    """Evaluate the small subgraphs whose inputs are all constants (the exporter leaves some,
    and shape inference cannot see through them) and store their outputs as initializers."""
    from onnx import helper, numpy_helper
    from onnx.reference import ReferenceEvaluator

    graph = proto.graph
    known = {i.name: numpy_helper.to_array(i) for i in graph.initializer
             if np.prod(i.dims, dtype=np.int64) <= _FOLD_MAX_ELEMENTS}
    keep, folded = [], {}
    for node in graph.node:
        inputs = [i for i in node.input if i]
        if node.op_type in _FOLDABLE and all(i in known for i in inputs):
            feeds = [helper.make_tensor_value_info(
                i, helper.np_dtype_to_tensor_dtype(known[i].dtype), known[i].shape)
                for i in dict.fromkeys(inputs)]
            fetches = [helper.make_tensor_value_info(o, 0, None) for o in node.output]
            model = helper.make_model(helper.make_graph([node], "fold", feeds, fetches),
                                      opset_imports=list(proto.opset_import))
            values = ReferenceEvaluator(model).run(None, {i: known[i] for i in inputs})
            if all(np.asarray(v).size <= _FOLD_MAX_ELEMENTS for v in values):
                for name, value in zip(node.output, values):
                    known[name] = folded[name] = np.asarray(value)
                continue
        keep.append(node)
    if not folded:
        return
    used = {i for n in keep for i in n.input} | {o.name for o in graph.output}
    del graph.node[:]
    graph.node.extend(keep)
    graph.initializer.extend(numpy_helper.from_array(v, k) for k, v in folded.items()
                             if k in used)


# ----------------------------------------------------------------------------- export
def export_cnn_onnx(model, input_shape: Sequence[int], out_path: str | os.PathLike | None = None,
                    *, batch: int = 1, opset: int = OPSET,
                    input_names: Sequence[str] = ("input",),
                    output_names: Sequence[str] | None = None,
                    metadata: Mapping | None = None):
    """Export ``model`` (dense and codebook layers) on an input of one sample's
    ``input_shape`` (e.g. ``(3, 96, 320)``) times ``batch``; returns the ``onnx.ModelProto``.

    The model is not modified (a copy is exported, in eval mode).  ``metadata`` (JSON-able) is
    stored under :data:`METADATA_KEY` with the input shape and the accelerated layers.  With
    ``out_path`` the model is also written there atomically.  Raises ExportError if the graph
    fails ``onnx.checker`` (full check) or strict shape inference.
    """
    import onnx
    import torch

    if opset < OPSET:
        raise ConfigError(f"opset must be >= {OPSET}, got {opset}")
    shape = tuple(int(d) for d in input_shape)
    if not shape or any(d < 1 for d in shape) or batch < 1:
        raise ConfigError(f"input shape must be positive whole numbers, got {tuple(input_shape)}"
                          f" with batch {batch}")
    try:
        param = next(iter(model.parameters()))
        dtype = param.dtype
    except StopIteration:
        dtype = torch.float32
    if dtype not in (torch.float32, torch.float64):
        raise ConfigError(f"export needs a float32 model, got {dtype}")
    work = copy.deepcopy(model).to("cpu", torch.float32).eval()
    calls: list[_Call] = []
    accelerated = _replace_codebook_layers(work, calls)
    example = torch.zeros((batch, *shape), dtype=torch.float32)
    buf = io.BytesIO()
    with warnings.catch_warnings():
        # the TorchScript exporter announces its deprecation on every call (see module notes)
        # and warns about folding Slice steps; neither is actionable here
        warnings.simplefilter("ignore", DeprecationWarning)
        warnings.filterwarnings("ignore", message=".*(legacy TorchScript|Constant folding).*")
        try:
            torch.onnx.export(work, (example,), buf, dynamo=False, opset_version=opset,
                              input_names=list(input_names), do_constant_folding=True,
                              custom_opsets={_STUB_DOMAIN: 1} if calls else None)
        except RuntimeError as exc:
            raise ConfigError(f"the model cannot run on input {(batch, *shape)}: "
                              f"{str(exc).strip().splitlines()[0]}") from None
    proto = onnx.load_from_string(buf.getvalue())
    _name_outputs(proto, output_names)
    _splice(proto, calls, np.float32)
    _fold_constants(proto)
    meta = {"format": 1, "input_shape": [batch, *shape], "accelerated_layers": accelerated,
            "codebooks": {c.name: c.layer.params.summary() for c in calls}}
    if metadata:
        meta.update(dict(metadata))
    entry = proto.metadata_props.add()
    entry.key, entry.value = METADATA_KEY, json.dumps(meta, sort_keys=True)
    proto.producer_name = "hwcodesign"
    try:
        proto = onnx.shape_inference.infer_shapes(proto, check_type=True, strict_mode=True,
                                                  data_prop=True)
        onnx.checker.check_model(proto, full_check=True)
    except (onnx.checker.ValidationError, onnx.shape_inference.InferenceError) as exc:
        raise ExportError(f"exported graph is not valid ONNX: "
                          f"{str(exc).strip().splitlines()[0]}") from None
    if out_path is not None:
        save_onnx(proto, out_path)
    return proto


def _name_outputs(proto, names: Sequence[str] | None) -> None:
    """Call the graph outputs ``names`` (default ``output`` or ``output_0``, ``output_1``...)."""
    outs = proto.graph.output
    if names is None:
        names = ["output"] if len(outs) == 1 else [f"output_{i}" for i in range(len(outs))]
    if len(names) != len(outs):
        raise ConfigError(f"{len(names)} output names for {len(outs)} outputs")
    rename = {o.name: new for o, new in zip(outs, names)}
    for node in proto.graph.node:
        for field_ in (node.input, node.output):
            for i, name in enumerate(field_):
                if name in rename:
                    field_[i] = rename[name]
    for o in outs:
        o.name = rename[o.name]


def save_onnx(proto, out_path: str | os.PathLike) -> Path:
    """Write ``proto`` to ``out_path`` atomically (one file, weights inside)."""
    data = proto.SerializeToString()
    if len(data) >= 2**31:
        raise ExportError(f"{out_path}: model is over 2 GB, which one ONNX file cannot hold")
    atomic_write_bytes(out_path, data)
    return Path(out_path)


def read_metadata(proto) -> dict:
    """The exporter's metadata of a model (empty if it was not written by hwcodesign)."""
    for entry in proto.metadata_props:
        if entry.key == METADATA_KEY:
            try:
                value = json.loads(entry.value)
            except json.JSONDecodeError:
                raise ModelFormatError(f"ONNX metadata {METADATA_KEY!r} is not JSON") from None
            if not isinstance(value, dict):
                raise ModelFormatError(f"ONNX metadata {METADATA_KEY!r} is not a JSON object")
            return value
    return {}


# ----------------------------------------------------------------------------- models
