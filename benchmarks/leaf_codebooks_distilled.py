"""DL (and VQ) leaf codebooks fine-tuned on the distilled default data, measured against the
teacher on its held-out sources (hwcodesign/explore/default_data.py).

Models: dlib's 68-point model, a cut of it with re-fitted leaves (10 cascades x 50 trees, the
best of the default exploration) and a model trained from scratch on the distilled faces (8
cascades x 50 trees, depth 4).  For each, the fixed-point NME (bit-exact emulator, default
QuantSpec: 16-bit leaves with a 4-bit shift per leaf) with plain leaves and with each codebook,
before and after fine-tuning on the distilled training faces (``finetune_target`` residual:
the teacher's labels; teacher: the uncompressed model's increments), the leaf memory's payload
as the cost model sizes it and the compression (plain leaf bits / codebook leaf bits).

Goal (issue 14): DL at >= 30x leaf compression within 1.15x the NME of plain 16-bit leaves.

    python benchmarks/leaf_codebooks_distilled.py [--models dlib-68 cut trained] [--quick]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from hwcodesign.cost import HLSDesign, ModelDims, Widths, estimate
from hwcodesign.ert import load_dat
from hwcodesign.ert.refit import refit_leaves
from hwcodesign.ert.trainer import ERTTrainer
from hwcodesign.explore.datasets import load_face_sets
from hwcodesign.explore.objectives import mean_nme
from hwcodesign.quantize import QuantSpec, quantize_ert
from hwcodesign.quantize.leaf_codebooks import LeafCodebookSpec, compress_leaves
from hwcodesign.resources import resolve_model
from hwcodesign.verify import emulate, to_pixels

LEAF_MEMORIES = ("leaves", "codewords", "leaf_codes", "atoms")
CODEBOOKS = [dict(method="dl", atoms=64, nonzeros=2), dict(method="dl", atoms=32, nonzeros=2),
             dict(method="dl", atoms=128, nonzeros=4), dict(method="vq", codewords=256)]
FINETUNES = [None, dict(finetune_target="residual", finetune_jitter=1, finetune_ridge=0.01),
             dict(finetune_target="teacher", finetune_jitter=1, finetune_ridge=0.01)]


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
    est = estimate(ModelDims.of(fixed), Widths.of(qspec), HLSDesign(), "zcu104")
    return value, sum(m["bits"] for m in est.memories if m["name"] in LEAF_MEMORIES)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", nargs="+", default=["dlib-68", "cut", "trained"],
                        choices=["dlib-68", "cut", "trained"])
    parser.add_argument("--quick", action="store_true", help="DL L=64 alpha=2 only")
    args = parser.parse_args()
    faces = load_face_sets({"train": "default", "validation": "default"})
    print(f"train: {faces.description['train']}\nvalidation: {faces.description['validation']}")
    qspec = QuantSpec()
    head = (f"{'model':<22}{'leaves':<16}{'fine-tune':<10}{'fit s':>7}{'NME fixed':>10}"
            f"{'x plain':>8}{'leaf kB':>9}{'compress':>9}")
    print(head)
    for name, model in models(args.models, faces.train).items():
        plain, plain_bits = measure(model, None, faces, qspec)
        print(f"{name:<22}{'plain 16-bit':<16}{'':<10}{0:>7.1f}{plain:>10.5f}{1:>8.3f}"
              f"{plain_bits / 8e3:>9.1f}{1:>9.1f}", flush=True)
        for config in CODEBOOKS[:1] if args.quick else CODEBOOKS:
            base = LeafCodebookSpec.from_mapping(config)
            start = time.perf_counter()
            fitted = compress_leaves(model, base)
            fit_s = time.perf_counter() - start
            for ft in FINETUNES:
                cb, label, seconds = fitted, "none", fit_s
                if ft is not None:
                    start = time.perf_counter()
                    cb = fitted.finetune(faces.train, LeafCodebookSpec.from_mapping(
                        {**config, **ft}))
                    seconds = time.perf_counter() - start
                    label = ft["finetune_target"]
                value, bits = measure(model, cb, faces, qspec)
                print(f"{'':<22}{base.label():<16}{label:<10}{seconds:>7.1f}{value:>10.5f}"
                      f"{value / plain:>8.3f}{bits / 8e3:>9.1f}{plain_bits / bits:>9.1f}",
                      flush=True)


if __name__ == "__main__":
    main()
