"""DSM objectives in ``explore``: the metrics of a trial on a (tiny) cached synthetic split,
as objectives and budgets of a short study; the bundled ZCU102 space."""

from __future__ import annotations

from pathlib import Path

import pytest

from hwcodesign.explore.objectives import ERTEvaluator, uses_dsm_metrics
from hwcodesign.explore.space import load_space, parse_budget, space_from_mapping
from hwcodesign.explore.trial import make_objective

TINY = {"version": 1, "split": "dev", "max_faces": 1, "duration_s": 3.0, "fps": 10.0,
        "profile": "drowsy", "width": 240, "height": 180, "eye_px": 40.0, "seed": 0,
        "reference": "dlib-68", "relative_threshold": 0.75, "detector": "auto"}


def _space(faces_dir):
    train = str(faces_dir / "training_with_face_landmarks.xml")
    valid = str(faces_dir / "testing_with_face_landmarks.xml")
    return space_from_mapping({
        "name": "dsm-tiny", "kind": "ert", "target": "zcu102",
        "data": {"train": train, "validation": valid}, "trials": 2, "sampler": "random",
        "seed": 0, "objectives": ["blink_f1", "latency_ms"],
        "budgets": ["blink_f1 >= 0.0", "bram18 <= target"],
        "pretrained": {"model": "dlib-68", "cascades": 2, "trees_per_cascade": [3, 5],
                       "refit_leaves": False},
        "quant": {"leaf_bits": 12, "coordinate_bits": 32, "threshold_bits": 9},
        "leaf_codebook": {"method": "none"}, "hls": {"leaf_storage": "bram"}}, "test")


def test_short_dsm_objective_study(dlib_faces, tmp_path, monkeypatch):
    import optuna

    monkeypatch.setenv("HWCODESIGN_CACHE", str(tmp_path / "cache"))
    space = _space(dlib_faces)
    assert uses_dsm_metrics(space)
    evaluator = ERTEvaluator(space, dsm_recipe=TINY)
    study = optuna.create_study(directions=space.directions())
    study.optimize(make_objective(space, evaluator), n_trials=2)
    done = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    assert len(done) == 2
    for t in done:
        m = t.user_attrs["result"]["metrics"]
        assert 0.0 <= m["blink_f1"] <= 1.0 and 0.0 <= m["closed_agreement"] <= 1.0
        assert m["ear_rmse"] > 0 and m["perclos_abs_err"] >= 0
        assert t.values[0] == m["blink_f1"] and t.values[1] == m["latency_ms"]
        assert "dsm" in t.user_attrs["result"]["timings"]
    assert len(list((tmp_path / "cache").glob("dsm-split-*/manifest.json"))) == 1


def test_dsm_metrics_are_objectives_and_budgets():
    b = parse_budget("blink_f1 >= 0.9", "ert")
    assert b.met(0.95, {}) and not b.met(0.85, {})
    space = load_space(Path(__file__).resolve().parents[1] / "models" / "explore"
                       / "dsm_zcu102.yaml")
    assert space.objectives == ["blink_f1", "latency_ms"]
    assert space.directions() == ["maximize", "minimize"]
    assert space.target == "zcu102" and uses_dsm_metrics(space)
    assert not uses_dsm_metrics(load_space(None))  # other spaces measure what they did


def test_unknown_dsm_metric_is_refused():
    from hwcodesign.errors import ConfigError

    with pytest.raises(ConfigError, match="blink_f2"):
        parse_budget("blink_f2 >= 0.9", "ert")


def test_dsm_space_carries_the_eye_weight_into_the_leaf_codebook(tmp_path):
    from hwcodesign.errors import ConfigError
    from hwcodesign.explore.objectives import leaf_codebook_spec

    space = load_space(Path(__file__).resolve().parents[1] / "models" / "explore"
                       / "dsm_zcu102.yaml")
    config = space.complete({"pretrained.cascades": 15, "pretrained.trees_per_cascade": 500,
                             "pretrained.refit_leaves": False, "leaf_codebook.method": "dl",
                             "leaf_codebook.atoms": 64, "leaf_codebook.nonzeros": 3,
                             "leaf_codebook.eye_weight": 40, "quant.leaf_bits": 16,
                             "hls.trees_in_parallel": 8})
    spec = leaf_codebook_spec(config)
    assert (spec.atoms, spec.nonzeros, spec.eye_weight) == (64, 3, 40)
    assert spec.finetune_target == "teacher"
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nkind: ert\nleaf_codebook: {method: [dl], eye_weight: [0, 40]}\n")
    with pytest.raises(ConfigError, match=r"leaf_codebook.eye_weight must be .*\(0, 1000\]"):
        load_space(bad)
