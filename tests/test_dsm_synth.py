"""Synthetic ground-truth clips: determinism, ground truth consistent with the rendered
landmarks, the warp's fixed points, the blink process, the CLI's errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hwcodesign.cli import main
from hwcodesign.dsm.metrics import LEFT_EYE, RIGHT_EYE, eye_aspect_ratio, mouth_aspect_ratio
from hwcodesign.dsm.synth import SynthOptions, load_base_faces, make_canvas, synth_clip
from hwcodesign.dsm.synth.blinks import eye_events, mouth_events
from hwcodesign.dsm.synth.render import FaceState, deform
from hwcodesign.dsm.synth.warp import ThinPlateSpline, warp_window
from hwcodesign.dsm.tagfile import read_tag
from hwcodesign.errors import ConfigError, DatasetError

SMALL = SynthOptions(duration_s=3.0, fps=10.0, profile="drowsy", yawns=True, width=240,
                     height=180, eye_px=40.0)


@pytest.fixture(scope="module")
def canvas():
    return make_canvas(load_base_faces(split="dev")[1], SMALL.eye_px)


def _clip(canvas, folder, seed=5):
    return synth_clip(canvas, folder, "clip", SMALL, seed)


def test_same_seed_same_clip(canvas, tmp_path):
    import cv2

    _clip(canvas, tmp_path / "a")
    _clip(canvas, tmp_path / "b")
    for ext in ("json", "tag"):
        assert (tmp_path / "a" / f"clip.{ext}").read_bytes() == \
            (tmp_path / "b" / f"clip.{ext}").read_bytes()
    la = np.load(tmp_path / "a" / "clip.npz")["landmarks"]
    lb = np.load(tmp_path / "b" / "clip.npz")["landmarks"]
    assert np.array_equal(la, lb)
    frames = []
    for side in ("a", "b"):
        cap = cv2.VideoCapture(str(tmp_path / side / "clip.mp4"))
        got = []
        while True:
            ok, f = cap.read()
            if not ok:
                break
            got.append(f)
        frames.append(np.stack(got))
    assert frames[0].shape[0] == 30 and np.array_equal(frames[0], frames[1])
    _clip(canvas, tmp_path / "c", seed=6)
    assert (tmp_path / "c" / "clip.json").read_bytes() != \
        (tmp_path / "a" / "clip.json").read_bytes()


def test_truth_ear_is_the_ear_of_the_truth_landmarks(canvas, tmp_path):
    _clip(canvas, tmp_path)
    side = json.loads((tmp_path / "clip.json").read_text())
    lm = np.load(tmp_path / "clip.npz")["landmarks"].astype(np.float64)
    pf = side["per_frame"]
    for i in range(len(lm)):
        left, right = eye_aspect_ratio(lm[i][LEFT_EYE]), eye_aspect_ratio(lm[i][RIGHT_EYE])
        assert pf["ear_left"][i] == pytest.approx(left, abs=1e-4)
        assert pf["ear_right"][i] == pytest.approx(right, abs=1e-4)
        assert pf["ear"][i] == pytest.approx((left + right) / 2, abs=1e-4)
        assert pf["mar"][i] == pytest.approx(mouth_aspect_ratio(lm[i][60:68]), abs=1e-4)
    closure = np.array(pf["closure_left"])
    ear = np.array(pf["ear_left"])
    if (closure >= 0.8).any():  # closed frames have a far smaller EAR than open ones
        assert ear[closure >= 0.8].max() < 0.3 * ear[closure == 0].min()
    tag = read_tag(tmp_path / "clip.tag")
    assert np.array_equal(tag.left_closed, closure >= 0.8)
    assert len(tag.frames) == side["frames"] == 30


def test_spline_interpolates_its_control_points():
    rng = np.random.default_rng(0)
    pts = rng.uniform(0, 100, (30, 2))
    vals = pts + rng.normal(0, 3, (30, 2))
    vals[:10] = pts[:10]  # fixed points
    tps = ThinPlateSpline(pts, vals)
    assert np.allclose(tps(pts), vals, atol=1e-6)


def test_warp_leaves_fixed_control_points_in_place():
    h, w = 80, 100
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    image = np.stack([xs, ys], axis=-1)  # each pixel holds its own coordinates
    fixed = np.array([[20.0, 20.0], [80.0, 20.0], [20.0, 60.0], [80.0, 60.0], [50.0, 15.0],
                      [50.0, 65.0]])
    src = np.concatenate([fixed, [[50.0, 30.0]]])
    dst = np.concatenate([fixed, [[50.0, 45.0]]])  # one point moved down 15 px
    out = warp_window(image, src, dst, (5, 5, 94, 74), step=1)
    for x, y in fixed.astype(int):
        assert out[y, x] == pytest.approx([x, y], abs=1e-3)
    assert out[45, 50] == pytest.approx([50.0, 30.0], abs=1e-3)  # the moved point's content
    assert np.array_equal(out[:5], image[:5])  # outside the window: untouched


def test_deform_keeps_the_landmarks_that_do_not_move(canvas):
    image, points = deform(canvas.image, canvas.landmarks, FaceState(1.0, 1.0))
    still = np.r_[0:3, 14:36, 36, 39, 42, 45]
    assert np.array_equal(points[still], canvas.landmarks[still])
    assert image.shape == canvas.image.shape
    assert not np.array_equal(image, canvas.image)


def test_blink_process_in_seconds():
    rng = np.random.default_rng(1)
    events = eye_events(600.0, "drowsy", rng)
    assert len(events) > 150
    for a, b in zip(events, events[1:]):
        assert a.end < b.start
    for e in events:
        assert e.end - e.peak_end > e.peak_start - e.start  # closing faster than reopening
    kinds = {e.kind for e in events}
    assert {"blink", "incomplete_blink", "long_closure", "microsleep"} <= kinds
    micro = [e.peak_end - e.peak_start for e in events if e.kind == "microsleep"]
    assert all(1.0 <= d <= 3.0 for d in micro)
    alert = eye_events(600.0, "alert", np.random.default_rng(1))
    assert 10 < len(alert) / 10 < 25  # blinks a minute
    mouth = mouth_events(600.0, np.random.default_rng(2), "alert")
    assert {"yawn", "talking", "smile"} == {m.kind for m in mouth}
    with pytest.raises(ConfigError, match="profile"):
        eye_events(10.0, "sleepy", rng)


def test_synth_cli_errors(tmp_path, capsys):
    assert main(["dsm", "synth", "--out", str(tmp_path), "--duration", "1"]) == 2
    assert "--duration must be at least 2 seconds" in capsys.readouterr().err
    assert main(["dsm", "synth", "--out", str(tmp_path), "--size", "big"]) == 2
    assert "--size must be WIDTHxHEIGHT" in capsys.readouterr().err
    missing = tmp_path / "none.xml"
    assert main(["dsm", "synth", "--out", str(tmp_path), "--faces", str(missing)]) == 2
    assert "faces XML not found" in capsys.readouterr().err


def test_base_faces_from_video_frames(shared_data):
    from hwcodesign.dsm.synth.faces import video_faces

    faces = video_faces(shared_data / "videos" / "single_face.mp4", count=1)
    assert len(faces) == 1 and faces[0].split == "video" and faces[0].image is not None
    canvas = make_canvas(faces[0], 40.0)
    assert canvas.landmarks.shape == (68, 2)
    with pytest.raises(DatasetError, match="no frame with a face"):
        video_faces(shared_data / "videos" / "no_face.mp4", count=1)
