"""Per-layer roofline estimate of a CNN on a GPU target (Jetson), from an ONNX graph.

For every layer (the nodes whose names share a module path, ``/fire2/expand3x3/...``, the
names :mod:`hwcodesign.emit.onnx_cnn` writes) the graph gives

* **MACs**, counted from the nodes and their inferred shapes: ``Conv`` = output elements x
  (C_in / group) x kh x kw; ``ConvTranspose`` = *input* elements x (C_out / group) x kh x kw
  (every input pixel meets the kernel once, :mod:`hwcodesign.cnn.macs`' default rule);
  ``Gemm`` / ``MatMul`` = output elements x the reduced dimension; ``Mul`` = one per output
  element (a DL layer's Lambda coefficients).  Everything else -- additions, ``Sum``,
  ``Gather``, ``Slice``, ``Pad``, pooling, activations, batch norms -- counts no MACs, as in
  :mod:`hwcodesign.cnn.macs`, so the totals equal the PyTorch model's count.
* **bytes**: with ``fusion="none"`` (default) every node reads its data inputs and weights
  from DRAM and writes its output back: an upper bound on traffic, and the honest one for the
  gathers, slices and sums of an accelerated layer, which TensorRT runs as separate kernels.
  ``fusion="layer"`` counts a layer's external inputs, weights and outputs once: the lower
  bound a perfectly fused layer reaches.  Reshape-like nodes (Reshape, Flatten, Squeeze,
  Unsqueeze, Identity, Dropout) are views and move nothing; a ``Slice`` or ``Gather`` reads
  only the elements it outputs; Q/DQ nodes of an int8 graph are
  folded into their neighbours, as TensorRT does.  Elements are 2 bytes at ``fp16`` and 1 at
  ``int8``; index tensors 4 bytes (TensorRT's int32); shape arguments (Reshape shapes, Slice
  bounds, pads, axes) are not traffic.

Each layer's time is then :func:`hwcodesign.cost.ert_estimate.roofline` -- ``max(2 MACs / peak,
bytes / bandwidth)`` with the target file's dense peak and DRAM bandwidth -- and the model's
time is the sum over the layers (they run one after another).  Assumptions, stated with every
report: dense peak rates of the GPU alone (no DLA, no sparsity), perfect overlap of compute
and memory within a layer, no kernel-launch overhead, no cache reuse between layers, full
occupancy, batch as exported.  It is a lower bound for a given traffic model, meant to compare
original and accelerated graphs, not to predict measured Jetson latency.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from ..errors import ConfigError, ModelFormatError

__all__ = ["LayerWork", "RooflineRow", "RooflineReport", "graph_layers", "graph_macs",
           "roofline_onnx", "FUSION_MODES"]

FUSION_MODES = ("none", "layer")
_VIEW_OPS = {"Reshape", "Flatten", "Squeeze", "Unsqueeze", "Identity", "Dropout", "Constant",
             "Shape", "QuantizeLinear", "DequantizeLinear"}
#: ops whose inputs after the first few are shape arguments, not data
_DATA_INPUTS = {"Reshape": 1, "Slice": 1, "Pad": 1, "ReduceSum": 1, "ReduceMean": 1,
                "ReduceMax": 1, "Squeeze": 1, "Unsqueeze": 1, "Expand": 1, "Tile": 1,
                "Resize": 1, "Upsample": 1, "Gather": 2, "Clip": 1, "Split": 1}
_WINDOW_OPS = {"Slice", "Gather"}
_INDEX_TYPES = {6, 7, 12, 13}  # INT32, INT64, UINT32, UINT64
_FLOAT_BYTES = {"fp16": 2, "int8": 1}
_INDEX_BYTES = 4


@dataclass
class LayerWork:
    """MACs and DRAM bytes of one layer of a graph, and the ops it is made of."""

    name: str
    ops: dict[str, int] = field(default_factory=dict)
    macs: int = 0
    bytes: int = 0
    nodes: int = 0


def _shapes(proto) -> tuple[dict, dict, set]:
    """Value name -> (shape, elem_type), initializer name -> array, and the graph inputs."""
    from onnx import numpy_helper

    info = {}
    for vi in (*proto.graph.input, *proto.graph.value_info, *proto.graph.output):
        t = vi.type.tensor_type
        if not t.HasField("shape"):
            continue
        dims = [d.dim_value if d.HasField("dim_value") else None for d in t.shape.dim]
        info[vi.name] = (dims, t.elem_type)
    inits = {}
    for init in proto.graph.initializer:
        inits[init.name] = numpy_helper.to_array(init)
        info[init.name] = (list(init.dims), init.data_type)
    return info, inits, {i.name for i in proto.graph.input}


def _elements(info, name) -> int:
    if name not in info:
        raise ModelFormatError(f"ONNX value {name!r} has no inferred shape (run shape "
                               "inference; dynamic dimensions are not supported)")
    dims = info[name][0]
    if any(d is None for d in dims):
        raise ModelFormatError(f"ONNX value {name!r} has a dynamic shape {dims}; the roofline "
                               "needs static shapes")
    return int(np.prod(dims, dtype=np.int64)) if dims else 1


def _attr(node, name, default=None):
    for a in node.attribute:
        if a.name == name:
            from onnx import helper

            return helper.get_attribute_value(a)
    return default


def _node_macs(node, info) -> int:
    op = node.op_type
    if op == "Conv":
        return _elements(info, node.output[0]) * int(np.prod(info[node.input[1]][0][1:]))
    if op == "ConvTranspose":
        return _elements(info, node.input[0]) * int(np.prod(info[node.input[1]][0][1:]))
    if op == "Gemm":
        a = info[node.input[0]][0]
        k = a[0] if _attr(node, "transA", 0) else a[-1]
        return _elements(info, node.output[0]) * int(k)
    if op == "MatMul":
        return _elements(info, node.output[0]) * int(info[node.input[0]][0][-1])
    if op == "Mul":
        return _elements(info, node.output[0])
    return 0


def _tensor_bytes(info, name, float_bytes) -> int:
    elem_type = info[name][1] if name in info else 1
    size = _INDEX_BYTES if elem_type in _INDEX_TYPES else float_bytes
    return _elements(info, name) * size


def layer_of(node_name: str) -> str:
    """The module path a node belongs to: ``/fire2/expand3x3/Conv`` -> ``fire2.expand3x3``;
    nodes without a path belong to ``(graph)``."""
    parts = node_name.strip("/").split("/")
    return ".".join(parts[:-1]) if len(parts) > 1 else "(graph)"


def _dq_sources(proto) -> dict:
    """DequantizeLinear output -> the tensor it dequantizes (int8 graphs), to see weights and
    activations through their Q/DQ pairs."""
    src = {}
    for node in proto.graph.node:
        if node.op_type in ("QuantizeLinear", "DequantizeLinear"):
            src[node.output[0]] = node.input[0]
    return src


def graph_layers(proto, *, precision: str = "fp16", fusion: str = "none") -> list[LayerWork]:
    """Per-layer MACs and bytes of a shape-inferred ONNX graph (see the module notes), in graph
    order of each layer's first node."""
    if precision not in _FLOAT_BYTES:
        raise ConfigError(f"precision must be fp16 or int8, got {precision!r}")
    if fusion not in FUSION_MODES:
        raise ConfigError(f"fusion must be one of {', '.join(FUSION_MODES)}, got {fusion!r}")
    info, inits, _ = _shapes(proto)
    fb = _FLOAT_BYTES[precision]
    dq = _dq_sources(proto)

    def origin(name):
        seen = 0
        while name in dq and seen < 4:
            name, seen = dq[name], seen + 1
        return name

    layers: dict[str, LayerWork] = {}
    produced_in: dict[str, str] = {}
    consumers: dict[str, set] = {o.name: {"(output)"} for o in proto.graph.output}
    for node in proto.graph.node:
        for name in node.input:
            consumers.setdefault(name, set()).add(layer_of(node.name))
    for node in proto.graph.node:
        key = layer_of(node.name)
        for out in node.output:
            produced_in[out] = key
        if node.op_type in ("QuantizeLinear", "DequantizeLinear", "Constant"):
            continue
        work = layers.setdefault(key, LayerWork(key))
        work.nodes += 1
        work.ops[node.op_type] = work.ops.get(node.op_type, 0) + 1
        work.macs += _node_macs(node, info)
        if node.op_type in _VIEW_OPS:
            continue
        data = node.input[:_DATA_INPUTS.get(node.op_type, len(node.input))]
        for j, name in enumerate(data):
            if not name:
                continue
            src = origin(name)
            external = src in inits or produced_in.get(src, "(input)") != key
            if fusion == "none" or external:
                # a Slice or Gather reads only the elements it outputs
                window = node.op_type in _WINDOW_OPS and j == 0
                work.bytes += _tensor_bytes(info, node.output[0] if window else name, fb)
        for name in node.output:
            if fusion == "none" or consumers.get(name, set()) - {key}:
                work.bytes += _tensor_bytes(info, name, fb)
    return list(layers.values())


def graph_macs(proto) -> dict[str, int]:
    """Layer name -> MACs of a shape-inferred ONNX graph (layers with no MACs left out)."""
    return {w.name: w.macs for w in graph_layers(proto) if w.macs}


@dataclass
class RooflineRow:
    """One layer's roofline estimate."""

    layer: str
    ops: str
    macs: int
    bytes: int
    compute_ms: float
    memory_ms: float
    time_ms: float
    bound: str


@dataclass
class RooflineReport:
    """A graph's per-layer roofline on a target, the totals and the assumptions."""

    target: str
    precision: str
    precision_used: str
    fusion: str
    rows: list[RooflineRow]
    assumptions: list[str]

    @property
    def total_macs(self) -> int:
        return sum(r.macs for r in self.rows)

    @property
    def total_bytes(self) -> int:
        return sum(r.bytes for r in self.rows)

    @property
    def time_ms(self) -> float:
        return sum(r.time_ms for r in self.rows)

    def to_dict(self) -> dict:
        return {"target": self.target, "precision": self.precision,
                "precision_used": self.precision_used, "fusion": self.fusion,
                "total_macs": self.total_macs, "total_bytes": self.total_bytes,
                "time_ms": self.time_ms, "rows": [asdict(r) for r in self.rows],
                "assumptions": self.assumptions}

    def format_table(self, max_rows: int | None = None) -> str:
        """A text table, one row per layer (the slowest ``max_rows`` if given), the total and
        the assumptions."""
        rows = self.rows
        if max_rows is not None and len(rows) > max_rows:
            keep = set(id(r) for r in sorted(rows, key=lambda r: -r.time_ms)[:max_rows])
            rows = [r for r in rows if id(r) in keep]
        total = self.time_ms or 1.0
        head = ["layer", "ops", "MACs", "bytes", "compute ms", "memory ms", "bound", "share"]
        body = [[r.layer, r.ops, f"{r.macs:,}", f"{r.bytes:,}", f"{r.compute_ms:.5f}",
                 f"{r.memory_ms:.5f}", r.bound, f"{100 * r.time_ms / total:.1f}%"]
                for r in rows]
        foot = ["total", f"{len(self.rows)} layers", f"{self.total_macs:,}",
                f"{self.total_bytes:,}", f"{sum(r.compute_ms for r in self.rows):.5f}",
                f"{sum(r.memory_ms for r in self.rows):.5f}", "", "100.0%"]
        widths = [max(len(x[c]) for x in [head, *body, foot]) for c in range(len(head))]
        right = {2, 3, 4, 5, 7}

        def line(row):
            return "  ".join(v.rjust(w) if c in right else v.ljust(w)
                             for c, (v, w) in enumerate(zip(row, widths))).rstrip()

        rule = "  ".join("-" * w for w in widths)
        out = [f"roofline on {self.target} ({self.precision_used}, fusion={self.fusion}): "
               f"{self.time_ms:.4f} ms per batch",
               line(head), rule, *map(line, body)]
        if len(rows) < len(self.rows):
            out.append(f"... {len(self.rows) - len(rows)} faster layers not shown")
        out += [rule, line(foot), "assumptions:"]
        out += [f"  - {a}" for a in self.assumptions]
        return "\n".join(out)


def _ops_text(ops: dict[str, int]) -> str:
    return ",".join(op if n == 1 else f"{op}x{n}" for op, n in ops.items())


def roofline_onnx(proto, target, *, precision: str = "fp16",
                  fusion: str = "none") -> RooflineReport:
    """The per-layer roofline of a shape-inferred ONNX graph on a GPU ``target`` (name, path or
    GPUTarget); see the module notes for what is counted and assumed."""
    from .ert_estimate import roofline

    layers = graph_layers(proto, precision=precision, fusion=fusion)
    rows = []
    assumptions: list[str] = []
    used = precision
    for w in layers:
        r = roofline(w.macs, w.bytes, target, precision)
        assumptions, used, name = r["assumptions"], r["precision_used"], r["target"]
        rows.append(RooflineRow(w.name, _ops_text(w.ops), w.macs, w.bytes,
                                r["compute_s"] * 1e3, r["memory_s"] * 1e3, r["time_ms"],
                                r["bound"] if w.macs else "memory"))
    if not rows:
        raise ModelFormatError("the ONNX graph has no nodes to estimate")
    assumptions = list(assumptions) + [
        f"bytes: {_FLOAT_BYTES[precision]} per {precision} element, {_INDEX_BYTES} per index; "
        + ("every node reads its inputs and writes its output through DRAM (no fusion)"
           if fusion == "none" else "each layer reads its inputs and weights and writes its "
           "outputs once (perfect fusion)"),
        "layers run one after another: model time = sum of layer times; no launch overhead",
        "MACs counted from the graph's Conv/ConvTranspose/Gemm/MatMul/Mul nodes",
    ]
    return RooflineReport(name, precision, used, fusion, rows, assumptions)
