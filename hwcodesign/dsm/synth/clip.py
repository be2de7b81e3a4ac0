"""Synthetic clips with exact ground truth: a base face, a timeline of closures and mouth
events (:mod:`.blinks`), head drift, a camera look, rendered frame by frame
(:mod:`.render`) and re-encoded through ``cv2.VideoWriter`` (MPEG-4 part 2, ``.mp4``).

Each clip ``<name>.mp4`` comes with ``<name>.tag`` (the Eyeblink8 format, :mod:`..tagfile`;
``C`` where an eye's closure is at least :data:`~.blinks.FULLY_CLOSED`), ``<name>.json`` (the
sidecar: seed, settings, base face, per-frame closure of each eye, ground-truth EAR / MAR / pose,
the event list) and ``<name>.npz`` (the ground-truth landmarks, float32 (frames, 68, 2)).  A
seed gives the same files (the same bytes for the sidecars; the video through the same OpenCV
build).  Frame ``i`` is at ``i / fps`` seconds.

Head motion is in the image plane: a slow drift of roll (+-4 degrees), position (+-4 % of the
frame) and scale (+-4 %); ``head_turns`` adds roll episodes of 15-25 degrees lasting 1.5-3 s
(``head_turn`` events; yaw and pitch are not rendered: the pose in the sidecar is the solver's
on the ground-truth landmarks).
"""

from __future__ import annotations

import json
import os
import zlib
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ...errors import ConfigError
from ..metrics import face_metrics
from ..tagfile import tag_line, write_tag
from .blinks import (
    FULLY_CLOSED,
    PROFILE_NAMES,
    eye_closure,
    eye_events,
    mixed_stretches,
    mouth_events,
)
from .render import FaceState, Look, degrade, render

SIDECAR_FORMAT = "hwcodesign-dsm-synth"
SIDECAR_VERSION = 1


@dataclass(frozen=True)
class SynthOptions:
    """Settings of a clip: duration (s), frame rate, blink profile (alert, drowsy, mixed),
    whether it has yawns (with talking and smiles as negatives), head-turn episodes, the
    night look, the frame size (width, height) and the outer-eye distance of the face (px)."""

    duration_s: float = 60.0
    fps: float = 30.0
    profile: str = "alert"
    yawns: bool = False
    head_turns: bool = False
    nir: bool = False
    width: int = 480
    height: int = 360
    eye_px: float = 70.0

    def check(self) -> SynthOptions:
        """Self, or ConfigError for a value out of range."""
        if not (self.duration_s >= 2.0 and np.isfinite(self.duration_s)):
            raise ConfigError(f"--duration must be at least 2 seconds, got {self.duration_s!r}")
        if not (0 < self.fps <= 240):
            raise ConfigError(f"--fps must be in (0, 240], got {self.fps!r}")
        if self.profile not in PROFILE_NAMES:
            raise ConfigError(f"--profile must be one of {', '.join(PROFILE_NAMES)}, got "
                              f"{self.profile!r}")
        if self.width < 160 or self.height < 120:
            raise ConfigError(f"frame size must be at least 160x120, got {self.width}x"
                              f"{self.height}")
        return self


def clip_rng(seed: int, face_name: str) -> np.random.Generator:
    """The generator of one clip: the seed and the face's name (a stable CRC)."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), zlib.crc32(
        face_name.encode("utf-8"))]))


def _drift(t: np.ndarray, amplitude: float, rng: np.random.Generator) -> np.ndarray:
    """A smooth random signal of peak about ``amplitude``: three slow sinusoids."""
    freqs = rng.uniform(0.02, 0.15, 3)
    phases = rng.uniform(0, 2 * np.pi, 3)
    weights = rng.uniform(0.5, 1.0, 3)
    s = sum(w * np.sin(2 * np.pi * f * t + p) for w, f, p in zip(weights, freqs, phases))
    return amplitude * s / weights.sum()


def head_turns(duration: float, rng: np.random.Generator) -> list[dict]:
    """Roll episodes (about one per 20 s): start, end, peak roll (degrees, either side)."""
    out, t = [], float(rng.uniform(5, 15))
    while t < duration - 4:
        length = float(rng.uniform(1.5, 3.0))
        peak = float(rng.uniform(15, 25) * rng.choice([-1, 1]))
        out.append({"event": "head_turn", "start": round(t, 6), "end": round(t + length, 6),
                    "peak_roll": round(peak, 3)})
        t += length + float(rng.uniform(12, 28))
    return out


def _episodes(t: np.ndarray, episodes: list[dict]) -> np.ndarray:
    roll = np.zeros_like(t)
    for e in episodes:
        r = np.clip(np.minimum(t - e["start"], e["end"] - t) / 0.5, 0, 1)
        roll += e["peak_roll"] * r * r * (3 - 2 * r)
    return roll


def timeline(options: SynthOptions, rng: np.random.Generator) -> dict:
    """Every per-frame signal and event of a clip (before rendering)."""
    n = int(np.floor(options.duration_s * options.fps + 1e-9))
    t = np.arange(n) / options.fps
    stretches = mixed_stretches(options.duration_s, rng) if options.profile == "mixed" \
        else [(0.0, options.duration_s, options.profile)]
    eyes = eye_events(options.duration_s, options.profile, rng, stretches)
    lag = float(rng.uniform(0.0, 0.01))  # the right lid trails the left by a few ms
    mouth = mouth_events(options.duration_s, rng, options.profile) if options.yawns else []
    turns = head_turns(options.duration_s, rng) if options.head_turns else []
    w, h = options.width, options.height
    signals = {
        "t": t,
        "closure_left": eye_closure(eyes, t),
        "closure_right": eye_closure(eyes, t - lag),
        "mouth": sum((e.opening(t) for e in mouth), np.zeros(n)),
        "smile": sum((e.smile(t) for e in mouth), np.zeros(n)),
        "roll": _drift(t, 4.0, rng) + _episodes(t, turns),
        "scale": 1.0 + _drift(t, 0.04, rng),
        "dx": _drift(t, 0.04 * w, rng),
        "dy": _drift(t, 0.03 * h, rng),
    }
    look = Look(noise=float(rng.uniform(1.5, 4.0)),
                blur=0.0 if rng.uniform() < 0.6 else float(rng.uniform(0.4, 1.0)),
                gamma=float(rng.uniform(0.8, 1.25)), night=options.nir)
    return {"signals": signals, "eyes": eyes, "mouth": mouth, "turns": turns,
            "stretches": stretches, "look": look}


def _blink_ids(eyes, t: np.ndarray) -> tuple[np.ndarray, list]:
    """Per frame the 1-based number of the visible closure it lies in (-1: none), and each
    event's first and last frame (None when no frame samples it)."""
    ids = np.full(len(t), -1, np.int64)
    spans, number = [], 0
    for e in eyes:
        inside = np.nonzero((t >= e.start) & (t < e.end))[0]
        if len(inside) == 0:
            spans.append(None)
            continue
        number += 1
        ids[inside] = number
        spans.append((int(inside[0]), int(inside[-1])))
    return ids, spans


def _r(values, digits: int = 6) -> list:
    return [round(float(v), digits) for v in values]


def synth_clip(canvas, out_dir: str | os.PathLike, name: str, options: SynthOptions,
               seed: int) -> dict:
    """Render one clip of ``canvas`` into ``out_dir`` (module notes); returns its index entry
    (name, files, counts)."""
    import cv2

    from ..._io import atomic_write_text

    options.check()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rng = clip_rng(seed, canvas.face.name)
    plan = timeline(options, rng)
    s = plan["signals"]
    n, size = len(s["t"]), (options.width, options.height)
    ids, spans = _blink_ids(plan["eyes"], s["t"])
    truth = {k: [] for k in ("ear_left", "ear_right", "ear", "mar", "yaw", "pitch", "roll")}
    landmarks = np.zeros((n, 68, 2), np.float32)
    tag_lines = []
    video_tmp = out / f".{name}.tmp.mp4"
    writer = cv2.VideoWriter(os.fspath(video_tmp), cv2.VideoWriter_fourcc(*"mp4v"),
                             float(options.fps), size)
    if not writer.isOpened():
        raise ConfigError("cv2.VideoWriter cannot write MPEG-4 (mp4v) video here")
    try:
        for i in range(n):
            state = FaceState(float(s["closure_left"][i]), float(s["closure_right"][i]),
                              float(s["mouth"][i]), float(s["smile"][i]), float(s["roll"][i]),
                              float(s["scale"][i]), float(s["dx"][i]), float(s["dy"][i]))
            frame, points = render(canvas, state, size)
            writer.write(degrade(frame, plan["look"], rng))
            landmarks[i] = points
            m = face_metrics(points, *size)
            for key, value in (("ear_left", m.ear_left), ("ear_right", m.ear_right),
                               ("ear", m.ear), ("mar", m.mar)):
                truth[key].append(value)
            for key in ("yaw", "pitch", "roll"):
                truth[key].append(getattr(m.pose, key) if m.pose is not None else None)
            tag_lines.append(tag_line(i, int(ids[i]), state.closure_left >= FULLY_CLOSED,
                                      state.closure_right >= FULLY_CLOSED, points,
                                      abs(state.roll) > 30))
    except BaseException:
        writer.release()
        video_tmp.unlink(missing_ok=True)
        raise
    writer.release()
    os.replace(video_tmp, out / f"{name}.mp4")
    events = []
    for e, span in zip(plan["eyes"], spans):
        events.append({**e.to_dict(), "frames": None if span is None else list(span)})
    events += [e.to_dict() for e in plan["mouth"]] + plan["turns"]
    events.sort(key=lambda e: (e["start"], e["event"]))
    sidecar = {
        "format": SIDECAR_FORMAT, "version": SIDECAR_VERSION, "name": name, "seed": int(seed),
        "options": asdict(options), "base_face": canvas.face.describe(),
        "fps": float(options.fps), "frames": n, "width": options.width,
        "height": options.height, "fully_closed": FULLY_CLOSED,
        "look": asdict(plan["look"]),
        "stretches": [[round(a, 6), round(b, 6), p] for a, b, p in plan["stretches"]],
        "events": events,
        "per_frame": {
            "t": _r(s["t"]), "closure_left": _r(s["closure_left"], 5),
            "closure_right": _r(s["closure_right"], 5), "blink_id": ids.tolist(),
            **{k: _r(v) for k, v in truth.items() if k in ("ear_left", "ear_right", "ear",
                                                             "mar")},
            **{k: [None if v is None else round(float(v), 4) for v in truth[k]]
               for k in ("yaw", "pitch", "roll")},
            "roll_rendered": _r(s["roll"], 4), "mouth": _r(s["mouth"], 5),
        },
        "landmarks": f"{name}.npz",
        "video": f"{name}.mp4",
    }
    atomic_write_text(out / f"{name}.json", json.dumps(sidecar, separators=(",", ":")) + "\n")
    np.savez_compressed(out / f"{name}.npz", landmarks=landmarks)
    write_tag(out / f"{name}.tag", tag_lines,
              [f"hwcodesign dsm synth {name}", f"fps: {options.fps:g}", f"frames: {n}",
               f"seed: {seed}", "LE = the subject's left eye (landmarks 42-47); frame IDs from 0",
               f"C = closure >= {FULLY_CLOSED}"])
    kinds: dict = {}
    for e in events:
        if e.get("frames", True) is not None:
            kinds[e["event"]] = kinds.get(e["event"], 0) + 1
    return {"name": name, "video": f"{name}.mp4", "tag": f"{name}.tag", "json": f"{name}.json",
            "face": canvas.face.name, "split": canvas.face.split, "frames": n,
            "events": kinds}


def synthesize(faces, out_dir: str | os.PathLike, options: SynthOptions, seed: int = 0,
               progress=None) -> list[dict]:
    """One clip per base face into ``out_dir`` and an index ``clips.json``; returns the
    index entries.  ``progress(entry)`` is called after each clip."""
    from ..._io import atomic_write_text
    from .faces import make_canvas

    options.check()
    entries = []
    for face in faces:
        canvas = make_canvas(face, options.eye_px)
        name = f"{face.name}_{options.profile}_{options.fps:g}fps_s{seed}"
        entry = synth_clip(canvas, out_dir, name, options, seed)
        entries.append(entry)
        if progress is not None:
            progress(entry)
    index = {"format": f"{SIDECAR_FORMAT}-index", "version": SIDECAR_VERSION,
             "seed": int(seed), "options": asdict(options), "clips": entries}
    atomic_write_text(Path(out_dir) / "clips.json", json.dumps(index, indent=1) + "\n")
    return entries
