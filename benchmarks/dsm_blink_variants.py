"""Does the FPGA-sized model still see the eyes close?  Blink figures of model variants on
synthetic driver clips with exact ground truth (``python benchmarks/dsm_blink_variants.py``).

1. The realism check of every base face (float dlib-68 must see the closure); failing faces
   are excluded from everything below.
2. Float dlib-68 on a development set with at least ``--min-blinks`` (300) blinks: blink F1
   under both matching rules (goal: >= 0.90, any-overlap rule); the held-out faces reported
   apart (never used to choose the threshold).
3. ``dsm compare`` on a smaller set: float dlib-68, the default fixed-point spec, 8-bit leaves,
   VQ and DL leaf codebooks at two sizes each, and small models from the explorer's evaluator
   (cuts of dlib-68 with re-fitted leaves, all memories on chip, in the ``dsm_zcu102`` space),
   keeping those on the (blink F1 on the DSM split, latency) Pareto front.
4. The on-chip candidates: the whole dlib-68 with eye-weighted DL leaf codebooks
   (:data:`CANDIDATES`; ``eye_weight`` in ``LeafCodebookSpec``), fine-tuned toward the teacher
   on the distilled default data, on the same development and held-out clips as float dlib-68.
5. The goals: an on-chip variant whose estimated ZCU102 kernel time is <= 1 ms per face with
   blink F1 within 0.02 of float dlib-68 on the same clips, and an estimate of the whole DSM on
   the ZCU102: the kernel plus the host's share (decode, detection, tracking, metrics; measured
   here on the shared videos, the least of three runs, and multiplied by :data:`A53_FACTOR`),
   also without the decode (a camera's frames arrive raw, no video to decode).

Every FPGA figure is an estimate of the cost model (``hwcodesign.cost``), not a measurement.
Eyes count as closed below ``--relative-threshold`` (0.75) of each variant's own calibrated
open-eye EAR, a value chosen on the development faces.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

#: Cortex-A53 (the ZCU102's application cores, 1.2 GHz, in-order) against one core of this x86
#: host for the DSM's host code (OpenCV decode and HOG, numpy metrics, Python).  Published
#: single-thread benchmark ratios put an A53 at 1.2 GHz about 6-10x below a current desktop
#: core; 10 is used, the conservative end.  An assumption, not a measurement.
A53_FACTOR = 10.0

#: the on-chip candidates of step 4: (atoms, non-zeros) of a DL leaf codebook of the whole
#: dlib-68 with the eye landmarks weighted 40x, fine-tuned toward the teacher
CANDIDATES = ((64, 3), (96, 2))
EYE_WEIGHT = 40.0
#: the shared videos the host share is measured on (the larger share counts)
HOST_VIDEOS = ("WolfgangLanger_Pexels.mp4", "single_face.mp4")


def _log(msg: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", flush=True)


def make_set(faces, out: Path, seconds: float, fps: float, profile: str, seed: int):
    from hwcodesign.dsm.synth import SynthOptions, synthesize

    opts = SynthOptions(seconds, fps, profile, width=320, height=240, eye_px=50.0)
    if not (out / "clips.json").is_file():
        synthesize(faces, out, opts, seed)
    from hwcodesign.dsm.compare import load_clips

    return load_clips(out)


def explorer_points(grid: list[dict], progress) -> list[dict]:
    """Evaluate design points of the dsm_zcu102 space with the explorer's evaluator."""
    from hwcodesign.explore.objectives import ERTEvaluator, hls_design
    from hwcodesign.explore.space import load_space

    space = load_space(Path(__file__).resolve().parents[1] / "models" / "explore"
                       / "dsm_zcu102.yaml")
    evaluator = ERTEvaluator(space)
    points = []
    for params in grid:
        config = space.complete(params)
        t0 = time.perf_counter()
        out = evaluator.evaluate(config)
        m = out.metrics
        points.append({"config": config, "metrics": {k: m[k] for k in (
            "blink_f1", "ear_rmse", "closed_agreement", "latency_ms", "faces_per_second",
            "bram18", "uram", "model_bytes", "leaf_storage", "fits_target", "nme_fixed")},
            "model": out.artifacts["model"], "fixed": out.artifacts["fixed"],
            "codebook": out.artifacts["codebook"], "design": hls_design(config),
            "seconds": time.perf_counter() - t0})
        progress(f"explorer point {params}: F1 {m['blink_f1']:.3f}, {m['latency_ms']:.3f} ms, "
                 f"BRAM18 {m['bram18']}, URAM {m['uram']}, fits {m['fits_target']} "
                 f"({points[-1]['seconds']:.0f} s)")
    return points


def pareto(points: list[dict]) -> list[dict]:
    """Points not dominated in (max blink_f1, min latency_ms), among those that fit."""
    ok = [p for p in points if p["metrics"]["fits_target"]]
    front = []
    for p in ok:
        f, lat = p["metrics"]["blink_f1"], p["metrics"]["latency_ms"]
        if not any(q["metrics"]["blink_f1"] >= f and q["metrics"]["latency_ms"] <= lat
                   and (q["metrics"]["blink_f1"] > f or q["metrics"]["latency_ms"] < lat)
                   for q in ok):
            front.append(p)
    return sorted(front, key=lambda p: p["metrics"]["latency_ms"])


def host_share_ms(fallback, repeats: int = 3, max_frames: int = 300) -> dict:
    """Per-frame ms of the DSM's host stages (all but landmarks) on this machine: for each
    shared video (``fallback``, a synthetic clip, without them) the least of ``repeats`` runs
    of its first ``max_frames`` frames, stage by stage; the video with the larger share counts.
    ``host_ms`` has the decode, ``camera_host_ms`` not."""
    from _common import SHARED

    from hwcodesign.dsm.monitor import monitor

    videos = [SHARED / "videos" / name for name in HOST_VIDEOS
              if (SHARED / "videos" / name).is_file()] or [fallback]
    best = None
    for video in videos:
        runs = [monitor(video, model="dlib-68", backend="float", max_frames=max_frames)
                ["latency_ms"] for _ in range(repeats)]
        lat = {k: min(r[k] for r in runs) for k in ("decode", "detect", "track", "metrics")}
        out = {"video": Path(video).name, "runs": repeats, "stages_ms": lat,
               "host_ms": sum(lat.values()),
               "camera_host_ms": sum(v for k, v in lat.items() if k != "decode")}
        if best is None or out["host_ms"] > best["host_ms"]:
            best = out
    return best


def codebook_variant(name: str, model, spec, samples=None):
    """A fixed-point variant of ``model`` with the leaf codebook ``spec`` (fine-tuned on
    ``samples`` when given), every memory in BRAM and 8 tree lanes."""
    from hwcodesign.cost import HLSDesign
    from hwcodesign.dsm.compare import Variant
    from hwcodesign.dsm.models import model_from_memory
    from hwcodesign.quantize import QuantSpec, quantize_ert
    from hwcodesign.quantize.leaf_codebooks import compress_leaves

    cb = compress_leaves(model, spec, samples=samples)
    fixed = quantize_ert(model, QuantSpec(), leaf_codebook=cb)
    return Variant(name, model_from_memory(name, cb.float_model(), fixed), "fixed", fixed=fixed,
                   design=HLSDesign(trees_in_parallel=8, leaf_storage="bram"))


def fine_tune_faces():
    """The faces the candidates' codebooks are fine-tuned on: the distilled default training
    data (the bundled stills without the shared videos)."""
    from hwcodesign.data import load_imglab
    from hwcodesign.explore.datasets import resolve_xmls

    xmls, what = resolve_xmls("default", "train", progress=False)
    return [s for x in xmls for s in load_imglab(x)], what


def candidates(ref_model, dev_clips, held_clips, relative_threshold: float, progress) -> list:
    """Step 4: every :data:`CANDIDATES` codebook of the whole dlib-68 against float dlib-68 on
    the development and held-out clips (rows of both, float first)."""
    from hwcodesign.dsm.compare import Variant, compare
    from hwcodesign.quantize.leaf_codebooks import LeafCodebookSpec

    faces, what = fine_tune_faces()
    progress(f"candidates fine-tune on {len(faces)} faces: {what}")
    variants = [Variant("float dlib-68", ref_model, "float")]
    for atoms, nonzeros in CANDIDATES:
        t0 = time.perf_counter()
        spec = LeafCodebookSpec(method="dl", atoms=atoms, nonzeros=nonzeros,
                                eye_weight=EYE_WEIGHT, finetune_target="teacher")
        name = f"DL {atoms}x{nonzeros} eyes x{EYE_WEIGHT:g} (dlib-68)"
        variants.append(codebook_variant(name, ref_model.ert, spec, faces))
        progress(f"{name}: codebook and fine-tune {time.perf_counter() - t0:.0f} s")
    out = {}
    for label, clips in (("dev", dev_clips), ("heldout", held_clips)):
        if clips:
            out[label] = [r.row() for r in compare(clips, variants,
                                                    relative_threshold=relative_threshold)]
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="bench_out/dsm_blinks")
    p.add_argument("--min-blinks", type=int, default=300)
    p.add_argument("--dev-seconds", type=float, default=300.0)
    p.add_argument("--compare-seconds", type=float, default=20.0)
    p.add_argument("--fps", type=float, default=10.0)
    p.add_argument("--relative-threshold", type=float, default=0.75)
    p.add_argument("--codebook-base", choices=("dlib-68", "explorer"), default="explorer",
                   help="the model the VQ/DL rows compress (dlib-68 takes minutes per "
                        "codebook)")
    args = p.parse_args(argv)
    from hwcodesign.dsm.compare import Variant, compare, format_table
    from hwcodesign.dsm.models import load_model, model_from_memory
    from hwcodesign.dsm.synth import load_base_faces
    from hwcodesign.dsm.synth.realism import format_realism, realism_check
    from hwcodesign.quantize import QuantSpec

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    report: dict = {"relative_threshold": args.relative_threshold, "a53_factor": A53_FACTOR}
    started = time.perf_counter()

    # 1. realism
    faces = load_base_faces()
    ref_model = load_model("dlib-68")
    checks = realism_check(faces, ref_model)
    _log("realism check\n" + format_realism(checks))
    report["realism"] = [c.to_dict() for c in checks]
    passed = {c.face for c in checks if c.passed}
    dev = [f for f in faces if f.split == "dev" and f.name in passed]
    held = [f for f in faces if f.split == "heldout" and f.name in passed]

    # 2. float dlib-68 on >= min_blinks blinks
    float_variant = Variant("float dlib-68", ref_model, "float")
    dev_clips = make_set(dev, out / "dev", args.dev_seconds, args.fps, "drowsy", 1)
    _log(f"dev set: {len(dev_clips)} clips of {args.dev_seconds:g} s")
    (res,) = compare(dev_clips, [float_variant], relative_threshold=args.relative_threshold)
    row = res.row()
    report["float_dev"] = row["eval"]
    _log(f"float dlib-68 on dev: {row['blinks_true']} blinks, F1 overlap "
         f"{row['blink_f1_overlap']}, IoU {row['blink_f1_iou']}")
    held_clips = []
    if held:
        held_clips = make_set(held, out / "heldout", args.dev_seconds / 2, args.fps, "drowsy", 2)
        (res,) = compare(held_clips, [float_variant],
                         relative_threshold=args.relative_threshold)
        report["float_heldout"] = res.row()["eval"]
        _log(f"float dlib-68 on held-out: {res.row()['blinks_true']} blinks, F1 overlap "
             f"{res.row()['blink_f1_overlap']}, IoU {res.row()['blink_f1_iou']}")

    # 3. variants
    base = ref_model.ert
    grid = [{"pretrained.cascades": c, "pretrained.trees_per_cascade": t, "quant.leaf_bits": b,
             "pretrained.refit_leaves": True,
             "leaf_codebook.method": "none", "hls.trees_in_parallel": 8,
             "hls.leaf_storage": "bram"}
            for c, t, b in ((15, 100, 8), (15, 50, 12), (10, 50, 8))]
    points = explorer_points(grid, _log)
    front = pareto(points)
    report["explorer_points"] = [{"config": q["config"], "metrics": q["metrics"]}
                                 for q in points]
    report["explorer_front"] = [q["config"] for q in front]
    variants = [float_variant,
                Variant("fixed default", ref_model, "fixed", QuantSpec()),
                Variant("fixed 8-bit leaves", ref_model, "fixed", QuantSpec(leaf_bits=8))]
    # the smallest explorer model: DL sparse coding takes minutes per thousand trees
    cb_point = min(points, key=lambda q: q["model"].n_trees if hasattr(q["model"], "n_trees")
                   else q["config"]["pretrained.cascades"]
                   * q["config"]["pretrained.trees_per_cascade"])
    c = cb_point["config"]
    cb_model = base if args.codebook_base == "dlib-68" else cb_point["model"]
    cb_label = "dlib-68" if args.codebook_base == "dlib-68" else \
        f"explorer {c['pretrained.cascades']}x{c['pretrained.trees_per_cascade']}"
    from hwcodesign.quantize.leaf_codebooks import LeafCodebookSpec

    for spec in (LeafCodebookSpec(method="vq", codewords=64),
                 LeafCodebookSpec(method="vq", codewords=256),
                 LeafCodebookSpec(method="dl", atoms=16, nonzeros=2),
                 LeafCodebookSpec(method="dl", atoms=32, nonzeros=2)):
        t0 = time.perf_counter()
        size = f"{spec.codewords}" if spec.method == "vq" else f"{spec.atoms}x{spec.nonzeros}"
        name = f"{spec.method.upper()} {size} ({cb_label})"
        variants.append(codebook_variant(name, cb_model, spec))
        _log(f"{name}: codebook {time.perf_counter() - t0:.0f} s")
    for q in front:
        c = q["config"]
        name = (f"explorer {c['pretrained.cascades']}x{c['pretrained.trees_per_cascade']} "
                f"{c['quant.leaf_bits']}b")
        variants.append(Variant(name, model_from_memory(name, q["model"], q["fixed"]),
                                "fixed", fixed=q["fixed"], design=q["design"]))
    cmp_clips = make_set(dev, out / "compare", args.compare_seconds, args.fps, "mixed", 3)
    _log(f"compare set: {len(cmp_clips)} clips of {args.compare_seconds:g} s, "
         f"{len(variants)} variants")
    results = compare(cmp_clips, variants, relative_threshold=args.relative_threshold,
                      progress=_log)
    rows = [r.row() for r in results]
    table = format_table(rows)
    report["compare"] = rows
    _log("compare table (FPGA figures are cost-model estimates)\n" + table)

    # 4. the on-chip candidates on the development and held-out clips
    cand = candidates(ref_model, dev_clips, held_clips, args.relative_threshold, _log)
    report["candidates"] = cand
    for label, cand_rows in cand.items():
        _log(f"candidates on the {label} clips (FPGA figures are cost-model estimates)\n"
             + format_table(cand_rows))

    # 5. goals
    host = host_share_ms(cmp_clips[0][0])
    report["host"] = host
    goals = []
    candidate_rows = [(cand["dev"][0]["blink_f1_overlap"], r) for r in cand["dev"][1:]]
    for float_f1, r in [(rows[0]["blink_f1_overlap"], r) for r in rows[1:]] + candidate_rows:
        z = (r["fpga_estimates"] or {}).get("zcu102")
        if z is None:
            continue
        on_chip = z["leaf_storage"] != "ddr" and z["fits"]
        whole_ms = z["ms_per_face"] + host["host_ms"] * A53_FACTOR
        camera_ms = z["ms_per_face"] + host["camera_host_ms"] * A53_FACTOR
        goals.append({"variant": r["variant"], "on_chip": on_chip,
                      "kernel_ms": z["ms_per_face"], "f1": r["blink_f1_overlap"],
                      "f1_gap": None if r["blink_f1_overlap"] is None or float_f1 is None
                      else float_f1 - r["blink_f1_overlap"],
                      "whole_dsm_fps_estimate": 1e3 / whole_ms,
                      "camera_dsm_fps_estimate": 1e3 / camera_ms})
    report["goals"] = goals
    report["seconds"] = time.perf_counter() - started
    stages = ", ".join(f"{k} {v:.2f}" for k, v in host["stages_ms"].items())
    lines = ["", f"host share here ({host['video']}, least of {host['runs']} runs): "
             f"{host['host_ms']:.2f} ms/frame ({stages}) x {A53_FACTOR:g} (Cortex-A53 factor, "
             f"an assumption) = "
             f"{host['host_ms'] * A53_FACTOR:.1f} ms on the ZCU102's A53 (estimate); from a "
             f"camera (no decode) {host['camera_host_ms'] * A53_FACTOR:.1f} ms"]
    for g in goals:
        ok = g["on_chip"] and g["kernel_ms"] <= 1.0 and g["f1_gap"] is not None \
            and g["f1_gap"] <= 0.02
        lines.append(f"{g['variant']}: on chip {g['on_chip']}, est. kernel {g['kernel_ms']:.3f}"
                     f" ms, F1 gap {'-' if g['f1_gap'] is None else format(g['f1_gap'], '.3f')}"
                     f", est. whole DSM {g['whole_dsm_fps_estimate']:.1f} fps (camera "
                     f"{g['camera_dsm_fps_estimate']:.1f})"
                     + ("  <- meets the kernel goal" if ok else ""))
    _log("\n".join(lines))
    (out / "report.json").write_text(json.dumps(report, indent=1, default=str))
    (out / "compare.md").write_text(table + "\n" + "\n".join(lines) + "\n")
    _log(f"done in {report['seconds']:.0f} s -> {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
