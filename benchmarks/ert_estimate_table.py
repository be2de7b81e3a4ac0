"""The cost model's estimate of dlib's 5- and 68-point models, default QuantSpec, automatic leaf
storage, on ZCU104 / ZCU102 / KV260 at 1 and 4 trees in parallel: ms per face, BRAM18, URAM,
DSPs, where the leaves live and whether the design fits.  Estimates, not csynth figures (no
Vitis here; hwcodesign/cost/ESTIMATOR.md).  Run it at two commits to compare cost models:

    python benchmarks/ert_estimate_table.py [--json]
"""

import argparse
import json

from hwcodesign.cost import HLSDesign, ModelDims, Widths, estimate
from hwcodesign.cost.targets import load_target
from hwcodesign.ert import load_dat
from hwcodesign.quantize import QuantSpec, quantize_ert
from hwcodesign.resources import resolve_model

MODELS = ("dlib-5", "dlib-68")
TARGETS = ("zcu104", "zcu102", "kv260")
LANES = (1, 4)


def rows() -> list[dict]:
    """One row per model x target x lanes."""
    out = []
    for name in MODELS:
        fixed = quantize_ert(load_dat(resolve_model(name)), QuantSpec())
        dims, widths = ModelDims.of(fixed), Widths.of(fixed.spec)
        for target in TARGETS:
            for lanes in LANES:
                est = estimate(dims, widths, HLSDesign(trees_in_parallel=lanes),
                               load_target(target))
                res = est.resources
                out.append(dict(model=name, target=target, lanes=lanes,
                                ms=round(est.latency_ms, 3), leaves=est.leaf_storage,
                                bram18=res["bram18"], uram=res["uram"], dsps=res["dsps"],
                                fits=est.fits()))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true", help="print the rows as JSON")
    args = parser.parse_args()
    table = rows()
    if args.json:
        print(json.dumps(table))
        return
    print(f"{'model':8} {'board':7} {'L':>2} {'ms/face':>8} {'BRAM18':>7} {'URAM':>5} {'DSP':>5} "
          f"{'leaves':>6} fits")
    for r in table:
        print(f"{r['model']:8} {r['target']:7} {r['lanes']:>2} {r['ms']:8.3f} {r['bram18']:7} "
              f"{r['uram']:5} {r['dsps']:5} {r['leaves']:>6} {'yes' if r['fits'] else 'no'}")


if __name__ == "__main__":
    main()
