"""The monitor end to end on the shared videos: one run per landmark backend, the backends
against each other on the same boxes, the JSON Lines schema, the annotated video and report."""

from __future__ import annotations

import datetime as dt
import json
import uuid

import numpy as np
import pytest

from hwcodesign.dsm.backends import BACKENDS, make_backend
from hwcodesign.dsm.detectors import make_detector
from hwcodesign.dsm.jsonl import JsonlSink, read_jsonl
from hwcodesign.dsm.models import load_model
from hwcodesign.dsm.options import DSMOptions
from hwcodesign.dsm.runner import FRAME_KEYS, STAGES, run_session
from hwcodesign.dsm.sources import open_source
from hwcodesign.dsm.tracking import FaceTracker

FRAMES = 12  # single_face.mp4 at 30 fps: 0.4 s, two detections at K = 5 and 10 tracked frames


@pytest.fixture(scope="module")
def clip(shared_data):
    return shared_data / "videos" / "single_face.mp4"


@pytest.fixture(scope="module")
def model(dlib_model_path):
    dlib_model_path("shape_predictor_68_face_landmarks.dat")  # skips without the package
    return load_model("dlib-68")


@pytest.fixture(scope="module")
def backends(model, tmp_path_factory):
    """Every backend built once (the kernel and the ONNX graphs are exported here)."""
    work = tmp_path_factory.mktemp("dsm_work")
    return {name: make_backend(name, model, work_dir=work) for name in BACKENDS}


@pytest.fixture(scope="module")
def runs(clip, model, backends, tmp_path_factory):
    """One session per backend on the first FRAMES frames, recorded as JSON Lines."""
    out = {}
    detector = make_detector("hog")
    for name, backend in backends.items():
        path = tmp_path_factory.mktemp("dsm_runs") / f"{name}.jsonl"
        tracker = FaceTracker(detector, backend, model.ert.mean_shape, DSMOptions())
        run_session(open_source(clip, max_frames=FRAMES), tracker, DSMOptions(),
                    sinks=[JsonlSink(path)])
        out[name] = read_jsonl(path)
    return out


@pytest.mark.parametrize("name", BACKENDS)
def test_every_backend_runs_end_to_end(runs, name):
    records = runs[name]
    header, frames, summary = records[0], records[1:-1], records[-1]
    assert header["type"] == "session" and header["backend"] == name
    assert summary["type"] == "summary" and summary["frames"] == FRAMES == len(frames)
    assert all(f["faces"] == 1 and f["eye_state"] == "open" for f in frames)
    assert [f["detected"] for f in frames] == [i % 5 == 0 for i in range(FRAMES)]
    for f in frames:  # an open-eyed, frontal face
        assert 0.2 < f["ear"] < 0.45 and f["mar"] < 0.5
        assert abs(f["yaw"]) < 15 and abs(f["pitch"]) < 15 and abs(f["roll"]) < 10
    # every form of the model sees the same face: EAR within 0.03 of the float backend's
    ref = [f["ear"] for f in runs["float"][1:-1]]
    assert np.allclose([f["ear"] for f in frames], ref, atol=0.03)


def test_backends_agree_on_the_same_boxes(clip, backends):
    """On one frame and box: kernel == fixed == onnx-fixed exactly (bit-exact contract), dlib ==
    the float landmarks rounded as dlib rounds, onnx == float within 1e-3 px."""
    from hwcodesign.ert.metrics import round_like_dlib

    frame = next(iter(open_source(clip)))
    box = make_detector("hog").detect(frame.gray)[0]
    got = {name: b.predict(frame.gray, box) for name, b in backends.items()}
    assert np.array_equal(got["kernel"], got["fixed"])
    assert np.array_equal(got["onnx-fixed"], got["fixed"])
    assert np.array_equal(got["dlib"], round_like_dlib(got["float"][None])[0])
    assert np.abs(got["onnx"] - got["float"]).max() < 1e-3
    assert 0 < np.abs(got["fixed"] - got["float"]).max() < 3  # quantized, not rounded
    assert not np.array_equal(got["fixed"], np.round(got["fixed"]))  # sub-pixel


def _iso(text: str) -> dt.datetime:
    assert text.endswith("Z")
    return dt.datetime.fromisoformat(text[:-1] + "+00:00")


def test_json_lines_schema(runs):
    records = runs["float"]
    header, frames, summary = records[0], records[1:-1], records[-1]
    session = header["session_uuid"]
    uuid.UUID(session)
    _iso(header["session_timestamp"])
    assert {"source", "backend", "model", "quant_spec", "detector", "options",
            "calibration"} <= set(header)
    assert len(header["model"]["sha256"]) == 64 and header["options"] == DSMOptions().to_dict()
    previous = None
    for number, f in enumerate(frames, 1):
        assert tuple(f) == FRAME_KEYS
        assert f["session_uuid"] == session and f["frame_number"] == number
        uuid.UUID(f["frame_uuid"])
        stamp = _iso(f["frame_timestamp"])
        assert previous is None or stamp > previous
        previous = stamp
        # the deliverable's Figure 8 fields, as typed JSON values
        assert isinstance(f["faces"], int)
        for flag in ("eyes_closed", "yawning", "looking_left", "looking_right", "alert",
                     "detected"):
            assert isinstance(f[flag], bool)
        assert f["alert"] == bool(f["alarms"])
        assert set(f["perclos"]) == {"ear", "p70", "p80", "valid"}
        assert set(f["latency_ms"]) == set(STAGES)
        assert all(isinstance(v, (int, float)) and v >= 0 for v in f["latency_ms"].values())
        assert len(f["box"]) == 4 and isinstance(f["events"], list)
    assert len({f["frame_uuid"] for f in frames}) == len(frames)
    assert frames[1]["t"] == pytest.approx(1 / 30, abs=1e-4)
    assert {"frames", "fps", "blinks", "blink_rate_per_min", "long_closures", "yawns",
            "alarms", "alarm_log", "calibration", "latency_ms", "tracker",
            "warnings"} <= set(summary)
    assert summary["session_uuid"] == session and summary["warnings"] == []


def test_annotated_video_and_report(clip, tmp_path):
    import cv2

    from hwcodesign.dsm.monitor import monitor

    lines = []
    summary = monitor(clip, max_frames=36, jsonl=tmp_path / "s.jsonl",
                      video_out=tmp_path / "annotated.mp4", report=tmp_path / "report",
                      console=lines.append)
    assert summary["frames"] == 36 and len(lines) == 2  # one console line per second: 0 s, 1 s
    assert lines[0].startswith("[    0.00 s] faces 1  EAR 0.")
    cap = cv2.VideoCapture(str(tmp_path / "annotated.mp4"))
    count = 0
    while cap.read()[0]:
        count += 1
    assert count == 36 and cap.get(cv2.CAP_PROP_FRAME_WIDTH) == 640
    names = {p.name for p in (tmp_path / "report").iterdir()}
    assert names == {"report.md", "report.html", "summary.json", "ear.png", "mar.png",
                     "perclos.png", "pose.png"}
    assert (tmp_path / "report" / "ear.png").read_bytes()[:4] == b"\x89PNG"
    html = (tmp_path / "report" / "report.html").read_text()
    assert html.count("<img") == 4 and "Events" in html
    assert json.loads((tmp_path / "report" / "summary.json").read_text())["frames"] == 36
    assert sorted(p.name for p in tmp_path.iterdir()) == ["annotated.mp4", "report",
                                                           "s.jsonl"]  # no temporary left


def test_a_project_and_an_onnx_file_as_the_model(clip, backends, tmp_path):
    """--model PROJECT runs the kernel, --model X.onnx its graph; each is hashed as read and
    gives the landmarks of the backend that exported it."""
    from hwcodesign.dsm.monitor import monitor

    for name, path in (("kernel", backends["kernel"].project_dir),
                       ("onnx-fixed", backends["onnx-fixed"].path)):
        model = load_model(path)
        assert model.kind == ("project" if name == "kernel" else "onnx")
        assert model.n_landmarks == 68 and len(model.sha256) == 64
        summary = monitor(clip, model=model, max_frames=4, jsonl=tmp_path / f"{name}.jsonl")
        header, frames = read_jsonl(tmp_path / f"{name}.jsonl")[0], \
            read_jsonl(tmp_path / f"{name}.jsonl")[1:-1]
        assert header["backend"] == name and header["model"]["sha256"] == model.sha256
        assert summary["frames"] == 4 and all(f["faces"] == 1 for f in frames)
        if name == "kernel":  # a project records its spec; an ONNX file only its out_frac
            assert header["quant_spec"]["out_frac"] == 8
    from hwcodesign.errors import ConfigError

    with pytest.raises(ConfigError, match="use --backend kernel"):
        make_backend("float", load_model(backends["kernel"].project_dir))
    with pytest.raises(ConfigError, match="use --backend onnx-fixed"):
        make_backend("onnx", load_model(backends["onnx-fixed"].path))
