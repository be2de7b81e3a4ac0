"""Claims of ``README.md`` that no other test states (issue 18): the Python example as written,
the ``train`` options it lists, dlib's grey pixels with ``decoder="dlib"``, the default spec,
``export onnx`` of an ERT model (float and ``--fixed``), ``predict``'s detectors, the dlib
model names and the report's trained-versus-cut table."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from hwcodesign.cli import main

README = Path(__file__).resolve().parent.parent / "README.md"


def _readme() -> str:
    return README.read_text(encoding="utf-8")


def test_the_python_example_runs_as_written(dlib_model_path, dlib_faces, tmp_path):
    """The README's "From Python" block, with its file names pointed at real files and the
    trainer's sizes made small (the calls and their arguments' names are the README's)."""
    from hwcodesign.data import load_imglab

    (block,) = re.findall(r"```python\n(.*?)```", _readme(), re.S)
    model_path = dlib_model_path("shape_predictor_68_face_landmarks.dat")
    train_xml = dlib_faces / "training_with_face_landmarks.xml"
    sample = load_imglab(dlib_faces / "testing_with_face_landmarks.xml")[0]
    code = (block.replace('"shape_predictor_68_face_landmarks.dat"', repr(str(model_path)))
            .replace('"photo.jpg"', repr(str(sample.image_path)))
            .replace('"copy.dat"', repr(str(tmp_path / "copy.dat")))
            .replace('"faces.xml"', repr(str(train_xml))))
    code, n = re.subn(r"cascade_depth=\d+, num_trees_per_cascade_level=\d+",
                      "cascade_depth=1, num_trees_per_cascade_level=3, oversampling_amount=2, "
                      "num_test_splits=2, feature_pool_size=40", code)
    assert n == 1 and "photo.jpg" not in code and "faces.xml" not in code
    scope = dict(zip("ltrb", sample.box))
    exec(compile(code, str(README), "exec"), scope)  # our own README's example
    assert scope["points"].shape == (1, 68, 2)
    assert (tmp_path / "copy.dat").read_bytes() == model_path.read_bytes()
    small = scope["small"]
    assert (small.n_cascades, small.cascades[0].n_trees, small.n_landmarks) == (1, 3, 68)


def _listed_train_flags() -> list[str]:
    text = _readme()
    start = text.index("`train` options are dlib's `shape_predictor_training_options`")
    paragraph = text[start:text.index("a YAML `--config`", start)]
    return re.findall(r"`(--[a-z-]+)`", paragraph)


def test_the_listed_train_options_are_dlibs_flags_and_config_names(tmp_path, capsys):
    """Every option the README lists is a ``train`` flag, and a YAML ``--config`` takes it
    with underscores; together they are dlib's options plus seed and threads."""
    dlib = pytest.importorskip("dlib")
    from hwcodesign.ert.trainer import TrainOptions, load_train_config

    flags = _listed_train_flags()
    assert len(flags) == 13
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    help_text = capsys.readouterr().out
    defaults = TrainOptions().to_dict()
    for flag in flags:
        assert re.search(rf"{flag}\b", help_text), flag
        name = flag[2:].replace("-", "_")
        config = tmp_path / f"{name}.yaml"
        config.write_text(yaml.safe_dump({name: defaults[name]}))
        assert load_train_config(config) == {name: defaults[name]}
    theirs = {n for n in dir(dlib.shape_predictor_training_options()) if not n.startswith("_")}
    theirs = {"lambda" if n == "lambda_param" else n for n in theirs} - {"be_verbose"}
    assert {f[2:].replace("-", "_") for f in flags} == theirs


def test_the_dlib_decoder_gives_dlibs_grey_pixels_on_every_shared_image(dlib_faces):
    """"dlib-exact grayscale" with ``decoder="dlib"``: equal to ``dlib.load_grayscale_image``
    on every shared JPEG, the chroma-subsampled ones (where OpenCV's decode differs) too."""
    dlib = pytest.importorskip("dlib")
    from hwcodesign.data import load_gray

    images = sorted(dlib_faces.glob("*.jpg"))
    assert len(images) >= 12
    differ = 0
    for path in images:
        theirs = np.asarray(dlib.load_grayscale_image(str(path)))
        assert np.array_equal(load_gray(path, decoder="dlib"), theirs), path.name
        differ += not np.array_equal(load_gray(path), theirs)
    assert differ > 0  # the default decoder is not exact on all of them: the option matters


def test_the_default_spec_keeps_16_bit_leaves_with_a_4_bit_shift_per_leaf():
    from hwcodesign.quantize import QuantSpec

    spec = QuantSpec()
    assert (spec.leaf_bits, spec.leaf_scale, spec.leaf_exp_bits) == (16, "per_leaf", 4)
    assert spec.leaf_exponent_bits == 4  # "a 4-bit shift per leaf (block floating point)"


def test_the_dlib_names_are_dlibs_trained_models(dlib_model_path, capsys):
    """``MODEL`` is a ``.dat`` or ``dlib-68`` / ``dlib-5``."""
    from hwcodesign.resources import resolve_model

    for name, file, landmarks in (("dlib-68", "shape_predictor_68_face_landmarks.dat", 68),
                                  ("dlib-5", "shape_predictor_5_face_landmarks.dat", 5)):
        assert resolve_model(name).read_bytes() == dlib_model_path(file).read_bytes()
        assert main(["info", name, "--json"]) == 0
        assert json.loads(capsys.readouterr().out)["landmarks"] == landmarks


def test_export_onnx_of_an_ert_model_float_and_fixed(tmp_path, capsys):
    """``export onnx MODEL --target jetson-... --out X.onnx [--fixed --quant q.yaml]``: the float
    graph gives our predictor's landmarks (<= 1e-4 px), the fixed one the emulator's exactly,
    with the spec of ``--quant``."""
    ort = pytest.importorskip("onnxruntime")
    from hwcodesign.ert import ShapePredictor, random_model, save_dat
    from hwcodesign.quantize import QuantSpec, quantize_ert
    from hwcodesign.verify import emulate

    model = random_model(3, n_landmarks=6, n_cascades=3, n_trees=8, depth=3, pool_size=30)
    save_dat(model, tmp_path / "m.dat")
    quant = tmp_path / "q.yaml"
    QuantSpec(leaf_bits=10, acc_overflow="wrap").save(quant)
    base = ["export", "onnx", str(tmp_path / "m.dat"), "--target", "jetson-orin-nano"]
    assert main(base + ["--out", str(tmp_path / "f.onnx")]) == 0
    assert main(base + ["--out", str(tmp_path / "x.onnx"), "--fixed", "--quant", str(quant)]) == 0
    capsys.readouterr()
    rng = np.random.default_rng(1)
    image = rng.integers(0, 256, (90, 120), dtype=np.uint8)
    boxes = np.array([[10, 12, 70, 80], [40, 5, 110, 60]], np.int64)

    def run(name):
        options = ort.SessionOptions()
        options.intra_op_num_threads = 1
        session = ort.InferenceSession(str(tmp_path / name), options,
                                       providers=["CPUExecutionProvider"])
        return session.run(None, {"image": image, "boxes": boxes})[0]

    assert np.abs(run("f.onnx") - ShapePredictor(model).predict(image, boxes)).max() <= 1e-4
    fixed = quantize_ert(model, QuantSpec.load(quant))
    np.testing.assert_array_equal(run("x.onnx"), emulate(fixed, image, boxes))


@pytest.mark.parametrize("detector", ["hog", "haar"])
def test_predict_detects_the_faces_itself(dlib_faces, tmp_path, detector):
    """``predict MODEL photo.jpg``: detect faces (dlib HOG, or OpenCV Haar) and predict; with
    HOG the faces are dlib's frontal detector's."""
    dlib = pytest.importorskip("dlib")
    from hwcodesign.data import load_gray

    image = dlib_faces / "2008_002470.jpg"
    assert main(["predict", "dlib-5", str(image), "--detector", detector,
                 "--out", str(tmp_path)]) == 0
    faces = json.loads((tmp_path / "2008_002470_landmarks.json").read_text())["faces"]
    assert faces and all(len(f["landmarks"]) == 5 for f in faces)
    assert (tmp_path / "2008_002470_landmarks.png").is_file()
    if detector == "hog":
        found = dlib.get_frontal_face_detector()(load_gray(image, decoder="dlib"), 1)
        assert sorted(tuple(f["box"]) for f in faces) == sorted(
            (r.left(), r.top(), r.right(), r.bottom()) for r in found)


def test_the_report_places_the_best_trained_model_and_the_best_cut(tmp_path):
    """"the report shows where the best trained model and the best cut stand on the same
    axes": one row per model source, its best trial within budgets, the objectives' values."""
    import optuna

    from hwcodesign.explore.report import write_results
    from hwcodesign.explore.space import space_from_mapping

    space = space_from_mapping({
        "name": "c", "kind": "ert", "trials": 5, "sampler": "random",
        "pretrained": {"model": ["none", "dlib-68"], "cascades": [2, 3],
                       "trees_per_cascade": 5, "refit_leaves": False},
        "train": {"cascade_depth": [2, 3], "tree_depth": 2},
        "hls": {"trees_in_parallel": [1, 2]}})
    trained = {"pretrained.model": "none", "train.tree_depth": 2,
               "train.num_trees_per_cascade_level": 500}
    cut = {"pretrained.model": "dlib-68", "pretrained.trees_per_cascade": 5,
           "pretrained.refit_leaves": False}
    rows = [({**trained, "train.cascade_depth": 2}, 0.20, 0.4, 10, True),
            ({**trained, "train.cascade_depth": 3}, 0.15, 0.5, 12, True),   # best trained
            ({**cut, "pretrained.cascades": 2}, 0.12, 0.3, 30, True),       # best cut
            ({**cut, "pretrained.cascades": 3}, 0.05, 0.6, 40, False),      # outside budgets
            ({**trained, "train.cascade_depth": 3}, 0.01, 0.1, 1, False)]   # outside budgets
    study = optuna.create_study(directions=space.directions())
    for config, nme, lat, bram, ok in rows:
        metrics = {"nme_fixed": nme, "nme_float": nme, "latency_ms": lat, "bram18": bram,
                   "uram": 0, "dsps": 1, "luts": 1, "model_bytes": 1, "macs": 1}
        study.add_trial(optuna.create_trial(
            values=[metrics[o] for o in space.objectives],
            user_attrs={"config": config, "result": {"metrics": metrics, "timings": {},
                                                     "feasible": ok,
                                                     "violations": [] if ok else ["x"]}}))
    report = (write_results(study, space, tmp_path) / "report.md").read_text()
    section = report[report.index("## Trained from scratch and cuts of a pretrained model"):]
    table = [line for line in section.splitlines()[1:] if line.startswith("| ")
             and "---" not in line][:3]
    assert table[0].startswith("| models | best trial | how | " + " | ".join(space.objectives))
    assert table[1].startswith("| dlib-68 | 2 | dlib-68 2x5 | 0.12 | 0.3 | 30")
    assert table[2].startswith("| trained | 1 | trained 3x500 depth 2 | 0.15 | 0.5 | 12")


def test_an_exported_trial_records_the_studys_latency_and_mac_budgets(tmp_path, dlib_faces,
                                                                       capsys):
    """"the exported project records the study's latency and MAC budgets, which ``verify``
    then checks unless given others"."""
    import subprocess
    import sys

    space = tmp_path / "s.yaml"
    space.write_text(yaml.safe_dump({
        "name": "b", "kind": "ert", "target": "zcu104", "trials": 1, "sampler": "random",
        "seed": 1,
        "data": {"train": str(dlib_faces / "training_with_face_landmarks.xml"),
                 "validation": str(dlib_faces / "testing_with_face_landmarks.xml")},
        "budgets": ["latency_ms <= 5.0", "macs <= 1000000", "bram18 <= target"],
        "train": {"cascade_depth": 1, "tree_depth": 2, "num_trees_per_cascade_level": 3,
                  "feature_pool_size": 20, "oversampling_amount": 2, "num_test_splits": 2},
        "hls": {"trees_in_parallel": 1, "leaf_storage": "bram"}}))
    out, proj = tmp_path / "out", tmp_path / "proj"
    run = subprocess.run([sys.executable, "-m", "hwcodesign", "explore", "--quiet", "--space",
                          str(space), "--out", str(out), "--workers", "1"],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0 and "1 completed" in run.stdout, run.stderr
    assert main(["export", "--from-study", str(out), "--trial", "best",
                 "--out", str(proj)]) == 0
    config_path = proj / "hwcodesign.yaml"
    config = yaml.safe_load(config_path.read_text())
    assert config["budgets"] == {"latency_ms": 5.0, "macs": 1_000_000}
    capsys.readouterr()
    assert main(["verify", str(proj)]) == 0
    text = capsys.readouterr().out
    assert "budget 5 ms" in text and "budget 1,000,000" in text
    macs = int(re.search(r"PASS  MACs +([\d,]+) per face", text).group(1).replace(",", ""))
    config["budgets"]["macs"] = macs - 1                 # the recorded budget is checked
    config_path.write_text(yaml.safe_dump(config, sort_keys=False))
    assert main(["verify", str(proj)]) == 1
    assert re.search(r"FAIL  MACs +[\d,]+ per face, budget", capsys.readouterr().out)
    assert main(["verify", str(proj), "--mac-budget", str(macs)]) == 0   # unless given another


def test_the_ert_onnx_graph_walks_the_trees_with_gathers_batched_over_faces(tmp_path):
    """"The ERT ONNX graph walks the trees with gathers, batched over faces": gathers and no
    control flow per face or node, a symbolic face count, and a batch equal to its faces run
    one at a time."""
    onnx = pytest.importorskip("onnx")
    ort = pytest.importorskip("onnxruntime")
    from hwcodesign.emit.onnx_ert import export_ert_onnx
    from hwcodesign.ert import random_model

    model = random_model(2, n_landmarks=5, n_cascades=2, n_trees=6, depth=3, pool_size=20)
    path = export_ert_onnx(model, tmp_path / "m.onnx")
    graph = onnx.load(str(path)).graph
    ops = {n.op_type for n in graph.node}
    assert {"Gather", "GatherElements"} <= ops and not ops & {"Loop", "If"}
    (boxes,) = [i for i in graph.input if i.name == "boxes"]
    assert boxes.type.tensor_type.shape.dim[0].dim_param        # any number of faces
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    image = np.random.default_rng(3).integers(0, 256, (60, 80), dtype=np.uint8)
    many = np.array([[5, 5, 50, 50], [20, 10, 70, 55], [-10, -5, 30, 40]], np.int64)
    batch = session.run(None, {"image": image, "boxes": many})[0]
    one = [session.run(None, {"image": image, "boxes": b[None]})[0][0] for b in many]
    np.testing.assert_array_equal(batch, np.stack(one))
