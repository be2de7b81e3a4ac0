"""onnxruntime CPU latency of original vs accelerated CNNs, side by side in one process.

For each model the dense network and its accelerated twin (the targeted layers replaced by
VQ or DL codebook layers fitted to the dense weights, no fine-tuning) are exported by
``hwcodesign.emit.onnx_cnn`` and timed in onnxruntime (CPU provider, same session options,
best of ``--repeats`` after a warm-up). Printed per model: MACs of both graphs (counted from
their nodes) and their ratio, the measured latencies and their ratio, and the Jetson roofline
ratio (``hwcodesign.cost.gpu_roofline``, no fusion) -- so a MAC saving that the gathers,
slices and sums eat up shows as a latency ratio below the MAC ratio, or below 1.

    .venv/bin/python benchmarks/onnx_cnn_latency.py
    .venv/bin/python benchmarks/onnx_cnn_latency.py --models squeezedet --method dl --ratio 8
"""

from __future__ import annotations

import argparse
import copy
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks._common import best_of

#: model -> (input shape for the benchmark, accelerate spec)
CASES = {
    "digits": ((1, 8, 8), "fire*.expand*=RHO"),
    "mtcnn-pnet": ((3, 120, 160), "conv3=RHO"),
    "mtcnn-onet": ((3, 48, 48), "conv2=RHO,conv3=RHO,conv4=RHO,dense5=RHO"),
    "squeezedet": ((3, 192, 624), "targeted=RHO"),
}


def _session(proto, threads: int):
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = opts.inter_op_num_threads = threads
    opts.log_severity_level = 3
    return ort.InferenceSession(proto.SerializeToString(), opts,
                                providers=["CPUExecutionProvider"])


def _time(proto, x, threads: int, repeats: int) -> float:
    session = _session(proto, threads)
    feed = {session.get_inputs()[0].name: x}
    session.run(None, feed)  # warm-up
    return best_of(lambda: session.run(None, feed), repeats)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", default="digits,mtcnn-pnet,mtcnn-onet,squeezedet")
    parser.add_argument("--method", choices=("vq", "dl"), default="vq")
    parser.add_argument("--ratio", type=float, default=10.0, help="rho of every layer")
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--threads", type=int, default=1, help="onnxruntime threads")
    parser.add_argument("--target", default="jetson-orin-nano")
    args = parser.parse_args(argv)

    import torch

    from hwcodesign.cnn.assembly import ModelRecipe, accelerate_layers, build_cnn_model
    from hwcodesign.cnn.zoo import get_entry
    from hwcodesign.cost.gpu_roofline import graph_macs, roofline_onnx
    from hwcodesign.emit.onnx_cnn import export_cnn_onnx
    from hwcodesign.verify.onnx_check import compare_with_torch

    torch.set_num_threads(args.threads)
    head = (f"{'model':<12} {'input':<12} {'MACs dense':>14} {'MACs acc.':>14} {'MAC x':>6} "
            f"{'ort dense ms':>12} {'ort acc. ms':>11} {'ort x':>6} {'roofline x':>10} "
            f"{'err':>8}")
    print(f"onnxruntime CPU, {args.threads} thread(s), best of {args.repeats}; "
          f"{args.method.upper()} rho={args.ratio:g} on the targeted layers, no fine-tuning; "
          f"roofline on {args.target} (fp16, no fusion)")
    print(head)
    print("-" * len(head))
    for name in args.models.split(","):
        shape, spec = CASES[name]
        spec = spec.replace("RHO", f"{args.ratio:g}")
        start = time.perf_counter()
        dense, _ = build_cnn_model(ModelRecipe(name, input_shape=list(shape)))
        fast = copy.deepcopy(dense)
        targeted = () if name == "digits" else get_entry(name).targeted
        accelerate_layers(fast, spec, shape, method=args.method, targeted=targeted)
        p_dense, p_fast = export_cnn_onnx(dense, shape), export_cnn_onnx(fast, shape)
        setup = time.perf_counter() - start
        x = np.random.default_rng(0).standard_normal((1, *shape), dtype=np.float32)
        err = compare_with_torch(p_fast, fast, x)
        m_dense, m_fast = sum(graph_macs(p_dense).values()), sum(graph_macs(p_fast).values())
        t_dense = _time(p_dense, x, args.threads, args.repeats)
        t_fast = _time(p_fast, x, args.threads, args.repeats)
        roof = (roofline_onnx(p_dense, args.target).time_ms /
                roofline_onnx(p_fast, args.target).time_ms)
        print(f"{name:<12} {'x'.join(map(str, shape)):<12} {m_dense:>14,} {m_fast:>14,} "
              f"{m_dense / m_fast:>6.2f} {1e3 * t_dense:>12.3f} {1e3 * t_fast:>11.3f} "
              f"{t_dense / t_fast:>6.2f} {roof:>10.2f} {err:>8.1e}   (setup {setup:.0f} s)")
    print("x = dense / accelerated (above 1: the accelerated graph is cheaper); err: "
          "onnxruntime vs PyTorch, relative")
    return 0


if __name__ == "__main__":
    sys.exit(main())
