"""DL (and VQ) leaf codebooks fine-tuned on the distilled default data, measured against the
teacher on its held-out sources (hwcodesign/explore/default_data.py).

Models: dlib's 68-point model, a cut of it with re-fitted leaves (10 cascades x 50 trees, the
best of the default exploration) and a model trained from scratch on the distilled faces (8
cascades x 50 trees, depth 4).  For each, the fixed-point NME (bit-exact emulator) with plain
leaves (default QuantSpec: 16-bit leaves with a 4-bit shift per leaf) and with each codebook,
before and after fine-tuning on the distilled training faces (``finetune_target`` residual:
the teacher's labels; teacher: the uncompressed model's increments; trajectory: the
uncompressed model's shapes, with DL's coefficients refitted too), the leaf memory's payload as
the cost model sizes it and the compression (plain leaf bits / codebook leaf bits).  DL rows
are measured twice: at the default QuantSpec (16-bit atoms and codes) and at ``NARROW``
(8-bit atoms and codes; where they are together coarser than the shapes' Q28 the kernel shifts
their products left, exactly).

Goal (issue 14): DL at >= 30x leaf compression within 1.15x the NME of plain 16-bit leaves; the
last lines name, per model, the most accurate DL row at >= 30x.

    python benchmarks/leaf_codebooks_distilled.py [--models dlib-68 cut trained] [--quick]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from hwcodesign.cost import HLSDesign, ModelDims, Widths, estimate
from hwcodesign.cost.ert_structure import LEAF_MEMORIES
from hwcodesign.errors import ConfigError
from hwcodesign.ert import load_dat
from hwcodesign.ert.refit import refit_leaves
from hwcodesign.ert.trainer import ERTTrainer
from hwcodesign.explore.datasets import load_face_sets
from hwcodesign.explore.objectives import mean_nme
from hwcodesign.quantize import QuantSpec, quantize_ert
from hwcodesign.quantize.leaf_codebooks import LeafCodebookSpec, compress_leaves
from hwcodesign.resources import resolve_model
from hwcodesign.verify import emulate, to_pixels

CODEBOOKS = [dict(method="dl", atoms=64, nonzeros=2), dict(method="dl", atoms=32, nonzeros=2),
             dict(method="dl", atoms=24, nonzeros=2), dict(method="dl", atoms=16, nonzeros=2),
             dict(method="dl", atoms=128, nonzeros=4), dict(method="vq", codewords=256)]
FINETUNES = [None, dict(finetune_target="residual", finetune_jitter=1, finetune_ridge=0.01),
             dict(finetune_target="teacher", finetune_jitter=1, finetune_ridge=0.01),
             dict(finetune_target="trajectory", finetune_jitter=1, finetune_ridge=0.01)]
#: the narrow DL widths: 8-bit atoms and codes (their products shifted left to the shapes' Q28)
NARROW = QuantSpec(atom_bits=8, code_bits=8)
GOAL_COMPRESSION, GOAL_RATIO = 30.0, 1.15


def models(names, train):
    """The float models to compress, by name."""
    full = load_dat(resolve_model("dlib-68"))
    out = {}
    for name in names:
        if name == "dlib-68":
            out[name] = full
        elif name == "cut":
            out["dlib-68 10x50 refit"] = refit_leaves(full.cut(10, 50), train, nu=0.2)
        elif name == "trained":
            out["trained 8x50 depth 4"] = ERTTrainer(
                cascade_depth=8, num_trees_per_cascade_level=50, tree_depth=4,
                feature_pool_size=200, oversampling_amount=2, num_threads=2).fit(train)
    return out


def measure(model, cb, faces, qspec) -> tuple[float, int]:
    """(fixed-point NME on the held-out faces, leaf memory bits)."""
    fixed = quantize_ert(model, qspec, leaf_codebook=cb)
    value = mean_nme(to_pixels(emulate(fixed, faces.items), qspec.out_frac), faces.truth)
    # leaves priced on chip whatever 'auto' would choose: a plain dlib-68 goes to DDR, whose
    # leaves hold no on-chip memory, and the compression is a ratio of leaf payloads
    est = estimate(ModelDims.of(fixed), Widths.of(qspec), HLSDesign(leaf_storage="bram"),
                   "zcu104")
    return value, sum(m["bits"] for m in est.memories if m["name"] in LEAF_MEMORIES)


def finetune_spec(config: dict, ft: dict) -> LeafCodebookSpec:
    """The codebook with fine-tuning ``ft`` (the trajectory goal refits DL's codes too)."""
    codes = config["method"] == "dl" and ft["finetune_target"] == "trajectory"
    return LeafCodebookSpec.from_mapping({**config, **ft, "finetune_codes": codes})


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", nargs="+", default=["dlib-68", "cut", "trained"],
                        choices=["dlib-68", "cut", "trained"])
    parser.add_argument("--quick", action="store_true", help="DL L=24 alpha=2 only")
    args = parser.parse_args()
    faces = load_face_sets({"train": "default", "validation": "default"})
    print(f"train: {faces.description['train']}\nvalidation: {faces.description['validation']}")
    qspec = QuantSpec()
    print(f"{'':<38}{'16-bit atoms, codes':>34}{'8-bit atoms, codes':>26}")
    print(f"{'model':<22}{'leaves':<16}{'fine-tune':<11}{'fit s':>6}{'NME':>9}{'x plain':>8}"
          f"{'leaf kB':>9}{'compress':>9}{'NME':>9}{'x plain':>8}{'compress':>9}")
    goals = []
    for name, model in models(args.models, faces.train).items():
        plain, plain_bits = measure(model, None, faces, qspec)
        print(f"{name:<22}{'plain 16-bit':<16}{'':<11}{0:>6.1f}{plain:>9.5f}{1:>8.3f}"
              f"{plain_bits / 8e3:>9.1f}{1:>9.1f}", flush=True)
        best = None
        for config in [CODEBOOKS[2]] if args.quick else CODEBOOKS:
            base = LeafCodebookSpec.from_mapping(config)
            start = time.perf_counter()
            fitted = compress_leaves(model, base)
            fit_s = time.perf_counter() - start
            for ft in FINETUNES:
                cb, label, seconds = fitted, "none", fit_s
                if ft is not None:
                    spec = finetune_spec(config, ft)
                    start = time.perf_counter()
                    cb = fitted.finetune(faces.train, spec)
                    seconds = time.perf_counter() - start
                    label = ("traj+codes" if spec.finetune_codes else ft["finetune_target"])
                value, bits = measure(model, cb, faces, qspec)
                row = (f"{'':<22}{base.label():<16}{label:<11}{seconds:>6.1f}{value:>9.5f}"
                       f"{value / plain:>8.3f}{bits / 8e3:>9.1f}{plain_bits / bits:>9.1f}")
                rows = [(value, bits)]
                if base.method == "dl":
                    try:
                        narrow, narrow_bits = measure(model, cb, faces, NARROW)
                    except ConfigError:   # these codes need wider fields
                        row += f"{'no fit':>26}"
                    else:
                        rows.append((narrow, narrow_bits))
                        row += (f"{narrow:>9.5f}{narrow / plain:>8.3f}"
                                f"{plain_bits / narrow_bits:>9.1f}")
                    for v, b in rows:
                        if plain_bits / b >= GOAL_COMPRESSION and (best is None or v < best[0]):
                            best = (v, b, base.label(), label, "16-bit" if b == bits
                                    else "8-bit")
                print(row, flush=True)
        goals.append((name, plain, plain_bits, best))
    print(f"\ngoal: DL at >= {GOAL_COMPRESSION:g}x within {GOAL_RATIO}x plain's NME")
    for name, plain, plain_bits, best in goals:
        if best is None:
            print(f"  {name}: no DL row reaches {GOAL_COMPRESSION:g}x")
            continue
        v, b, leaves, ft, widths = best
        ratio = v / plain
        print(f"  {name}: {leaves}, {ft}, {widths}: {plain_bits / b:.1f}x at {ratio:.3f}x plain "
              f"-> {'met' if ratio <= GOAL_RATIO else 'missed'}")


if __name__ == "__main__":
    main()
