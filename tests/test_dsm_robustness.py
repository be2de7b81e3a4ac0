"""Bad and awkward inputs of ``hwcodesign dsm``: corrupt, truncated, empty and zero-frame videos,
a face that leaves, no face, no camera, bad options -- clear one-line messages or NO_FACE
events, never a traceback -- and nothing half-written when a session fails."""

from __future__ import annotations

import numpy as np
import pytest

from hwcodesign.cli import main
from hwcodesign.dsm.jsonl import read_jsonl


@pytest.fixture(scope="module")
def bad_videos(videos, tmp_path_factory):
    import cv2

    folder = tmp_path_factory.mktemp("bad_videos")
    data = (videos / "WolfgangLanger_Pexels.mp4").read_bytes()
    (folder / "truncated.mp4").write_bytes(data[:len(data) // 5])
    (folder / "corrupt.mp4").write_bytes(np.random.default_rng(0).integers(
        0, 256, 30000, dtype=np.uint8).tobytes())
    (folder / "header_only.mp4").write_bytes(data[:2000])
    (folder / "empty.mp4").write_bytes(b"")
    writer = cv2.VideoWriter(str(folder / "zero_frames.mp4"), cv2.VideoWriter_fourcc(*"mp4v"),
                             30, (64, 48))
    writer.release()
    return folder


def dsm(*args, capsys=None):
    code = main(["dsm", *map(str, args)])
    out = capsys.readouterr() if capsys is not None else None
    return code, out


@pytest.mark.parametrize("name,words", [
    ("corrupt.mp4", "cannot open video"),
    ("header_only.mp4", "video"),
    ("empty.mp4", "video file is empty"),
    ("zero_frames.mp4", "video"),
    ("missing.mp4", "video file not found"),
])
def test_unreadable_videos_are_one_line_errors(bad_videos, tmp_path, capsys, name, words):
    code, out = dsm("run", bad_videos / name, "--jsonl", tmp_path / "x.jsonl", capsys=capsys)
    assert code == 2
    err = out.err.strip().splitlines()[-1]
    assert err.startswith("hwcodesign: error: ") and words in err
    assert "Traceback" not in out.err
    assert not (tmp_path / "x.jsonl").exists() and list(tmp_path.iterdir()) == []


def test_a_truncated_video_runs_to_where_it_breaks(bad_videos, tmp_path, capsys):
    code, out = dsm("run", bad_videos / "truncated.mp4", "--jsonl", tmp_path / "t.jsonl",
                    "--quiet", "--detector", "haar", capsys=capsys)
    assert code == 0 and "Traceback" not in out.err
    summary = read_jsonl(tmp_path / "t.jsonl")[-1]
    assert 0 < summary["frames"] < 472
    assert "decoding stopped" in summary["warnings"][0] and "warning: " in out.out


def test_a_face_that_leaves_gives_no_face_events(videos, tmp_path, capsys):
    # the face leaves at about 2.5 s (frame 66 of 169): 120 frames show it gone for 2 s
    code, _ = dsm("run", videos / "face_noface.mov", "--jsonl", tmp_path / "f.jsonl", "--quiet",
                  "--max-frames", 120, capsys=capsys)
    assert code == 0
    records = read_jsonl(tmp_path / "f.jsonl")
    frames, summary = records[1:-1], records[-1]
    faces = [f["faces"] for f in frames]
    assert faces[0] == 1 and faces[-1] == 0
    left = next(i for i, f in enumerate(faces) if f == 0)
    assert all(f == 0 for f in faces[left + 5:])  # gone for good once lost
    events = [e for f in frames for e in f["events"] if e.get("alarm") == "NO_FACE"]
    assert events and events[0]["state"] == "on"
    assert events[0]["t"] == pytest.approx(frames[left]["t"] + 1.0, abs=0.1)  # no_face_s
    assert summary["alarms"] == {"NO_FACE": 1}
    assert all(f["eye_state"] == "none" and f["ear"] is None for f in frames[left:])


def test_no_face_at_all(videos, tmp_path, capsys):
    code, out = dsm("run", videos / "no_face.mp4", "--jsonl", tmp_path / "n.jsonl",
                    "--max-frames", 40, "--quiet", capsys=capsys)
    assert code == 0 and "0 with a face" in out.out
    frames = read_jsonl(tmp_path / "n.jsonl")[1:-1]
    assert all(f["faces"] == 0 and f["box"] is None and not f["eyes_closed"] for f in frames)
    assert all(f["detected"] for f in frames)  # no track: the detector runs every frame
    assert [f["alarms"] for f in frames if f["t"] >= 1.0][0] == ["NO_FACE"]


def test_no_camera_is_exit_2(capsys):
    code, out = dsm("run", "--camera", 57, "--max-frames", 1, capsys=capsys)
    assert code == 2 and "camera 57 cannot be opened" in out.err


@pytest.mark.parametrize("args,words", [
    ([], "give a video file, a folder of frames or --camera N"),
    (["--set", "ear_closed"], "--set needs KEY=VALUE"),
    (["--set", "ear_closed=-1"], "ear_closed must be a number > 0"),
    (["--set", "nonsense=1"], "unknown field 'nonsense'"),
    (["--model", "dlib-5"], "needs a 68-point model"),
    (["--backend", "float", "--quant", "q.yaml"], "q.yaml"),
    (["--detector", "haar", "--mtcnn-compressed", "onet=x"], "--detector mtcnn"),
])
def test_bad_arguments_are_one_line_errors(videos, tmp_path, capsys, args, words):
    video = [] if not args else [videos / "single_face.mp4"]
    code, out = dsm("run", *video, "--jsonl", tmp_path / "o.jsonl", *args, capsys=capsys)
    assert code == 2 and words in out.err and "Traceback" not in out.err
    assert not (tmp_path / "o.jsonl").exists()


def test_a_failing_session_leaves_no_file_and_keeps_the_old_one(videos, tmp_path):
    from hwcodesign.dsm.events import Observation  # noqa: F401  (the package imports)
    from hwcodesign.dsm.jsonl import JsonlSink
    from hwcodesign.dsm.options import DSMOptions
    from hwcodesign.dsm.runner import run_session
    from hwcodesign.dsm.sources import open_source
    from hwcodesign.errors import VerifyError

    class Failing:
        detector = type("D", (), {"describe": lambda self: {"name": "none"}})()
        backend = type("B", (), {"describe": lambda self: {"backend": "none"}})()
        detections = redetections = 0

        def __init__(self):
            self.calls = 0

        def step(self, gray, bgr):
            self.calls += 1
            if self.calls == 4:
                raise VerifyError("kernel failed")
            from hwcodesign.dsm.tracking import TrackResult

            return TrackResult(None, None, 0, True)

    target = tmp_path / "s.jsonl"
    target.write_text("old\n")
    with pytest.raises(VerifyError):
        run_session(open_source(videos / "single_face.mp4"), Failing(), DSMOptions(),
                    sinks=[JsonlSink(target)])
    assert target.read_text() == "old\n" and sorted(p.name for p in tmp_path.iterdir()) \
        == ["s.jsonl"]


def test_a_folder_of_frames_with_fps(videos, tmp_path, capsys):
    import cv2

    folder = tmp_path / "frames"
    folder.mkdir()
    cap = cv2.VideoCapture(str(videos / "single_face.mp4"))
    for k in range(8):
        ok, image = cap.read()
        cv2.imwrite(str(folder / f"f{k:03d}.png"), image)
    (folder / "notes.txt").write_text("not a frame")
    code, _ = dsm("run", folder, "--fps", 10, "--jsonl", tmp_path / "d.jsonl", "--quiet",
                  "--backend", "fixed", capsys=capsys)
    assert code == 0
    frames = read_jsonl(tmp_path / "d.jsonl")[1:-1]
    assert [f["t"] for f in frames] == pytest.approx([k / 10 for k in range(8)])
    assert all(f["faces"] == 1 for f in frames)
    empty = tmp_path / "empty"
    empty.mkdir()
    code, out = dsm("run", empty, capsys=capsys)
    assert code == 2 and "holds no images" in out.err


def test_ctrl_c_ends_the_session_with_complete_outputs(videos, tmp_path, monkeypatch, capsys):
    """How a camera session stops: KeyboardInterrupt ends it as the end of the input would."""
    from hwcodesign.dsm import sources

    real_iter = sources.VideoSource.__iter__

    def interrupted(self):
        for frame in real_iter(self):
            if frame.index == 5:
                raise KeyboardInterrupt
            yield frame

    monkeypatch.setattr(sources.VideoSource, "__iter__", interrupted)
    code, out = dsm("run", videos / "single_face.mp4", "--jsonl", tmp_path / "c.jsonl",
                    "--quiet", capsys=capsys)
    assert code == 130 and "stopped by the user" in out.out
    records = read_jsonl(tmp_path / "c.jsonl")
    assert len(records) == 7 and records[-1]["interrupted"] is True
