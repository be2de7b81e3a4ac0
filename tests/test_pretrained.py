"""Variants of a pretrained model: cuts of dlib's 68-point model (its first cascades and trees)
that dlib itself loads and predicts with as we do, leaves re-fitted on new faces, and the
``pretrained`` section of a search space."""

from __future__ import annotations

import numpy as np
import pytest

from hwcodesign.data import group_by_image, load_gray, load_imglab
from hwcodesign.errors import ConfigError, DatasetError
from hwcodesign.ert import ShapePredictor, encode_dat, load_dat, save_dat
from hwcodesign.ert.metrics import nme, round_like_dlib
from hwcodesign.ert.model import random_model
from hwcodesign.ert.refit import refit_leaves
from hwcodesign.explore.space import space_from_mapping


@pytest.fixture(scope="module")
def dlib68(dlib_model_path):
    return load_dat(dlib_model_path("shape_predictor_68_face_landmarks.dat"))


@pytest.fixture(scope="module")
def faces(dlib_faces):
    return (load_imglab(dlib_faces / "training_with_face_landmarks.xml"),
            load_imglab(dlib_faces / "testing_with_face_landmarks.xml"))


def _predict_dlib_and_ours(model, samples, tmp_path):
    dlib = pytest.importorskip("dlib")
    path = tmp_path / "cut.dat"
    save_dat(model, path)
    sp, ours = dlib.shape_predictor(str(path)), ShapePredictor(load_dat(path))
    for image, group in group_by_image(samples):
        gray = load_gray(image, decoder="dlib")
        pts = round_like_dlib(ours.predict(gray, [s.box for s in group]))
        for s, p in zip(group, pts):
            det = sp(gray, dlib.rectangle(*s.box))
            assert p.astype(int).tolist() == [[q.x, q.y] for q in det.parts()]


def _mean_nme(model, samples) -> float:
    pred, truth = [], []
    for image, group in group_by_image(samples):
        pred.append(ShapePredictor(model).predict(load_gray(image), [s.box for s in group]))
        truth += [s.landmarks for s in group]
    return float(np.nanmean(nme(np.concatenate(pred), np.stack(truth))))


def test_a_cut_keeps_the_first_cascades_and_trees(dlib68):
    cut = dlib68.cut(4, 25)
    assert (cut.n_cascades, cut.cascades[0].n_trees, cut.cascades[0].depth) == (4, 25, 4)
    for a, b in zip(cut.cascades, dlib68.cascades):
        assert np.array_equal(a.leaves, b.leaves[:25]) and np.array_equal(a.deltas, b.deltas)
    assert encode_dat(dlib68.cut()) == encode_dat(dlib68)
    with pytest.raises(ConfigError, match=r"model cut: cascades must be an integer in \[1, 15\]"):
        dlib68.cut(16)
    with pytest.raises(ConfigError, match=r"trees must be an integer in \[1, 500\]"):
        dlib68.cut(2, 501)


def test_cuts_and_refits_load_in_dlib_and_predict_as_ours(dlib68, faces, tmp_path):
    cut = dlib68.cut(3, 20)
    _predict_dlib_and_ours(cut, faces[1], tmp_path)
    _predict_dlib_and_ours(refit_leaves(cut, faces[0]), faces[1], tmp_path)


def test_refit_is_deterministic_and_fits_the_new_faces(dlib68, faces):
    """Re-fitted on the training faces a short cut fits them far better (its leaves were
    fitted for the trees after it) and does not get worse on the held-out ones."""
    train, test = faces
    cut = dlib68.cut(6, 10)
    a = refit_leaves(cut, train, nu=0.2, oversampling_amount=3, random_seed=1)
    b = refit_leaves(cut, train, nu=0.2, oversampling_amount=3, random_seed=1)
    assert encode_dat(a) == encode_dat(b)
    assert encode_dat(refit_leaves(cut, train, nu=0.2, oversampling_amount=3,
                                   random_seed=2)) != encode_dat(a)
    assert all(np.array_equal(x.split_idx, y.split_idx) for x, y in zip(a.cascades,
                                                                         cut.cascades))
    assert _mean_nme(a, train) < 0.8 * _mean_nme(cut, train)
    assert _mean_nme(a, test) < _mean_nme(cut, test)


def test_refit_refuses_other_landmark_counts(faces):
    with pytest.raises(DatasetError, match="68 landmarks per face, the model 5"):
        refit_leaves(random_model(0, n_landmarks=5), faces[0])


def test_pretrained_section_switches_the_train_parameters_off():
    space = space_from_mapping({
        "name": "p", "trials": 3, "sampler": "random",
        "pretrained": {"model": ["none", "dlib-68"], "cascades": [2, 3],
                       "trees_per_cascade": 5, "refit_leaves": [False, True], "refit_nu": 0.3},
        "train": {"cascade_depth": [2, 3], "tree_depth": 2}})
    cut = space.complete({"pretrained.model": "dlib-68", "pretrained.cascades": 2,
                          "pretrained.refit_leaves": True})
    assert not any(k.startswith("train.") for k in cut)
    assert cut["pretrained.refit_nu"] == 0.3
    trained = space.complete({"pretrained.model": "none", "train.cascade_depth": 3})
    assert not any(k.startswith("pretrained.") and k != "pretrained.model" for k in trained)
    assert trained["train.tree_depth"] == 2
    no_refit = space.complete({"pretrained.model": "dlib-68", "pretrained.cascades": 3,
                               "pretrained.refit_leaves": False})
    assert "pretrained.refit_nu" not in no_refit
    with pytest.raises(ConfigError, match="pretrained.cascades must be an integer"):
        space_from_mapping({"pretrained": {"model": "dlib-68", "cascades": 0}})


def test_a_cut_is_a_design_point(dlib_faces):
    from hwcodesign.explore.objectives import ERTEvaluator

    space = space_from_mapping({
        "name": "c", "trials": 2, "sampler": "random",
        "data": {"train": str(dlib_faces / "training_with_face_landmarks.xml"),
                 "validation": str(dlib_faces / "testing_with_face_landmarks.xml")},
        "pretrained": {"model": "dlib-68", "cascades": 3, "trees_per_cascade": [10, 20],
                       "refit_leaves": True},
        "quant": {"leaf_bits": 12}, "hls": {"trees_in_parallel": [1, 4]}})
    ev = ERTEvaluator(space)
    small = ev.evaluate(space.complete({"pretrained.trees_per_cascade": 10,
                                        "hls.trees_in_parallel": 4}))
    big = ev.evaluate(space.complete({"pretrained.trees_per_cascade": 20,
                                      "hls.trees_in_parallel": 4}))
    assert small.metrics["counts_match"] and big.metrics["counts_match"]
    assert big.metrics["model_bytes"] > 1.5 * small.metrics["model_bytes"]
    model = small.artifacts["model"]
    assert (model.n_cascades, model.cascades[0].n_trees, model.cascades[0].depth) == (3, 10, 4)
    again = ev.evaluate(space.complete({"pretrained.trees_per_cascade": 10,
                                        "hls.trees_in_parallel": 1}))
    assert again.artifacts["model"] is model and "train" not in again.timings
    with pytest.raises(ConfigError, match="trees_in_parallel = 40 is outside its allowed "
                                          r"range \[1, 10\] \(pretrained.trees_per_cascade\)"):
        ev.evaluate(space.complete({"pretrained.trees_per_cascade": 10,
                                    "hls.trees_in_parallel": 40}))
