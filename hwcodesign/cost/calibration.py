"""Calibration of the ERT estimator's LUT/FF/DSP constants from synthesis reports.

A target's calibration file ``targets/calibration/<target>.yaml`` (bundled, or written by
``hwcodesign calibrate``) holds fitted values of :class:`~hwcodesign.cost.ert_kernel.
LogicConstants`; :func:`load_calibration` gives them to :func:`hwcodesign.cost.estimate`, and
the uncalibrated defaults where there is no file.  :func:`fit_constants` fits them, as conifer
fits its resource estimators, by least squares over pairs of (an estimate's feature counts, the
report's LUT/FF/DSP): LUTs and FFs are linear in the constants (a control term per kernel and
per m_axi bundle, a term per adder, shifter, multiplexer and memory bit), DSPs a scale of the
counted DSP48E2 tiles.  Constants the reports cannot tell apart keep their defaults (a fit
needs at least as many independent designs as constants).
"""

from __future__ import annotations

import os
from dataclasses import asdict, fields, replace
from pathlib import Path

import numpy as np

from .._io import atomic_write_text, read_yaml
from ..errors import ConfigError
from ..resources import bundled
from .ert_kernel import LogicConstants

#: the LUT and FF terms: constant -> the feature of an estimate it multiplies
LUT_TERMS = ("control_luts", "m_axi_luts", "adder_luts", "mux_luts", "lutram_luts",
             "shifter_luts")
FF_TERMS = ("control_ffs", "m_axi_ffs", "pipeline_ffs", "register_ffs")


def calibration_path(target_name: str) -> Path:
    """The calibration file of a target (it may not exist): in ``$HWCODESIGN_CALIBRATION_DIR``
    when that holds one, else the bundled ``targets/calibration/<target>.yaml``."""
    folder = os.environ.get("HWCODESIGN_CALIBRATION_DIR")
    if folder and (Path(folder) / f"{target_name}.yaml").is_file():
        return Path(folder) / f"{target_name}.yaml"
    return bundled("targets") / "calibration" / f"{target_name}.yaml"


def load_calibration(target_name: str, path: str | os.PathLike | None = None) -> LogicConstants:
    """The fitted constants of a target (``path`` or its bundled file), else the uncalibrated
    defaults; ConfigError for a file that is not a calibration file."""
    file = Path(path) if path is not None else calibration_path(target_name)
    if not file.is_file():
        if path is not None:
            raise ConfigError(f"calibration file {file} not found")
        return LogicConstants()
    data = read_yaml(file, "calibration file")
    if not isinstance(data, dict) or not isinstance(data.get("constants"), dict):
        raise ConfigError(f"{file}: a calibration file needs a mapping 'constants'")
    known = {f.name for f in fields(LogicConstants)} - {"calibrated"}
    values = data["constants"]
    unknown = sorted(set(values) - known)
    if unknown:
        raise ConfigError(f"{file}: unknown constant {unknown[0]!r}; known: "
                          + ", ".join(sorted(known)))
    for key, value in values.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or value < 0:
            raise ConfigError(f"{file}: constants.{key} must be a number >= 0, got {value!r}")
    return replace(LogicConstants(), **{k: float(v) for k, v in values.items()},
                   calibrated=True)


def features(estimate) -> dict:
    """What each LUT/FF constant multiplies in an estimate (at the default constants, the
    counted parts divided by their constants) and the DSP tiles."""
    k = estimate.constants
    luts, ffs = estimate.resources_by_part["luts"], estimate.resources_by_part["ffs"]
    bundles = len({p.bundle for p in estimate.structure.ports if p.interface == "m_axi"})
    adders = sum(v for part, v in luts.items()
                 if part not in ("control", "shifters", "memories")) / k.adder_luts
    mems = estimate.memories
    register_bits = sum(m["ffs"] for m in mems)
    lutram = sum(m["luts"] for m in mems if m["storage"] == "lutram") / k.lutram_luts
    mux = sum(m["luts"] for m in mems if m["storage"] == "registers") / k.mux_luts
    return {"luts": {"control_luts": 1.0, "m_axi_luts": bundles, "adder_luts": adders,
                     "mux_luts": mux, "lutram_luts": lutram,
                     "shifter_luts": luts["shifters"] / k.shifter_luts},
            "ffs": {"control_ffs": 1.0, "m_axi_ffs": bundles,
                    "pipeline_ffs": sum(v for part, v in ffs.items()
                                        if part not in ("control", "memories")) / k.pipeline_ffs,
                    "register_ffs": register_bits},
            "dsp_tiles": sum(estimate.resources_by_part["dsps"].values()) / k.dsp_scale}


def _fit(rows: list[dict], measured: list[float], terms: tuple, defaults: dict) -> dict:
    """Non-negative least squares of ``measured`` on the features ``rows`` (projected
    gradient), terms the data do not determine kept at their defaults."""
    a = np.array([[r[t] for t in terms] for r in rows], float)
    y = np.array(measured, float)
    x = np.array([defaults[t] for t in terms], float)
    rank = np.linalg.matrix_rank(a) if len(a) else 0
    if rank < len(terms):   # underdetermined: scale the defaults as a whole
        scale = float(y.sum() / max(1e-9, (a @ x).sum())) if len(a) else 1.0
        return {t: float(v * scale) for t, v in zip(terms, x)}
    step = 1.0 / max(1e-9, np.linalg.norm(a, 2) ** 2)
    for _ in range(20000):
        x = np.maximum(0.0, x - step * (a.T @ (a @ x - y)))
    return {t: float(v) for t, v in zip(terms, x)}


def fit_constants(pairs: list[tuple]) -> LogicConstants:
    """Constants fitted to ``pairs`` of (Estimate, report resources ``{luts, ffs, dsps}``)."""
    if not pairs:
        raise ConfigError("calibrate: no (estimate, report) pair to fit")
    defaults = asdict(LogicConstants())
    rows = [features(est) for est, _ in pairs]
    fitted = {}
    fitted.update(_fit([r["luts"] for r in rows], [rep["luts"] for _, rep in pairs],
                       LUT_TERMS, defaults))
    fitted.update(_fit([r["ffs"] for r in rows], [rep["ffs"] for _, rep in pairs],
                       FF_TERMS, defaults))
    tiles = sum(r["dsp_tiles"] for r in rows)
    fitted["dsp_scale"] = float(sum(rep["dsps"] for _, rep in pairs) / tiles) if tiles else 1.0
    return replace(LogicConstants(), **fitted, calibrated=True)


def write_calibration(path: str | os.PathLike, target_name: str, constants: LogicConstants,
                      reports: list[str]) -> Path:
    """Write a calibration file (atomically) and return its path."""
    import yaml

    values = {k: round(v, 6) for k, v in asdict(constants).items() if k != "calibrated"}
    text = yaml.safe_dump({"target": target_name, "reports": list(reports),
                           "constants": values}, sort_keys=False)
    atomic_write_text(path, "# fitted by hwcodesign calibrate (hwcodesign.cost.calibration)\n"
                      + text)
    return Path(path)
