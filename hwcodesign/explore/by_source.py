"""Where each kind of model stands: the best trial within budgets of the models trained from
scratch and of each pretrained model's cuts, on the same axes (the space's objectives), and the
data the exploration ran on.  Used by the report and by ``explore``'s closing lines."""

from __future__ import annotations

import json
import os
from pathlib import Path

from .pretrained import describe
from .space import SearchSpace

#: the file beside the study that records the data an exploration ran on
DATA_FILE = "data.json"


def write_data_note(out_dir: str | os.PathLike, description: dict, xmls: dict) -> None:
    """Record the data of an exploration (descriptions and XMLs per role) in its folder."""
    from .._io import atomic_write_text

    note = {"description": description,
            "xmls": {role: [os.fspath(x) for x in paths] for role, paths in xmls.items()}}
    atomic_write_text(Path(out_dir) / DATA_FILE, json.dumps(note, indent=1) + "\n")


def read_data_note(out_dir: str | os.PathLike) -> dict | None:
    """The data note of an exploration folder, or None."""
    path = Path(out_dir) / DATA_FILE
    return json.loads(path.read_text(encoding="utf-8")) if path.is_file() else None


def source_of(record: dict) -> str:
    """``trained`` or the pretrained model a trial cut (``dlib-68``)."""
    model = record["params"].get("pretrained.model")
    return "trained" if model in (None, "none") else str(model)


def best_by_source(pool: list[dict], rank) -> dict[str, dict]:
    """Per model source, the trial of ``pool`` (trials within budgets) that ``rank`` (a sort
    key: the report's order of "best") puts first."""
    best: dict[str, dict] = {}
    for r in pool:
        s = source_of(r)
        if s not in best or rank(r) < rank(best[s]):
            best[s] = r
    return best


def source_lines(pool: list[dict], rank, space: SearchSpace) -> list[str]:
    """Markdown: a table of the best trial of each model source on the objectives' axes."""
    best = best_by_source(pool, rank)
    if len(best) < 2 and not any(s != "trained" for s in best):
        return []
    axes = list(space.objectives)
    lines = ["| models | best trial | how | " + " | ".join(axes) + " |",
             "|---|---|---|" + "---|" * len(axes)]
    for s, r in sorted(best.items()):
        lines.append(f"| {s} | {r['number']} | {describe(r['params'])} | "
                     + " | ".join(f"{r['metrics'].get(a, float('nan')):.4g}" for a in axes)
                     + " |")
    return lines


def closing_lines(pool: list[dict], rank, space: SearchSpace, data: dict | None) -> list[str]:
    """What ``explore`` prints at the end: the data, the best of each model source (``pool``
    and ``rank`` as :func:`best_by_source`)."""
    lines = []
    if data:
        lines.append(f"data: train {data['description']['train']}; validation "
                     f"{data['description']['validation']}")
    for s, r in sorted(best_by_source(pool, rank).items()):
        what = "trained from scratch" if s == "trained" else f"cut of {s}"
        lines.append(f"best {what} within budgets: trial {r['number']} ({describe(r['params'])}"
                     "): " + ", ".join(f"{a} {r['metrics'].get(a, float('nan')):.4g}"
                                       for a in space.objectives))
    return lines
