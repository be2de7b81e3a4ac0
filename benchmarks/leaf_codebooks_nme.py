"""NME vs on-chip bytes of dlib's 68-point model with its leaves as they are (none), as VQ
codewords and as sparse DL codes, on the 25 faces of dlib_faces' testing XML.

For each configuration: the codebook fit time, the NME (outer-eye-corner distance; the XML's
landmarks as ground truth) of the float model with the decoded leaves and of the fixed-point
model (the bit-exact emulator, default QuantSpec), and the memories of the HLS kernel as the
cost model sizes them (``estimate`` on ZCU104, sequential design, one tree lane, leaf storage
chosen by the estimator): the leaf memories' payload (leaves and their shifts; or the
per-leaf codes + codewords / atoms), all payload (plus splits, feature pools, mean shape,
leaf-index and feature buffers), where the leaves went, BRAM18 / URAM, whether the design
fits the part, and the estimated latency per face.

Fine-tuning: dlib's model was trained on iBUG 300-W, which is not here; the only other
annotated faces are the 18 of dlib_faces' training XML.  The "+ft" rows refit each cascade's
codebook on those 18 faces with 20 jittered boxes each (378 samples), by distillation: to the
increments of the uncompressed model ("teacher"), which needs no better labels than the model
itself; "+ft-res" rows fit the training residuals (landmarks) instead.  The test faces are
never used for fitting.

    python benchmarks/leaf_codebooks_nme.py            # about 10 min on 2 busy cores
    python benchmarks/leaf_codebooks_nme.py --quick    # VQ K=256 and DL L=64 alpha=2 only
    python benchmarks/leaf_codebooks_nme.py --all      # and VQ K=1024
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import FACES, shared_images

from hwcodesign.cost import HLSDesign, ModelDims, Widths, estimate
from hwcodesign.cost.ert_structure import LEAF_MEMORIES
from hwcodesign.ert import ShapePredictor, load_dat
from hwcodesign.ert.metrics import nme
from hwcodesign.quantize import QuantSpec, quantize_ert
from hwcodesign.quantize.leaf_codebooks import LeafCodebookSpec, compress_leaves
from hwcodesign.resources import resolve_model
from hwcodesign.verify import emulate, to_pixels

#: the leaf memories of the kernel (as the cost model names them); the rest is the model's
#: splits, pools and mean shape and the kernel's buffers
FINETUNE = dict(finetune_target="teacher", finetune_jitter=20, finetune_ridge=0.01)
CONFIGS = [
    None,
    dict(method="vq", codewords=256),
    dict(method="vq", codewords=256, **FINETUNE),
    dict(method="dl", atoms=64, nonzeros=2),
    dict(method="dl", atoms=64, nonzeros=2, **FINETUNE),
    dict(method="dl", atoms=64, nonzeros=2, finetune_target="residual", finetune_jitter=20),
    dict(method="dl", atoms=128, nonzeros=4),
    dict(method="dl", atoms=128, nonzeros=4, **FINETUNE),
]
MORE = [dict(method="vq", codewords=1024), dict(method="vq", codewords=1024, **FINETUNE)]
QUICK = [CONFIGS[0], CONFIGS[1], CONFIGS[2], CONFIGS[3], CONFIGS[4]]


def label(config) -> str:
    if config is None:
        return "none"
    spec = LeafCodebookSpec.from_mapping(config)
    text = spec.label()
    if "finetune_target" in config:
        text += " +ft" if spec.finetune_target == "teacher" else " +ft-res"
    return text


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="VQ K=256 and DL L=64 only")
    parser.add_argument("--all", action="store_true", help="also VQ K=1024 (about 6 min more)")
    parser.add_argument("--target", default="zcu104")
    args = parser.parse_args()

    model = load_dat(resolve_model("dlib-68"))
    items, truth = shared_images(("testing_with_face_landmarks.xml",))
    train_xml = FACES / "training_with_face_landmarks.xml"
    qspec = QuantSpec()
    design = HLSDesign()   # leaf_storage auto: BRAM or URAM if the memories fit, else DDR
    fits = {}
    print(f"dlib 68-point model, {len(truth)} test faces; NME by outer-eye-corner distance; "
          f"memories and latency for {args.target}")
    head = (f"{'leaves':<22}{'fit s':>7}{'NME float':>10}{'NME fixed':>10}{'leaf MB':>9}"
            f"{'on-chip MB':>11}{'in':>5}{'BRAM18':>8}{'URAM':>6}{'fits':>5}{'us/face':>9}")
    print(head)
    for config in QUICK if args.quick else CONFIGS + (MORE if args.all else []):
        start = time.perf_counter()
        cb = None
        if config is not None:
            spec = LeafCodebookSpec.from_mapping(config)
            base = LeafCodebookSpec.from_mapping(
                {k: v for k, v in config.items() if not k.startswith("finetune")})
            if base not in fits:
                fits[base] = compress_leaves(model, base)
            cb = fits[base]
            if "finetune_target" in config:   # fit time: the fine-tune only
                start = time.perf_counter()
                cb = cb.finetune(train_xml, spec)
        fit_s = time.perf_counter() - start
        float_model = model if cb is None else cb.float_model()
        nme_float = nme(ShapePredictor(float_model).predict_many(items), truth).mean()
        fixed = quantize_ert(model, qspec, leaf_codebook=cb)
        nme_fixed = nme(to_pixels(emulate(fixed, items), qspec.out_frac), truth).mean()
        est = estimate(ModelDims.of(fixed), Widths.of(qspec), design, args.target)
        # the leaf payload whatever the storage (DDR leaves hold no on-chip memory)
        sized = est if est.leaf_storage != "ddr" else estimate(
            ModelDims.of(fixed), Widths.of(qspec), HLSDesign(leaf_storage="bram"), args.target)
        leaf_bits = sum(m["bits"] for m in sized.memories if m["name"] in LEAF_MEMORIES)
        all_bits = sum(m["bits"] for m in est.memories)
        print(f"{label(config):<22}{fit_s:>7.1f}{nme_float:>10.5f}{nme_fixed:>10.5f}"
              f"{leaf_bits / 8e6:>9.3f}{all_bits / 8e6:>11.3f}{est.leaf_storage:>5}"
              f"{est.resources['bram18']:>8}{est.resources['uram']:>6}"
              f"{'yes' if est.fits() else 'no':>5}{est.latency_ms * 1e3:>9.1f}", flush=True)


if __name__ == "__main__":
    main()
