"""The Optuna side of an exploration: storage, sampler, study, workers and their loop.

- **Storage**: an embedded SQLite file (``<out>/study.db``) by default; any Optuna RDB URL
  (``postgresql://...``, ``mysql://...``, ``sqlite:///...``) or ``journal:PATH`` (a journal
  file) otherwise, so that ``hwcodesign explore --study NAME --storage URL`` on several
  machines works on one study.  The search space is stored in the study (user attribute
  ``space``), so a machine joining with ``--resume`` needs no space file.
- **Crash safety** (RDB storages): running trials send a heartbeat every ``heartbeat`` seconds;
  a trial whose heartbeat is older than ``3 * heartbeat`` is failed by the next worker that
  looks, and :class:`~optuna.storages.RetryHeartbeatStaleTrialCallback` queues a copy with the
  same parameters (system attribute ``failed_trial`` = the original's number); a trial killed
  before its first heartbeat is caught by :func:`fail_stale`.  Completed trials are in the
  database and are never redone.  Journal storages get the same heartbeats
  (:mod:`.journal`).
- **Workers** are real processes (``python -m hwcodesign.cli.explore_worker``); each loops
  until the study holds ``trials`` finished configurations (completed, or failed with a
  recorded error such as a design the model cannot have) and no retry is waiting.  A trial that
  repeats a configuration an earlier trial finished is not counted (:func:`trial_counts`); a
  study stops early, saying why in its user attribute ``stopped_early``, once every
  configuration of a finite space is measured or the sampler proposed only measured ones
  :data:`REPEAT_LIMIT` times in a row.
- **Samplers**: ``grid`` (every combination of the varied dimensions), ``random``, ``nsga2``
  and ``tpe``, both multi-objective; the budgets reach them as trial constraints
  (``Trial.set_constraint``, <= 0 met).  Seeds: :func:`sampler_seed`.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

from ..errors import ConfigError, HwcodesignError
from .space import SearchSpace, space_from_mapping

DEFAULT_HEARTBEAT_S = 5
SPACE_ATTR = "space"
STOPPED_ATTR = "stopped_early"
#: consecutive trials repeating measured configurations after which a study stops early
REPEAT_LIMIT = 50
#: retries of a stale trial (a killed worker's), and how long after it failed its retry
#: counts as due (a worker killed between the two leaves none: the study must not wait for it)
MAX_RETRY = 3
RETRY_DUE_S = 30.0


def _optuna():
    import optuna

    # a refused configuration is recorded on its trial; Optuna's own traceback is noise
    optuna.logging.set_verbosity(optuna.logging.ERROR)
    import warnings

    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    return optuna


def default_storage_url(out_dir: str | os.PathLike) -> str:
    """The embedded SQLite file of a results folder."""
    return f"sqlite:///{Path(out_dir).resolve() / 'study.db'}"


def open_storage(url: str, heartbeat: int = DEFAULT_HEARTBEAT_S):
    """An Optuna storage for ``url`` (see the module notes); ConfigError if it cannot open."""
    optuna = _optuna()
    if isinstance(heartbeat, bool) or not isinstance(heartbeat, int) or heartbeat < 1:
        raise ConfigError(f"--heartbeat must be a whole number of seconds >= 1, got "
                          f"{heartbeat!r}")
    from optuna.storages import RetryHeartbeatStaleTrialCallback

    retry = RetryHeartbeatStaleTrialCallback(max_retry=MAX_RETRY)
    if url.startswith("journal:"):
        from .journal import HeartbeatJournalStorage, journal_path

        return HeartbeatJournalStorage(journal_path(url), heartbeat, 3 * heartbeat, retry)
    kwargs = {}
    if url.startswith("sqlite:"):
        kwargs = {"connect_args": {"timeout": 120}}
        db = url[len("sqlite:///"):]
        if db and db != ":memory:":
            Path(db).parent.mkdir(parents=True, exist_ok=True)
    try:
        storage = optuna.storages.RDBStorage(
            url, engine_kwargs=kwargs, heartbeat_interval=heartbeat,
            grace_period=3 * heartbeat, heartbeat_stale_trial_callback=retry)
    except Exception as exc:  # sqlalchemy: bad URL, missing driver, unreachable server
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConfigError(f"--storage {url!r}: cannot open the study storage ({first})") \
            from None
    if url.startswith("sqlite:"):
        _sqlite_wal(storage.engine)
    return storage


def _sqlite_wal(engine) -> None:
    """Write-ahead log with ``synchronous=NORMAL``: a commit no longer waits for two fsyncs
    (they dominated a small trial), and a killed process still loses no committed trial (only
    a power cut can drop the last commits)."""
    from sqlalchemy import event

    def pragmas(dbapi_conn, _record):
        cur = dbapi_conn.cursor()
        cur.execute("PRAGMA journal_mode=WAL")
        cur.execute("PRAGMA synchronous=NORMAL")
        cur.close()

    event.listen(engine, "connect", pragmas)
    engine.dispose()  # connections opened before the listener get the pragmas on reconnect


def sampler_seed(space_seed: int, worker: int, primary: bool) -> int:
    """The sampler seed of worker ``worker`` of this process.

    ``primary``: the workers started by the process that created the study get
    ``space_seed + 7919 * worker`` (a fresh study repeats for its seed).  Any other worker
    (another machine or process joining the study, ``--resume``) mixes the host name and
    process id in: two processes' worker 0 drew the same points before."""
    if primary:
        return space_seed + 7919 * worker
    key = f"{space_seed}:{socket.gethostname()}:{os.getpid()}:{worker}".encode()
    return int.from_bytes(hashlib.sha256(key).digest()[:4], "little") & 0x7FFF_FFFF


def make_sampler(space: SearchSpace, worker: int = 0, seed: int | None = None):
    """The space's sampler, seeded with ``seed`` (default: ``space.seed + 7919 * worker``);
    the grid sampler always with ``space.seed``: its seed only shuffles the grid, and the grid
    ids that the trials record index that one order, which every worker must share (with
    their own orders two workers ran one point twice and skipped another)."""
    optuna = _optuna()
    seed = sampler_seed(space.seed, worker, True) if seed is None else seed
    if space.sampler == "grid":
        grid = space.grid()
        if not grid:
            raise ConfigError(f"{space.source}: the grid sampler needs at least one varied "
                              "dimension")
        return optuna.samplers.GridSampler(grid, seed=space.seed)
    if space.sampler == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    if space.sampler == "nsga2":
        population = max(4, min(50, space.trials // 4))
        return optuna.samplers.NSGAIISampler(population_size=population, seed=seed)
    return optuna.samplers.TPESampler(seed=seed, multivariate=True,
                                      n_startup_trials=min(10, space.trials))


def open_study(space: SearchSpace | None, storage_url: str, study_name: str | None, *,
               resume: bool = False, heartbeat: int = DEFAULT_HEARTBEAT_S,
               trials: int | None = None, worker: int = 0, seed: int | None = None):
    """(study, space): create the study or join the existing one of that name.

    An existing study keeps its search space; a different ``space`` is a ConfigError.
    ``resume`` requires the study to exist and takes its space when ``space`` is None.
    ``trials`` changes the target number of trials of the study.  The sampler is seeded with
    ``seed``, else by :func:`sampler_seed` (primary when this call created the study).
    """
    optuna = _optuna()
    storage = open_storage(storage_url, heartbeat)
    name = study_name or (space.name if space is not None else None)
    if name is None:
        raise ConfigError("--resume without --space needs --study NAME (or the default space)")
    names = {s.study_name for s in optuna.study.get_all_study_summaries(storage)}
    created = name not in names
    if not created:
        study = optuna.load_study(study_name=name, storage=storage)
        stored = study.user_attrs.get(SPACE_ATTR)
        if stored is None:
            raise ConfigError(f"study {name!r} in {storage_url} was not made by hwcodesign "
                              "explore (it has no search space)")
        stored_space = space_from_mapping(stored, f"study {name!r}")
        if space is not None and space.to_dict() != stored_space.to_dict():
            raise ConfigError(f"study {name!r} in {storage_url} was made with a different "
                              f"search space than {space.source}; pass --resume without "
                              "--space to continue it, or --study NEW / another --out")
        space = stored_space
        if trials is not None and trials != study.user_attrs.get("trials"):
            study.set_user_attr("trials", int(trials))
    else:
        if resume:
            raise ConfigError(f"--resume: there is no study {name!r} in {storage_url}")
        if space is None:
            raise ConfigError("a new study needs a search space (--space)")
        study = optuna.create_study(study_name=name, storage=storage,
                                    directions=space.directions(),
                                    load_if_exists=True)
        study.set_user_attr(SPACE_ATTR, space.to_dict())
        study.set_user_attr("trials", int(trials or space.trials))
        study.set_user_attr("objectives", list(space.objectives))
    if seed is None:
        seed = sampler_seed(space.seed, worker, created)
    study.sampler = make_sampler(space, worker, seed)
    return study, space


def study_exists(storage_url: str, name: str) -> bool:
    """Whether the storage holds a study called ``name``."""
    optuna = _optuna()
    storage = open_storage(storage_url)
    return name in {s.study_name for s in optuna.study.get_all_study_summaries(storage)}


def config_key(config) -> str:
    """A configuration as a comparable text (its parameters, sorted)."""
    return json.dumps(config, sort_keys=True, default=str)


def trial_counts(study) -> dict:
    """Trials by state; 'repeat' = finished trials (completed or failed with a recorded error)
    whose configuration an earlier trial had finished, 'done' = the finished ones that are
    not repeats (distinct configurations), 'streak' = repeats since the last new one,
    'retrying' = stale trials whose retry is due but not queued yet (another worker is
    between failing one and queueing its retry: a worker that counted neither would start a
    trial too many), for :data:`RETRY_DUE_S` after they failed."""
    return _counts(study.get_trials(deepcopy=False))


def _counts(trials) -> dict:
    """:func:`trial_counts` of a list of frozen trials."""
    import datetime

    optuna = _optuna()
    TS = optuna.trial.TrialState
    counts = {"complete": 0, "error": 0, "running": 0, "waiting": 0, "stale": 0, "repeat": 0,
              "streak": 0, "retrying": 0}
    seen: set[str] = set()
    trials = sorted(trials, key=lambda t: t.number)
    retried = {n for t in trials for n in t.system_attrs.get("retry_history", ())}
    now = datetime.datetime.now()
    for t in trials:
        finished = t.state == TS.COMPLETE or (t.state == TS.FAIL and "error" in t.user_attrs)
        if t.state == TS.COMPLETE:
            counts["complete"] += 1
        elif t.state == TS.FAIL:
            counts["error" if "error" in t.user_attrs else "stale"] += 1
            if "error" not in t.user_attrs and t.number not in retried \
                    and len(t.system_attrs.get("retry_history", ())) < MAX_RETRY \
                    and t.datetime_complete is not None \
                    and (now - t.datetime_complete).total_seconds() < RETRY_DUE_S:
                counts["retrying"] += 1
        elif t.state == TS.RUNNING:
            counts["running"] += 1
        elif t.state == TS.WAITING:
            counts["waiting"] += 1
        if finished:
            key = config_key(t.user_attrs.get("config", t.params))
            repeat = key in seen
            seen.add(key)
            counts["repeat"] += repeat
            counts["streak"] = counts["streak"] + 1 if repeat else 0
    counts["done"] = counts["complete"] + counts["error"] - counts["repeat"]
    return counts


def space_size(space: SearchSpace) -> int | None:
    """How many distinct configurations the space holds, or None when it is continuous or
    has conditional dimensions (then only the repeat streak stops a study early)."""
    from .schema import CONDITIONS

    size = 1
    for name in space.varied():
        dim = space.dimensions[name]
        if name in CONDITIONS:
            return None
        if dim.choices is not None:
            size *= len(dim.choices)
        elif dim.step is None and not dim.integer:
            return None
        else:
            step = dim.step or 1
            size *= int(math.floor((dim.high - dim.low) / step + 1e-9)) + 1
    return size


def stop_reason(space: SearchSpace, counts: dict) -> str | None:
    """Why the study should stop before its target (see the module notes), or None."""
    size = space_size(space)
    if size is not None and counts["done"] >= size:
        return f"every one of the space's {size} configurations is measured"
    if counts["streak"] >= REPEAT_LIMIT:
        return (f"the sampler proposed only measured configurations in the last "
                f"{counts['streak']} trials")
    return None


def is_surplus(study, number: int, target: int) -> bool:
    """Whether trial ``number`` is one too many: the trials numbered below it (finished,
    running, queued, or due for a retry) already make the study's ``target``.  Workers check
    the counts before they ask for a trial, but two that check at the same moment both ask;
    the later-numbered trial then steps back (a retry never does: it replaces a failed one)."""
    trials = study.get_trials(deepcopy=False)
    if any(t.number == number and "failed_trial" in t.system_attrs for t in trials):
        return False
    counts = _counts([t for t in trials if t.number < number])
    return counts["done"] + counts["running"] + counts["waiting"] + counts["retrying"] >= target


def fail_stale(study, grace_s: float) -> None:
    """Fail trials whose worker stopped sending heartbeats, and queue their retries.

    Optuna only sees trials that sent a first heartbeat; a worker killed between creating a
    trial and that first beat leaves it RUNNING for ever.  The objective beats before it
    writes its ``worker`` attribute (:func:`~hwcodesign.explore.trial.first_heartbeat`), so
    a RUNNING trial without that attribute that is older than ``grace_s`` has no heartbeat
    and never will: it is failed and retried here the same way."""
    import datetime

    from optuna.storages import RetryHeartbeatStaleTrialCallback, fail_stale_trials

    optuna = _optuna()
    fail_stale_trials(study)
    now = datetime.datetime.now()
    for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)):
        if "worker" in t.user_attrs or t.datetime_start is None or \
                (now - t.datetime_start).total_seconds() <= grace_s:
            continue
        try:
            study.tell(t.number, state=optuna.trial.TrialState.FAIL)
        except (ValueError, RuntimeError, optuna.exceptions.UpdateFinishedTrialError):
            continue  # another worker got there first
        RetryHeartbeatStaleTrialCallback(max_retry=MAX_RETRY)(study, t)


def run_worker(study, space: SearchSpace, *, out_dir: str | os.PathLike | None,
               worker: int = 0, num_threads: int = 1, poll_s: float = 0.5,
               heartbeat: int = DEFAULT_HEARTBEAT_S) -> int:
    """Run trials until the study holds its target of finished trials; return how many this
    worker finished.  ``out_dir`` receives each trial's model (``models/``); ``heartbeat`` is
    the storage's interval (a trial silent for 3x that is stale)."""
    from .objectives import make_evaluator
    from .trial import make_objective

    optuna = _optuna()
    evaluator = make_evaluator(space, num_threads)
    label = f"{socket.gethostname()}:{os.getpid()}:w{worker}"
    target = int(study.user_attrs.get("trials", space.trials))
    objective = make_objective(space, evaluator, out_dir=out_dir, label=label,
                               surplus=lambda s, number: is_surplus(s, number, target))
    finished = 0
    while True:
        fail_stale(study, 3 * heartbeat)
        counts = trial_counts(study)
        # others' running trials may still fail, or belong to a killed worker and be retried
        busy = counts["running"] + counts["retrying"]
        if counts["done"] >= target and not counts["waiting"] and not busy:
            break
        reason = stop_reason(space, counts) if not counts["waiting"] else None
        if reason is not None:
            study.set_user_attr(STOPPED_ATTR, f"{reason} ({counts['done']} of the target "
                                              f"{target})")
            break
        if counts["waiting"] or counts["done"] + busy < target:
            study.optimize(objective, n_trials=1, catch=(HwcodesignError,),
                           gc_after_trial=False)
            finished += 1
        else:  # wait for the others' running trials
            time.sleep(poll_s)
        if space.sampler == "grid" and _grid_exhausted(study, optuna):
            break
    return finished


def _grid_exhausted(study, optuna) -> bool:
    sampler = study.sampler
    return isinstance(sampler, optuna.samplers.GridSampler) and sampler.is_exhausted(study) \
        and not trial_counts(study)["waiting"]


# ----------------------------------------------------------------------------- processes
def worker_command(storage_url: str, study_name: str, worker: int, out_dir, heartbeat: int,
                   num_threads: int, seed: int | None = None) -> list[str]:
    """The command line of one worker process (``seed``: its sampler's, else its own
    :func:`sampler_seed`)."""
    return [sys.executable, "-m", "hwcodesign.cli.explore_worker", "--storage", storage_url,
            "--study", study_name, "--worker", str(worker), "--out", str(out_dir),
            "--heartbeat", str(heartbeat), "--threads", str(num_threads),
            *([] if seed is None else ["--seed", str(seed)])]


def start_workers(n: int, storage_url: str, study_name: str, out_dir, heartbeat: int,
                  num_threads: int | None = None, space_seed: int | None = None
                  ) -> list[tuple[subprocess.Popen, Path]]:
    """Start ``n`` worker processes; their output goes to ``<out>/logs/worker_<i>.log``.
    ``space_seed`` (the caller created the study) gives them the primary seeds of
    :func:`sampler_seed`; without it each worker seeds itself by host, pid and number."""
    if num_threads is None:  # the split search's products are small: extra BLAS threads
        num_threads = 1      # only contend (2 threads trained 10x slower on a busy 2-core box)
    logs = Path(out_dir) / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    procs = []
    for i in range(n):
        log_path = logs / f"worker_{i}.log"
        with open(log_path, "ab") as log:
            seed = None if space_seed is None else sampler_seed(space_seed, i, True)
            proc = subprocess.Popen(worker_command(storage_url, study_name, i, out_dir,
                                                   heartbeat, num_threads, seed),
                                    stdout=log, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL)
        procs.append((proc, log_path))
    return procs


def best_so_far(study, space: SearchSpace) -> dict:
    """Best value of each objective over the completed trials within budget."""
    optuna = _optuna()
    best: dict[str, float] = {}
    for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)):
        if not t.user_attrs.get("result", {}).get("feasible", False):
            continue
        for name, direction, value in zip(space.objectives, space.directions(), t.values):
            if value is None or not math.isfinite(value):
                continue
            old = best.get(name)
            if old is None or (value < old if direction == "minimize" else value > old):
                best[name] = value
    return best


def monitor(study, space: SearchSpace, procs, *, progress: bool = True,
            poll_s: float = 0.5) -> dict:
    """Wait for the workers, showing a bar with the best-so-far value of each objective;
    return the final trial counts.  Ctrl-C stops the workers (their trials are retried on
    ``--resume``)."""
    target = int(study.user_attrs.get("trials", space.trials))
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=target, desc=f"explore {study.study_name}", unit="trial",
                   file=sys.stderr)
    try:
        while True:
            counts = trial_counts(study)
            if bar is not None:
                bar.n = min(counts["done"], target)
                best = best_so_far(study, space)
                bar.set_postfix_str(" ".join(f"{k}={v:.4g}" for k, v in best.items())
                                    + f" run={counts['running']}", refresh=False)
                bar.refresh()
            if all(p.poll() is not None for p, _ in procs):
                break
            time.sleep(poll_s)
    except KeyboardInterrupt:
        for p, _ in procs:
            p.terminate()
        for p, _ in procs:
            p.wait()
        raise
    finally:
        if bar is not None:
            bar.close()
    return trial_counts(study)
