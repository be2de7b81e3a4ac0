"""The default training data of ``explore``: faces distilled from the shared videos and stills by
dlib's 68-point model, with a validation split held out by source.

Recipe (:data:`RECIPE`, versioned): the training sources are the video of one woman
(``WolfgangLanger_Pexels.mp4``, tracked, every frame), dlib's example stills (12 images) and
``multi_face.jpg`` (five people); each kept face gets ``augment`` variants (flip with the 68-point
permutation, rotation, scale, brightness, blur, sensor noise, a night look).  The validation
sources are the footage of one man that the training never sees (``single_face.mp4``,
``face_noface.mov`` and ``noface_face.mov``, which share frames: near-duplicates across them
are skipped, and ``single_face.jpg``), labelled without augmentation.  Every label is the
teacher's prediction on the stored face crop, so the NME of a student is measured against the
teacher on sources it was not trained on.

The set is built on first use into a cache folder (``$HWCODESIGN_CACHE``, else
``$XDG_CACHE_HOME/hwcodesign``, else ``~/.cache/hwcodesign``) named by a hash of the recipe,
the teacher file and the source files' contents, so the same inputs give the same folder and
bytes; a build is written beside it and renamed into place (all or nothing, safe against a
concurrent build).  :func:`default_sets` returns None when the videos or the teacher are not
available (a bare clone): ``explore`` then falls back to the bundled stills.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

#: the recipe; change ``version`` whenever the build would write other bytes
RECIPE = {
    "version": 1,
    "teacher": "dlib-68",
    "train_videos": ["WolfgangLanger_Pexels.mp4"],
    "train_stills": ["multi_face.jpg"],     # from the videos folder; plus dlib's stills
    "validation_videos": ["single_face.mp4", "face_noface.mov", "noface_face.mov"],
    "validation_stills": ["single_face.jpg"],
    "video": {"track": True, "every": 1, "upsample": 0, "face_size": 150, "margin": 0.5},
    "stills": {"upsample": 1, "face_size": 150, "margin": 0.5},
    "train_dedupe": {"dedupe_pixels": 0.12, "dedupe_shape": 0.012},
    "validation_dedupe": {"dedupe_pixels": 0.06, "dedupe_shape": 0.006},
    "augment": 9,
    "augmentation": {"flip_prob": 0.5, "max_rotation": 15.0, "scale_range": [0.9, 1.1],
                     "brightness_range": [-25, 25], "blur_prob": 0.25,
                     "blur_sigma": [0.5, 1.5], "noise_prob": 0.3, "noise_std": [1.0, 6.0],
                     "night_prob": 0.2, "seed": 0},
}
TRAIN_XMLS = ("train_video.xml", "train_stills.xml")
VALIDATION_XMLS = ("validation_video.xml", "validation_stills.xml")
MANIFEST = "manifest.json"


@dataclass(frozen=True)
class DefaultSets:
    """The distilled default data: its folder, training and validation XMLs, and the
    manifest (recipe, sources, counts, build seconds)."""

    folder: Path
    train: tuple[Path, ...]
    validation: tuple[Path, ...]
    manifest: dict


def cache_root() -> Path:
    """Where distilled sets are cached (see the module notes)."""
    for var, sub in (("HWCODESIGN_CACHE", ""), ("XDG_CACHE_HOME", "hwcodesign")):
        value = os.environ.get(var)
        if value:
            return Path(value) / sub if sub else Path(value)
    return Path.home() / ".cache" / "hwcodesign"


def videos_dir() -> Path | None:
    """The shared videos: ``$HWCODESIGN_DATA/videos``, ``$HWCODESIGN_SHARED_DATA/videos``,
    then ``../shared/data/videos`` beside the repository; None when none holds the recipe's."""
    cands = [Path(os.environ[v]) / "videos" for v in ("HWCODESIGN_DATA", "HWCODESIGN_SHARED_DATA")
             if os.environ.get(v)]
    cands.append(Path(__file__).resolve().parents[2].parent / "shared" / "data" / "videos")
    need = RECIPE["train_videos"] + RECIPE["validation_videos"]
    for c in cands:
        if all((c / name).is_file() for name in need):
            return c
    return None


def default_sets(stills_dir: Path, *, recipe: dict | None = None,
                 progress: bool = True) -> DefaultSets | None:
    """The distilled default data, built and cached on first use; None when the videos or the
    teacher are missing.  ``stills_dir``: dlib's example faces (their images are training
    stills).  ``recipe`` overrides :data:`RECIPE` (tests use short ones: a ``limits`` mapping
    of VideoOptions per kind, e.g. ``{"video": {"max_frames": 12}}``, and ``dlib_stills``, the
    names of the faces folder's images to use)."""
    recipe = RECIPE if recipe is None else recipe
    vids = videos_dir()
    teacher = _teacher_path(recipe["teacher"])
    if vids is None or teacher is None:
        return None
    sources = _sources(recipe, vids, stills_dir)
    key = _key(recipe, teacher, sources)
    folder = cache_root() / f"distilled-{key[:16]}"
    if not (folder / MANIFEST).is_file():
        _build(folder, recipe, teacher, sources, key, progress)
    manifest = json.loads((folder / MANIFEST).read_text(encoding="utf-8"))
    return DefaultSets(folder, tuple(folder / n for n in TRAIN_XMLS),
                       tuple(folder / n for n in VALIDATION_XMLS), manifest)


def _teacher_path(name: str) -> Path | None:
    from ..errors import ConfigError
    from ..resources import resolve_model

    try:
        return resolve_model(name)
    except ConfigError:
        return None


def _sources(recipe: dict, vids: Path, stills_dir: Path) -> dict[str, list[Path]]:
    """The files of each role: train/validation videos and stills (dlib's stills: every
    image of the faces folder)."""
    from ..data.video import STILL_EXTENSIONS

    only = recipe.get("dlib_stills")  # None: every image of the faces folder
    dlib_stills = sorted(p for p in stills_dir.iterdir()
                         if p.suffix.lower() in STILL_EXTENSIONS and (only is None
                                                                      or p.name in only))
    return {"train_video": [vids / n for n in recipe["train_videos"]],
            "train_stills": dlib_stills + [vids / n for n in recipe["train_stills"]],
            "validation_video": [vids / n for n in recipe["validation_videos"]],
            "validation_stills": [vids / n for n in recipe["validation_stills"]]}


def _key(recipe: dict, teacher: Path, sources: dict) -> str:
    """A hash of everything the build reads: recipe, teacher bytes, source names and bytes."""
    h = hashlib.sha256(json.dumps(recipe, sort_keys=True).encode())
    for path in [teacher] + [p for role in sorted(sources) for p in sources[role]]:
        h.update(path.name.encode() + b"\0")
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()


def _build(folder: Path, recipe: dict, teacher: Path, sources: dict, key: str,
           progress: bool) -> None:
    """Distill every role into a temporary folder beside ``folder``, then rename it."""
    import sys

    from ..ert import ShapePredictor, load_dat
    from ..ert.augment import Augmentation
    from ..ert.distill_video import VideoOptions, distill_video

    start = time.perf_counter()
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=folder.parent, prefix=f".{folder.name}.", suffix=".tmp"))
    if progress:
        print(f"building the default training data (once) in {folder}", file=sys.stderr)
    try:
        predictor = ShapePredictor(load_dat(teacher))
        aug = Augmentation.from_mapping(recipe["augmentation"])
        counts = {}
        for role in ("train_video", "train_stills", "validation_video", "validation_stills"):
            kind = "video" if role.endswith("video") else "stills"
            dedupe = recipe["train_dedupe" if role.startswith("train") else "validation_dedupe"]
            options = VideoOptions.from_mapping({**recipe[kind], **dedupe,
                                                 **recipe.get("limits", {}).get(kind, {})})
            report = distill_video(predictor, sources[role], tmp / f"{role}.xml",
                                   options=options, detector="hog",
                                   augment=recipe["augment"] if role.startswith("train") else 0,
                                   aug=aug, allow_empty=True, progress=False)
            counts[role] = {"faces": report.faces, "augmented": report.augmented,
                            "near_duplicates": report.near_duplicates,
                            "frames": report.frames, "per_source": report.per_video}
            if progress:
                print(f"  {role}: {report.faces} face(s) kept (+{report.augmented} augmented) "
                      f"from {report.frames} frame(s)", file=sys.stderr)
        manifest = {"key": key, "recipe": recipe, "teacher": teacher.name,
                    "sources": {r: [p.name for p in ps] for r, ps in sources.items()},
                    "counts": counts, "build_seconds": round(time.perf_counter() - start, 1)}
        (tmp / MANIFEST).write_text(json.dumps(manifest, indent=1), encoding="utf-8")
        try:
            os.rename(tmp, folder)
        except OSError:
            if not (folder / MANIFEST).is_file():  # not a concurrent build that won the race
                raise
            shutil.rmtree(tmp, ignore_errors=True)
        tmp = None
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
