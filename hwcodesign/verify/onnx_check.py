"""``verify`` of a ``.onnx`` file, and the onnxruntime-vs-PyTorch comparisons that
:func:`hwcodesign.pipeline.export_onnx_verified` also records at export.

:func:`verify_onnx` (``hwcodesign verify model.onnx --target jetson-orin-nano``) reports:

- **onnx checker**: ``onnx.checker.check_model(full_check=True)`` and strict shape inference;
- **cost = counts**: the MACs counted from the graph's nodes equal the PyTorch model's
  count recorded at export (:func:`hwcodesign.cnn.stagewise.model_macs`), layer by layer;
- **onnxruntime vs PyTorch**: when the export recorded a recipe, the reference is rebuilt
  and both run on seeded inputs: relative error ``max |ort - torch| / max |torch|`` at most
  :data:`FLOAT_TOLERANCE` for float graphs.  An int8 graph is run twice: with onnxruntime's
  graph optimizations off, which executes every QuantizeLinear/DequantizeLinear pair as the
  ONNX operators define them (the semantics TensorRT implements for explicit quantization),
  and with them on, where onnxruntime fuses the pairs into its own int8 CPU kernels
  (``QLinearConv``).  On x86 CPUs without VNNI those kernels multiply u8 x s8 pairs into
  16-bit sums that can saturate (onnxruntime documents ``reduce_range`` for such CPUs), so
  their error says something about this CPU, not about the model a Jetson runs.  Both are
  reported (int8 has no tolerance: the check fails only on non-finite outputs), the fused row
  with the CPU's int8 support named (:func:`cpu_int8_support`);
- **MACs** / **latency**: graph MACs and the roofline time within ``--mac-budget`` /
  ``--latency-budget-ms``.

and prints the per-layer roofline (:mod:`hwcodesign.cost.gpu_roofline`) with its assumptions.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import ConfigError, ModelFormatError, VerifyError
from .report import Check, VerifyReport

__all__ = ["FLOAT_TOLERANCE", "compare_with_torch", "cpu_int8_support", "reference_inputs",
           "relative_error", "run_onnxruntime", "verify_onnx"]

#: Largest relative error of a float graph against PyTorch (the issue's 1e-4).
FLOAT_TOLERANCE = 1e-4


def relative_error(got, want) -> float:
    """``max |got - want| / max |want|`` over all outputs (``max |got - want|`` when the
    reference is all zeros)."""
    num = max(float(np.max(np.abs(np.asarray(g, np.float64) - np.asarray(w, np.float64))))
              for g, w in zip(got, want))
    den = max(float(np.max(np.abs(np.asarray(w, np.float64)))) for w in want)
    return num / den if den > 0 else num


def run_onnxruntime(proto, x: np.ndarray, *, threads: int | None = 1,
                    optimize: bool = True) -> list[np.ndarray]:
    """Outputs of ``proto`` on ``x`` with onnxruntime's CPU provider (batches of the graph's
    batch size); one thread by default -- a correctness check, not a benchmark.  With
    ``optimize=False`` no graph optimization runs: QDQ pairs execute as the ONNX operators
    define them instead of being fused into onnxruntime's int8 kernels."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.log_severity_level = 3
    if not optimize:
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_DISABLE_ALL
    if threads is not None:
        opts.intra_op_num_threads = opts.inter_op_num_threads = threads
    session = ort.InferenceSession(proto.SerializeToString(), opts,
                                   providers=["CPUExecutionProvider"])
    inp = session.get_inputs()[0]
    batch = inp.shape[0] if isinstance(inp.shape[0], int) else len(x)
    if len(x) % batch:
        raise ConfigError(f"{len(x)} inputs do not split into batches of {batch}")
    parts = [session.run(None, {inp.name: x[i:i + batch]}) for i in range(0, len(x), batch)]
    return [np.concatenate([p[k] for p in parts]) for k in range(len(parts[0]))]


def _torch_outputs(model, x: np.ndarray) -> list[np.ndarray]:
    import torch

    with torch.no_grad():
        out = model.eval()(torch.from_numpy(x))
    outs = out if isinstance(out, (tuple, list)) else (out,)
    return [o.numpy() for o in outs]


def compare_with_torch(proto, model, x: np.ndarray, *, optimize: bool = True) -> float:
    """Relative error of onnxruntime's outputs against ``model``'s on ``x`` (``optimize``: see
    :func:`run_onnxruntime`)."""
    return relative_error(run_onnxruntime(proto, x, optimize=optimize),
                          _torch_outputs(model, x))


def cpu_int8_support() -> str:
    """What this CPU offers onnxruntime's fused int8 kernels, in words (x86: whether it has
    VNNI; elsewhere the machine name)."""
    import platform

    machine = platform.machine().lower()
    if machine not in ("x86_64", "amd64", "i686", "i386"):
        return f"{machine} CPU"
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as f:
            flags = next((line.split(":", 1)[1].split() for line in f
                          if line.startswith("flags")), [])
    except OSError:
        return "x86 CPU (VNNI support unknown)"
    if "avx512_vnni" in flags or "avx_vnni" in flags:
        return "x86 CPU with VNNI"
    return ("x86 CPU without VNNI (onnxruntime's u8 x s8 int8 kernels sum pairs of products "
            "in 16 bits and can saturate)")


def reference_inputs(recipe_name: str, shape, n: int, seed: int = 0) -> np.ndarray:
    """Seeded test inputs: uniform [0, 1) for the digits net (its images' range), uniform
    [-1, 1) for MTCNN (its normalised pixels), standard normal otherwise."""
    rng = np.random.default_rng(seed)
    size = (n, *shape)
    if recipe_name == "digits":
        return rng.random(size, dtype=np.float32)
    if recipe_name.startswith("mtcnn"):
        return (2 * rng.random(size, dtype=np.float32) - 1).astype(np.float32)
    return rng.standard_normal(size, dtype=np.float32)


def _load(path: Path):
    import onnx

    if not path.is_file():
        raise VerifyError(f"{path}: no such ONNX file")
    try:
        return onnx.load(path)
    except Exception as exc:
        raise ModelFormatError(f"{path}: not a readable ONNX model ({type(exc).__name__})") \
            from None


def verify_onnx(path: str | os.PathLike, *, target: str | None = None,
                mac_budget: int | None = None, latency_budget_ms: float | None = None,
                fusion: str = "none") -> tuple[VerifyReport, object]:
    """Run the checks of the module notes on ``path``; returns (report, roofline report)."""
    import onnx

    from ..cnn.assembly import ModelRecipe, build_cnn_model
    from ..cost.gpu_roofline import graph_layers, roofline_onnx
    from ..emit.onnx_cnn import read_metadata

    root = Path(path)
    proto = _load(root)
    report = VerifyReport(root)
    try:
        proto = onnx.shape_inference.infer_shapes(proto, strict_mode=True, data_prop=True)
        onnx.checker.check_model(proto, full_check=True)
        report.checks.append(Check("onnx checker", True, f"opset "
                                   f"{max(o.version for o in proto.opset_import if not o.domain)}"
                                   ", full check and strict shape inference pass"))
    except (onnx.checker.ValidationError, onnx.shape_inference.InferenceError) as exc:
        report.checks.append(Check("onnx checker", False, str(exc).strip().splitlines()[0]))
        return report, None
    kind = {e.key: e.value for e in proto.metadata_props}.get("hwcodesign.kind", "")
    if kind.startswith("ert"):  # written by hwcodesign.emit.onnx_ert: dynamic image sizes
        report.checks[-1].detail += (f"; {kind} graph: the CNN checks (MAC counts, roofline, "
                                     "PyTorch reference) do not apply")
        return report, None
    meta = read_metadata(proto)
    int8 = any(n.op_type == "QuantizeLinear" for n in proto.graph.node)
    target = target or meta.get("target")
    if not target:
        raise ConfigError(f"{root}: no target recorded; give --target (a jetson-* name)")
    layers = graph_layers(proto, precision="int8" if int8 else "fp16", fusion=fusion)
    graph = {w.name: w.macs for w in layers if w.macs}
    total = sum(graph.values())
    recorded = meta.get("torch_macs")
    batch = int(meta.get("input_shape", [1])[0])
    if isinstance(recorded, dict):
        recorded = {k: batch * int(v) for k, v in recorded.items() if int(v)}
        differ = sorted(set(graph) ^ set(recorded) |
                        {k for k in graph if k in recorded and graph[k] != recorded[k]})
        report.checks.append(Check(
            "cost = counts", not differ,
            f"graph MACs equal the PyTorch count in all {len(graph)} layers ({total:,})"
            if not differ else f"differ in {', '.join(differ[:6])}"
            f"{', ...' if len(differ) > 6 else ''}"))
    recipe = meta.get("recipe")
    if isinstance(recipe, dict):
        try:
            r = ModelRecipe(**recipe)
        except TypeError as exc:
            raise ModelFormatError(f"{root}: recorded recipe is malformed ({exc})") from None
        model, shape = build_cnn_model(r)
        x = reference_inputs(r.name, shape, max(4 // batch, 1) * batch, r.seed + 1)
        err = compare_with_torch(proto, model, x, optimize=not int8)
        if int8:
            report.checks.append(Check("onnxruntime vs PyTorch (int8)", bool(np.isfinite(err)),
                                       f"relative error {err:.4g} on {len(x)} seeded inputs "
                                       "with QDQ semantics, as TensorRT runs it (reported; "
                                       "int8 has no tolerance)"))
            fused = compare_with_torch(proto, model, x)
            report.checks.append(Check("onnxruntime fused int8 kernels", bool(np.isfinite(fused)),
                                       f"relative error {fused:.4g} (reported, not a check of "
                                       f"the model: {cpu_int8_support()})"))
        else:
            report.checks.append(Check("onnxruntime vs PyTorch", err <= FLOAT_TOLERANCE,
                                       f"relative error {err:.3g} on {len(x)} seeded inputs, "
                                       f"tolerance {FLOAT_TOLERANCE:g}"))
    ok = mac_budget is None or total <= mac_budget
    budget = "no budget" if mac_budget is None else f"budget {mac_budget:,}"
    report.checks.append(Check("MACs", ok, f"{total:,} per batch (graph nodes), {budget}"))
    roof = roofline_onnx(proto, target, precision="int8" if int8 else "fp16", fusion=fusion)
    ok = latency_budget_ms is None or roof.time_ms <= latency_budget_ms
    budget = "no budget" if latency_budget_ms is None else f"budget {latency_budget_ms:g} ms"
    report.checks.append(Check("latency", ok, f"{roof.time_ms:.4f} ms roofline on {roof.target} "
                               f"({roof.precision_used}), {budget}"))
    return report, roof
