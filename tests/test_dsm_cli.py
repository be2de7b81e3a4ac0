"""``hwcodesign dsm run`` with each detector (Haar, HOG, MTCNN dense and codebook-compressed), the
tracker's box convention and sanity checks, a study's trial as the model, and ``dsm bench``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hwcodesign.cli import main
from hwcodesign.dsm.jsonl import read_jsonl
from hwcodesign.dsm.options import DSMOptions
from hwcodesign.dsm.tracking import FaceTracker, ShapeBox


@pytest.fixture(scope="module")
def first_frame(videos):
    from hwcodesign.dsm.sources import open_source

    return next(iter(open_source(videos / "single_face.mp4")))


@pytest.fixture(scope="module")
def onet_checkpoint(shared_data, tmp_path_factory):
    """A stage-wise checkpoint of the MTCNN O-Net with conv3 shared through a VQ codebook."""
    import torch

    from hwcodesign.cnn.stagewise import StagewiseCompressor
    from hwcodesign.cnn.zoo import load_mtcnn

    folder = tmp_path_factory.mktemp("onet_vq")
    x, y = torch.zeros(2, 3, 48, 48), torch.zeros(2, dtype=torch.long)
    StagewiseCompressor("vq", 4.0, finetune_epochs=0, checkpoint_dir=folder, progress=False,
                        n_init=1).run(load_mtcnn("onet"), [["conv3"]], train_loader=[(x, y)],
                                      eval_fn=lambda m: 0.0, input_shape=(3, 48, 48))
    return folder


def _iou(a, b) -> float:
    w = max(0, min(a[2], b[2]) - max(a[0], b[0]) + 1)
    h = max(0, min(a[3], b[3]) - max(a[1], b[1]) + 1)
    area = lambda r: (r[2] - r[0] + 1) * (r[3] - r[1] + 1)  # noqa: E731
    return w * h / (area(a) + area(b) - w * h)


def test_every_detector_finds_the_face_and_none_in_an_empty_frame(first_frame, videos,
                                                                  onet_checkpoint):
    from hwcodesign.dsm.detectors import make_detector
    from hwcodesign.dsm.sources import open_source

    empty = next(iter(open_source(videos / "no_face.mp4")))
    hog = make_detector("hog").detect(first_frame.gray)
    assert len(hog) == 1
    for name, kwargs in (("haar", {}), ("mtcnn", {}),
                         ("mtcnn", {"mtcnn_checkpoints": {"onet": onet_checkpoint}})):
        detector = make_detector(name, **kwargs)
        boxes = detector.detect(first_frame.gray, first_frame.bgr)
        assert len(boxes) == 1 and _iou(boxes[0], hog[0]) > 0.4, (name, kwargs)
        small = empty.gray[::2, ::2].copy()
        assert len(detector.detect(small, empty.bgr[::2, ::2].copy())) == 0
    assert make_detector("mtcnn", mtcnn_checkpoints={"onet": onet_checkpoint}) \
        .describe()["compressed_stages"] == ["onet"]


def test_mtcnn_refuses_unknown_stages_and_bad_checkpoints(tmp_path):
    from hwcodesign.dsm.detectors import make_detector
    from hwcodesign.errors import HwcodesignError

    with pytest.raises(HwcodesignError, match="unknown stage 'xnet'"):
        make_detector("mtcnn", mtcnn_checkpoints={"xnet": tmp_path})
    (tmp_path / "checkpoint.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(HwcodesignError, match="not a readable stage-wise checkpoint"):
        make_detector("mtcnn", mtcnn_checkpoints={"rnet": tmp_path})


@pytest.mark.parametrize("detector", ["haar", "mtcnn-vq"])
def test_run_with_other_detectors(videos, tmp_path, capsys, onet_checkpoint, detector):
    extra = (["--detector", "haar"] if detector == "haar" else
             ["--detector", "mtcnn", "--mtcnn-compressed", f"onet={onet_checkpoint}"])
    code = main(["dsm", "run", str(videos / "single_face.mp4"), "--max-frames", "10",
                 "--jsonl", str(tmp_path / "h.jsonl"), "--quiet", *extra])
    assert code == 0, capsys.readouterr().err
    records = read_jsonl(tmp_path / "h.jsonl")
    assert records[0]["detector"]["name"] == detector.split("-")[0]
    assert all(f["faces"] == 1 and 0.2 < f["ear"] < 0.45 for f in records[1:-1])


def test_the_tracked_box_is_the_models_convention():
    """The mean shape placed in a box gives that box back (the model's own convention); a
    rotated shape gives a box of the same size."""
    from hwcodesign.ert import load_dat
    from hwcodesign.resources import resolve_model

    mean = load_dat(resolve_model("dlib-68")).mean_shape.astype(np.float64)
    convention = ShapeBox(mean)
    box = np.array([100, 50, 300, 250])
    placed = mean * 200 + (100, 50)
    assert np.array_equal(convention(placed), box)
    a = np.radians(20)
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    centre = placed.mean(axis=0)
    turned = convention((placed - centre) @ rot.T + centre)
    assert turned[2] - turned[0] == 200


def test_sanity_checks_ask_for_a_new_detection():
    tracker = FaceTracker(None, None, np.random.default_rng(0).uniform(0, 1, (68, 2)),
                          DSMOptions())
    prev = np.array([100, 100, 299, 299])
    assert tracker.plausible(prev, prev, 640, 480) is None
    assert tracker.plausible(np.array([100, 100, 120, 120]), prev, 640, 480) == \
        "shape collapsed"
    assert tracker.plausible(np.array([560, 100, 759, 299]), None, 640, 480) == \
        "face left the frame"
    assert tracker.plausible(np.array([180, 100, 379, 299]), prev, 640, 480) == \
        "jump too large"
    assert tracker.plausible(np.array([100, 100, 369, 369]), prev, 640, 480) == \
        "size changed too fast"


def test_a_study_trial_as_the_model(dlib_faces, videos, tmp_path, capsys):
    """--model STUDY_DIR --trial best: the trial's model (trained again, as export does) runs
    through the monitor."""
    import optuna

    from hwcodesign.explore.report import write_results
    from hwcodesign.explore.space import space_from_mapping

    space = space_from_mapping({
        "name": "t", "kind": "ert", "trials": 1, "sampler": "random",
        "data": {"train": str(dlib_faces / "training_with_face_landmarks.xml"),
                 "validation": str(dlib_faces / "testing_with_face_landmarks.xml")},
        "train": {"cascade_depth": 2, "tree_depth": 2, "num_trees_per_cascade_level": 4,
                  "feature_pool_size": 40, "oversampling_amount": 2, "num_test_splits": 4},
        "quant": {"leaf_bits": 16}, "hls": {"trees_in_parallel": 1, "leaf_storage": "bram"}})
    study = optuna.create_study(directions=space.directions())
    metrics = {"nme_fixed": 0.2, "nme_float": 0.2, "latency_ms": 1.0, "bram18": 10, "uram": 0,
               "dsps": 1, "luts": 1, "model_bytes": 1, "macs": 1, "train_threads": 1}
    config = space.complete({})
    study.add_trial(optuna.create_trial(
        values=[0.2, 1.0, 10], user_attrs={"config": config, "result": {
            "metrics": metrics, "timings": {}, "feasible": True, "violations": []}}))
    write_results(study, space, tmp_path / "study")
    code = main(["dsm", "run", str(videos / "single_face.mp4"), "--model",
                 str(tmp_path / "study"), "--trial", "best", "--backend", "fixed",
                 "--max-frames", "6", "--jsonl", str(tmp_path / "s.jsonl"), "--quiet"])
    assert code == 0, capsys.readouterr().err
    header = read_jsonl(tmp_path / "s.jsonl")[0]
    assert header["model"]["kind"] == "memory" and "trial 0" in header["model"]["name"]
    assert header["quant_spec"]["leaf_bits"] == 16
    code = main(["dsm", "run", str(videos / "single_face.mp4"), "--model",
                 str(tmp_path / "study")])
    assert code == 2 and "--trial" in capsys.readouterr().err


def test_bench_reports_every_stage_against_upat(videos, tmp_path, capsys):
    code = main(["dsm", "bench", str(videos / "single_face.mp4"), "--backends", "float",
                 "--ks", "1", "5", "--max-frames", "8", "--with-video", "--json",
                 str(tmp_path / "b.json")])
    out = capsys.readouterr().out
    assert code == 0
    assert "UPAT (dlib HOG every frame + dlib 68)" in out and "monitor float K=5" in out
    rows = json.loads((tmp_path / "b.json").read_text())
    assert [(r["backend"], r["detect_every"], r["video"]) for r in rows] == [
        ("dlib", 1, False), ("float", 1, False), ("float", 5, False), ("float", 5, True)]
    for r in rows:
        assert r["frames"] == 8 and r["fps"] > 0
        assert set(r["stages_ms"]) == {"decode", "detect", "track", "landmarks", "metrics",
                                       "write"}
    assert rows[2]["stages_ms"]["detect"] < rows[1]["stages_ms"]["detect"]  # K = 5 vs 1
    assert rows[3]["stages_ms"]["write"] > 10 * rows[2]["stages_ms"]["write"]  # the video
