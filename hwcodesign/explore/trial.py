"""The Optuna objective: sample a configuration, evaluate it, record everything on the trial.

User attributes of every trial: ``config`` (every parameter, fixed ones included),
``worker``, and then either ``error`` (a configuration the toolchain refuses, e.g. more tree
lanes than trees, or an internal error, then with its ``traceback``: the trial FAILs, counts as
finished and the exploration goes on) or ``result``: ``metrics``,
``timings``, ``constraints`` (Optuna's: <= 0 met, one per budget plus "fits the target"),
``feasible``, ``violations`` and ``model_file`` (the trained model under ``<out>/models/``).
A configuration that an earlier completed trial already measured is not trained again: the
trial takes that result and records ``duplicate_of`` (its number).
"""

from __future__ import annotations

import math
import os
from pathlib import Path

from ..errors import HwcodesignError
from .space import SearchSpace


def budget_check(space: SearchSpace, metrics: dict, capacity: dict | None) -> tuple[list, list]:
    """(constraint values, violated budget texts) of a trial's metrics."""
    capacity = capacity or {}
    constraints, violated = [], []
    for b in space.budgets:
        value = float(metrics[b.metric])
        constraints.append(b.violation(value, capacity))
        if not b.met(value, capacity):
            violated.append(b.text)
    if space.kind == "ert":
        constraints.append(float(metrics["max_utilization"]) - 1.0)
        if not metrics["fits_target"]:
            violated.append(f"fits {space.target}")
    return constraints, violated


def model_path(out_dir, number: int, kind: str) -> Path:
    """Where a trial's model is kept: ``<out>/models/trial_<number>.dat`` (ERT)."""
    return Path(out_dir) / "models" / f"trial_{number:05d}.{'dat' if kind == 'ert' else 'json'}"


def _plain(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if hasattr(value, "item"):
        return value.item()
    return value


def _completed_twin(trial, config: dict):
    """A completed trial of the same study with exactly this configuration, or None."""
    import optuna

    done = trial.study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
    for t in done:
        if t.user_attrs.get("config") == config and "result" in t.user_attrs:
            return t
    return None


def first_heartbeat(trial) -> None:
    """Record the trial's heartbeat now, before the objective writes anything (storages with
    heartbeats only).  Optuna's heartbeat thread records its first beat while the objective
    already runs; a worker killed before that beat leaves a RUNNING trial that Optuna never
    fails.  With this beat first, every trial that has a ``worker`` attribute has a heartbeat,
    and :func:`~hwcodesign.explore.study.fail_stale` fails the others."""
    storage = getattr(trial.study, "_storage", None)  # Optuna keeps the storage private
    interval = getattr(storage, "get_heartbeat_interval", lambda: None)()
    if interval is not None:
        storage.record_heartbeat(trial._trial_id)


def make_objective(space: SearchSpace, evaluator, *, out_dir=None, label: str = "",
                   surplus=None):
    """The objective function of a worker (returns the space's objective values).
    ``surplus(study, number)``: whether a trial is one too many for the study's target
    (:func:`~hwcodesign.explore.study.is_surplus`); such a trial is pruned before any work,
    with the user attribute ``surplus``."""

    def objective(trial):
        first_heartbeat(trial)
        trial.set_user_attr("worker", label)
        if surplus is not None and surplus(trial.study, trial.number):
            import optuna

            trial.set_user_attr("surplus", True)
            raise optuna.TrialPruned("the study's target is reached by earlier trials")
        config = space.sample(trial)
        trial.set_user_attr("config", config)
        twin = _completed_twin(trial, config)
        if twin is not None:  # samplers re-propose points of a discrete space: reuse them
            trial.set_user_attr("duplicate_of", twin.number)
            trial.set_user_attr("result", twin.user_attrs["result"])
            for name, value in twin.constraints.items():
                trial.set_constraint(name, value)
            return tuple(twin.values)
        try:
            outcome = evaluator.evaluate(config)
        except HwcodesignError as exc:
            trial.set_user_attr("error", f"{type(exc).__name__}: {exc}")
            raise
        except Exception as exc:  # a bug must not stop a long exploration: record, go on
            import traceback

            trial.set_user_attr("error", f"internal error {type(exc).__name__}: {exc}")
            trial.set_user_attr("traceback", traceback.format_exc()[-4000:])
            raise HwcodesignError(f"trial {trial.number}: internal error "
                                  f"{type(exc).__name__}: {exc}") from exc
        metrics = {k: _plain(v) for k, v in outcome.metrics.items()}
        constraints, violated = budget_check(space, metrics,
                                             outcome.artifacts.get("capacity"))
        result = {"metrics": metrics,
                  "timings": {k: round(v, 6) for k, v in outcome.timings.items()},
                  "constraints": constraints, "feasible": not violated,
                  "violations": violated, "model_file": None}
        if out_dir is not None and space.kind == "ert":
            from ..ert import save_dat

            path = model_path(out_dir, trial.number, "ert")
            path.parent.mkdir(parents=True, exist_ok=True)
            save_dat(outcome.artifacts["model"], path)
            result["model_file"] = os.fspath(path)
        trial.set_user_attr("result", result)  # one write: SQLite commits are the slow part
        names = [b.text for b in space.budgets] + (["fits target"] if space.kind == "ert"
                                                   else [])
        for name, value in zip(names, constraints):  # the samplers prefer feasible trials
            trial.set_constraint(name, value)
        values = []
        for name in space.objectives:
            v = metrics[name]
            values.append(float("nan") if v is None else float(v))
        return tuple(values)

    return objective
