"""Distributed studies on a real PostgreSQL server (a throw-away cluster: ``postgres_db`` in
conftest.py): both URL forms open a study; four worker processes join one study as if on four
machines (each its own results folder, joined without the space file), one of them SIGKILLed
mid-trial and its trial retried after ``--resume``: every trial number once, no completed trial
lost, and the report equal to one made from an SQLite copy of the study."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

from spaces import tiny_ert_space, write_space
from test_explore_study import _wait_paused

PAUSED_WORKER = Path(__file__).with_name("paused_worker.py")


def _space_file(path: Path, faces: Path) -> Path:
    return write_space(path, tiny_ert_space(faces, name="dist", trials=6, seed=2))


def _explore(*args: str, wait: bool = True):
    cmd = [sys.executable, "-m", "hwcodesign", "explore", "--quiet", *args]
    if wait:
        return subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_both_postgresql_url_forms_open_one_study(postgres_db):
    import optuna

    from hwcodesign.explore.study import open_storage

    plain = postgres_db
    assert plain.startswith("postgresql://")   # SQLAlchemy 2 maps this form to psycopg 3
    study = optuna.create_study(storage=open_storage(plain), study_name="forms")
    study.optimize(lambda t: t.suggest_float("x", 0, 1), n_trials=2)
    explicit = plain.replace("postgresql://", "postgresql+psycopg2://", 1)
    again = optuna.load_study(study_name="forms", storage=open_storage(explicit))
    assert [t.params for t in again.get_trials()] == [t.params for t in study.get_trials()]


def test_four_machines_share_one_study_and_a_killed_one_is_retried(postgres_db, tmp_path,
                                                                   dlib_faces):
    import optuna

    from hwcodesign.explore.report import write_results
    from hwcodesign.explore.space import space_from_mapping
    from hwcodesign.explore.study import trial_counts

    url = postgres_db
    space = _space_file(tmp_path / "space.yaml", dlib_faces)
    made = _explore("--space", str(space), "--study", "dist", "--storage", url,
                    "--out", str(tmp_path / "m0"), "--workers", "0", "--heartbeat", "1")
    assert made.returncode == 0, made.stderr
    # machine 3: a worker that stops inside its second trial, then is SIGKILLed there
    paused = subprocess.Popen([sys.executable, str(PAUSED_WORKER), "2", "--storage", url,
                               "--study", "dist", "--worker", "0", "--out",
                               str(tmp_path / "m3"), "--heartbeat", "1", "--threads", "1"],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, start_new_session=True)
    # machines 0-2 join with --resume and no space file, each with its own folder
    others = [_explore("--resume", "--study", "dist", "--storage", url, "--out",
                       str(tmp_path / f"m{i}"), "--workers", "1", "--heartbeat", "1",
                       wait=False) for i in range(3)]
    try:
        _wait_paused(paused, 2)
        os.killpg(paused.pid, signal.SIGKILL)
        paused.communicate()
        storage = optuna.storages.RDBStorage(url)
        (killed,) = [t for t in optuna.load_study(study_name="dist", storage=storage)
                     .get_trials() if t.state.name == "RUNNING"
                     and t.user_attrs.get("worker", "").endswith(f":{paused.pid}:w0")]
        # machine 3 comes back
        resumed = _explore("--resume", "--study", "dist", "--storage", url, "--out",
                           str(tmp_path / "m3"), "--workers", "1", "--heartbeat", "1")
        assert resumed.returncode == 0, resumed.stderr
        for proc in others:
            _, err = proc.communicate(timeout=300)
            assert proc.returncode == 0, err
    finally:
        for proc in [paused, *others]:
            if proc.poll() is None:
                proc.kill()
    study = optuna.load_study(study_name="dist", storage=storage)
    trials = study.get_trials()
    assert sorted(t.number for t in trials) == list(range(len(trials)))  # each number once
    counts = trial_counts(study)
    assert counts["done"] == 6 and counts["running"] == counts["waiting"] == 0
    by_number = {t.number: t for t in trials}
    assert by_number[killed.number].state.name == "FAIL"
    (retry,) = [t for t in trials if t.system_attrs.get("failed_trial") == killed.number]
    assert retry.state.name == "COMPLETE" and retry.params == killed.params
    machines = {t.user_attrs["worker"].rsplit(":", 2)[1] for t in trials
                if t.state.name == "COMPLETE"}
    assert len(machines) >= 2                     # the work was shared
    for t in trials:                              # every model in its machine's folder
        if t.state.name == "COMPLETE" and "duplicate_of" not in t.user_attrs:
            assert Path(t.user_attrs["result"]["model_file"]).is_file()

    # the report of the server's study equals one made from an SQLite copy of it
    copy = f"sqlite:///{tmp_path / 'copy.db'}"
    optuna.copy_study(from_study_name="dist", from_storage=url, to_storage=copy)
    stored = space_from_mapping(study.user_attrs["space"], "study 'dist'")
    a = write_results(study, stored, tmp_path / "from_server")
    b = write_results(optuna.load_study(study_name="dist", storage=copy), stored,
                      tmp_path / "from_copy")
    for name in ("trials.json", "trials.csv", "pareto.csv", "report.md"):
        assert (a / name).read_text() == (b / name).read_text(), name
    assert json.loads((a / "trials.json").read_text())["study"] == "dist"
