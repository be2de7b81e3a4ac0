"""``monitor``: a whole session from arguments, as ``hwcodesign dsm run`` runs it -- the source,
the model and backend, the detector and tracker, the sinks -- with the temporary work folder
(exported projects, ONNX files) cleaned up afterwards unless one is given."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Callable, Mapping

from ..errors import ConfigError
from .backends import make_backend
from .detectors import make_detector
from .metrics import N_LANDMARKS
from .models import LandmarkModel, load_model
from .options import DSMOptions
from .runner import run_session
from .sources import open_source
from .tracking import FaceTracker


def mean_shape_of(model: LandmarkModel, backend):
    """The unit-box mean shape (N, 2) that sets the tracker's box convention: the model's own,
    or for a project / ONNX file (which keep it as integers or in a graph) the 68-point
    dlib model's, whose box convention every exported 68-point model shares."""
    if model.ert is not None:
        return model.ert.mean_shape
    fixed = getattr(backend, "_fixed", None)
    if fixed is not None:
        return fixed.mean_q / float(1 << fixed.spec.shape_frac)
    if model.kind == "project":
        from ..verify.csim import read_project

        _, config = read_project(model.path, "ert_hls", "an ERT HLS project")
        shape_frac = int(config["quant_spec"]["shape_frac"])
        mean = _project_mean(model.path, config)
        if mean is not None:
            return mean / float(1 << shape_frac)
    from ..ert import load_dat
    from ..resources import resolve_model

    return load_dat(resolve_model("dlib-68")).mean_shape


def _project_mean(root, config):
    """The mean shape (Q shape_frac integers) from a project's model data header, or None."""
    import re

    import numpy as np

    path = root / "firmware" / f"{config['identifier']}_data.h"
    try:
        text = path.read_text(encoding="utf-8")
    except OSError:
        return None
    match = re.search(r"\bMEAN\s*\[[^\]]*\]\s*=\s*\{([^}]*)\}", text)
    if match is None:
        return None
    values = [int(v) for v in re.findall(r"-?\d+", match.group(1))]
    if len(values) % 2:
        return None
    return np.array(values, dtype=np.float64).reshape(-1, 2)


def build_tracker(model: LandmarkModel | str, *, backend: str | None = None, quant=None,
                  detector: str = "auto", options: DSMOptions | None = None,
                  work_dir: str | os.PathLike | None = None, mtcnn_weights=None,
                  mtcnn_checkpoints: Mapping | None = None) -> FaceTracker:
    """The tracker (detector + landmark backend) of a session; ``quant`` a QuantSpec or a YAML
    path; ConfigError for a model that is not a 68-point one."""
    from ..quantize import QuantSpec

    options = options or DSMOptions()
    model = load_model(model) if not isinstance(model, LandmarkModel) else model
    if model.n_landmarks != N_LANDMARKS:
        raise ConfigError(f"{model.name} predicts {model.n_landmarks} landmarks; driver-state "
                          f"monitoring needs a {N_LANDMARKS}-point model (eyes and mouth)")
    spec = quant if isinstance(quant, QuantSpec) or quant is None else QuantSpec.load(quant)
    be = make_backend(backend, model, spec=spec, work_dir=work_dir)
    det = make_detector(detector, min_face=options.min_face_px, mtcnn_weights=mtcnn_weights,
                        mtcnn_checkpoints=mtcnn_checkpoints)
    return FaceTracker(det, be, mean_shape_of(model, be), options)


def monitor(video=None, *, camera: int | None = None, model: LandmarkModel | str = "dlib-68",
            backend: str | None = None, quant=None, detector: str = "auto",
            options: DSMOptions | None = None, fps: float | None = None,
            max_frames: int | None = None, jsonl=None, video_out=None, report=None,
            console: Callable[[str], None] | None = None, work_dir=None, mtcnn_weights=None,
            mtcnn_checkpoints: Mapping | None = None, focal_px: float | None = None) -> dict:
    """Run one session (see :func:`hwcodesign.dsm.runner.run_session`) and return its summary.
    ``jsonl`` / ``video_out`` / ``report``: where the JSON Lines, the annotated video and the
    report folder go (None: not written)."""
    from .annotate import VideoSink
    from .jsonl import JsonlSink
    from .report import ReportSink

    options = options or DSMOptions()
    if focal_px is not None and not (0 < focal_px < float("inf")):  # NaN fails both
        raise ConfigError(f"--focal-px must be a number of pixels > 0, got {focal_px!r}")
    with contextlib.ExitStack() as stack:
        if work_dir is None:
            work_dir = stack.enter_context(tempfile.TemporaryDirectory(prefix="hwcodesign-dsm-"))
        source = open_source(video, camera=camera, fps=fps, max_frames=max_frames)
        stack.callback(source.close)
        tracker = build_tracker(model, backend=backend, quant=quant, detector=detector,
                                options=options, work_dir=work_dir, mtcnn_weights=mtcnn_weights,
                                mtcnn_checkpoints=mtcnn_checkpoints)
        sinks = []
        try:
            if jsonl is not None:
                sinks.append(JsonlSink(jsonl))
            if video_out is not None:
                sinks.append(VideoSink(video_out, source.fps, source.size))
            if report is not None:
                sinks.append(ReportSink(report, options))
        except BaseException:
            for sink in sinks:
                sink.abort()
            raise
        return run_session(source, tracker, options, sinks=sinks, console=console,
                           focal_px=focal_px)
