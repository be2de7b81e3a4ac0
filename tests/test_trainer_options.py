"""Trainer parity with dlib per training option, and determinism at 1 and 4 threads.

For every field of dlib's ``shape_predictor_training_options`` a value off the small base
configuration: the option must change our model; our mean test error
(``dlib.test_shape_predictor`` on our .dat) must be within :data:`MARGIN` of dlib's trained
with the same options and seeds in the same run; and the first cascade of both models must
agree on what the options shape directly (:func:`pool_stats`): the feature pool's extent
(padding and its mode), the mean distance between a split's two pixels (lambda) and the mean
leaf magnitude (nu).  Test error alone is too blunt on 18 training faces: lambda inverted,
the padding's sign flipped or nu 1.5 times too large all stay within its margin.  The base is
small (2 cascades of 20 depth-3 trees, 5 samples per face, 10 test splits): the whole file
(45 trainings of ours, 44 of dlib's) takes about 26 s on 2 cores.
"""

import numpy as np
import pytest

from hwcodesign.ert import encode_dat, load_dat, save_dat
from hwcodesign.ert.trainer import ERTTrainer

BASE = dict(cascade_depth=2, tree_depth=3, num_trees_per_cascade_level=20,
            oversampling_amount=5, num_test_splits=10, num_threads=2)
SEEDS = range(4)
#: |mean ours / mean dlib - 1| over SEEDS.  Measured over 6 seeds (ratio of the means): 0.94
#: to 1.01 across the options below; one seed alone moves the ratio by about +-0.07, so over 4
#: seeds 0.10 is about three standard deviations.
MARGIN = 0.10
#: our first cascade against dlib's, means over SEEDS (measured across OPTIONS): the pool's
#: bounding box within 0.01 unit-box sides (measured up to 0.0051); the split pixels' mean
#: distance within 15 % (0.928 to 1.083); the mean leaf magnitude within 10 % (0.962 to 1.035)
EXTENT_TOL, DISTANCE_TOL, LEAF_TOL = 0.01, 0.15, 0.10

#: (option, value off BASE); dlib spells lambda_ as lambda_param
OPTIONS = [
    ("cascade_depth", 3),
    ("tree_depth", 2),
    ("num_trees_per_cascade_level", 40),
    ("nu", 0.3),
    ("oversampling_amount", 10),
    ("oversampling_translation_jitter", 0.1),
    ("feature_pool_size", 50),
    ("lambda_", 0.5),
    ("num_test_splits", 20),
    ("feature_pool_region_padding", 0.2),
    ("landmark_relative_padding_mode", False),
]


@pytest.fixture(scope="module")
def xmls(dlib_faces):
    return (dlib_faces / "training_with_face_landmarks.xml",
            dlib_faces / "testing_with_face_landmarks.xml")


@pytest.fixture(scope="module")
def base_model_bytes(xmls):
    return encode_dat(ERTTrainer(**BASE, random_seed=0).fit(xmls[0]))


def pool_stats(model) -> np.ndarray:
    """Of the first cascade: the feature pool's bounding box in the mean shape (x0, y0, x1, y1),
    the mean distance between the two pixels of a split, and the mean leaf magnitude."""
    cas = model.cascades[0]
    pixel = model.mean_shape[cas.anchor_idx].astype(np.float64) + cas.deltas
    pairs = np.linalg.norm(pixel[cas.split_idx[..., 0]] - pixel[cas.split_idx[..., 1]], axis=-1)
    return np.r_[pixel.min(axis=0), pixel.max(axis=0), pairs.mean(), np.abs(cas.leaves).mean()]


def _dlib_error(dlib, options, seed, train_xml, test_xml, path) -> float:
    o = dlib.shape_predictor_training_options()
    for name, value in options.items():
        setattr(o, "lambda_param" if name == "lambda_" else name, value)
    o.random_seed = str(seed)
    dlib.train_shape_predictor(str(train_xml), str(path), o)
    return dlib.test_shape_predictor(str(test_xml), str(path))


def test_every_dlib_option_is_covered():
    dlib = pytest.importorskip("dlib")
    theirs = {n for n in dir(dlib.shape_predictor_training_options()) if not n.startswith("_")}
    theirs -= {"be_verbose", "random_seed", "num_threads"}      # not training choices
    ours = {"lambda_param" if n == "lambda_" else n for n, _ in OPTIONS}
    assert ours == theirs


@pytest.mark.parametrize("name,value", OPTIONS, ids=[n for n, _ in OPTIONS])
def test_option_changes_our_model_and_keeps_parity_with_dlib(xmls, base_model_bytes, tmp_path,
                                                             name, value):
    dlib = pytest.importorskip("dlib")
    train_xml, test_xml = xmls
    options = dict(BASE, **{name: value})
    ours, theirs, our_stats, their_stats = [], [], [], []
    for seed in SEEDS:
        model = ERTTrainer(**options, random_seed=seed).fit(train_xml)
        if seed == 0:
            assert encode_dat(model) != base_model_bytes, f"{name} = {value} changed nothing"
        save_dat(model, tmp_path / "ours.dat")
        ours.append(dlib.test_shape_predictor(str(test_xml), str(tmp_path / "ours.dat")))
        theirs.append(_dlib_error(dlib, options, seed, train_xml, test_xml,
                                  tmp_path / "dlib.dat"))
        our_stats.append(pool_stats(model))
        their_stats.append(pool_stats(load_dat(tmp_path / "dlib.dat")))
    ratio = np.mean(ours) / np.mean(theirs)
    assert abs(ratio - 1) <= MARGIN, (name, value, ours, theirs)
    mine, dlibs = np.mean(our_stats, axis=0), np.mean(their_stats, axis=0)
    assert np.abs(mine[:4] - dlibs[:4]).max() <= EXTENT_TOL, ("pool extent", mine, dlibs)
    assert abs(mine[4] / dlibs[4] - 1) <= DISTANCE_TOL, ("split distance", mine, dlibs)
    assert abs(mine[5] / dlibs[5] - 1) <= LEAF_TOL, ("leaf magnitude", mine, dlibs)


@pytest.mark.parametrize("threads", [1, 4])
def test_same_seed_and_thread_count_give_the_same_bytes(xmls, threads):
    options = dict(BASE, num_threads=threads, num_trees_per_cascade_level=10)
    first = encode_dat(ERTTrainer(**options, random_seed=5).fit(xmls[0]))
    again = encode_dat(ERTTrainer(**options, random_seed=5).fit(xmls[0]))
    assert first == again
    assert first != encode_dat(ERTTrainer(**options, random_seed=6).fit(xmls[0]))
