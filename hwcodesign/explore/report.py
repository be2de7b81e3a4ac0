"""The results folder of an exploration, written from the study's trials.

``<out>/results/``: ``trials.csv`` and ``trials.json`` (every trial: state, parameters,
metrics, timings, budgets), ``pareto.csv`` / ``pareto.json`` (the non-dominated trials within
budget), ``pareto_<objective>_vs_<x>.png`` (first objective against latency and BRAM18 for ERT,
against MACs and bytes for CNNs, coloured by ``color_by``), ``report.md`` and ``report.html``
(self-contained: the plots are embedded).  The folder is built beside its final place and
renamed over it, so a reader never sees half a report.

**Best** (``export --trial best``): among completed trials within every budget (and, for ERT,
fitting the target), the lowest value of the first objective (fixed-point NME for the default
space); ties go to the lower values of the following objectives, then the lower trial number.
"""

from __future__ import annotations

import base64
import csv
import html
import io
import json
import math
import os
import shutil
import tempfile
from pathlib import Path

from .._io import atomic_write_text
from ..errors import ConfigError
from .space import METRICS, SearchSpace

RESULTS = "results"


def trial_records(study) -> list[dict]:
    """Every trial of the study as a plain dict (JSON-safe)."""
    out = []
    for t in study.get_trials(deepcopy=False):
        ua = t.user_attrs
        res = ua.get("result", {})
        duration = (t.datetime_complete - t.datetime_start).total_seconds() \
            if t.datetime_complete and t.datetime_start else None
        out.append({
            "number": t.number,
            "state": t.state.name,
            "params": dict(ua.get("config", t.params)),
            "metrics": dict(res.get("metrics", {})),
            "timings": dict(res.get("timings", {})),
            "values": list(t.values) if t.values is not None else None,
            "feasible": bool(res.get("feasible", False)),
            "violations": list(res.get("violations", [])),
            "error": ua.get("error"),
            "worker": ua.get("worker"),
            "model_file": res.get("model_file"),
            "retry_of": t.system_attrs.get("failed_trial"),
            "duplicate_of": ua.get("duplicate_of"),
            "surplus": bool(ua.get("surplus", False)),
            "duration_s": duration,
        })
    return out


def rank(space: SearchSpace):
    """The order of "best" as a sort key of a record (lower first)."""
    return lambda r: (_key(r, space), r["number"])


def _key(record: dict, space: SearchSpace) -> list[float]:
    """Objective values, all as 'smaller is better'."""
    return [(1 if d == "minimize" else -1) * float(record["metrics"][o])
            for o, d in zip(space.objectives, space.directions())]


def feasible(records: list[dict]) -> list[dict]:
    return [r for r in records if r["state"] == "COMPLETE" and r["feasible"]]


def pareto_front(records: list[dict], space: SearchSpace) -> list[dict]:
    """The completed trials within budget that no other such trial dominates (as good in every
    objective and better in one), ordered by the first objective; a configuration measured
    twice appears once (its first trial)."""
    pool = [r for r in feasible(records) if r.get("duplicate_of") is None]
    keys = [_key(r, space) for r in pool]
    front = []
    for i, ki in enumerate(keys):
        dominated = any(all(a <= b for a, b in zip(kj, ki)) and any(a < b for a, b in
                                                                   zip(kj, ki))
                        for j, kj in enumerate(keys) if j != i)
        if not dominated:
            front.append(pool[i])
    return sorted(front, key=lambda r: (_key(r, space), r["number"]))


def best_record(records: list[dict], space: SearchSpace) -> dict:
    """The ``best`` trial (see the module notes); ConfigError when none is within budget."""
    pool = feasible(records)
    if not pool:
        raise ConfigError("no completed trial is within the budgets, so there is no 'best'; "
                          "pick one with --trial ID")
    return min(pool, key=lambda r: (_key(r, space), r["number"]))


# ----------------------------------------------------------------------------- tables
def _columns(records: list[dict]) -> tuple[list[str], list[str], list[str]]:
    params, metrics, timings = [], [], []
    for r in records:
        for k in r["params"]:
            if k not in params:
                params.append(k)
        for k in r["metrics"]:
            if k not in metrics:
                metrics.append(k)
        for k in r["timings"]:
            if k not in timings:
                timings.append(k)
    return params, metrics, timings


def _fmt(value) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def records_csv(records: list[dict]) -> str:
    """One row per trial: number, state, feasible, parameters, metrics, timings, error."""
    params, metrics, timings = _columns(records)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["number", "state", "feasible", "violations", *params, *metrics,
                *[f"time_{k}_s" for k in timings], "duration_s", "worker", "retry_of",
                "duplicate_of", "error"])
    for r in records:
        w.writerow([r["number"], r["state"], r["feasible"], "; ".join(r["violations"]),
                    *[_fmt(r["params"].get(k)) for k in params],
                    *[_fmt(r["metrics"].get(k)) for k in metrics],
                    *[_fmt(r["timings"].get(k)) for k in timings],
                    _fmt(r["duration_s"]), r["worker"] or "",
                    "" if r["retry_of"] is None else r["retry_of"],
                    "" if r.get("duplicate_of") is None else r["duplicate_of"],
                    r["error"] or ""])
    return buf.getvalue()


def _table_columns(space: SearchSpace) -> list[str]:
    extra = {"ert": ["nme_float", "nme_fixed", "latency_ms", "bram18", "uram", "dsps", "luts",
                     "model_bytes", "macs"],
             "cnn": ["accuracy", "error", "macs", "acceleration", "model_bytes"]}[space.kind]
    return list(dict.fromkeys(space.objectives + extra))


def markdown_table(rows: list[dict], space: SearchSpace) -> str:
    """The Pareto table: trial, varied parameters, objective and cost metrics."""
    params = space.varied()
    metrics = _table_columns(space)
    short = [p.split(".", 1)[1] for p in params]
    head = ["trial", *short, *metrics]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [str(r["number"]), *[_fmt(r["params"].get(p)) for p in params],
                 *[_fmt(r["metrics"].get(m)) for m in metrics]]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


# ----------------------------------------------------------------------------- plots
def _plot_axes(space: SearchSpace) -> list[tuple[str, str]]:
    first = space.objectives[0]
    xs = ["latency_ms", "bram18"] if space.kind == "ert" else ["macs", "model_bytes"]
    return [(first, x) for x in xs if x != first]


def pareto_plot(records: list[dict], space: SearchSpace, y: str, x: str) -> bytes:
    """PNG: every completed trial as a dot coloured by ``color_by``, trials outside the budgets
    hollow, and the 2-D Pareto front of (x, y) over the feasible trials as a line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    done = [r for r in records if r["state"] == "COMPLETE"]
    color_by = space.color_by or (space.varied()[0] if space.varied() else None)
    fig, ax = plt.subplots(figsize=(6.4, 4.4), dpi=110)
    try:
        values = [r["params"].get(color_by) for r in done] if color_by else []
        cats = sorted({str(v) for v in values}, key=_natural)
        cmap = plt.get_cmap("viridis", max(2, len(cats)))
        for i, cat in enumerate(cats):
            for ok in (True, False):
                pts = [r for r, v in zip(done, values) if str(v) == cat and r["feasible"] == ok]
                if not pts:
                    continue
                ax.scatter([r["metrics"][x] for r in pts], [r["metrics"][y] for r in pts],
                           s=28, facecolors=cmap(i) if ok else "none", edgecolors=cmap(i),
                           label=f"{color_by.split('.', 1)[-1]}={cat}" if ok else None)
        if not cats:
            ax.scatter([r["metrics"][x] for r in done], [r["metrics"][y] for r in done], s=28)
        front = _front_2d([r for r in done if r["feasible"]], x, y, space)
        if front:
            ax.step([r["metrics"][x] for r in front], [r["metrics"][y] for r in front],
                    where="post", color="crimson", lw=1.2, label="Pareto front")
        ax.set_xlabel(_label(x, space))
        ax.set_ylabel(_label(y, space))
        if x in ("bram18", "macs", "model_bytes", "latency_ms"):
            positive = [r["metrics"][x] for r in done if r["metrics"][x] > 0]
            if positive and max(positive) / max(min(positive), 1e-12) > 50:
                ax.set_xscale("log")
        ax.set_title(f"{space.name}: {y} vs {x} (hollow: outside budgets)", fontsize=10)
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
        buf = io.BytesIO()
        fig.tight_layout()
        fig.savefig(buf, format="png")
        return buf.getvalue()
    finally:
        plt.close(fig)


def _natural(text: str):
    try:
        return (0, float(text), "")
    except ValueError:
        return (1, 0.0, text)


_AXIS_LABELS = {"nme_fixed": "NME, fixed point (outer-eye)", "nme_float": "NME, float",
                "latency_ms": "latency per face, estimated (ms)", "bram18": "BRAM18 blocks",
                "model_bytes": "model bytes", "macs": "MACs per inference", "error": "top-1 error"}


def _label(metric: str, space: SearchSpace) -> str:
    return _AXIS_LABELS.get(metric, metric)


def _front_2d(records: list[dict], x: str, y: str, space: SearchSpace) -> list[dict]:
    sx = 1 if METRICS[space.kind][x][0] == "minimize" else -1
    sy = 1 if METRICS[space.kind][y][0] == "minimize" else -1
    ordered = sorted(records, key=lambda r: (sx * r["metrics"][x], sy * r["metrics"][y]))
    front, best = [], math.inf
    for r in ordered:
        if sy * r["metrics"][y] < best:
            front.append(r)
            best = sy * r["metrics"][y]
    return front


# ----------------------------------------------------------------------------- report
def study_status(study, space: SearchSpace) -> str | None:
    """Why the study holds fewer distinct finished configurations than its target (it stopped
    early, or its workers have not finished), or None when it reached it."""
    from .study import STOPPED_ATTR, trial_counts

    counts = trial_counts(study)
    target = int(study.user_attrs.get("trials", space.trials))
    if counts["done"] >= target:
        return None
    why = study.user_attrs.get(STOPPED_ATTR)
    if why:
        return f"stopped early: {why}"
    return (f"not finished: {counts['done']} of the target {target} configurations so far "
            "(workers still running, or stopped: --resume continues)")


def _summary_lines(records: list[dict], space: SearchSpace, study_name: str,
                   status: str | None = None) -> list[str]:
    states = {}
    for r in records:
        key = r["state"] if r["state"] != "FAIL" else ("FAIL (error)" if r["error"]
                                                         else "FAIL (worker lost)")
        if r.get("surplus"):
            key = "PRUNED (one too many: workers asked at once)"
        states[key] = states.get(key, 0) + 1
    return [f"- study: `{study_name}`, kind {space.kind}, target `{space.target}`, sampler "
            f"{space.sampler}, seed {space.seed}",
            "- objectives: " + ", ".join(f"{o} ({d})" for o, d in
                                         zip(space.objectives, space.directions())),
            "- budgets: " + (", ".join(f"`{b.text}`" for b in space.budgets) or "none")
            + (f"; and fits `{space.target}`" if space.kind == "ert" else ""),
            "- trials: " + ", ".join(f"{v} {k}" for k, v in sorted(states.items())),
            f"- within budgets: {len(feasible(records))}"] + (
                [f"- **{status}**"] if status else [])


def _timing_line(records: list[dict]) -> str:
    done = [r for r in records if r["state"] == "COMPLETE"]
    if not done:
        return ""
    totals: dict[str, float] = {}
    for r in done:
        for k, v in r["timings"].items():
            totals[k] = totals.get(k, 0.0) + v
    whole = sum(totals.values()) or 1.0
    return ("- time per completed trial (mean): " + ", ".join(
        f"{k} {v / len(done):.3f} s ({v / whole:.0%})" for k, v in totals.items()))


def markdown_report(records: list[dict], space: SearchSpace, study_name: str,
                    plots: dict[str, bytes], embed: bool, data: dict | None = None,
                    status: str | None = None) -> str:
    """The report as Markdown; ``embed`` puts the plots inline as data URIs; ``data`` the
    exploration's data note (:mod:`.by_source`); ``status`` (:func:`study_status`) is said in
    the summary."""
    from .by_source import source_lines

    front = pareto_front(records, space)
    lines = [f"# Design-space exploration: {space.name}", ""]
    if space.description:
        lines += [space.description.strip(), ""]
    lines += _summary_lines(records, space, study_name, status)
    if data:
        lines += [f"- data: train {data['description']['train']}; validation "
                  f"{data['description']['validation']}"]
    t = _timing_line(records)
    if t:
        lines.append(t)
    lines += ["", f"## Pareto set ({len(front)} trials within budgets)", ""]
    lines.append(markdown_table(front, space) if front else "_no completed trial is within the "
                 "budgets_")
    try:
        best = best_record(records, space)
        lines += ["", f"**best** (lowest {space.objectives[0]} within budgets): trial "
                  f"{best['number']} — `hwcodesign export --from-study DIR --trial best "
                  "--out PROJECT`"]
    except ConfigError:
        pass
    by_source = source_lines(feasible(records), lambda r: (_key(r, space), r["number"]), space)
    if by_source:
        lines += ["", "## Trained from scratch and cuts of a pretrained model (best within "
                  "budgets)", ""] + by_source
    first = space.objectives[0]
    if first != "model_bytes":
        pool = [r for r in feasible(records) if r.get("duplicate_of") is None]
        bytes_front = _front_2d(pool, "model_bytes", first, space)
        lines += ["", f"## {first} vs model bytes (the 2-D front within budgets)", ""]
        lines.append(markdown_table(bytes_front, space) if bytes_front else "_none_")
    lines += ["", "## Plots", ""]
    for name, png in plots.items():
        src = ("data:image/png;base64," + base64.b64encode(png).decode()) if embed else name
        lines += [f"![{name}]({src})", ""]
    lines += ["All trials: `trials.csv`, `trials.json`; the Pareto set: `pareto.csv`, "
              "`pareto.json`."]
    return "\n".join(lines) + "\n"


def html_report(records: list[dict], space: SearchSpace, study_name: str,
                plots: dict[str, bytes], status: str | None = None) -> str:
    """A self-contained HTML page: summary (with ``status``), Pareto table, embedded plots."""
    front = pareto_front(records, space)
    params, metrics = space.varied(), _table_columns(space)
    esc = html.escape
    rows = "".join(
        "<tr>" + "".join(f"<td>{esc(_fmt(v))}</td>" for v in
                         [r["number"], *[r["params"].get(p) for p in params],
                          *[r["metrics"].get(m) for m in metrics]]) + "</tr>"
        for r in front)
    head = "".join(f"<th>{esc(h)}</th>" for h in ["trial", *[p.split('.', 1)[1] for p in params],
                                                   *metrics])
    summary = "".join(f"<li>{esc(line[2:]).replace('`', '').replace('**', '')}</li>"
                      for line in _summary_lines(records, space, study_name, status)
                      + ([_timing_line(records)] if _timing_line(records) else []))
    imgs = "".join(f'<p><img alt="{esc(n)}" src="data:image/png;base64,'
                   f'{base64.b64encode(p).decode()}"></p>' for n, p in plots.items())
    return (f"<!DOCTYPE html>\n<html><head><meta charset='utf-8'><title>{esc(space.name)}"
            "</title><style>body{font-family:sans-serif;margin:2em}table{border-collapse:"
            "collapse}td,th{border:1px solid #bbb;padding:2px 6px;text-align:right}"
            "</style></head><body>"
            f"<h1>Design-space exploration: {esc(space.name)}</h1><ul>{summary}</ul>"
            f"<h2>Pareto set ({len(front)} trials within budgets)</h2>"
            f"<table><tr>{head}</tr>{rows}</table><h2>Plots</h2>{imgs}</body></html>\n")


def write_results(study, space: SearchSpace, out_dir: str | os.PathLike) -> Path:
    """Write ``<out>/results/`` (see the module notes) atomically; return its path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    records = trial_records(study)
    front = pareto_front(records, space)
    final = out / RESULTS
    tmp = Path(tempfile.mkdtemp(dir=out, prefix=f".{RESULTS}."))
    try:
        os.chmod(tmp, 0o755)  # mkdtemp's 0700 would hide the report from other users
        atomic_write_text(tmp / "trials.json", json.dumps(
            {"study": study.study_name, "space": space.to_dict(), "trials": records},
            indent=1, default=str) + "\n")
        atomic_write_text(tmp / "trials.csv", records_csv(records))
        atomic_write_text(tmp / "pareto.json", json.dumps(front, indent=1, default=str) + "\n")
        atomic_write_text(tmp / "pareto.csv", records_csv(front))
        plots = {}
        if any(r["state"] == "COMPLETE" for r in records):
            for y, x in _plot_axes(space):
                plots[f"pareto_{y}_vs_{x}.png"] = pareto_plot(records, space, y, x)
        for name, png in plots.items():
            (tmp / name).write_bytes(png)
        from .by_source import read_data_note

        status = study_status(study, space)
        atomic_write_text(tmp / "report.md", markdown_report(records, space, study.study_name,
                                                             plots, embed=False,
                                                             data=read_data_note(out),
                                                             status=status))
        atomic_write_text(tmp / "report.html", html_report(records, space, study.study_name,
                                                           plots, status))
        old = None
        if final.exists():
            old = Path(tempfile.mkdtemp(dir=out, prefix=f".{RESULTS}.old."))
            os.replace(final, old / RESULTS)
        os.replace(tmp, final)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return final


def load_results(study_dir: str | os.PathLike) -> dict:
    """``trials.json`` of a results folder (``DIR`` or ``DIR/results``)."""
    d = Path(study_dir)
    for cand in (d / RESULTS / "trials.json", d / "trials.json"):
        if cand.is_file():
            try:
                data = json.loads(cand.read_text(encoding="utf-8"))
            except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
                raise ConfigError(f"{cand}: not a readable trials file ({exc})") from None
            if not isinstance(data, dict) or "trials" not in data or "space" not in data:
                raise ConfigError(f"{cand}: not a trials file written by hwcodesign explore")
            return data
    raise ConfigError(f"{d}: no results of hwcodesign explore here (expected "
                      f"{d / RESULTS / 'trials.json'})")
