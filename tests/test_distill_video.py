"""Distillation from video: frames, detection and tracking, teacher labels on the crops,
near-duplicates, augmentation (blur, noise, night), all-or-nothing writes, the command line.

A short stretch of one shared video (the first 24 frames of WolfgangLanger_Pexels.mp4, one face
throughout) keeps it fast."""

from __future__ import annotations

import numpy as np
import pytest

from hwcodesign.cli import main
from hwcodesign.data import load_imglab, to_gray
from hwcodesign.data.video import list_videos, read_frames, video_info
from hwcodesign.errors import ConfigError, DatasetError, NoFaceError
from hwcodesign.ert import ShapePredictor, load_dat
from hwcodesign.ert.augment import Augmentation, augment, photometric
from hwcodesign.ert.distill import MARKER
from hwcodesign.ert.distill_video import VideoOptions, distill_video
from hwcodesign.ert.metrics import round_like_dlib

cv2 = pytest.importorskip("cv2")
pytest.importorskip("dlib")

FRAMES = 24


@pytest.fixture(scope="module")
def clip(videos):
    return videos / "WolfgangLanger_Pexels.mp4"


@pytest.fixture(scope="module")
def teacher(dlib_model_path):
    return load_dat(dlib_model_path("shape_predictor_68_face_landmarks.dat"))


@pytest.fixture(scope="module")
def tracked(teacher, clip, tmp_path_factory):
    out = tmp_path_factory.mktemp("tracked") / "clip.xml"
    report = distill_video(teacher, clip, out, detector="hog", progress=False,
                           options=VideoOptions(track=True, max_frames=FRAMES))
    return report, out


# ------------------------------------------------------------------------------ frames
def test_frames_are_the_decoders_in_dlibs_grey(clip):
    cap = cv2.VideoCapture(str(clip))
    first = [cap.read()[1] for _ in range(7)]
    cap.release()
    frames = list(read_frames(clip, every=3, stop=7))
    assert [f.index for f in frames] == [0, 3, 6]
    for f in frames:
        assert np.array_equal(f.gray, to_gray(first[f.index]))
    assert frames[1].time_s == pytest.approx(3 / video_info(clip)["fps"], abs=2e-3)
    assert [f.index for f in read_frames(clip, start=5, stop=8)] == [5, 6, 7]


def test_video_paths_and_errors(videos, tmp_path):
    assert [p.name for p in list_videos(videos)] == sorted(
        p.name for p in videos.iterdir() if p.suffix.lower() in (".mp4", ".mov"))
    with pytest.raises(DatasetError, match="video not found"):
        list_videos(tmp_path / "none.mp4")
    with pytest.raises(DatasetError, match="no video files"):
        list_videos(tmp_path)
    (tmp_path / "bad.mp4").write_bytes(b"not a video")
    with pytest.raises(DatasetError, match="cannot open"):
        list(read_frames(tmp_path / "bad.mp4"))
    with pytest.raises(ConfigError, match="every must be an integer >= 1"):
        list(read_frames(videos / "single_face.mp4", every=0))


# ------------------------------------------------------------------------- distillation
def test_report_counts_add_up(tracked):
    report, out = tracked
    c = report.per_video["WolfgangLanger_Pexels.mp4"]
    assert c["frames"] == FRAMES and c["frames_with_faces"] >= FRAMES - 5
    assert c["faces"] + c["near_duplicates"] == c["detections"] + c["tracked"]
    assert c["tracked"] > c["detections"] >= FRAMES // 5
    assert c["lost"] <= 4  # the frames after the last detection are never confirmed
    assert len(load_imglab(out)) == report.faces == c["faces"] > 3
    assert "near-duplicate" in str(report) and str(out) in str(report)


def test_labels_are_the_teachers_on_the_crop(tracked, teacher):
    report, out = tracked
    predictor = ShapePredictor(teacher)
    samples = load_imglab(out)
    assert {s.image_path.parent for s in samples} == {report.images_dir}
    assert (report.images_dir / MARKER).is_file()
    for s in samples[:4]:
        gray = cv2.imread(str(s.image_path), cv2.IMREAD_GRAYSCALE)
        assert gray.shape[1] <= 2.1 * VideoOptions().face_size
        expected = round_like_dlib(predictor.predict(gray, [s.box]))[0]
        assert np.array_equal(s.landmarks, expected)
        assert s.box[2] - s.box[0] + 1 <= VideoOptions().face_size + 1


def test_tracking_agrees_with_detecting_every_frame(tracked, teacher, clip, tmp_path):
    """Tracked boxes give labels within a few percent of the box of detected ones."""
    out = tmp_path / "detected.xml"
    report = distill_video(teacher, clip, out, detector="hog", progress=False,
                           options=VideoOptions(max_frames=FRAMES, dedupe_pixels=0,
                                                dedupe_shape=0))
    assert report.faces == report.detections == FRAMES and report.tracked == 0
    detected = {s.image_path.name: s for s in load_imglab(out)}
    for s in load_imglab(tracked[1]):
        d = detected[s.image_path.name]
        width = d.box[2] - d.box[0] + 1
        assert abs(width - (s.box[2] - s.box[0] + 1)) < 0.15 * width


def test_same_inputs_same_bytes_and_near_duplicates_can_be_kept(teacher, clip, tmp_path):
    options = VideoOptions(track=True, max_frames=10)
    aug = Augmentation(seed=3, blur_prob=0.5, noise_prob=0.5, night_prob=0.5)
    a = distill_video(teacher, clip, tmp_path / "a.xml", options=options, augment=2, aug=aug,
                      detector="hog", progress=False)
    b = distill_video(teacher, clip, tmp_path / "b.xml", options=options, augment=2, aug=aug,
                      detector="hog", progress=False)
    files = sorted(p.name for p in a.images_dir.iterdir())
    assert files == sorted(p.name for p in b.images_dir.iterdir())
    assert all((a.images_dir / n).read_bytes() == (b.images_dir / n).read_bytes() for n in files)
    assert a.augmented + a.dropped == 2 * a.faces
    every = distill_video(teacher, clip, tmp_path / "c.xml", detector="hog", progress=False,
                          options=VideoOptions(track=True, max_frames=10, dedupe_pixels=0))
    assert every.near_duplicates == 0 and every.faces >= a.faces


def test_no_face_writes_nothing_and_a_failure_keeps_the_previous_dataset(teacher, videos,
                                                                          clip, tmp_path,
                                                                          monkeypatch):
    out = tmp_path / "d.xml"
    with pytest.raises(NoFaceError, match="no face found"):
        distill_video(teacher, videos / "no_face.mp4", out, detector="hog", progress=False,
                      options=VideoOptions(max_frames=6))
    assert list(tmp_path.iterdir()) == []
    distill_video(teacher, clip, out, detector="hog", progress=False,
                  options=VideoOptions(max_frames=3))
    before = out.read_bytes(), sorted(p.name for p in (tmp_path / "d_images").iterdir())
    from hwcodesign.ert import distill_video as module

    calls = []

    def failing(*args, **kwargs):
        calls.append(1)
        if len(calls) > 4:
            raise DatasetError("disk full")
        return b"png"

    monkeypatch.setattr(module, "_encode_png", failing)
    with pytest.raises(DatasetError, match="disk full"):
        distill_video(teacher, clip, out, detector="hog", progress=False,
                      options=VideoOptions(max_frames=12, dedupe_pixels=0))
    assert (out.read_bytes(), sorted(p.name for p in (tmp_path / "d_images").iterdir())) \
        == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.xml", "d_images"]


def test_a_folder_distill_did_not_write_is_refused(teacher, clip, tmp_path):
    (tmp_path / "e_images").mkdir()
    (tmp_path / "e_images" / "mine.txt").write_text("keep me")
    with pytest.raises(ConfigError, match="was not written by distill"):
        distill_video(teacher, clip, tmp_path / "e.xml", progress=False)
    assert (tmp_path / "e_images" / "mine.txt").read_text() == "keep me"


# ------------------------------------------------------------------------- augmentation
def test_photometric_variants_keep_the_labels_and_change_the_pixels():
    rng = np.random.default_rng(0)
    gray = rng.integers(40, 220, (60, 80), dtype=np.uint8)
    boxes = np.array([[10, 10, 50, 50]])
    points = rng.uniform(12, 48, (1, 68, 2))
    plain = Augmentation(flip_prob=0, max_rotation=0, scale_range=(1, 1),
                         brightness_range=(0, 0))
    g, b, p = augment(gray, boxes, points, plain, np.random.default_rng(1))
    assert np.array_equal(g, gray) and np.array_equal(p, points)
    night = Augmentation.from_mapping({**plain.to_dict(), "night_prob": 1.0})
    g, b, p = augment(gray, boxes, points, night, np.random.default_rng(1))
    assert np.array_equal(p, points) and np.array_equal(b, boxes)
    assert g.mean() < gray.mean() - 15 and g.std() < gray.std()
    blur = Augmentation.from_mapping({**plain.to_dict(), "blur_prob": 1.0,
                                      "blur_sigma": (2.0, 2.0)})
    smooth = photometric(gray, blur, np.random.default_rng(2))
    assert np.abs(np.diff(smooth.astype(int), axis=1)).mean() < \
        0.5 * np.abs(np.diff(gray.astype(int), axis=1)).mean()
    noisy = Augmentation.from_mapping({**plain.to_dict(), "noise_prob": 1.0,
                                       "noise_std": (5.0, 5.0)})
    diff = photometric(gray, noisy, np.random.default_rng(3)).astype(int) - gray
    assert 4.0 < diff.std() < 6.0 and abs(diff.mean()) < 0.5


def test_without_photometric_options_the_draws_are_as_before():
    """Blur, noise and night off: augment draws the four values it always drew."""
    rng_a, rng_b = np.random.default_rng(9), np.random.default_rng(9)
    gray = np.full((40, 40), 100, np.uint8)
    augment(gray, np.array([[5, 5, 30, 30]]), np.full((1, 68, 2), 20.0), Augmentation(), rng_a)
    rng_b.random(), rng_b.uniform(-1, 1), rng_b.uniform(0, 1), rng_b.integers(0, 2)
    assert rng_a.random() == rng_b.random()


# ------------------------------------------------------------------------- command line
def test_command_line_video(dlib_model_path, clip, tmp_path, capsys):
    teacher = str(dlib_model_path("shape_predictor_68_face_landmarks.dat"))
    out = tmp_path / "cli.xml"
    aug = tmp_path / "aug.yaml"
    aug.write_text("night_prob: 0.5\nblur_prob: 0.3\n")
    assert main(["data", "distill", "--teacher", teacher, "--video", str(clip), "--every", "4",
                 "--track", "--augment", "1", "--aug-config", str(aug), "--seed", "2",
                 "--detector", "hog", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "WolfgangLanger_Pexels.mp4: frames 118" in text and "augmented" in text
    assert "night 0.5" in out.read_text()
    with pytest.raises(SystemExit) as info:  # --images and --video exclude each other
        main(["data", "distill", "--teacher", teacher, "--video", str(clip), "--images",
              str(tmp_path), "--out", str(out)])
    assert info.value.code == 2 and "not allowed with" in capsys.readouterr().err
