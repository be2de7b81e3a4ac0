"""Cost of quantization as fidelity to the float model: how far the fixed-point predictor (the
bit-exact emulator) lands from the float one on the 43 shared faces with dlib's 68-point model,
per QuantSpec: the mean and largest distance per landmark (px) and the same normalised by the
float shape's outer-eye-corner distance (NME of fixed against float).

This is not accuracy: the shared XML landmarks are dlib-68's own rounded output, so an NME
against them would measure agreement with dlib.  An accuracy claim needs human-labelled faces,
and none ship here.

    python benchmarks/quant_cost.py
"""

import time

import numpy as np
from _common import shared_images

from hwcodesign.ert import ShapePredictor, load_dat
from hwcodesign.ert.metrics import nme
from hwcodesign.quantize import QuantSpec, quantize_ert
from hwcodesign.resources import resolve_model
from hwcodesign.verify import emulate, to_pixels

CONFIGS = [
    dict(leaf_bits=16), dict(leaf_bits=12), dict(leaf_bits=8),
    dict(leaf_bits=16, delta_bits=18, delta_frac=16), dict(leaf_bits=16, delta_bits=24,
                                                          delta_frac=22),
    dict(leaf_bits=16, leaf_scale="per_cascade", delta_bits=18, delta_frac=16),
    dict(leaf_bits=16, leaf_scale="per_model", delta_bits=18, delta_frac=16),
    dict(leaf_bits=12, leaf_scale="per_cascade"), dict(leaf_bits=8, leaf_scale="per_cascade"),
    dict(leaf_bits=18, leaf_scale="per_cascade", delta_bits=24, delta_frac=22),
    dict(leaf_bits=24, leaf_scale="per_cascade", delta_bits=24, delta_frac=22),
]


def main() -> None:
    model = load_dat(resolve_model("dlib-68"))
    items, _ = shared_images()
    float_pred = ShapePredictor(model, backend="numpy").predict_many(items)
    print(f"fidelity of the fixed-point dlib-68 to the float one on {len(float_pred)} faces "
          "(not accuracy: the shared labels are dlib-68's own output)")
    print(f"{'leaf':>4} {'scale':>11} {'delta':>7} {'leaf MB':>7} {'mean px':>8} {'max px':>7} "
          f"{'NME vs float':>12}")
    for kw in CONFIGS:
        spec = QuantSpec(**kw)
        start = time.perf_counter()
        fixed = to_pixels(emulate(quantize_ert(model, spec), items), spec.out_frac)
        leaf_bits = sum(c.leaves.size * spec.leaf_bits + c.leaves[..., 0].size
                        * spec.leaf_exponent_bits for c in model.cascades)  # + per-leaf shifts
        leaf_mb = leaf_bits / 8 / 1e6
        dist = np.linalg.norm(fixed - float_pred, axis=2)
        seconds = time.perf_counter() - start
        print(f"{spec.leaf_bits:4d} {spec.leaf_scale:>11} "
              f"{spec.delta_bits:3d}/{spec.delta_frac:<3d} {leaf_mb:7.1f} {dist.mean():8.4f} "
              f"{dist.max():7.3f} {100 * nme(fixed, float_pred).mean():11.4f}%  "
              f"({seconds:.1f} s)")


if __name__ == "__main__":
    main()
