"""explore, in one process: the search-space schema, budgets, Pareto set, 'best', one trial's
metrics against the emulator/estimator, and the results folder."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from hwcodesign.errors import ConfigError, DatasetError
from hwcodesign.explore.space import load_space, parse_budget, space_from_mapping


def _space(**extra) -> dict:
    base = {"name": "t", "kind": "ert", "trials": 4, "sampler": "random",
            "train": {"cascade_depth": [2, 3], "tree_depth": 2,
                      "num_trees_per_cascade_level": 4, "feature_pool_size": 40,
                      "oversampling_amount": 3, "num_test_splits": 4},
            "quant": {"leaf_bits": [8, 16]},
            "hls": {"trees_in_parallel": [1, 2], "leaf_storage": ["bram", "ddr"]}}
    base.update(extra)
    return base


# ----------------------------------------------------------------------------- schema
def test_bundled_default_space_is_valid_and_varies_the_issue_dimensions():
    space = load_space()
    assert space.kind == "ert" and space.target == "zcu104" and space.data == {
        "train": "default", "validation": "default"}
    assert set(space.varied()) >= {"train.tree_depth", "train.num_trees_per_cascade_level",
                                   "train.cascade_depth", "quant.leaf_bits",
                                   "hls.trees_in_parallel"}
    assert space.directions() == ["minimize"] * len(space.objectives)


@pytest.mark.parametrize("change, words", [
    ({"train": {"tree_dept": 3}}, ["unknown field 'train.tree_dept'; known fields: ",
                                   "tree_depth"]),
    ({"train": {"tree_depth": [2, 20]}}, ["train.tree_depth", "[1, 16]"]),
    ({"train": {"nu": {"low": 0.0, "high": 0.5}}}, ["train.nu", "(0.0, 1.0]"]),
    ({"quant": {"leaf_bits": 40}}, ["quant.leaf_bits", "[4, 24]"]),
    ({"quant": {"coordinate_bits": 12}}, ["quant.coordinate_bits", "[16, 32]"]),
    ({"hls": {"leaf_storage": ["bram", "flash"]}}, ["hls.leaf_storage", "bram, uram, ddr"]),
    ({"hls": {"trees_in_parallel": 0}}, ["hls", "trees_in_parallel"]),
    ({"leaf_codebook": {"method": ["none", "pq"]}}, ["leaf_codebook.method", "none, vq, dl"]),
    ({"leaf_codebook": {"codewords": 1}}, ["leaf_codebook.codewords", "[2, 65536]"]),
    ({"sampler": "bayes"}, ["sampler", "grid, random, nsga2, tpe"]),
    ({"trials": 0}, ["trials", "[1, 100000]"]),
    ({"objectives": ["nme_fixed", "speed"]}, ["objective 'speed'", "latency_ms"]),
    ({"budgets": ["latency_ms < fast"]}, ["latency_ms < fast", "not a number"]),
    ({"budgets": ["nme_fixed <= target"]}, ["'target'", "bram18"]),
    ({"colour": 1}, ["unknown field 'colour'; known fields: ", "color_by"]),
    ({"train": {"cascade_depth": 4.0}}, ["train.cascade_depth must be an integer in [1, 1000]",
                                         "got 4.0"]),
    ({"train": {"nu": {"low": 0.1, "high": 0.2, "step": -1}}},
     ["train.nu.step must be a number > 0, got -1"]),
    ({"hls": {"clock_mhz": 1500}}, ["hls.clock_mhz must be a number in (0, 1000]"]),
    ({"seed": 2**31}, ["seed must be an integer in [0, 2147483648), got 2147483648"]),
    ({"data": {"train": 3}}, ["data: train must be an imglab XML path or 'default', got 3"]),
    ({"cnn": {"model": "digits"}}, ["section 'cnn'", "kind ert"]),
    ({"sampler": "grid", "train": {"nu": {"low": 0.05, "high": 0.2}}}, ["train.nu", "grid"]),
])
def test_bad_space_names_key_and_allowed_range(change, words):
    data = _space()
    for key, value in change.items():
        if isinstance(value, dict) and isinstance(data.get(key), dict):
            data[key] = {**data[key], **value}
        else:
            data[key] = value
    with pytest.raises(ConfigError) as err:
        space_from_mapping(data, "s.yaml")
    for w in words:
        assert w in str(err.value), (w, str(err.value))


def test_space_yaml_errors_are_config_errors(tmp_path):
    bad = tmp_path / "s.yaml"
    bad.write_text("train: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_space(bad)
    bad.write_text("!!python/object/apply:os.system ['true']\n")
    with pytest.raises(ConfigError):
        load_space(bad)


def test_ranges_grid_and_conditional_codebook_dimensions():
    data = _space(sampler="grid")
    data["train"]["tree_depth"] = {"low": 2, "high": 4}
    data["train"]["nu"] = {"low": 0.05, "high": 0.15, "step": 0.05}
    data["leaf_codebook"] = {"method": ["none", "vq"], "codewords": [16, 64],
                             "atoms": [8], "nonzeros": [2]}
    space = space_from_mapping(data)
    grid = space.grid()
    assert grid["train.tree_depth"] == [2, 3, 4]
    assert np.allclose(grid["train.nu"], [0.05, 0.10, 0.15])
    # codewords only exist with method vq; atoms/nonzeros only with dl
    full = space.complete({**{k: v[0] for k, v in grid.items()},
                           "leaf_codebook.method": "none"})
    assert "leaf_codebook.codewords" not in full and "leaf_codebook.atoms" not in full
    full = space.complete({**{k: v[0] for k, v in grid.items()},
                           "leaf_codebook.method": "vq", "leaf_codebook.codewords": 64})
    assert full["leaf_codebook.codewords"] == 64 and "leaf_codebook.atoms" not in full
    assert full["train.feature_pool_size"] == 40  # fixed values are filled in


def test_quant_combinations_are_checked_before_any_trial():
    data = _space()
    data["quant"] = {"coordinate_bits": [16, 32], "out_frac": [8, 14]}
    with pytest.raises(ConfigError, match="coordinate_bits=16, quant.out_frac=14"):
        space_from_mapping(data)


def test_budgets():
    cap = {"bram18": 624}
    b = parse_budget("bram18 <= target", "ert")
    assert b.met(624, cap) and not b.met(625, cap) and b.violation(700, cap) == 76
    b = parse_budget("latency_ms < 0.5", "ert")
    assert b.met(0.49, cap) and not b.met(0.5, cap) and b.violation(0.25, cap) == -0.25
    b = parse_budget("faces_per_second >= 1000", "ert")
    assert b.met(1000, cap) and b.violation(900, cap) == 100


# ----------------------------------------------------------------------------- Pareto, best
def _rec(number, nme, lat, bram, feasible=True, state="COMPLETE"):
    return {"number": number, "state": state, "feasible": feasible, "params": {},
            "metrics": {"nme_fixed": nme, "latency_ms": lat, "bram18": bram}, "timings": {},
            "violations": [], "error": None, "worker": None, "retry_of": None,
            "duration_s": 1.0, "values": [nme, lat, bram], "model_file": None}


def test_pareto_front_and_best_by_hand():
    from hwcodesign.explore.report import best_record, pareto_front

    space = space_from_mapping(_space())
    recs = [_rec(0, 0.10, 1.0, 10), _rec(1, 0.12, 0.5, 10),   # both on the front
            _rec(2, 0.12, 0.6, 10),                            # dominated by 1
            _rec(3, 0.09, 2.0, 50, feasible=False),            # best NME, outside budgets
            _rec(4, 0.15, 0.5, 5),                             # front (fewest BRAM)
            _rec(5, 0.10, 1.0, 10),                            # equal to 0: both stay
            _rec(6, 0.01, 0.1, 1, state="FAIL")]
    assert [r["number"] for r in pareto_front(recs, space)] == [0, 5, 1, 4]
    assert best_record(recs, space)["number"] == 0   # tie with 5 broken by trial number
    with pytest.raises(ConfigError, match="no completed trial is within the budgets"):
        best_record([recs[3], recs[6]], space)


# ----------------------------------------------------------------------------- one trial
def test_trial_metrics_come_from_the_emulator_and_estimator(dlib_faces):
    from hwcodesign.cost import HLSDesign, ModelDims, Widths, estimate
    from hwcodesign.ert.metrics import nme
    from hwcodesign.explore.objectives import ERTEvaluator
    from hwcodesign.quantize import QuantSpec, quantize_ert
    from hwcodesign.verify.ert_emulator import emulate, to_pixels

    data = _space(data={"train": str(dlib_faces / "training_with_face_landmarks.xml"),
                        "validation": str(dlib_faces / "testing_with_face_landmarks.xml")})
    space = space_from_mapping(data)
    ev = ERTEvaluator(space)
    config = space.complete({"train.cascade_depth": 2, "quant.leaf_bits": 8,
                             "hls.trees_in_parallel": 2, "hls.leaf_storage": "ddr"})
    out = ev.evaluate(config)
    m = out.metrics
    model = out.artifacts["model"]
    assert model.n_cascades == 2 and model.cascades[0].n_trees == 4
    fixed = quantize_ert(model, QuantSpec(leaf_bits=8))
    pred = to_pixels(emulate(fixed, ev.faces.items), 8)
    assert m["nme_fixed"] == pytest.approx(float(np.nanmean(nme(pred, ev.faces.truth))),
                                           rel=1e-12)
    est = estimate(ModelDims.of(fixed), Widths.of(fixed.spec),
                   HLSDesign(trees_in_parallel=2, leaf_storage="ddr"), "zcu104")
    assert m["latency_ms"] == est.latency_ms and m["bram18"] == est.resources["bram18"]
    assert m["leaf_storage"] == "ddr" and m["counts_match"] is True
    assert m["validation_faces"] == 25 and set(out.timings) == {
        "train", "quantize", "predict", "emulate", "estimate"}
    # a design the model cannot have is refused before training
    bad = space.complete({"train.cascade_depth": 2, "quant.leaf_bits": 8,
                          "hls.trees_in_parallel": 8, "hls.leaf_storage": "ddr"})
    with pytest.raises(ConfigError, match="trees_in_parallel = 8 is outside its allowed range "
                                          r"\[1, 4\]"):
        ev.evaluate(bad)


def test_leaf_codebook_trials_count_their_decode_and_shrink_the_model(dlib_faces):
    from hwcodesign.explore.objectives import ERTEvaluator

    space = load_space(__import__("hwcodesign.explore.space", fromlist=["x"])
                       .default_space_path().with_name("ert_codebooks.yaml"))
    assert {"leaf_codebook.method", "leaf_codebook.atoms"} <= set(space.varied())
    small = {"train.cascade_depth": 6, "train.tree_depth": 3,
             "train.num_trees_per_cascade_level": 50, "quant.leaf_bits": 16,
             "hls.trees_in_parallel": 1, "hls.leaf_storage": "bram"}
    ev = ERTEvaluator(space)
    plain = ev.evaluate(space.complete({**small, "leaf_codebook.method": "none"}))
    dl = ev.evaluate(space.complete({**small, "leaf_codebook.method": "dl",
                                     "leaf_codebook.atoms": 8, "leaf_codebook.nonzeros": 1}),
                     model=plain.artifacts["model"])
    assert plain.metrics["counts_match"] is True and dl.metrics["counts_match"] is True
    # the DL decode is one 2N x L product per cascade
    assert dl.metrics["macs"] - plain.metrics["macs"] == 6 * 2 * 68 * 8
    assert dl.metrics["model_bytes"] < plain.metrics["model_bytes"] / 4
    # a trial's eye weight reaches the fit: the weighted codebook decodes other leaves
    from hwcodesign.explore.objectives import build_fixed

    config = space.complete({**small, "leaf_codebook.method": "dl", "leaf_codebook.atoms": 8,
                             "leaf_codebook.nonzeros": 1})
    _, _, flat = build_fixed(plain.artifacts["model"], config, None)
    _, fixed, eyes = build_fixed(plain.artifacts["model"], {**config,
                                                           "leaf_codebook.eye_weight": 40},
                                 None)
    assert (flat.spec.eye_weight, eyes.spec.eye_weight) == (1.0, 40)
    assert not np.array_equal(flat.decoded_leaves(0), eyes.decoded_leaves(0))
    assert (fixed.spec.atom_bits, fixed.spec.code_bits) == (8, 8)   # the space's quant widths
    assert (eyes.spec.finetune_target, eyes.spec.finetune_codes) == ("trajectory", True)
    with pytest.raises(ConfigError, match="leaf_storage = 'ddr' is not available"):
        ev.evaluate(space.complete({**small, "leaf_codebook.method": "vq",
                                    "leaf_codebook.codewords": 16, "hls.leaf_storage": "ddr"}))


def test_missing_default_data_is_a_clear_error(monkeypatch, tmp_path):
    from hwcodesign.explore import datasets

    monkeypatch.setenv("HWCODESIGN_DATA", str(tmp_path))
    monkeypatch.setattr(datasets, "__file__", str(tmp_path / "a" / "b" / "c.py"))
    monkeypatch.delenv("HWCODESIGN_SHARED_DATA", raising=False)
    with pytest.raises(DatasetError, match="HWCODESIGN_DATA"):
        datasets.default_faces_dir()


# ----------------------------------------------------------------------------- results
def test_results_folder_from_a_study(tmp_path):
    import optuna

    from hwcodesign.explore.report import write_results

    space = space_from_mapping(_space())
    study = optuna.create_study(directions=space.directions())
    rows = [(0.10, 1.0, 10, True), (0.12, 0.5, 12, True), (0.08, 3.0, 700, False)]
    for i, (nme_v, lat, bram, ok) in enumerate(rows):
        metrics = {"nme_fixed": nme_v, "nme_float": nme_v, "latency_ms": lat, "bram18": bram,
                   "uram": 0, "dsps": 1, "luts": 1, "model_bytes": 1, "macs": 1}
        study.add_trial(optuna.create_trial(
            values=[nme_v, lat, bram],
            user_attrs={"config": {"train.cascade_depth": 2 + i, "quant.leaf_bits": 8,
                                   "hls.trees_in_parallel": 1, "hls.leaf_storage": "bram"},
                        "result": {"metrics": metrics, "timings": {"train": 0.5},
                                   "feasible": ok, "violations": [] if ok else ["x"]}}))
    study.add_trial(optuna.create_trial(state=optuna.trial.TrialState.FAIL,
                                        user_attrs={"config": {}, "error": "ConfigError: no"}))
    res = write_results(study, space, tmp_path)
    names = {p.name for p in res.iterdir()}
    assert {"trials.csv", "trials.json", "pareto.csv", "pareto.json", "report.md",
            "report.html", "pareto_nme_fixed_vs_latency_ms.png",
            "pareto_nme_fixed_vs_bram18.png"} <= names
    trials = json.loads((res / "trials.json").read_text())
    assert [t["state"] for t in trials["trials"]] == ["COMPLETE"] * 3 + ["FAIL"]
    assert trials["trials"][3]["error"] == "ConfigError: no"
    assert [p["number"] for p in json.loads((res / "pareto.json").read_text())] == [0, 1]
    md = (res / "report.md").read_text()
    assert "| trial | cascade_depth | leaf_bits |" in md and "trial 0" in md
    assert (res / "report.html").read_text().count("data:image/png;base64,") == 2
    assert (res / "pareto_nme_fixed_vs_bram18.png").read_bytes()[:4] == b"\x89PNG"
    csv_lines = (res / "trials.csv").read_text().splitlines()
    assert len(csv_lines) == 5 and csv_lines[0].startswith("number,state,feasible")
    # rewriting replaces the folder whole, no leftovers beside it
    write_results(study, space, tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results"]


def test_cli_help_imports_neither_optuna_nor_torch():
    code = ("import sys; from hwcodesign.cli import build_parser; build_parser(); "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('optuna', 'torch')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "[]"


def test_export_needs_a_kind_or_a_study(capsys, tmp_path):
    from hwcodesign.cli import main

    assert main(["export"]) == 2
    assert "--from-study" in capsys.readouterr().err
    assert main(["export", "--from-study", str(tmp_path), "--out", str(tmp_path / "p")]) == 2
    assert "no results of hwcodesign explore" in capsys.readouterr().err


def test_objective_records_refusals_and_internal_errors_and_goes_on():
    import optuna

    from hwcodesign.errors import HwcodesignError
    from hwcodesign.explore.objectives import TrialOutcome
    from hwcodesign.explore.trial import make_objective

    space = space_from_mapping(_space(budgets=["latency_ms <= 1.0"]))

    class Fake:
        def evaluate(self, config):
            if config["hls.trees_in_parallel"] == 2:
                raise ConfigError("refused")
            if config["quant.leaf_bits"] == 16:
                raise RuntimeError("boom")
            return TrialOutcome({"nme_fixed": 0.1, "latency_ms": 2.0, "bram18": 3,
                                 "fits_target": True, "max_utilization": 0.5}, {"train": 0.1},
                                {"capacity": {"bram18": 10}})

    study = optuna.create_study(directions=space.directions())
    objective = make_objective(space, Fake())
    for params in ({"hls.trees_in_parallel": 2}, {"quant.leaf_bits": 16,
                                                  "hls.trees_in_parallel": 1},
                   {"hls.trees_in_parallel": 1}):
        study.enqueue_trial({"train.cascade_depth": 2, "quant.leaf_bits": 8,
                             "hls.leaf_storage": "bram", **params})
    study.optimize(objective, n_trials=3, catch=(HwcodesignError,))
    a, b, c = study.get_trials()
    assert a.state.name == b.state.name == "FAIL"
    assert a.user_attrs["error"] == "ConfigError: refused"
    assert b.user_attrs["error"] == "internal error RuntimeError: boom"
    assert "RuntimeError: boom" in b.user_attrs["traceback"]
    assert c.state.name == "COMPLETE" and c.values == [0.1, 2.0, 3.0]
    # latency 2.0 > 1.0: outside the budget, as the constraint Optuna's samplers see
    assert c.user_attrs["result"]["feasible"] is False
    assert c.user_attrs["result"]["violations"] == ["latency_ms <= 1.0"]
    assert c.constraints == {"latency_ms <= 1.0": 1.0, "fits target": -0.5}


def test_cnn_space_maps_to_the_stagewise_compressor():
    pytest.importorskip("torch")
    from hwcodesign.explore.objectives import CNNEvaluator

    space = load_space(__import__("hwcodesign.explore.space", fromlist=["x"])
                       .default_space_path().with_name("cnn_digits.yaml"))
    assert space.kind == "cnn" and space.objectives == ["error", "macs"]
    config = space.complete({"cnn.method": "dl", "cnn.subspace_dim": 4, "cnn.ratio.*": 12,
                             "cnn.ratio.fire4.*": 4, "cnn.alpha": 1})
    comp = CNNEvaluator.compressor(config)
    assert comp.method == "dl" and comp.subspace_dim == 4 and comp.alpha == 1 and comp.c == 2.0
    assert comp.ratio_for("fire2.expand1x1") == 12 and comp.ratio_for("fire4.squeeze") == 4
    vq = space.complete({"cnn.method": "vq", "cnn.subspace_dim": 8, "cnn.ratio.*": 4,
                         "cnn.ratio.fire4.*": 8})
    assert "cnn.alpha" not in vq and CNNEvaluator.compressor(vq).c is None


def test_explore_refuses_bad_storage_and_missing_data_in_one_line(capsys, tmp_path):
    from hwcodesign.cli import main

    space = tmp_path / "s.yaml"
    space.write_text("name: t\ntrain: {cascade_depth: 2}\n"
                     f"data: {{train: {tmp_path / 'none.xml'}, validation: default}}\n")
    assert main(["explore", "--space", str(space), "--out", str(tmp_path / "o"),
                 "--storage", "nosuchdb://x/y", "--quiet"]) == 2
    assert "cannot open the study storage" in capsys.readouterr().err
    assert main(["explore", "--space", str(space), "--out", str(tmp_path / "o"),
                 "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "data.train" in err and "none.xml is not a file" in err
    assert not (tmp_path / "o" / "logs").exists()   # no worker was started


@pytest.mark.filterwarnings("ignore:Heartbeat of storage")  # ask() stands in for a worker
def test_a_trial_killed_before_its_first_heartbeat_is_failed_and_retried(tmp_path):
    import optuna

    from hwcodesign.explore.study import fail_stale, open_storage, trial_counts
    from hwcodesign.explore.trial import first_heartbeat

    storage = open_storage(f"sqlite:///{tmp_path / 's.db'}", heartbeat=1)
    study = optuna.create_study(storage=storage, study_name="s")
    lost = study.ask()           # RUNNING, and no heartbeat: Optuna alone never fails it
    lost.suggest_int("x", 0, 9)
    alive = study.ask()
    first_heartbeat(alive)                   # what the objective does first
    alive.set_user_attr("worker", "w0")      # reached the objective: heartbeats cover it
    fail_stale(study, grace_s=1e9)
    assert trial_counts(study)["running"] == 2      # younger than the grace period
    fail_stale(study, grace_s=0.0)
    states = {t.number: t.state.name for t in study.get_trials()}
    assert states[lost.number] == "FAIL" and states[alive.number] == "RUNNING"
    (retry,) = [t for t in study.get_trials() if t.state.name == "WAITING"]
    assert retry.system_attrs["failed_trial"] == lost.number
    assert retry.params == {"x": lost.params["x"]}


def test_the_objective_beats_before_it_writes_anything(tmp_path, monkeypatch):
    """Optuna's heartbeat thread beats for the first time while the objective already runs; a
    worker killed before that beat left a RUNNING trial with a ``worker`` attribute that no
    check failed (a --resume waited for it for ever).  The objective now beats first."""
    import sqlite3

    import optuna
    from optuna.storages import _heartbeat

    from hwcodesign.explore.study import open_storage
    from hwcodesign.explore.trial import make_objective

    # Optuna's own thread never beats here, as when the worker dies before it gets to run
    monkeypatch.setattr(_heartbeat.HeartbeatThread, "_record_heartbeat",
                        staticmethod(lambda *args: None))
    db = tmp_path / "s.db"
    study = optuna.create_study(storage=open_storage(f"sqlite:///{db}", heartbeat=1),
                                study_name="s")
    seen = {}

    class KilledWhileSampling:
        def sample(self, trial):
            with sqlite3.connect(db) as con:
                seen["beats"] = con.execute("SELECT trial_id FROM trial_heartbeats").fetchall()
            seen["worker"] = trial.user_attrs.get("worker")
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        study.optimize(make_objective(KilledWhileSampling(), None, label="w0"), n_trials=1)
    assert seen == {"beats": [(study.trials[0]._trial_id,)], "worker": "w0"}


def test_a_space_sets_the_codebook_fine_tuning_and_refuses_bad_values():
    from hwcodesign.explore.objectives import leaf_codebook_spec

    space = space_from_mapping({"name": "x", "kind": "ert", "leaf_codebook": {
        "method": ["vq", "dl"], "codewords": 16, "atoms": 8, "nonzeros": 2,
        "finetune_target": "trajectory", "finetune_codes": True, "finetune_ridge": 0.01,
        "finetune_jitter": 1}})
    dl = leaf_codebook_spec(space.complete({"leaf_codebook.method": "dl"}))
    vq = leaf_codebook_spec(space.complete({"leaf_codebook.method": "vq"}))
    assert (dl.finetune_target, dl.finetune_codes, dl.finetune_ridge, dl.finetune_jitter) \
        == ("trajectory", True, 0.01, 1)
    # the coefficients exist only for DL: a VQ trial leaves them out rather than failing
    assert (vq.method, vq.finetune_target, vq.finetune_codes) == ("vq", "trajectory", False)
    for key, value, words in (("finetune_codes", 1, "true or false"),
                              ("finetune_target", "labels", "trajectory"),
                              ("finetune_ridge", 0, "> 0")):
        with pytest.raises(ConfigError, match=f"leaf_codebook.{key}.*{words}"):
            space_from_mapping({"name": "x", "kind": "ert",
                                "leaf_codebook": {"method": "dl", key: value}})
