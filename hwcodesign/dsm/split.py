"""A small fixed synthetic split for judging a landmark model by driver-state figures (the DSM
objectives of ``explore``): built once from :data:`RECIPE`, cached by a hash of everything it
reads, then loaded by every trial.

Build: the development base faces that pass the realism check (:mod:`.synth.realism`), the
first ``max_faces`` of them, one clip each (:mod:`.synth`); each clip is tracked once with the
reference model (float dlib-68), its boxes kept, and the reference's own session records kept
for the agreement figure.  A trial's fixed-point model then predicts in exactly those boxes
(batched through the bit-exact emulator) and the monitor's runner turns its landmarks into
events (:mod:`.compare`), with eyes closed below ``relative_threshold`` of the model's own
open-eye EAR (the held-out faces are never used here: they stay for reporting).

Metrics (:data:`METRICS`): ``blink_f1`` (any-overlap rule, all clips together), ``ear_rmse``
(against the ground-truth EAR), ``perclos_abs_err`` (mean over clips) and
``closed_agreement`` (fraction of frames whose closed flag equals the reference's).

The cache folder is ``<cache root>/dsm-split-<hash>`` (the caller gives the root); a build is
written beside it and renamed into place.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DatasetError

RECIPE = {"version": 2, "split": "dev", "max_faces": 3, "duration_s": 20.0, "fps": 15.0,
          "profile": "drowsy", "width": 320, "height": 240, "eye_px": 50.0, "seed": 0,
          "reference": "dlib-68", "relative_threshold": 0.75, "detector": "auto"}
METRICS = ("blink_f1", "ear_rmse", "perclos_abs_err", "closed_agreement")
MANIFEST = "manifest.json"


def _detector_name(name: str) -> str:
    import importlib.util

    if name != "auto":
        return name
    return "hog" if importlib.util.find_spec("dlib") is not None else "haar"


def _key(recipe: dict) -> str:
    from ..resources import resolve_model
    from .synth.faces import DEV_XML, HELDOUT_XML, bundled_faces_dir

    h = hashlib.sha256(json.dumps({**recipe, "detector": _detector_name(recipe["detector"])},
                                  sort_keys=True).encode())
    root = bundled_faces_dir()
    files = [resolve_model(recipe["reference"]), root / DEV_XML, root / HELDOUT_XML]
    files += sorted(p for p in root.iterdir() if p.suffix.lower() == ".jpg")
    for path in files:
        h.update(path.name.encode() + b"\0" + path.read_bytes())
    import cv2

    h.update(cv2.__version__.encode())  # the encoder writes the clips
    return h.hexdigest()


def _build(folder: Path, recipe: dict, progress) -> None:
    from .backends import make_backend
    from .compare import Variant, predict_variant, replay, track_once, variant_options
    from .models import load_model
    from .options import DSMOptions
    from .synth import SynthOptions, load_base_faces, synthesize
    from .synth.realism import realism_check

    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=folder.parent, prefix=f".{folder.name}."))
    try:
        model = load_model(recipe["reference"])
        faces = load_base_faces(split=recipe["split"])
        checked = realism_check(faces, model)
        keep = [f for f, r in zip(faces, checked) if r.passed][:recipe["max_faces"]]
        if not keep:
            raise DatasetError("no development base face passed the realism check")
        options = SynthOptions(recipe["duration_s"], recipe["fps"], recipe["profile"],
                               width=recipe["width"], height=recipe["height"],
                               eye_px=recipe["eye_px"])
        entries = synthesize(keep, tmp, options, recipe["seed"])
        reference = Variant("reference", model, "float")
        backend = make_backend("float", model)
        dsm = DSMOptions()
        tracks = {}
        for e in entries:
            track = track_once(tmp / e["video"], reference, dsm, detector=recipe["detector"])
            marks, times = predict_variant(track, backend)
            opts = variant_options(dsm, track, marks, recipe["relative_threshold"])
            records = replay(track, backend, marks, times, opts)
            (tmp / f"{e['name']}.reference.jsonl").write_text(
                "".join(json.dumps(r, separators=(",", ":")) + "\n" for r in records))
            tracks[e["name"]] = {"times": track.times, "fps": track.fps,
                                 "size": list(track.size), "faces": track.faces,
                                 "detected": track.detected, "detector": track.detector,
                                 "boxes": [None if b is None else [int(v) for v in b]
                                           for b in track.boxes]}
            if progress is not None:
                progress(f"dsm split: {e['name']} tracked")
        (tmp / "tracks.json").write_text(json.dumps(tracks))
        (tmp / MANIFEST).write_text(json.dumps({"recipe": recipe, "clips": entries,
                                                "realism": [r.to_dict() for r in checked]},
                                               indent=1))
        try:
            os.replace(tmp, folder)
        except OSError:  # a concurrent build finished first: keep that one
            if not (folder / MANIFEST).is_file():
                raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


@dataclass
class SplitClip:
    """One clip of the split: its shared track (frames decoded), truth, reference records."""

    track: object
    truth: object
    reference: list


class DsmSplit:
    """The split, loaded (module notes); :meth:`metrics` judges one model."""

    def __init__(self, folder: Path, recipe: dict):
        from .compare import SharedTrack
        from .evaluate import load_truth
        from .sources import open_source

        self.folder, self.recipe = folder, recipe
        manifest = json.loads((folder / MANIFEST).read_text(encoding="utf-8"))
        tracks = json.loads((folder / "tracks.json").read_text(encoding="utf-8"))
        self.clips = []
        for e in manifest["clips"]:
            info = tracks[e["name"]]
            track = SharedTrack(e["name"], info["fps"], list(info["times"]), [],
                                [None if b is None else np.array(b, np.int64)
                                 for b in info["boxes"]], info["faces"], info["detected"],
                                info["detector"], size=tuple(info["size"]))
            source = open_source(folder / e["video"])
            track.grays = [f.gray for f in source][:len(track.times)]
            if len(track.grays) != len(track.times):
                raise DatasetError(f"{folder / e['video']}: decoded {len(track.grays)} frames, "
                                   f"the split recorded {len(track.times)}")
            reference = [json.loads(line) for line in (folder / f"{e['name']}.reference.jsonl")
                         .read_text(encoding="utf-8").splitlines() if line.strip()]
            self.clips.append(SplitClip(track, load_truth(folder / e["json"]), reference))
        self.realism = manifest["realism"]

    def metrics(self, fixed) -> dict:
        """The DSM figures (:data:`METRICS`) of a FixedERT on the split (the bit-exact
        emulator)."""
        return self.backend_metrics(_emulator(fixed))

    def backend_metrics(self, backend) -> dict:
        """The DSM figures of any landmark backend on the split."""
        from .compare import agreement, predict_variant, replay, variant_options
        from .evaluate import combine, evaluate, prediction_from_records
        from .options import DSMOptions

        dsm, evals, agree, frames = DSMOptions(), [], 0.0, 0
        for clip in self.clips:
            marks, times = predict_variant(clip.track, backend, timed=0)
            opts = variant_options(dsm, clip.track, marks, self.recipe["relative_threshold"])
            records = replay(clip.track, backend, marks, times, opts)
            evals.append(evaluate(prediction_from_records(records, clip.truth.fps), clip.truth,
                                  opts.closed_alarm_s))
            a = agreement(records, clip.reference)
            agree += a["closed_agree"] * a["frames"]
            frames += a["frames"]
        total = combine(evals).to_dict()
        f1 = total["blink_overlap"]["f1"]
        return {"blink_f1": 0.0 if f1 is None else float(f1),
                "ear_rmse": total["ear_rmse"], "perclos_abs_err": total["perclos_abs_err"],
                "closed_agreement": agree / frames if frames else None}


def _emulator(fixed):
    """The fixed backend of a FixedERT alone (a trial's, without a LandmarkModel)."""
    from .backends import FixedBackend

    class TrialEmulator(FixedBackend):
        def __init__(self):
            self.model, self.spec = None, fixed.spec
            self._fixed, self._scale = fixed, 1.0 / (1 << fixed.spec.out_frac)

        def describe(self) -> dict:
            return {"backend": self.name, "model": None, "quant_spec": self.spec.to_dict(),
                    "integer_landmarks": False}

    return TrialEmulator()


def load_split(cache_root: str | os.PathLike, recipe: dict | None = None,
               progress=None) -> DsmSplit:
    """The split of ``recipe`` (default :data:`RECIPE`) under ``cache_root``, built on first
    use."""
    recipe = dict(RECIPE if recipe is None else recipe)
    folder = Path(cache_root) / f"dsm-split-{_key(recipe)[:16]}"
    if not (folder / MANIFEST).is_file():
        _build(folder, recipe, progress)
    return DsmSplit(folder, recipe)
