"""Issue 17, exploration that does not waste or hang: samplers seeded per process and worker,
repeated configurations not counted toward the target, a study that stops early says so, and
``journal:`` storage with heartbeats (a killed trial there is failed and retried, not waited
for) and with its path checked."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest

from hwcodesign.cli import main
from hwcodesign.errors import ConfigError
from hwcodesign.explore.space import space_from_mapping


def _space(**extra) -> dict:
    base = {"name": "rely", "kind": "ert", "trials": 6, "sampler": "random", "seed": 1,
            "train": {"cascade_depth": [1, 2, 3, 4, 5, 6, 7, 8], "tree_depth": [1, 2, 3, 4],
                      "num_trees_per_cascade_level": [2, 3, 4, 5, 6, 7, 8, 9]},
            "quant": {"leaf_bits": [8, 10, 12, 14, 16]},
            "hls": {"trees_in_parallel": 1, "leaf_storage": "bram"}}
    base.update(extra)
    return base


class _Instant:
    """An evaluator that measures nothing: every configuration 'costs' its cascade depth."""

    def evaluate(self, config):
        from hwcodesign.explore.objectives import TrialOutcome

        depth = config["train.cascade_depth"]
        return TrialOutcome({"nme_fixed": 1.0 / depth, "latency_ms": 0.1 * depth,
                             "bram18": depth, "model_bytes": 100 * depth, "fits_target": True,
                             "max_utilization": 0.1},
                            {"train": 0.0}, {"capacity": {"bram18": 100}})


@pytest.fixture
def instant(monkeypatch):
    from hwcodesign.explore import objectives

    monkeypatch.setattr(objectives, "make_evaluator", lambda space, threads=1: _Instant())


_JOIN = """
import json, sys
from hwcodesign.explore.study import open_study
study, space = open_study(None, sys.argv[1], "rely", resume=True, worker=0)
trial = study.ask()
print(json.dumps(space.sample(trial), sort_keys=True))
"""


def test_worker_0_of_two_processes_draws_different_points(tmp_path):
    """Two processes joining one study as worker 0 (two machines) drew the same points:
    2 processes x 2 workers made 31 distinct configurations in 60 trials."""
    from hwcodesign.explore.study import open_study, sampler_seed

    url = f"sqlite:///{tmp_path / 's.db'}"
    open_study(space_from_mapping(_space()), url, None)
    firsts = [subprocess.run([sys.executable, "-c", _JOIN, url], capture_output=True,
                             text=True, timeout=120, check=True).stdout for _ in range(2)]
    assert firsts[0] != firsts[1], firsts          # of 1,280 configurations
    assert sampler_seed(1, 0, True) == 1 and sampler_seed(1, 1, True) == 1 + 7919
    assert sampler_seed(1, 0, False) != sampler_seed(1, 0, True)


def test_repeats_are_not_counted_and_an_exhausted_space_stops_early(tmp_path, instant):
    from hwcodesign.explore.report import write_results
    from hwcodesign.explore.study import STOPPED_ATTR, open_study, run_worker, trial_counts

    small = _space(trials=10, train={"cascade_depth": [1, 2, 3], "tree_depth": 1},
                   quant={"leaf_bits": 8})
    study, space = open_study(space_from_mapping(small), f"sqlite:///{tmp_path / 's.db'}",
                              None)
    run_worker(study, space, out_dir=None)
    counts = trial_counts(study)
    configs = [t.user_attrs["config"]["train.cascade_depth"] for t in study.get_trials()]
    assert sorted(set(configs)) == [1, 2, 3] and counts["done"] == 3
    assert counts["repeat"] == len(configs) - 3 and counts["complete"] == len(configs)
    assert "every one of the space's 3 configurations" in study.user_attrs[STOPPED_ATTR]
    report = (write_results(study, space, tmp_path) / "report.md").read_text()
    assert "stopped early: every one of the space's 3 configurations is measured (3 of the " \
           "target 10)" in report


def test_a_sampler_that_only_repeats_stops_after_the_limit(tmp_path, instant, monkeypatch):
    from hwcodesign.explore import study as study_mod

    monkeypatch.setattr(study_mod, "REPEAT_LIMIT", 5)
    monkeypatch.setattr(study_mod, "space_size", lambda space: None)  # as if continuous
    small = _space(trials=10, train={"cascade_depth": [1, 2], "tree_depth": 1},
                   quant={"leaf_bits": 8})
    study, space = study_mod.open_study(space_from_mapping(small),
                                        f"sqlite:///{tmp_path / 's.db'}", None)
    study_mod.run_worker(study, space, out_dir=None)
    counts = study_mod.trial_counts(study)
    assert counts["done"] == 2 and counts["streak"] == 5
    assert "only measured configurations in the last 5" in study.user_attrs["stopped_early"]


def test_the_target_counts_distinct_configurations(tmp_path, instant):
    from hwcodesign.explore.study import open_study, run_worker, trial_counts

    study, space = open_study(space_from_mapping(_space(trials=12)),
                              f"sqlite:///{tmp_path / 's.db'}", None)
    run_worker(study, space, out_dir=None)
    keys = {json.dumps(t.user_attrs["config"], sort_keys=True) for t in study.get_trials()}
    assert len(keys) == 12 == trial_counts(study)["done"]


# ----------------------------------------------------------------------------- journal
@pytest.mark.parametrize("make,words", [
    (lambda p: "/dev/null", "not a regular file"),
    (lambda p: str(p), "is a folder"),
    (lambda p: (p / "notes.txt").write_text("my notes\n") and str(p / "notes.txt"),
     "not an Optuna journal"),
])
def test_journal_paths_that_are_not_journals_are_refused(tmp_path, make, words):
    from hwcodesign.explore.study import open_storage

    path = make(tmp_path)
    with pytest.raises(ConfigError, match=words):
        open_storage(f"journal:{path}")
    if path.endswith("notes.txt"):  # nothing was appended to someone else's file
        assert (tmp_path / "notes.txt").read_text() == "my notes\n"


def test_journal_paths_refused_on_the_command_line(tmp_path, capsys):
    space = tmp_path / "s.yaml"
    space.write_text(json.dumps(_space()))
    for path in ("/dev/null", str(tmp_path)):
        assert main(["explore", "--space", str(space), "--out", str(tmp_path / "o"),
                     "--storage", f"journal:{path}", "--workers", "0", "--quiet"]) == 2
        err = capsys.readouterr().err
        assert err.startswith("hwcodesign: error: --storage journal:") and len(
            err.strip().splitlines()) == 1


@pytest.mark.filterwarnings("ignore:Heartbeat of storage")
def test_a_killed_trial_in_a_journal_is_failed_and_retried(tmp_path):
    """--resume on journal: storage waited for ever for a RUNNING trial whose worker was
    killed: the journal had no heartbeats."""
    import optuna

    from hwcodesign.explore.study import fail_stale, open_storage, trial_counts
    from hwcodesign.explore.trial import first_heartbeat

    url = f"journal:{tmp_path / 'j.log'}"
    study = optuna.create_study(storage=open_storage(url, heartbeat=1), study_name="j")
    lost = study.ask()
    lost.suggest_int("x", 0, 9)
    first_heartbeat(lost)
    lost.set_user_attr("worker", "w0")  # reached the objective, then was killed
    time.sleep(3.5)                     # more than 3 heartbeats of silence
    again = optuna.load_study(study_name="j", storage=open_storage(url, heartbeat=1))
    fail_stale(again, grace_s=3)
    states = {t.number: t.state.name for t in again.get_trials()}
    assert states[lost.number] == "FAIL"
    (retry,) = [t for t in again.get_trials() if t.state.name == "WAITING"]
    assert retry.params == lost.params and retry.system_attrs["failed_trial"] == lost.number
    assert trial_counts(again)["running"] == 0
