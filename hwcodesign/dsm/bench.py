"""``hwcodesign dsm bench``: frames per second and milliseconds per stage (decode, detect, track,
landmarks, metrics, write) of the monitor for each backend and detection interval K, side by
side, in the same process, with the deliverable's UPAT pipeline (dlib HOG on every frame, dlib's
68-point predictor, EAR and its consecutive-frame counter: :func:`upat_pipeline`).

Times are wall-clock seconds of the whole loop, decoding included; with ``video`` the annotated
video is written too (to a temporary file).  Each run decodes the clip again.  On a shared
machine the load drifts, so the UPAT pipeline runs again before each backend's runs, and each
row's ratio (``x UPAT``) is to the UPAT run just before it (``upat_fps``).  Each row also
gives its frames per CPU-second of this process (``cpu_fps``, all its threads): on a machine
busy with other work the wall-clock rate varies from run to run, the CPU time much less.
"""

from __future__ import annotations

import os
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from .backends import BACKENDS
from .metrics import LEFT_EYE, RIGHT_EYE, eye_aspect_ratio
from .models import load_model
from .options import DSMOptions
from .runner import STAGES, run_session
from .sources import open_source

DEFAULT_KS = (1, 2, 5)


@dataclass
class BenchRow:
    """One run: what ran, its frames per second and mean milliseconds per stage."""

    name: str
    backend: str
    detect_every: int | None
    frames: int
    fps: float
    stages_ms: dict = field(default_factory=dict)
    video: bool = False
    upat_fps: float | None = None
    cpu_fps: float | None = None
    upat_cpu_fps: float | None = None

    @property
    def ratio(self) -> float | None:
        """Frames per second over the UPAT pipeline's, measured just before."""
        return self.fps / self.upat_fps if self.upat_fps else None

    @property
    def cpu_ratio(self) -> float | None:
        """Frames per CPU-second over the UPAT pipeline's, measured just before."""
        return self.cpu_fps / self.upat_cpu_fps if self.cpu_fps and self.upat_cpu_fps else None

    def to_dict(self) -> dict:
        """The row as plain data."""
        return {"name": self.name, "backend": self.backend, "detect_every": self.detect_every,
                "frames": self.frames, "fps": round(self.fps, 2), "video": self.video,
                "upat_fps": None if self.upat_fps is None else round(self.upat_fps, 2),
                "x_upat": None if self.ratio is None else round(self.ratio, 3),
                "cpu_fps": None if self.cpu_fps is None else round(self.cpu_fps, 2),
                "x_upat_cpu": None if self.cpu_ratio is None else round(self.cpu_ratio, 3),
                "stages_ms": {k: (None if v is None else round(v, 3))
                              for k, v in self.stages_ms.items()}}


def upat_pipeline(video, *, model_path=None, max_frames: int | None = None,
                  ear_closed: float = 0.25, alarm_frames: int = 48) -> BenchRow:
    """The deliverable's UPAT DSM loop as it describes it: grey frame -> dlib HOG detector on
    every frame -> dlib 68-point predictor on the first face -> EAR of both eyes -> a counter of
    consecutive frames below ``ear_closed``, alarm at ``alarm_frames``.  Needs dlib."""
    try:
        import dlib
    except ImportError:
        raise ConfigError("the UPAT pipeline needs dlib: pip install dlib-bin") from None
    from ..resources import resolve_model

    detector = dlib.get_frontal_face_detector()
    predictor = dlib.shape_predictor(os.fspath(model_path or resolve_model("dlib-68")))
    source = open_source(video, max_frames=max_frames)
    totals = dict.fromkeys(("decode", "detect", "landmarks", "metrics"), 0.0)
    frames, counter, clock = 0, 0, time.perf_counter
    start, cpu_start = clock(), time.process_time()
    iterator = iter(source)
    while True:
        t0 = clock()
        frame = next(iterator, None)
        t1 = clock()
        if frame is None:
            break
        rects = detector(frame.gray, 0)
        t2 = clock()
        points = None
        if len(rects):
            shape = predictor(frame.gray, rects[0])
            points = np.array([(p.x, p.y) for p in shape.parts()], dtype=np.float64)
        t3 = clock()
        if points is not None:
            ear = (eye_aspect_ratio(points[LEFT_EYE]) + eye_aspect_ratio(points[RIGHT_EYE])) / 2
            counter = counter + 1 if ear < ear_closed else 0
            _ = counter >= alarm_frames
        t4 = clock()
        for k, dt in zip(totals, (t1 - t0, t2 - t1, t3 - t2, t4 - t3)):
            totals[k] += dt * 1e3
        frames += 1
    seconds, cpu = clock() - start, time.process_time() - cpu_start
    source.close()
    return BenchRow("UPAT (dlib HOG every frame + dlib 68)", "dlib", 1, frames,
                    frames / seconds if seconds > 0 else 0.0,
                    {k: totals.get(k, 0.0) / max(1, frames) if k in totals else 0.0
                     for k in STAGES}, cpu_fps=frames / cpu if cpu > 0 else None)


def monitor_row(video, tracker_factory, options: DSMOptions, *, backend: str, k: int,
                max_frames: int | None = None, with_video: bool = False) -> BenchRow:
    """One run of the monitor (no JSON, report or console; the annotated video with
    ``with_video``)."""
    from .annotate import VideoSink

    source = open_source(video, max_frames=max_frames)
    tracker = tracker_factory()
    with tempfile.TemporaryDirectory(prefix="hwcodesign-bench-") as tmp:
        sinks = [VideoSink(Path(tmp) / "annotated.mp4", source.fps, source.size)] \
            if with_video else []
        cpu_start = time.process_time()
        summary = run_session(source, tracker, options, sinks=sinks)
        cpu = time.process_time() - cpu_start
    return BenchRow(f"monitor {backend} K={k}" + (" +video" if with_video else ""), backend, k,
                    summary["frames"], summary["fps"] or 0.0, dict(summary["latency_ms"]),
                    with_video, cpu_fps=summary["frames"] / cpu if cpu > 0 else None)


def run_bench(video, *, backends=("float", "fixed"), ks=DEFAULT_KS, model="dlib-68",
              detector: str = "auto", options: DSMOptions | None = None,
              max_frames: int | None = None, with_video: bool = False, upat: bool = True,
              work_dir=None, mtcnn_weights=None, mtcnn_checkpoints=None,
              progress=None) -> list[BenchRow]:
    """For every backend: the UPAT pipeline (with ``upat``), then the monitor at every K
    (``with_video`` adds a run writing the annotated video at the largest K); ``progress`` gets
    each row as it is measured."""
    from .monitor import build_tracker

    unknown = [b for b in backends if b not in BACKENDS]
    if unknown:
        raise ConfigError(f"unknown backend {unknown[0]!r} (backends: {', '.join(BACKENDS)})")
    if not ks or any(int(k) < 1 for k in ks):
        raise ConfigError("--detect-every values must be integers >= 1")
    options = options or DSMOptions()
    landmark_model = load_model(model) if isinstance(model, (str, os.PathLike)) else model
    rows = []

    def add(row: BenchRow) -> None:
        rows.append(row)
        if progress is not None:
            progress(row)

    baseline = None  # (fps, cpu fps) of the last UPAT run
    with tempfile.TemporaryDirectory(prefix="hwcodesign-bench-") as tmp:
        work = Path(work_dir) if work_dir else Path(tmp)
        for backend in backends:
            if upat:
                row = upat_pipeline(video, max_frames=max_frames)
                row.upat_fps, row.upat_cpu_fps = baseline = (row.fps, row.cpu_fps)
                add(row)
            built = build_tracker(landmark_model, backend=backend, detector=detector,
                                  options=options, work_dir=work, mtcnn_weights=mtcnn_weights,
                                  mtcnn_checkpoints=mtcnn_checkpoints)  # exports once
            runs = [(int(k), False) for k in ks] + ([(int(max(ks)), True)] if with_video else [])
            for k, video_out in runs:
                opts = DSMOptions.from_mapping({**options.to_dict(), "detect_every": k})
                row = monitor_row(video, lambda opts=opts, built=built: built.fresh(opts), opts,
                                  backend=backend, k=k, max_frames=max_frames,
                                  with_video=video_out)
                if baseline is not None:
                    row.upat_fps, row.upat_cpu_fps = baseline
                add(row)
    return rows


def format_table(rows: list[BenchRow]) -> str:
    """The rows as a text table, with each run's speed relative to the UPAT run before it."""
    head = (f"{'pipeline':40s} {'frames':>6s} {'fps':>6s} {'x UPAT':>6s} {'cpu fps':>7s} "
            f"{'x UPAT':>6s}  " + " ".join(f"{s:>9s}" for s in STAGES) + "  (ms per frame)")
    lines = [head]

    def num(v, width, digits):
        return f"{v:{width}.{digits}f}" if v else "-".rjust(width)

    for r in rows:
        stages = " ".join(f"{r.stages_ms.get(s) or 0.0:9.2f}" for s in STAGES)
        lines.append(f"{r.name:40s} {r.frames:6d} {r.fps:6.1f} {num(r.ratio, 6, 2)} "
                     f"{num(r.cpu_fps, 7, 1)} {num(r.cpu_ratio, 6, 2)}  {stages}")
    return "\n".join(lines)
