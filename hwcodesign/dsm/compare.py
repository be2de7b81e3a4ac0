"""``dsm compare``: model variants on the same frames from the same boxes.

The detector and the tracker run once per clip, with the first variant (the reference, normally
the float dlib-68); the box each frame's landmarks were predicted in is recorded.  Every variant
then predicts its landmarks in exactly those boxes (its CPU time per frame measured, one face
per call as the monitor runs it), and the monitor's own runner and state machine
(:func:`~hwcodesign.dsm.runner.run_session`) turn them into the same records a ``dsm run``
writes, so each variant's events come from the same code, the same frames and the same faces.

Per variant: blink F1 under both rules and the other figures of :mod:`.evaluate` where the
clip has ground truth; against the reference: EAR RMSE, closed-flag agreement (% of frames with
the same closed/not-closed verdict) and flipped events (closures one of them reports and the
other does not, any-overlap rule); CPU ms per frame; and, for every variant with a fixed-point
form, the cost model's *estimates* of the kernel on ZCU102, ZCU104 and KV260 (ms per face,
faces per second, BRAM18 / URAM, model bytes, whether it fits).

``relative_threshold`` R (optional) replaces the absolute ``ear_closed`` per clip and variant by
R times that variant's open-eye EAR (the ``open_ear_percentile`` of its EAR over the first
``calibrate_s`` seconds): the monitor's 0.25 suits an open EAR near 0.3, not faces whose open
EAR is 0.2 or 0.35.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ConfigError, DatasetError
from .evaluate import (
    EvalResult,
    combine,
    count_matches,
    evaluate,
    load_truth,
    prediction_from_records,
)
from .options import DSMOptions

BOARDS = ("zcu102", "zcu104", "kv260")


@dataclass
class Variant:
    """A named model on a backend, with its fixed-point form (None for float / dlib) and the
    HLS design its estimates use."""

    name: str
    model: object
    backend: str | None = None
    spec: object = None
    fixed: object = None
    design: object = None

    def fixed_form(self):
        """The FixedERT the estimates price (None for a float or dlib variant)."""
        if self.fixed is not None:
            return self.fixed
        if self.backend in ("fixed", "kernel", "onnx-fixed") and self.model.ert is not None:
            from ..quantize import QuantSpec, quantize_ert

            if self.model.fixed is not None and self.spec is None:
                self.fixed = self.model.fixed
            else:
                self.fixed = quantize_ert(self.model.ert, self.spec or QuantSpec())
        return self.fixed


def parse_variant(text: str) -> Variant:
    """``NAME=MODEL[:backend[:quant.yaml]]`` as a :class:`Variant`; ConfigError when malformed
    or when the model cannot be read."""
    from ..quantize import QuantSpec
    from .backends import BACKENDS
    from .models import load_model

    name, sep, rest = text.partition("=")
    if not sep or not name.strip() or not rest:
        raise ConfigError(f"--variant needs NAME=MODEL[:backend[:quant.yaml]], got {text!r}")
    parts = rest.split(":")
    model, backend, quant = parts[0], None, None
    if len(parts) > 3:
        raise ConfigError(f"--variant {text!r}: too many ':' fields (NAME=MODEL[:backend"
                          "[:quant.yaml]])")
    if len(parts) >= 2 and parts[1]:
        backend = parts[1]
        if backend not in BACKENDS:
            raise ConfigError(f"--variant {name}: backend must be one of {', '.join(BACKENDS)}, "
                              f"got {backend!r}")
    if len(parts) == 3 and parts[2]:
        quant = QuantSpec.load(parts[2])
    return Variant(name.strip(), load_model(model), backend, quant)


# ------------------------------------------------------------------------- one tracking pass
class _Recorder:
    """A backend wrapper that remembers the box of its last call (the box whose landmarks
    the tracker kept for the frame)."""

    def __init__(self, backend):
        self.backend, self.last_box = backend, None
        self.name = backend.name

    def predict(self, gray, box):
        self.last_box = np.asarray(box, dtype=np.int64).reshape(4).copy()
        return self.backend.predict(gray, box)

    def describe(self):
        return self.backend.describe()


@dataclass
class SharedTrack:
    """One clip decoded once and tracked once: per frame its time, grey pixels, the box its
    landmarks were predicted in (None: no face), the faces the detector found, whether it ran."""

    name: str
    fps: float
    times: list = field(default_factory=list)
    grays: list = field(default_factory=list)
    boxes: list = field(default_factory=list)
    faces: list = field(default_factory=list)
    detected: list = field(default_factory=list)
    detector: dict = field(default_factory=dict)
    detections: int = 0
    redetections: int = 0
    size: tuple = (0, 0)


def track_once(video, reference: Variant, options: DSMOptions, *, detector: str = "auto",
               max_frames: int | None = None, work_dir=None) -> SharedTrack:
    """Decode ``video`` and run detection and tracking with the reference variant's
    landmarks, recording the boxes (module notes)."""
    from .monitor import build_tracker
    from .sources import open_source

    source = open_source(video, max_frames=max_frames)
    tracker = build_tracker(reference.model, backend=reference.backend, quant=reference.spec,
                            detector=detector, options=options, work_dir=work_dir)
    recorder = _Recorder(tracker.backend)
    tracker.backend = recorder
    track = SharedTrack(Path(str(video)).stem, float(source.fps or 30.0),
                        detector=tracker.detector.describe(), size=source.size)
    try:
        for frame in source:
            recorder.last_box = None
            result = tracker.step(frame.gray, frame.bgr)
            track.times.append(frame.t)
            track.grays.append(frame.gray)
            track.boxes.append(None if result.landmarks is None else recorder.last_box)
            track.faces.append(result.faces)
            track.detected.append(result.detected)
    finally:
        source.close()
    track.detections, track.redetections = tracker.detections, tracker.redetections
    return track


# ------------------------------------------------------------------------- replaying variants
class _ReplaySource:
    kind = "replay"

    def __init__(self, track: SharedTrack):
        self.track, self.warning = track, None
        self.fps, self.size, self.name = track.fps, track.size, track.name
        self.frame_count = len(track.times)

    def __iter__(self):
        from .sources import Frame

        for i, (t, gray) in enumerate(zip(self.track.times, self.track.grays)):
            yield Frame(i, t, None, gray)

    def describe(self):
        return {"kind": self.kind, "name": self.name, "fps": self.fps, "width": self.size[0],
                "height": self.size[1], "frames": self.frame_count}


class _ReplayDetector:
    name = "shared"

    def __init__(self, described: dict):
        self._described = described

    def describe(self):
        return {**self._described, "shared": True}


class _ReplayTracker:
    """The tracker's interface over precomputed landmarks in the shared boxes."""

    def __init__(self, track: SharedTrack, landmarks: list, times_ms: list, backend):
        self.track, self.landmarks, self.times_ms = track, landmarks, times_ms
        self.backend, self.detector = backend, _ReplayDetector(track.detector)
        self.detections, self.redetections = track.detections, track.redetections
        self._i = 0

    def step(self, gray, bgr=None):
        from .tracking import TrackResult

        i, self._i = self._i, self._i + 1
        t = self.track
        return TrackResult(t.boxes[i], self.landmarks[i], t.faces[i], t.detected[i], None,
                           0.0, self.times_ms[i], 0.0)


class _ListSink:
    def __init__(self):
        self.records = []

    def header(self, record):
        self.records.append(record)

    def frame(self, record, frame, track, metrics):
        self.records.append(record)

    def close(self, summary):
        self.records.append(summary)

    def abort(self):
        self.records = []


TIMED_CALLS = 100  # single-face calls timed per clip for the CPU figure
BATCH = 128


def _batch_predict(backend):
    """A batched form of ``backend.predict`` with the same results (float and fixed
    backends), or None."""
    from .backends import FixedBackend, FloatBackend

    if isinstance(backend, FixedBackend):
        from ..verify.ert_emulator import emulate

        scale = 1.0 / (1 << backend._fixed.spec.out_frac)
        return lambda items: emulate(backend._fixed, items).astype(np.float64) * scale
    if isinstance(backend, FloatBackend):
        return backend._predictor.predict_many
    return None


def predict_variant(track: SharedTrack, backend, timed: int = TIMED_CALLS) -> tuple[list, list]:
    """Landmarks of every frame in the shared boxes (None without a face), and the ms of a
    single-face call on each of the first ``timed`` faces (0 elsewhere).  Float
    and fixed backends predict the rest in batches (the same numbers, faster)."""
    marks = [None] * len(track.grays)
    times = [0.0] * len(track.grays)
    faces = [i for i, b in enumerate(track.boxes) if b is not None]
    clock = time.perf_counter
    for i in faces[:timed]:
        t0 = clock()
        marks[i] = np.asarray(backend.predict(track.grays[i], track.boxes[i]), np.float64)
        times[i] = (clock() - t0) * 1e3
    rest = faces[timed:]
    batch = _batch_predict(backend)
    if batch is None:
        for i in rest:
            marks[i] = np.asarray(backend.predict(track.grays[i], track.boxes[i]), np.float64)
        return marks, times
    for k in range(0, len(rest), BATCH):
        chunk = rest[k:k + BATCH]
        out = batch([(track.grays[i], np.asarray(track.boxes[i]).reshape(1, 4))
                     for i in chunk])
        for i, p in zip(chunk, out):
            marks[i] = np.asarray(p, np.float64)
    return marks, times


def variant_options(options: DSMOptions, track: SharedTrack, landmarks: list,
                    relative_threshold: float | None) -> DSMOptions:
    """``options``, with ``ear_closed`` relative to the variant's open EAR when asked (module
    notes)."""
    if relative_threshold is None:
        return options
    from .metrics import face_metrics

    w, h = track.size
    t0 = track.times[0] if track.times else 0.0
    ears = [face_metrics(p, w, h).ear for t, p in zip(track.times, landmarks)
            if p is not None and t - t0 <= options.calibrate_s]
    if not ears:
        return options
    open_ear = float(np.percentile(ears, options.open_ear_percentile))
    return dataclasses.replace(options, ear_closed=relative_threshold * open_ear)


def replay(track: SharedTrack, backend, landmarks: list, times_ms: list,
           options: DSMOptions) -> list[dict]:
    """The monitor's records (header, frames, summary) of a variant's landmarks."""
    from .runner import run_session

    sink = _ListSink()
    run_session(_ReplaySource(track), _ReplayTracker(track, landmarks, times_ms, backend),
                options, sinks=[sink])
    return sink.records


# ------------------------------------------------------------------------- figures
def fpga_estimates(fixed, design=None) -> dict:
    """The cost model's estimates of ``fixed`` on each of :data:`BOARDS` (labelled as
    estimates by the caller): ms per face, faces/s, BRAM18, URAM, model bytes, fits."""
    from ..cost import HLSDesign, ModelDims, Widths, estimate, load_target

    design = design or HLSDesign()
    out = {}
    for board in BOARDS:
        est = estimate(ModelDims.of(fixed), Widths.of(fixed.spec), design, load_target(board))
        out[board] = {"ms_per_face": float(est.latency_ms),
                      "faces_per_s": float(est.faces_per_second),
                      "bram18": int(est.resources["bram18"]), "uram": int(est.resources["uram"]),
                      "model_bytes": int(est.model_bytes), "leaf_storage": est.leaf_storage,
                      "fits": bool(est.fits())}
    return out


def agreement(records: list[dict], reference: list[dict]) -> dict:
    """A variant against the reference on the same frames: EAR RMSE, closed-flag agreement
    and flipped events (module notes)."""
    fps = 1.0  # both on the same clock: frame index as time
    a, b = prediction_from_records(records, fps), prediction_from_records(reference, fps)
    n = min(a.frames, b.frames)
    ok = np.isfinite(a.ear[:n]) & np.isfinite(b.ear[:n])
    rmse = float(np.sqrt(np.mean((a.ear[:n][ok] - b.ear[:n][ok]) ** 2))) if ok.any() else None
    flips = count_matches(b.closures, a.closures, "overlap")
    return {"ear_rmse_vs_ref": rmse, "closed_agree": float((a.closed[:n] == b.closed[:n]).mean())
            if n else None, "flipped_events": flips.fp + flips.fn, "frames": int(n)}


@dataclass
class VariantResult:
    """One variant over all clips."""

    name: str
    backend: str
    evals: list = field(default_factory=list)
    agreements: list = field(default_factory=list)
    cpu_ms: list = field(default_factory=list)
    fpga: dict | None = None
    records: dict = field(default_factory=dict)

    def row(self) -> dict:
        """The variant's row of the table (plain numbers)."""
        ev = combine(self.evals).to_dict() if self.evals else None
        frames = sum(a["frames"] for a in self.agreements) or 1
        rmse_ref = [a["ear_rmse_vs_ref"] for a in self.agreements
                    if a["ear_rmse_vs_ref"] is not None]
        row = {"variant": self.name, "backend": self.backend,
               "blink_f1_overlap": ev and ev["blink_overlap"]["f1"],
               "blink_f1_iou": ev and ev["blink_iou"]["f1"],
               "blinks_true": ev and ev["blinks_true"],
               "ear_rmse_truth": ev and ev["ear_rmse"],
               "ear_rmse_vs_ref": float(np.mean(rmse_ref)) if rmse_ref else None,
               "closed_agree_pct": 100.0 * sum(a["closed_agree"] * a["frames"]
                                               for a in self.agreements) / frames,
               "flipped_events": sum(a["flipped_events"] for a in self.agreements),
               "perclos_abs_err": ev and ev["perclos_abs_err"],
               "frame_accuracy": ev and ev["frame_accuracy"],
               "cpu_ms_per_frame": float(np.mean(self.cpu_ms)) if self.cpu_ms else None,
               "fpga_estimates": self.fpga, "eval": ev}
        return row


def load_clips(path, truth=None) -> list[tuple[Path, Path | None]]:
    """(video, truth or None) of a synthetic folder (its ``clips.json``) or of one video
    (``truth``: its ``.tag`` or sidecar, optional)."""
    path = Path(path)
    if path.is_dir():
        if truth is not None:
            raise ConfigError("--truth goes with a single video; a synthetic folder carries "
                              "its own")
        index = path / "clips.json"
        if not index.is_file():
            raise DatasetError(f"{path} is a folder but not a synthetic set (no clips.json); "
                               "give a video or the --out folder of hwcodesign dsm synth")
        clips = json.loads(index.read_text(encoding="utf-8"))["clips"]
        return [(path / c["video"], path / c["json"]) for c in clips]
    if not path.is_file():
        raise DatasetError(f"video not found: {path}")
    if truth is not None and not Path(truth).is_file():
        raise DatasetError(f"truth file not found: {truth}")
    return [(path, None if truth is None else Path(truth))]


def compare(clips, variants: list[Variant], options: DSMOptions | None = None, *,
            detector: str = "auto", max_frames: int | None = None, work_dir=None,
            relative_threshold: float | None = None, out_dir=None,
            progress=None) -> list[VariantResult]:
    """Run every variant on every clip ``(video, truth or None)`` (module notes); the first
    variant is the reference.  ``out_dir``: write each variant's JSON Lines there."""
    import tempfile

    from .backends import make_backend

    if not variants:
        raise ConfigError("compare needs at least one --variant")
    names = [v.name for v in variants]
    if len(set(names)) != len(names):
        raise ConfigError(f"variant names must differ, got {', '.join(names)}")
    options = options or DSMOptions()
    results = [VariantResult(v.name, v.backend or "") for v in variants]
    with tempfile.TemporaryDirectory(prefix="hwcodesign-compare-") as tmp:
        work = Path(work_dir or tmp)
        backends = [make_backend(v.backend, v.model, spec=v.spec, work_dir=work / v.name)
                    for v in variants]
        for v, r, be in zip(variants, results, backends):
            r.backend = be.name
            if v.fixed is None and be.name in ("fixed", "kernel", "onnx-fixed"):
                v.fixed = getattr(be, "_fixed", None)
            fixed = v.fixed_form() if be.name != "float" and be.name != "dlib" else None
            r.fpga = fpga_estimates(fixed, v.design) if fixed is not None else None
        for video, truth_path in clips:
            track = track_once(video, variants[0], options, detector=detector,
                               max_frames=max_frames, work_dir=work / "reference")
            truth = load_truth(truth_path) if truth_path is not None else None
            reference = None
            for v, r, be in zip(variants, results, backends):
                marks, times = predict_variant(track, be)
                opts = variant_options(options, track, marks, relative_threshold)
                records = replay(track, be, marks, times, opts)
                if reference is None:
                    reference = records
                r.cpu_ms += [t for t in times if t > 0]
                r.agreements.append(agreement(records, reference))
                if truth is not None:
                    r.evals.append(evaluate(prediction_from_records(records, truth.fps), truth,
                                            opts.closed_alarm_s))
                if out_dir is not None:
                    _write_jsonl(Path(out_dir) / track.name / f"{v.name}.jsonl", records)
                if progress is not None:
                    progress(f"{track.name}: {v.name} done")
            del track
    return results


def _write_jsonl(path: Path, records: list[dict]) -> None:
    from .._io import atomic_write_text

    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, "".join(json.dumps(r, separators=(",", ":")) + "\n"
                                    for r in records))


def _f(v, spec: str = ".3f") -> str:
    return "-" if v is None else format(v, spec)


def _board(e: dict | None) -> str:
    if e is None:
        return "-"
    fits = "" if e["fits"] else " (does not fit)"
    return f"{e['ms_per_face']:.3f} ({e['faces_per_s']:,.0f}) {e['leaf_storage']}{fits}"


def format_table(rows: list[dict]) -> str:
    """The comparison as a Markdown table; FPGA figures are the cost model's estimates."""
    head = ("| variant | backend | F1 overlap | F1 IoU>=0.5 | EAR RMSE truth | EAR RMSE vs ref "
            "| closed agree % | flipped | PERCLOS err | CPU ms/frame | est. ZCU102 ms/face "
            "(faces/s) | est. ZCU104 ms/face (faces/s) | est. KV260 ms/face (faces/s) "
            "| ZCU102 BRAM18/URAM | model bytes |")
    lines = [head, "|" + "---|" * 15]
    for r in rows:
        est = r["fpga_estimates"] or {}
        board = lambda b, est=est: _board(est.get(b))  # noqa: E731
        z = est.get("zcu102")
        lines.append(
            f"| {r['variant']} | {r['backend']} | {_f(r['blink_f1_overlap'])} | "
            f"{_f(r['blink_f1_iou'])} | {_f(r['ear_rmse_truth'], '.4f')} | "
            f"{_f(r['ear_rmse_vs_ref'], '.4f')} | {_f(r['closed_agree_pct'], '.2f')} | "
            f"{r['flipped_events']} | {_f(r['perclos_abs_err'], '.4f')} | "
            f"{_f(r['cpu_ms_per_frame'], '.2f')} | {board('zcu102')} | {board('zcu104')} | "
            f"{board('kv260')} | {'-' if z is None else str(z['bram18']) + '/' + str(z['uram'])}"
            f" | {'-' if z is None else format(z['model_bytes'], ',')} |")
    return "\n".join(lines)


def combine_evals(evals: list[EvalResult]) -> dict | None:
    """The summed evaluation of several clips (None without any)."""
    return combine(evals).to_dict() if evals else None


def write_rows(path: str | os.PathLike, rows: list[dict]) -> None:
    """The rows as JSON (atomically)."""
    from .._io import atomic_write_text

    atomic_write_text(path, json.dumps(rows, indent=1) + "\n")
