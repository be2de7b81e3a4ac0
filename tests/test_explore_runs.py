"""explore's samplers and storages: NSGA-II and TPE run multi-objective studies with the budgets
as constraints and repeat themselves for a seed; a ``journal:`` storage holds a whole study;
running explore again in the same folder continues its study instead of starting over."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from spaces import tiny_ert_space, write_space


def _space_file(path: Path, faces: Path, **extra) -> Path:
    return write_space(path, tiny_ert_space(faces, **{"name": "runs", "trials": 4, "seed": 5,
                                                      **extra}))


def _explore(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hwcodesign", "explore", "--quiet", *args],
                          capture_output=True, text=True, timeout=240)


def _run_in_process(space_path: Path, db: Path):
    """Create the study in ``db`` and run one worker on it here; its trials."""
    from hwcodesign.explore.space import load_space
    from hwcodesign.explore.study import open_study, run_worker

    study, space = open_study(load_space(space_path), f"sqlite:///{db}", None)
    run_worker(study, space, out_dir=None)
    return study, space


@pytest.mark.parametrize("sampler,cls", [("nsga2", "NSGAIISampler"), ("tpe", "TPESampler")])
def test_multi_objective_samplers_use_the_budgets_and_repeat_for_a_seed(tmp_path, dlib_faces,
                                                                       sampler, cls):
    # 12 trials: NSGA-II (population 4) breeds two generations, TPE leaves its 10 random
    # start-up trials for 2 of its own
    path = _space_file(tmp_path / "s.yaml", dlib_faces, sampler=sampler, trials=12)
    study, space = _run_in_process(path, tmp_path / "a.db")
    assert type(study.sampler).__name__ == cls
    from hwcodesign.explore.study import trial_counts

    trials = study.get_trials()
    # 12 distinct configurations; the samplers' repeats of measured ones are not counted
    assert trial_counts(study)["done"] == 12 and len(trials) >= 12
    assert all(t.state.name == "COMPLETE" for t in trials)
    assert len(study.directions) == len(space.objectives) == 3
    for t in trials:  # each budget and "fits the target", as the samplers' constraints
        assert sorted(t.constraints) == sorted([b.text for b in space.budgets] + ["fits target"])
        assert (max(t.constraints.values()) <= 0) == t.user_attrs["result"]["feasible"]
    assert study.best_trials
    if sampler == "nsga2":
        generations = {t.system_attrs["NSGAIISampler:generation"] for t in trials}
        assert {0, 1, 2} <= generations
    again, _ = _run_in_process(path, tmp_path / "b.db")
    assert [t.params for t in again.get_trials()] == [t.params for t in trials]
    other = _space_file(tmp_path / "o.yaml", dlib_faces, sampler=sampler, trials=4, seed=6)
    changed, _ = _run_in_process(other, tmp_path / "c.db")    # another seed, other points
    assert [t.params for t in changed.get_trials()] != [t.params for t in trials[:4]]


def test_a_journal_storage_holds_the_whole_study(tmp_path, dlib_faces):
    import optuna
    from optuna.storages.journal import JournalFileBackend

    space = _space_file(tmp_path / "s.yaml", dlib_faces, trials=3)
    out, journal = tmp_path / "out", tmp_path / "journal" / "study.log"
    run = _explore("--space", str(space), "--out", str(out), "--workers", "1",
                   "--storage", f"journal:{journal}")
    assert run.returncode == 0, run.stderr
    assert "3 completed" in run.stdout
    assert journal.is_file() and not (out / "study.db").exists()
    storage = optuna.storages.JournalStorage(JournalFileBackend(str(journal)))
    trials = optuna.load_study(study_name="runs", storage=storage).get_trials()
    assert [t.state.name for t in trials] == ["COMPLETE"] * 3
    records = json.loads((out / "results" / "trials.json").read_text())["trials"]
    assert [r["number"] for r in records] == [t.number for t in trials]
    assert [r["metrics"]["nme_fixed"] for r in records] == [
        t.user_attrs["result"]["metrics"]["nme_fixed"] for t in trials]


def test_running_explore_again_continues_the_study(tmp_path, dlib_faces):
    from test_explore_study import _trials

    space = _space_file(tmp_path / "s.yaml", dlib_faces, trials=4)
    out = tmp_path / "out"
    first = _explore("--space", str(space), "--out", str(out), "--workers", "1",
                     "--trials", "2")
    assert first.returncode == 0 and "2 completed" in first.stdout, first.stderr
    before = {t.number: (t.params, t.values) for t in _trials(out, "runs")}
    assert len(before) == 2
    again = _explore("--space", str(space), "--out", str(out), "--workers", "1",
                     "--trials", "4")
    assert again.returncode == 0 and "4 completed" in again.stdout, again.stderr
    after = {t.number: (t.params, t.values) for t in _trials(out, "runs")}
    assert len(after) == 4 and all(after[n] == before[n] for n in before)
    # the study keeps its target of 4 trials: a third run adds none and redoes none
    third = _explore("--space", str(space), "--out", str(out), "--workers", "1")
    assert third.returncode == 0 and "4 completed" in third.stdout, third.stderr
    assert {t.number: (t.params, t.values) for t in _trials(out, "runs")} == after
    records = json.loads((out / "results" / "trials.json").read_text())["trials"]
    assert sorted(r["number"] for r in records) == sorted(after)
