"""``hwcodesign explore`` end to end: open the study, run the workers, write the results."""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from pathlib import Path

import yaml

from .._io import atomic_write_text
from ..errors import ConfigError
from .space import SearchSpace


@dataclass
class ExploreResult:
    """Where the results are and how the trials ended."""

    study_name: str
    storage_url: str
    results_dir: Path
    counts: dict
    worker_codes: list
    stopped_early: str | None = None


def default_workers() -> int:
    """Worker processes when ``--workers`` is not given: one per core, at most 2."""
    return max(1, min(2, os.cpu_count() or 1))


def explore(space: SearchSpace | None, out_dir: str | os.PathLike, *,
            storage_url: str | None = None, study_name: str | None = None, workers: int = 1,
            resume: bool = False, heartbeat: int = 5, trials: int | None = None,
            progress: bool = True, threads: int | None = None) -> ExploreResult:
    """Run (or continue) an exploration with ``workers`` local processes and write
    ``<out>/results``; ``space`` None with ``resume`` takes the study's stored space."""
    from .report import write_results
    from .study import (
        STOPPED_ATTR,
        default_storage_url,
        monitor,
        open_study,
        start_workers,
        study_exists,
        trial_counts,
    )

    if isinstance(workers, bool) or not isinstance(workers, int) or not 0 <= workers <= 256:
        raise ConfigError(f"--workers must be in [0, 256], got {workers!r}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    url = storage_url or default_storage_url(out)
    if space is None and study_name is None and (out / "space.yaml").is_file():
        from .._io import read_yaml

        stored = read_yaml(out / "space.yaml", "search space")  # this folder's last study
        study_name = stored.get("name") if isinstance(stored, dict) else None
    name = study_name or (space.name if space is not None else None)
    created = name is not None and not resume and not study_exists(url, name)
    study, space = open_study(space, url, study_name, resume=resume, heartbeat=heartbeat,
                              trials=trials)
    if space.kind == "ert" and workers:  # fail here, not in every worker, if data is missing
        from .by_source import write_data_note
        from .datasets import resolve_xmls

        resolved = {role: resolve_xmls(space.data[role], role, progress=progress)
                    for role in ("train", "validation")}  # builds the default data once, here
        write_data_note(out, {r: text for r, (_, text) in resolved.items()},
                        {r: xmls for r, (xmls, _) in resolved.items()})
    atomic_write_text(out / "space.yaml", yaml.safe_dump(space.to_dict(), sort_keys=False))
    codes = []
    if workers:
        procs = start_workers(workers, url, study.study_name, out, heartbeat, threads,
                              space.seed if created else None)
        monitor(study, space, procs, progress=progress)
        codes = [p.returncode for p, _ in procs]
        for (_, log), code in zip(procs, codes):
            if code != 0:
                tail = log.read_text(errors="replace").strip().splitlines()[-3:]
                print(f"hwcodesign explore: worker log {log} (exit {code}): "
                      + " | ".join(tail), file=sys.stderr)
    counts = trial_counts(study)
    results = write_results(study, space, out)
    if space.kind == "ert":
        from .by_source import closing_lines, read_data_note
        from .report import feasible, rank, trial_records

        for line in closing_lines(feasible(trial_records(study)), rank(space), space,
                                  read_data_note(out)):
            print(line)
    return ExploreResult(study.study_name, url, results, counts, codes,
                         study.user_attrs.get(STOPPED_ATTR))
