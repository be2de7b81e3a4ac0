"""``hwcodesign export --from-study DIR --trial ID|best --out DIR``: the chosen point of an
exploration as an HLS project (ERT; ready for ``hwcodesign verify``) or a compressed model
checkpoint (CNN).

The ERT model is the one the trial trained (``<study>/models/trial_<n>.dat``); if that file is
not here (the trial ran on another machine) it is trained again with the trial's options and
thread count, which gives the same model byte for byte.  ``best`` is defined in
:mod:`.report`.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

from .._io import atomic_write_text
from ..errors import ConfigError
from .report import best_record, load_results
from .space import space_from_mapping
from .trial import model_path


def pick_trial(records: list[dict], space, which: str) -> dict:
    """The record ``which`` names: ``best`` or a trial number (a completed trial)."""
    if which == "best":
        return best_record(records, space)
    try:
        number = int(which)
    except (TypeError, ValueError):
        raise ConfigError(f"--trial must be a trial number or 'best', got {which!r}") from None
    for r in records:
        if r["number"] == number:
            if r["state"] != "COMPLETE":
                why = f": {r['error']}" if r.get("error") else ""
                raise ConfigError(f"trial {number} did not complete ({r['state']}{why}); "
                                  "pick a completed one")
            return r
    raise ConfigError(f"no trial {number} in this study (trials 0..{len(records) - 1})")


def _ert_model(study_dir: Path, record: dict, space, evaluator):
    from ..ert import load_dat

    candidates = [study_dir / "models" / model_path(".", record["number"], "ert").name]
    if record.get("model_file"):
        candidates.append(Path(record["model_file"]))
    for path in candidates:
        if path.is_file():
            return load_dat(path)
    return evaluator.train(record["params"])


def trial_models(study_dir, which: str) -> tuple[dict, object, object]:
    """(record, float ERTModel, FixedERT) of trial ``which`` (``best`` or a number) of the ERT
    exploration in ``study_dir``: the model the trial trained (or trained again, identically)
    and its quantized form with the trial's spec and leaf codebook.  The float model is the
    one the fixed-point one approximates (with a leaf codebook, its decoded leaves)."""
    from .objectives import ERTEvaluator, build_fixed

    study_dir = Path(study_dir)
    data = load_results(study_dir)
    space = space_from_mapping(data["space"], f"{study_dir} (stored space)")
    if space.kind == "cnn":
        raise ConfigError(f"{study_dir} explores CNNs; landmarks need an ERT study")
    record = pick_trial(data["trials"], space, which)
    evaluator = ERTEvaluator(space, int(record["metrics"].get("train_threads", 1)))
    model = _ert_model(study_dir, record, space, evaluator)
    float_model, fixed, _ = build_fixed(model, record["params"], evaluator.faces.train)
    return record, float_model, fixed


def export_trial(study_dir, which: str, out_dir, *, allow_outside: bool = False
                 ) -> tuple[Path, str]:
    """Export trial ``which`` of the exploration in ``study_dir`` to ``out_dir``; return (path,
    a printable summary)."""
    if out_dir is None:
        raise ConfigError("export --from-study needs --out DIR")
    study_dir = Path(study_dir)
    data = load_results(study_dir)
    space = space_from_mapping(data["space"], f"{study_dir} (stored space)")
    record = pick_trial(data["trials"], space, which)
    if space.kind == "cnn":
        return _export_cnn(record, space, Path(out_dir))
    from ..cost import load_target
    from ..emit.hls_project import check_target, publish
    from ..pipeline import export_verified
    from .objectives import ERTEvaluator, build_fixed, hls_design

    threads = int(record["metrics"].get("train_threads", 1))
    evaluator = ERTEvaluator(space, threads)
    model = _ert_model(study_dir, record, space, evaluator)
    _, fixed, _ = build_fixed(model, record["params"], evaluator.faces.train)
    target = load_target(space.target)
    budgets = {b.metric: b.bound for b in space.budgets if b.metric in ("latency_ms", "macs")
               and b.op in ("<=", "<") and b.bound is not None}
    path = Path(out_dir)
    if path.name in ("", ".", ".."):
        raise ConfigError(f"export: --out {str(out_dir)!r} must name a folder")
    path = path.parent.resolve() / path.name
    check_target(path)  # refuse a folder that is not an export before any work
    path.parent.mkdir(parents=True, exist_ok=True)
    # the project and its explore_trial.json replace the previous export together: both are
    # written beside it, then published at once (a failure leaves the previous one whole)
    staging = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}."))
    try:
        staged, est = export_verified(fixed, staging / "project", target=target,
                                      design=hls_design(record["params"]),
                                      name=f"{space.name}_trial{record['number']}",
                                      budgets=budgets)
        files = {p.relative_to(staged).as_posix(): p.read_bytes()
                 for p in sorted(staged.rglob("*")) if p.is_file()}
        files["explore_trial.json"] = json.dumps(
            {"study_dir": os.fspath(study_dir.resolve()), "trial": record["number"],
             "chosen_as": which, "params": record["params"], "metrics": record["metrics"]},
            indent=1, default=str) + "\n"
        publish(path, files)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    summary = (est.format_table() + f"\ntrial {record['number']} "
               f"(nme_fixed {record['metrics'].get('nme_fixed', float('nan')):.4f}) -> HLS "
               f"project {path}  (hwcodesign verify {path})")
    return path, summary


def _export_cnn(record: dict, space, out: Path) -> tuple[Path, str]:
    from .objectives import CNNEvaluator

    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}."))
    try:
        outcome = CNNEvaluator(space).evaluate(record["params"], checkpoint_dir=tmp / "checkpoint")
        report = outcome.artifacts["report"]
        atomic_write_text(tmp / "report.json", report.to_json() + "\n")
        atomic_write_text(tmp / "explore_trial.json", json.dumps(
            {"trial": record["number"], "params": record["params"],
             "metrics_in_study": record["metrics"], "metrics_now": outcome.metrics},
            indent=1, default=str) + "\n")
        if out.exists():
            shutil.rmtree(out)
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out, report.format_table() + f"\ncompressed model (stage-wise checkpoint) -> {out}"
