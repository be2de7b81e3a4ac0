"""explore with real worker processes: two workers share one SQLite study, a worker killed
with SIGKILL mid-trial leaves its trial failed and retried on --resume without losing any
completed trial, the grid sampler covers its grid once, and export --from-study writes a
project that verify passes.

Where a test needs a worker at a given point (both workers inside a trial at once; a worker
killed mid-trial) the worker is ``paused_worker.py``: it stops before its K-th evaluation and
says so on stdout, and the test goes on from there: no sleep, no poll, no race."""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from hwcodesign.cli import main
from hwcodesign.data import load_imglab
from hwcodesign.verify.csim import BUILD_DIR


def _write_space(path: Path, faces: Path, **extra) -> Path:
    data = {"name": "proc", "kind": "ert", "target": "zcu104", "trials": 8,
            "sampler": "random", "seed": 3,
            "data": {"train": str(faces / "training_with_face_landmarks.xml"),
                     "validation": str(faces / "testing_with_face_landmarks.xml")},
            "budgets": ["latency_ms <= 1.0", "bram18 <= target"],
            "train": {"cascade_depth": [2, 3], "tree_depth": 2,
                      "num_trees_per_cascade_level": 8, "feature_pool_size": 40,
                      "oversampling_amount": 4, "num_test_splits": 4},
            "quant": {"leaf_bits": [8, 16]},
            "hls": {"trees_in_parallel": [1, 2, 4], "leaf_storage": ["bram", "ddr"]}}
    for k, v in extra.items():
        data[k] = {**data[k], **v} if isinstance(v, dict) and k in data else v
    path.write_text(yaml.safe_dump(data))
    return path


def _trials(out: Path, name: str):
    import optuna

    storage = optuna.storages.RDBStorage(f"sqlite:///{out / 'study.db'}")
    return optuna.load_study(study_name=name, storage=storage).get_trials()


def _explore(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hwcodesign", "explore", "--quiet", *args],
                          capture_output=True, text=True, timeout=240)


PAUSED_WORKER = Path(__file__).with_name("paused_worker.py")


def _paused_worker(pause_at: int, out: Path, study: str, worker: int = 0,
                   heartbeat: int = 5) -> subprocess.Popen:
    """A worker process of the study in ``out`` that stops before its ``pause_at``-th
    evaluation (``paused_worker.py``)."""
    from hwcodesign.explore.study import default_storage_url

    return subprocess.Popen([sys.executable, str(PAUSED_WORKER), str(pause_at), "--storage",
                             default_storage_url(out), "--study", study, "--worker",
                             str(worker), "--out", str(out), "--heartbeat", str(heartbeat),
                             "--threads", "1"],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def _wait_paused(proc: subprocess.Popen, pause_at: int, limit_s: float = 180) -> None:
    """Block until ``proc`` says it paused (the limit only turns a hang into a failure)."""
    ready, _, _ = select.select([proc.stdout], [], [], limit_s)
    line = proc.stdout.readline() if ready else ""
    if line.strip() != f"paused at {pause_at}":
        proc.kill()
        raise AssertionError(f"worker did not pause ({line!r}): {proc.stderr.read()[-2000:]}")


@pytest.fixture(scope="module")
def two_worker_study(tmp_path_factory, dlib_faces):
    """A study of 8 trials run by two worker processes, each held inside its first trial until
    the other is inside its own, so that both take part whatever their start-up times; then
    ``explore --resume --workers 0`` writes the results."""
    root = tmp_path_factory.mktemp("explore2")
    space = _write_space(root / "space.yaml", dlib_faces)
    out = root / "out"
    made = _explore("--space", str(space), "--out", str(out), "--workers", "0")
    assert made.returncode == 0, made.stderr
    workers = [_paused_worker(1, out, "proc", worker=i) for i in range(2)]
    try:
        for proc in workers:
            _wait_paused(proc, 1)
        for proc in workers:                    # both are inside a trial: let them go
            proc.stdin.write("go\n")
            proc.stdin.flush()
        for proc in workers:
            _, err = proc.communicate(timeout=240)
            assert proc.returncode == 0, err
    finally:
        for proc in workers:
            if proc.poll() is None:
                proc.kill()
    run = _explore("--out", str(out), "--resume", "--study", "proc", "--workers", "0")
    assert run.returncode == 0, run.stderr
    return out, run


def test_two_workers_share_one_study(two_worker_study):
    out, run = two_worker_study
    trials = _trials(out, "proc")
    done = [t for t in trials if t.state.name == "COMPLETE"]
    new = [t for t in done if "duplicate_of" not in t.user_attrs]
    # 8 distinct configurations (repeats are not counted); two workers may both start the last
    assert len({json.dumps(t.params, sort_keys=True) for t in done}) >= 8
    assert len(new) <= 9
    workers = {t.user_attrs["worker"] for t in done}
    assert len(workers) == 2, workers
    assert all(t.user_attrs["result"]["metrics"]["counts_match"] for t in done)
    records = json.loads((out / "results" / "trials.json").read_text())["trials"]
    assert sorted(r["number"] for r in records) == sorted(t.number for t in trials)
    # a configuration sampled twice is trained once: the repeat points to the first's model
    by_number = {t.number: t for t in done}
    for t in done:
        first = by_number[t.user_attrs.get("duplicate_of", t.number)]
        assert t.user_attrs["result"]["model_file"] == os.fspath(
            out / "models" / f"trial_{first.number:05d}.dat")
        assert Path(t.user_attrs["result"]["model_file"]).is_file()
    assert f"{len(done)} completed" in run.stdout


def test_export_best_from_study_then_verify(two_worker_study, tmp_path, capsys):
    from hwcodesign.explore.report import best_record, load_results
    from hwcodesign.explore.space import space_from_mapping

    out, _ = two_worker_study
    data = load_results(out)
    best = best_record(data["trials"], space_from_mapping(data["space"]))
    proj = tmp_path / "proj"
    assert main(["export", "--from-study", str(out), "--trial", "best",
                 "--out", str(proj)]) == 0
    assert f"trial {best['number']}" in capsys.readouterr().out
    config = yaml.safe_load((proj / "hwcodesign.yaml").read_text())
    assert config["design"]["trees_in_parallel"] == best["params"]["hls.trees_in_parallel"]
    assert config["estimate"]["latency_ms"] == pytest.approx(best["metrics"]["latency_ms"],
                                                             rel=1e-12)
    assert config["budgets"] == {"latency_ms": 1.0}        # the study's, for verify
    assert main(["verify", str(proj)]) == 0
    text = capsys.readouterr().out
    assert "result: all checks passed" in text and "budget 1 ms" in text
    # a tighter budget than the trial's latency fails, given or recorded
    tight = best["metrics"]["latency_ms"] / 2
    assert main(["verify", str(proj), "--latency-budget-ms", str(tight)]) == 1
    config["budgets"]["latency_ms"] = tight
    (proj / "hwcodesign.yaml").write_text(yaml.safe_dump(config, sort_keys=False))
    assert main(["verify", str(proj)]) == 1
    capsys.readouterr()
    # a trial that is not complete, or not there, is refused with its number
    assert main(["export", "--from-study", str(out), "--trial", "999",
                 "--out", str(tmp_path / "p2")]) == 2
    assert "no trial 999" in capsys.readouterr().err
    # 'export study' is the same export as --from-study, byte for byte
    again = tmp_path / "again"
    assert main(["export", "study", str(out), "--trial", "best", "--out", str(again)]) == 0
    capsys.readouterr()
    exported = [p for p in proj.rglob("*") if p.is_file()
                and p.relative_to(proj).parts[0] != BUILD_DIR]        # verify's build, above
    assert len(exported) > 5
    for path in exported:
        if path.name not in ("hwcodesign.yaml", "explore_trial.json"):
            assert (again / path.relative_to(proj)).read_bytes() == path.read_bytes(), path
    assert main(["export", "--from-study", str(out), "study", str(out), "--out",
                 str(again)]) == 2
    assert "not both" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:      # after the kind, argparse refuses it
        main(["export", "study", str(out), "--out", str(again), "--from-study", str(out)])
    assert exc.value.code == 2 and "--from-study" in capsys.readouterr().err


def test_kill9_mid_trial_then_resume_keeps_completed_trials(tmp_path, dlib_faces):
    # the grid makes every trial different (none is a reused duplicate)
    space = _write_space(tmp_path / "space.yaml", dlib_faces, name="crash", trials=4,
                         sampler="grid", quant={"leaf_bits": [8, 12, 16]},
                         hls={"trees_in_parallel": [1, 2, 3], "leaf_storage": "bram"})
    out = tmp_path / "out"
    made = _explore("--space", str(space), "--out", str(out), "--workers", "0",
                    "--heartbeat", "1")
    assert made.returncode == 0, made.stderr
    proc = _paused_worker(2, out, "crash", heartbeat=1)  # one trial done, the next running
    try:
        _wait_paused(proc, 2)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
    trials = _trials(out, "crash")
    (killed,) = [t.number for t in trials if t.state.name == "RUNNING"]
    before = {t.number: t.values for t in trials if t.state.name == "COMPLETE"}
    assert len(before) == 1

    run = _explore("--out", str(out), "--resume", "--study", "crash", "--heartbeat", "1",
                   "--workers", "1", "--threads", "1")
    assert run.returncode == 0, run.stderr
    after = _trials(out, "crash")
    by_number = {t.number: t for t in after}
    assert by_number[killed].state.name == "FAIL" and "error" not in by_number[killed].user_attrs
    retries = [t for t in after if t.system_attrs.get("failed_trial") == killed]
    assert len(retries) == 1 and retries[0].state.name == "COMPLETE"
    # killed after sampling: the retry keeps every parameter the killed trial had chosen
    assert by_number[killed].params == retries[0].params
    for number, values in before.items():          # nothing completed was lost or redone
        assert by_number[number].state.name == "COMPLETE" and by_number[number].values == values
    assert sum(t.state.name == "COMPLETE" for t in after) == 4
    assert "lost to killed workers" in run.stdout and "1 lost" in run.stdout
    assert (out / "results" / "report.md").is_file()


def test_grid_sampler_covers_the_grid_once(tmp_path, dlib_faces):
    from hwcodesign.explore.space import load_space
    from hwcodesign.explore.study import default_storage_url, open_study, run_worker

    space = load_space(_write_space(tmp_path / "g.yaml", dlib_faces, name="grid",
                                    sampler="grid", trials=100,
                                    train={"num_trees_per_cascade_level": 4},
                                    hls={"trees_in_parallel": [1, 8],
                                         "leaf_storage": "bram"},
                                    quant={"leaf_bits": 8}))
    study, space = open_study(space, default_storage_url(tmp_path), None)
    run_worker(study, space, out_dir=None)
    trials = study.get_trials()
    combos = sorted((t.params["train.cascade_depth"], t.params["hls.trees_in_parallel"])
                    for t in trials)
    assert combos == [(2, 1), (2, 8), (3, 1), (3, 8)]
    # 8 lanes for 4 trees is refused, recorded on the trial, and counts as finished
    for t in trials:
        if t.params["hls.trees_in_parallel"] == 8:
            assert t.state.name == "FAIL" and "trees_in_parallel = 8" in t.user_attrs["error"]
        else:
            assert t.state.name == "COMPLETE"


def test_a_different_space_for_an_existing_study_is_refused(two_worker_study, tmp_path,
                                                           dlib_faces):
    out, _ = two_worker_study
    other = _write_space(tmp_path / "o.yaml", dlib_faces, quant={"leaf_bits": [6, 8]})
    run = _explore("--space", str(other), "--out", str(out), "--workers", "0")
    assert run.returncode == 2 and "different search space" in run.stderr
    run = _explore("--resume", "--study", "nope", "--out", str(out), "--workers", "0")
    assert run.returncode == 2 and "no study 'nope'" in run.stderr


def test_a_configuration_measured_before_is_reused_not_retrained(tmp_path, dlib_faces):
    from hwcodesign.explore.space import load_space
    from hwcodesign.explore.study import default_storage_url, open_study, run_worker

    space = load_space(_write_space(tmp_path / "d.yaml", dlib_faces, name="dup", trials=5,
                                    train={"cascade_depth": [2, 3]}, quant={"leaf_bits": 8},
                                    hls={"trees_in_parallel": 1, "leaf_storage": "bram"}))
    study, space = open_study(space, default_storage_url(tmp_path), None)
    for _ in range(2):  # the same configuration twice in a row, then the sampler's
        study.enqueue_trial({"train.cascade_depth": 2})
    run_worker(study, space, out_dir=tmp_path)
    trials = study.get_trials()
    assert len(trials) >= 3 and all(t.state.name == "COMPLETE" for t in trials)
    assert trials[1].user_attrs["duplicate_of"] == trials[0].number
    firsts = {t.params["train.cascade_depth"]: t for t in trials
              if "duplicate_of" not in t.user_attrs}
    seen = {t.params["train.cascade_depth"] for t in trials}
    assert sorted(firsts) == sorted(seen) == [2, 3]   # 2 configurations: each trained once
    assert len(list((tmp_path / "models").iterdir())) == len(seen)
    # repeats do not count toward the 5 trials: the study stops once both are measured
    assert "every one of the space's 2 configurations" in study.user_attrs["stopped_early"]
    for t in trials:
        twin = firsts[t.params["train.cascade_depth"]]
        assert t.values == twin.values and t.constraints == twin.constraints
        if t is not twin:
            assert t.user_attrs["duplicate_of"] == twin.number


def test_the_default_command_runs_the_bundled_space_on_the_shared_faces(tmp_path, dlib_faces):
    """The README's main job (one trial): on the distilled default data when the shared
    videos are there (built once, cached), else on dlib's example faces."""
    env = {k: v for k, v in os.environ.items() if k != "HWCODESIGN_DATA"}
    env["HWCODESIGN_SHARED_DATA"] = str(dlib_faces.parent)
    out = tmp_path / "default"
    run = subprocess.run([sys.executable, "-m", "hwcodesign", "explore", "--quiet",
                          "--out", str(out), "--trials", "1", "--workers", "1"],
                         capture_output=True, text=True, timeout=900, env=env)
    assert run.returncode == 0, run.stderr
    assert "1 completed" in run.stdout and "within budgets: trial 0" in run.stdout
    records = json.loads((out / "results" / "trials.json").read_text())
    assert records["study"] == "ert-default" and records["space"]["target"] == "zcu104"
    (trial,) = records["trials"]
    note = json.loads((out / "data.json").read_text())
    faces = sum(len(load_imglab(x)) for x in note["xmls"]["validation"])
    assert trial["metrics"]["validation_faces"] == faces and trial["metrics"]["counts_match"]
    distilled = (dlib_faces.parent / "videos").is_dir()
    assert ("held-out" in note["description"]["validation"]) == distilled
    assert faces > 25 if distilled else faces == 25
    report = (out / "results" / "report.md").read_text()
    assert "## Pareto set" in report and "- data: train " in report


def test_every_worker_walks_one_grid_order(tmp_path, dlib_faces):
    # the grid ids a trial records index the sampler's shuffled grid: workers with their own
    # seeds (other processes, --resume) must still share that order
    import optuna

    from hwcodesign.explore.space import load_space
    from hwcodesign.explore.study import make_sampler

    space = load_space(_write_space(tmp_path / "g.yaml", dlib_faces, name="grid",
                                    sampler="grid", quant={"leaf_bits": [8, 12, 16]},
                                    hls={"trees_in_parallel": [1, 2, 3]}))
    orders = []
    for worker, seed in ((0, None), (1, None), (0, 12345)):
        study = optuna.create_study(sampler=make_sampler(space, worker, seed),
                                    directions=space.directions())
        picks = []
        for _ in range(5):
            trial = study.ask()
            picks.append(tuple(sorted(space.sample(trial).items())))
            study.tell(trial, [0.0] * len(space.directions()))
        orders.append(picks)
    assert orders[0] == orders[1] == orders[2]
    assert len(set(orders[0])) == 5


def test_a_trial_beyond_the_target_is_surplus_unless_it_is_a_retry():
    import optuna

    from hwcodesign.explore.study import is_surplus, trial_counts

    study = optuna.create_study()
    for _ in range(2):
        trial = study.ask()
        trial.set_user_attr("config", {"x": trial.number})
        study.tell(trial, 1.0)
    running = study.ask()                       # number 2, still running
    late = study.ask()                          # number 3: asked at the same moment
    assert not is_surplus(study, running.number, 3)
    assert is_surplus(study, late.number, 3)
    assert not is_surplus(study, late.number, 4)
    # a stale trial due for a retry holds its place until the retry is queued
    study.tell(running, state=optuna.trial.TrialState.FAIL)
    assert trial_counts(study)["retrying"] == 1
    assert is_surplus(study, late.number, 3)
    study.add_trial(optuna.create_trial(state=optuna.trial.TrialState.WAITING,
                                        system_attrs={"failed_trial": running.number,
                                                      "retry_history": [running.number]}))
    assert trial_counts(study)["retrying"] == 0
    (retry,) = study.get_trials(states=(optuna.trial.TrialState.WAITING,))
    assert not is_surplus(study, retry.number, 3)
