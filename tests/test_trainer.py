"""The ERT trainer: options, determinism, dlib-loadable output, accuracy parity with dlib."""

import json

import numpy as np
import pytest

from hwcodesign.cli import main
from hwcodesign.data import load_imglab
from hwcodesign.errors import ConfigError, DatasetError
from hwcodesign.ert import ShapePredictor, encode_dat, load_dat, save_dat
from hwcodesign.ert import trainer as trainer_module
from hwcodesign.ert.metrics import round_like_dlib
from hwcodesign.ert.trainer import ERTTrainer, TrainOptions, load_train_config

SMALL = dict(oversampling_amount=20, nu=0.1, tree_depth=3, cascade_depth=2,
             num_trees_per_cascade_level=50, num_threads=2)


@pytest.fixture(scope="module")
def train_xml(dlib_faces):
    return dlib_faces / "training_with_face_landmarks.xml"


@pytest.fixture(scope="module")
def test_xml(dlib_faces):
    return dlib_faces / "testing_with_face_landmarks.xml"


def test_defaults_are_dlibs():
    dlib = pytest.importorskip("dlib")
    ours, theirs = TrainOptions(), dlib.shape_predictor_training_options()
    for name in ("cascade_depth", "tree_depth", "num_trees_per_cascade_level", "nu",
                 "oversampling_amount", "oversampling_translation_jitter", "feature_pool_size",
                 "num_test_splits", "feature_pool_region_padding",
                 "landmark_relative_padding_mode"):
        assert getattr(ours, name) == pytest.approx(getattr(theirs, name)), name
    assert ours.lambda_ == pytest.approx(theirs.lambda_param)


@pytest.mark.parametrize("name,value,expected", [
    ("cascade_depth", 0, "cascade_depth must be an integer in [1, 1000], got 0"),
    ("tree_depth", 17, "tree_depth must be an integer in [1, 16], got 17"),
    ("tree_depth", 4.0, "tree_depth must be an integer in [1, 16], got 4.0"),
    ("num_trees_per_cascade_level", 2.5, "num_trees_per_cascade_level must be an integer"),
    ("nu", 0.0, "nu must be a number in (0.0, 1.0], got 0.0"),
    ("nu", 1.5, "nu must be a number in (0.0, 1.0], got 1.5"),
    ("oversampling_amount", 0, "oversampling_amount must be an integer in [1, 100000], got 0"),
    ("oversampling_translation_jitter", -0.1,
     "oversampling_translation_jitter must be a number in [0.0, 1.0], got -0.1"),
    ("feature_pool_size", 1, "feature_pool_size must be an integer in [2, 65535], got 1"),
    ("lambda_", 0, "lambda must be a number > 0.0, got 0"),
    ("lambda_", float("inf"), "lambda must be a number > 0.0, got inf"),
    ("num_test_splits", 0, "num_test_splits must be an integer in [1, 100000], got 0"),
    ("feature_pool_region_padding", -0.5,
     "feature_pool_region_padding must be a number > -0.5, got -0.5"),
    ("num_threads", -1, "num_threads must be an integer in [0, 1024], got -1"),
    ("landmark_relative_padding_mode", 1, "landmark_relative_padding_mode must be true or false"),
    ("random_seed", 1.5, "random_seed must be an integer >= 0 or a string, got 1.5"),
    ("random_seed", True, "random_seed must be an integer >= 0 or a string, got True"),
    ("nu", "0.1", "nu must be a number in (0.0, 1.0], got '0.1'"),
])
def test_invalid_options_name_the_option_and_range(name, value, expected):
    with pytest.raises(ConfigError) as info:
        ERTTrainer(**{name: value})
    assert expected in str(info.value)


def test_yaml_config_is_validated(tmp_path):
    good = tmp_path / "train.yaml"
    good.write_text("tree_depth: 2\nlambda: 0.2\nrandom_seed: night-shift\n")
    options = TrainOptions.from_mapping(load_train_config(good))
    assert (options.tree_depth, options.lambda_, options.random_seed) == (2, 0.2, "night-shift")
    bad_key = tmp_path / "bad.yaml"
    bad_key.write_text("tree_dept: 2\n")
    with pytest.raises(ConfigError, match="unknown field 'tree_dept'; known fields: "):
        load_train_config(bad_key)
    broken = tmp_path / "broken.yaml"
    broken.write_text("tree_depth: [2\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_train_config(broken)
    not_a_map = tmp_path / "list.yaml"
    not_a_map.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="expected a mapping"):
        load_train_config(not_a_map)


def test_deterministic_for_a_seed_and_thread_count(train_xml):
    options = dict(SMALL, num_trees_per_cascade_level=20)
    a = encode_dat(ERTTrainer(**options, random_seed=7).fit(train_xml))
    b = encode_dat(ERTTrainer(**options, random_seed=7).fit(train_xml))
    c = encode_dat(ERTTrainer(**options, random_seed=8).fit(train_xml))
    assert a == b and a != c


def test_candidate_draws_do_not_depend_on_the_block_size(train_xml, monkeypatch):
    """Trees' split candidates are drawn a block of trees at a time: blocks of one tree, of
    a few and of a whole cascade give the same model (one stream of uniforms)."""
    options = dict(SMALL, num_trees_per_cascade_level=7, random_seed=4)
    whole = encode_dat(ERTTrainer(**options).fit(train_xml))
    nodes = (2 ** ERTTrainer(**options).options.tree_depth - 1) \
        * ERTTrainer(**options).options.num_test_splits
    for trees in (1, 3):
        monkeypatch.setattr(ERTTrainer, "DRAW_BLOCK", trees * nodes)
        assert encode_dat(ERTTrainer(**options).fit(train_xml)) == whole, trees


def test_numpy_fallback_trains_the_same_model(train_xml, monkeypatch):
    if trainer_module._native is None:
        pytest.skip("C helper not built")
    options = dict(SMALL, num_trees_per_cascade_level=15, random_seed=1)
    compiled = encode_dat(ERTTrainer(**options).fit(train_xml))
    monkeypatch.setattr(trainer_module, "_native", None)
    assert encode_dat(ERTTrainer(**options).fit(train_xml)) == compiled


def test_output_loads_in_dlib_and_predicts_as_ours(train_xml, test_xml, tmp_path):
    dlib = pytest.importorskip("dlib")
    model = ERTTrainer(**SMALL, random_seed=3).fit(train_xml)
    assert (model.n_cascades, model.cascades[0].n_trees, model.cascades[0].depth,
            model.cascades[0].feature_pool_size) == (2, 50, 3, 400)
    path = tmp_path / "ours.dat"
    save_dat(model, path)
    sp = dlib.shape_predictor(str(path))
    from hwcodesign.data import group_by_image, load_gray

    predictor = ShapePredictor(load_dat(path))
    for image_path, samples in group_by_image(load_imglab(test_xml)):
        gray = load_gray(image_path)
        ours = round_like_dlib(predictor.predict(gray, [s.box for s in samples]))
        for s, pts in zip(samples, ours):
            det = sp(gray, dlib.rectangle(*s.box))
            assert pts.astype(int).tolist() == [[p.x, p.y] for p in det.parts()]


def test_accuracy_parity_with_dlib_small(train_xml, test_xml, tmp_path):
    """Same options, same data, 3 seeds: our mean test error within 10% of dlib's.

    Measured over 6 seeds: ours 2.84 px, dlib 2.79 px (ratio 1.02); a seed moves either by
    about +-0.2 px, so 10% over a 3-seed mean is about three standard deviations.
    """
    dlib = pytest.importorskip("dlib")
    ours, theirs = [], []
    for seed in range(3):
        save_dat(ERTTrainer(**SMALL, random_seed=seed).fit(train_xml), tmp_path / "o.dat")
        ours.append(dlib.test_shape_predictor(str(test_xml), str(tmp_path / "o.dat")))
        o = dlib.shape_predictor_training_options()
        o.oversampling_amount, o.nu, o.tree_depth = 20, 0.1, 3
        o.cascade_depth, o.num_trees_per_cascade_level = 2, 50
        o.random_seed, o.num_threads = str(seed), 2
        dlib.train_shape_predictor(str(train_xml), str(tmp_path / "d.dat"), o)
        theirs.append(dlib.test_shape_predictor(str(test_xml), str(tmp_path / "d.dat")))
    assert np.mean(ours) <= 1.10 * np.mean(theirs), (ours, theirs)
    # and training does learn: the mean shape alone measures 4.1 px here, ours 2.8 px
    assert np.mean(ours) < 0.8 * _mean_shape_error(train_xml, test_xml, tmp_path, dlib)


def _mean_shape_error(train_xml, test_xml, tmp_path, dlib) -> float:
    model = ERTTrainer(**dict(SMALL, nu=1e-9), random_seed=0).fit(train_xml)
    save_dat(model, tmp_path / "mean.dat")
    return dlib.test_shape_predictor(str(test_xml), str(tmp_path / "mean.dat"))


def test_missing_landmarks_are_ignored_not_learned(train_xml, test_xml):
    samples = load_imglab(train_xml)
    rng = np.random.default_rng(0)
    holey = []
    for s in samples:
        pts = s.landmarks.copy()
        pts[rng.random(len(pts)) < 0.2] = np.nan  # a fifth of the parts not annotated
        holey.append(type(s)(s.image_path, s.box, pts, s.ignore))
    model = ERTTrainer(**SMALL, random_seed=0).fit(holey)
    assert all(np.isfinite(c.leaves).all() for c in model.cascades)
    assert np.isfinite(model.mean_shape).all()
    full = ERTTrainer(**SMALL, random_seed=0).fit(samples)
    from hwcodesign.data import group_by_image, load_gray
    from hwcodesign.ert.metrics import dlib_mean_error

    def error(m):
        pred, truth = [], []
        for path, group in group_by_image(load_imglab(test_xml)):
            pred.append(ShapePredictor(m).predict(load_gray(path), [g.box for g in group]))
            truth += [g.landmarks for g in group]
        return dlib_mean_error(np.concatenate(pred), np.stack(truth))

    assert error(model) < 1.25 * error(full)


def test_bad_datasets_are_refused(train_xml):
    samples = load_imglab(train_xml)
    with pytest.raises(DatasetError, match="no training faces"):
        ERTTrainer(**SMALL).fit([])
    mixed = [samples[0], type(samples[1])(samples[1].image_path, samples[1].box,
                                         samples[1].landmarks[:5])]
    with pytest.raises(DatasetError, match="same number of landmarks"):
        ERTTrainer(**SMALL).fit(mixed)
    tiny = [type(samples[0])(samples[0].image_path, (10, 10, 10, 30), samples[0].landmarks)]
    with pytest.raises(DatasetError, match="too small to train"):
        ERTTrainer(**SMALL).fit(tiny)


def test_cli_train_with_config_and_overrides(train_xml, test_xml, tmp_path, capsys):
    config = tmp_path / "train.yaml"
    config.write_text("cascade_depth: 2\nnum_trees_per_cascade_level: 30\n"
                      "oversampling_amount: 10\ntree_depth: 4\n")
    out = tmp_path / "model.dat"
    assert main(["train", str(train_xml), "--out", str(out), "--config", str(config),
                 "--tree-depth", "2", "--random-seed", "5", "--quiet"]) == 0
    assert "peak RSS" in capsys.readouterr().out
    model = load_dat(out)
    assert (model.n_cascades, model.cascades[0].n_trees, model.cascades[0].depth) == (2, 30, 2)
    assert main(["info", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["tree_depth"] == 2
    assert main(["train", str(train_xml), "--out", str(tmp_path / "x.dat"), "--nu", "3"]) == 2
    assert "nu must be a number in (0.0, 1.0], got 3.0" in capsys.readouterr().err
    assert not (tmp_path / "x.dat").exists()


def test_distilled_dataset_trains_through_the_cli(dlib_faces, dlib_model_path, tmp_path, capsys):
    """data distill -> train: the teacher's labels make a dataset the trainer reads."""
    import shutil

    images = tmp_path / "images"
    images.mkdir()
    for name in ("2008_002506.jpg", "2008_001009.jpg"):
        shutil.copy(dlib_faces / name, images / name)
    xml = tmp_path / "data" / "distilled.xml"
    teacher = str(dlib_model_path("shape_predictor_68_face_landmarks.dat"))
    assert main(["data", "distill", "--teacher", teacher, "--images", str(images),
                 "--out", str(xml), "--augment", "1", "--detector", "hog"]) == 0
    out = tmp_path / "student.dat"
    args = ["train", str(xml), "--out", str(out), "--cascade-depth", "1",
            "--num-trees-per-cascade-level", "10", "--oversampling-amount", "5", "--quiet"]
    assert main(args) == 2
    assert "leaves the dataset folder" in capsys.readouterr().err
    assert main(args + ["--allow-outside"]) == 0
    assert load_dat(out).n_landmarks == 68


# ------------------------------------------------------------------ split search (_train.c)
def _compiled_split_search():
    if trainer_module._train is None:
        pytest.skip("hwcodesign.ert._train is not built (reinstall with a C compiler)")
    return trainer_module._train


def test_split_sums_compiled_equal_the_numpy_twin_bit_for_bit():
    """Empty nodes, a coordinate count that is no multiple of the kernel's tile, more samples
    than one block, candidates that send every sample one way: the same float32 bits and
    counts from the C kernel (any thread count) and from the numpy twin."""
    compiled = _compiled_split_search()
    rng = np.random.default_rng(5)
    # the first case is big enough for the helper threads, the others run on one thread
    for samples, nodes, k, dim in ((3000, 3, 20, 136), (700, 4, 7, 50), (300, 8, 20, 136),
                                   (5, 2, 1, 10)):
        feat = rng.integers(0, 256, (samples, 40), dtype=np.uint8)
        node_of = rng.integers(0, nodes - 1, samples)  # the last node stays empty
        order = np.argsort(node_of, kind="stable").astype(np.intp)
        starts = np.zeros(nodes + 1, dtype=np.intp)
        np.cumsum(np.bincount(node_of, minlength=nodes), out=starts[1:])
        i1 = rng.integers(0, 40, (nodes, k)).astype(np.intp)
        i2 = rng.integers(0, 40, (nodes, k)).astype(np.intp)
        th = rng.uniform(-70, 70, (nodes, k)).astype(np.float32)
        th[0, 0] = 300  # nobody goes left
        resid = (rng.normal(0, 1, (samples, dim)) * 10.0 ** rng.integers(-6, 2, (samples, 1))
                 ).astype(np.float32)
        twin = (np.empty((nodes, k + 1, dim), np.float32), np.empty((nodes, k + 1), np.int64))
        trainer_module._split_sums_numpy(feat, order, starts, i1, i2, th, resid, *twin)
        assert twin[1][0, 0] == 0 and (twin[1][-1] == 0).all()
        for threads in (1, 2, 5):
            out = (np.full((nodes, k + 1, dim), np.nan, np.float32),
                   np.full((nodes, k + 1), -1, np.int64))
            compiled.split_sums(feat, order, starts, i1, i2, th, resid, *out, threads)
            assert out[0].tobytes() == twin[0].tobytes() and (out[1] == twin[1]).all()


def test_same_model_for_every_thread_count_and_without_the_compiled_search(train_xml,
                                                                           monkeypatch):
    _compiled_split_search()
    options = dict(SMALL, tree_depth=4, num_trees_per_cascade_level=8, random_seed=11)
    models = {t: encode_dat(ERTTrainer(**dict(options, num_threads=t)).fit(train_xml))
              for t in (1, 2, 3)}
    monkeypatch.setattr(trainer_module, "_train", None)
    models["numpy"] = encode_dat(ERTTrainer(**dict(options, num_threads=2)).fit(train_xml))
    assert len(set(models.values())) == 1, {t: len(m) for t, m in models.items()}

