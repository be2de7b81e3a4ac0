"""Cost of quantization: NME of the float predictor vs the fixed-point one (the bit-exact
emulator) on the 43 shared faces with dlib's 68-point model, per QuantSpec.

NME is normalised by the outer-eye-corner distance; the ground truth is the XML's landmarks.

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
    items, truth = shared_images()
    float_pred = ShapePredictor(model).predict_many(items)
    base = nme(float_pred, truth).mean()
    print(f"float NME {base:.5f} on {len(truth)} faces")
    print(f"{'leaf':>4} {'scale':>11} {'delta':>7} {'leaf MB':>7} {'NME':>8} {'rel':>7} "
          f"{'|fixed-float| px':>16}")
    for kw in CONFIGS:
        spec = QuantSpec(**kw)
        start = time.perf_counter()
        fixed = to_pixels(emulate(quantize_ert(model, spec), items), spec.out_frac)
        err = nme(fixed, truth).mean()
        leaf_bits = sum(c.leaves.size * spec.leaf_bits + c.leaves[..., 0].size
                        * spec.leaf_exponent_bits for c in model.cascades)  # + per-leaf shifts
        leaf_mb = leaf_bits / 8 / 1e6
        diff = np.abs(fixed - float_pred)
        seconds = time.perf_counter() - start
        print(f"{spec.leaf_bits:4d} {spec.leaf_scale:>11} "
              f"{spec.delta_bits:3d}/{spec.delta_frac:<3d} "
              f"{leaf_mb:7.1f} {err:8.5f} {100 * (err / base - 1):+6.2f}% "
              f"{diff.mean():7.4f} mean {diff.max():5.2f} max  ({seconds:.1f} s)")


if __name__ == "__main__":
    main()
