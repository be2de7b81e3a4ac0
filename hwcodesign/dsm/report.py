"""The session report (``--report DIR``): ``report.md`` and ``report.html`` with the summary, the
time series plots (EAR with the closed threshold, MAR with the yawn thresholds, PERCLOS,
head pose; alarms shaded) and the event table; the plots as ``ear.png``, ``mar.png``,
``perclos.png``, ``pose.png`` and the summary as ``summary.json``.

Plots use matplotlib's Agg canvas (no GUI).  Every file is written atomically; the folder is
filled only when the session ends.
"""

from __future__ import annotations

import html
import io
import json
import os
from pathlib import Path

from .._io import atomic_write_bytes, atomic_write_text
from ..errors import ConfigError
from .options import DSMOptions

PLOTS = ("ear", "mar", "perclos", "pose")


class ReportSink:
    """A session sink collecting the series and events for the report in ``folder``."""

    def __init__(self, folder: str | os.PathLike, options: DSMOptions):
        self.folder = Path(folder)
        if self.folder.exists() and not self.folder.is_dir():
            raise ConfigError(f"--report {self.folder} is a file; give a folder")
        self.options = options
        self.header_record: dict = {}
        self.series: dict[str, list] = {k: [] for k in (
            "t", "ear", "mar", "perclos", "p80", "yaw", "pitch", "roll", "alert")}
        self.events: list[dict] = []

    def header(self, record: dict) -> None:
        """Keep the session header."""
        self.header_record = record

    def frame(self, record: dict, frame, track, metrics) -> None:
        """Keep the frame's values and events."""
        s = self.series
        s["t"].append(record["t"])
        for key in ("ear", "mar", "yaw", "pitch", "roll"):
            s[key].append(_nan(record[key]))
        s["perclos"].append(_nan(record["perclos"]["ear"]))
        s["p80"].append(_nan(record["perclos"]["p80"]))
        s["alert"].append(bool(record["alarms"]))
        self.events += record["events"]

    def close(self, summary: dict) -> None:
        """Write the report files."""
        self.events += summary.get("closing_events", [])
        self.folder.mkdir(parents=True, exist_ok=True)
        for name in PLOTS:
            atomic_write_bytes(self.folder / f"{name}.png", self._plot(name))
        atomic_write_text(self.folder / "summary.json", json.dumps(summary, indent=1) + "\n")
        atomic_write_text(self.folder / "report.md", self._markdown(summary))
        atomic_write_text(self.folder / "report.html", self._html(summary))

    def abort(self) -> None:
        """Nothing was written yet."""

    # -- contents ------------------------------------------------------------------------
    def _plot(self, name: str) -> bytes:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        o, s = self.options, self.series
        fig = Figure(figsize=(9, 3))
        FigureCanvasAgg(fig)
        ax = fig.add_subplot(1, 1, 1)
        t = s["t"]
        if name == "ear":
            ax.plot(t, s["ear"], lw=0.8, label="EAR (mean of both eyes)")
            ax.axhline(o.ear_closed, color="r", ls="--", lw=0.8, label="closed below")
        elif name == "mar":
            ax.plot(t, s["mar"], lw=0.8, label="MAR (inner lips)")
            ax.axhline(o.yawn_mar_open, color="r", ls="--", lw=0.8, label="yawn opens")
            ax.axhline(o.yawn_mar_close, color="orange", ls=":", lw=0.8, label="yawn closes")
        elif name == "perclos":
            ax.plot(t, [100 * v for v in s["perclos"]], lw=0.8, label="PERCLOS (EAR) %")
            ax.plot(t, [100 * v for v in s["p80"]], lw=0.8, label="P80 %")
            ax.axhline(100 * o.perclos_alarm, color="r", ls="--", lw=0.8, label="DROWSY above")
        else:
            for key in ("yaw", "pitch", "roll"):
                ax.plot(t, s[key], lw=0.8, label=f"{key} (deg)")
        for start, end in _spans(t, s["alert"]):
            ax.axvspan(start, end, color="r", alpha=0.12, lw=0)
        ax.set_xlabel("time (s)")
        ax.legend(loc="upper right", fontsize=7)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=100)
        return buf.getvalue()

    def _rows(self) -> list[tuple]:
        rows = []
        for e in self.events:
            what = e["event"] if e["event"] != "alarm" else f"{e['alarm']} {e['state']}"
            detail = ", ".join(f"{k} {_fmt(v)}" for k, v in e.items()
                               if k not in ("event", "t", "alarm", "state"))
            rows.append((f"{e['t']:.2f}", what, detail))
        return rows

    def _facts(self, summary: dict) -> list[tuple]:
        h = self.header_record
        model = h.get("model", {})
        return [("source", h.get("source", {}).get("name")), ("backend", h.get("backend")),
                ("model", f"{model.get('name')} (sha256 {str(model.get('sha256'))[:12]})"),
                ("detector", h.get("detector", {}).get("name")),
                ("frames", summary["frames"]), ("duration (s)", _fmt(summary["duration_s"])),
                ("processing fps", summary["fps"]), ("blinks", summary["blinks"]),
                ("blink rate (/min)", _fmt(summary["blink_rate_per_min"])),
                ("mean blink (s)", _fmt(summary["mean_blink_s"])),
                ("long closures", summary["long_closures"]), ("yawns", summary["yawns"]),
                ("alarms", ", ".join(f"{k} x{v}" for k, v in summary["alarms"].items()) or "-"),
                ("open-eye EAR", _fmt(summary["calibration"]["open_ear"]))]

    def _markdown(self, summary: dict) -> str:
        lines = ["# Driver-state monitoring report", "", "| | |", "|---|---|"]
        lines += [f"| {k} | {v} |" for k, v in self._facts(summary)]
        lines += ["", "## Time series", ""]
        lines += [f"![{n}]({n}.png)" for n in PLOTS]
        lines += ["", "## Events", "", "| t (s) | event | details |", "|---|---|---|"]
        lines += [f"| {t} | {w} | {d} |" for t, w, d in self._rows()] or ["| - | none | |"]
        return "\n".join(lines) + "\n"

    def _html(self, summary: dict) -> str:
        esc = html.escape
        facts = "".join(f"<tr><th>{esc(str(k))}</th><td>{esc(str(v))}</td></tr>"
                        for k, v in self._facts(summary))
        imgs = "".join(f"<p><img src='{n}.png' alt='{n}'></p>" for n in PLOTS)
        rows = "".join(f"<tr><td>{esc(t)}</td><td>{esc(w)}</td><td>{esc(d)}</td></tr>"
                       for t, w, d in self._rows())
        return ("<!DOCTYPE html>\n<html><head><meta charset='utf-8'><title>Driver-state "
                "monitoring report</title><style>body{font-family:sans-serif}td,th{padding:2px "
                "8px;text-align:left}</style></head><body><h1>Driver-state monitoring report"
                f"</h1><table>{facts}</table><h2>Time series</h2>{imgs}<h2>Events</h2>"
                f"<table><tr><th>t (s)</th><th>event</th><th>details</th></tr>{rows}</table>"
                "</body></html>\n")


def _nan(v):
    return float("nan") if v is None else float(v)


def _fmt(v) -> str:
    if v is None:
        return "-"
    return f"{v:.3f}" if isinstance(v, float) else str(v)


def _spans(t: list, flags: list) -> list[tuple]:
    """(start, end) times of the runs of true ``flags``."""
    spans, start = [], None
    for time_, flag in zip(t, flags):
        if flag and start is None:
            start = time_
        elif not flag and start is not None:
            spans.append((start, time_))
            start = None
    if start is not None:
        spans.append((start, t[-1]))
    return spans
