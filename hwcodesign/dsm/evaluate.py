"""A monitoring session (its JSON Lines) against ground truth: a ``.tag`` file (Eyeblink8 /
TalkingFace format, any source) or the JSON sidecar of a synthetic clip.

Time: frame ``i`` of the truth is at ``i / fps``; a predicted time (a frame's ``t``) is carried
to the truth's clock through the frame it belongs to, so containers whose timestamps are offset
or jittered still line up frame for frame.

- **Blinks**: every ground-truth closure that a frame samples (a ``.tag`` blink: a run of one
  blink ID; a sidecar: blinks, incomplete blinks, long closures and microsleeps), as intervals
  ``[start, end)`` in seconds, against the session's ``blink`` and ``long_closure`` events
  ``[start, t)``.  Always under both matching rules (:data:`RULES`), each one-to-one (a maximum
  matching, ties to the larger IoU): ``overlap`` (any overlap) and ``iou`` (IoU >= 0.5).  The
  rule decides the number: a closure covers only the closed part of a labelled blink, which
  runs from the first closing frame to the reopened eye.
- **Frames**: a frame is truly closed when both eyes are ``C`` (closure >= 0.8 on a sidecar),
  predicted closed when its ``eye_state`` is ``closed``; accuracy over every truth frame (a
  frame without a prediction counts as predicted open).
- **EAR RMSE** (sidecar only): predicted mean EAR against the ground-truth EAR, over frames
  with both.
- **PERCLOS**: the fraction of the clip with the eyes closed, predicted (closed frames) and
  true (``C`` frames); the error is the absolute difference.
- **Alarms**: a true EYES_CLOSED onset is ``closed_alarm_s`` after a run of truly closed frames
  began, when the run lasts that long; a predicted onset matches it when it comes between the
  run's start and one second after its end (one-to-one).  Delay = predicted - true onset;
  unmatched predicted onsets are false alarms, also per hour of video.
- **Yawns** (sidecar only): sidecar yawns against the session's ``yawn`` events, overlap rule.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import DatasetError
from .tagfile import read_tag

RULES = ("overlap", "iou")
IOU_MIN = 0.5
EYE_EVENTS = ("blink", "incomplete_blink", "long_closure", "microsleep")


@dataclass
class Truth:
    """Ground truth of one clip (see the module notes); ``ear`` and ``yawns`` are None from a
    ``.tag`` file."""

    fps: float
    closed: np.ndarray
    blinks: list
    ear: np.ndarray | None = None
    yawns: list | None = None
    source: str = ""

    @property
    def frames(self) -> int:
        """Frames of the clip."""
        return len(self.closed)

    @property
    def duration_s(self) -> float:
        """Seconds of video."""
        return self.frames / self.fps


def _tag_header_fps(path: Path) -> float | None:
    for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
        text = line.strip().lower()
        if text == "#start":
            break
        if text.startswith("#fps:"):
            try:
                return float(text[5:])
            except ValueError:
                return None
    return None


def load_truth(path: str | os.PathLike, fps: float | None = None) -> Truth:
    """The truth in a ``.tag`` file (``fps``: its frame rate, default the header's ``#fps:``
    line, else 30) or a synthetic clip's JSON sidecar; DatasetError for anything else."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"truth file not found: {path}")
    if path.suffix.lower() == ".json":
        try:
            side = json.loads(path.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise DatasetError(f"{path}: not a JSON file ({exc})") from None
        if not isinstance(side, dict) or side.get("format") != "hwcodesign-dsm-synth":
            raise DatasetError(f"{path}: not the JSON sidecar of a synthetic clip (hwcodesign "
                               "dsm synth); give it or a .tag file")
        pf, limit = side["per_frame"], side["fully_closed"]
        closed = (np.array(pf["closure_left"]) >= limit) & (np.array(pf["closure_right"])
                                                            >= limit)
        blinks = [(e["start"], e["end"]) for e in side["events"]
                  if e["event"] in EYE_EVENTS and e.get("frames") is not None]
        yawns = [(e["start"], e["end"]) for e in side["events"] if e["event"] == "yawn"]
        return Truth(float(side["fps"]), closed, blinks, np.array(pf["ear"], np.float64),
                     yawns, str(path))
    if path.suffix.lower() != ".tag":
        raise DatasetError(f"{path}: truth must be a .tag file or a synthetic clip's .json")
    tag = read_tag(path)
    fps = float(fps or _tag_header_fps(path) or 30.0)
    first = int(tag.frames[0])
    n = int(tag.frames[-1]) - first + 1
    closed = np.zeros(n, bool)
    closed[tag.frames - first] = tag.closed
    blinks = [((a - first) / fps, (b - first + 1) / fps) for _, a, b in tag.blinks()]
    return Truth(fps, closed, blinks, None, None, str(path))


@dataclass
class Prediction:
    """What a session reported, on the truth's clock: per frame (by index) closed flag and
    EAR, the closure and yawn intervals, and the EYES_CLOSED onsets."""

    closed: np.ndarray
    ear: np.ndarray
    closures: list
    yawns: list
    alarm_onsets: list
    frames: int


def prediction_from_records(records: list[dict], fps: float) -> Prediction:
    """A session's records (header, frames, summary) as a :class:`Prediction` for a truth of
    ``fps`` frames per second."""
    frames = [r for r in records if r.get("type") == "frame"]
    if not frames:
        raise DatasetError("the session has no frame records")
    index = np.array([int(r["frame_number"]) - 1 for r in frames])
    n = int(index.max()) + 1
    closed = np.zeros(n, bool)
    ear = np.full(n, np.nan)
    closed[index] = [r["eye_state"] == "closed" for r in frames]
    ear[index] = [np.nan if r["ear"] is None else float(r["ear"]) for r in frames]
    pred_t = np.array([float(r["t"]) for r in frames])
    order = np.argsort(pred_t, kind="stable")
    pred_t, truth_t = pred_t[order], index[order] / fps

    def clock(t: float) -> float:
        return float(np.interp(t, pred_t, truth_t))

    events = [e for r in frames for e in r["events"]]
    for r in records:
        if r.get("type") == "summary":
            events += r.get("closing_events", [])
    closures = [(clock(e["start"]), clock(e["t"])) for e in events
                if e["event"] in ("blink", "long_closure")]
    yawns = [(clock(e["start"]), clock(e["t"])) for e in events if e["event"] == "yawn"]
    onsets = [clock(e["t"]) for e in events if e["event"] == "alarm"
              and e.get("alarm") == "EYES_CLOSED" and e.get("state") == "on"]
    return Prediction(closed, ear, closures, yawns, onsets, n)


def iou(a: tuple, b: tuple) -> float:
    """Intersection over union of two intervals (0 when they do not overlap)."""
    inter = min(a[1], b[1]) - max(a[0], b[0])
    if inter <= 0:
        return 0.0
    return inter / (max(a[1], b[1]) - min(a[0], b[0]))


def match_intervals(truth: list, pred: list, rule: str) -> list[tuple[int, int]]:
    """The one-to-one matching (truth index, prediction index) with the most pairs under
    ``rule`` (``overlap``: any overlap; ``iou``: IoU >= 0.5), ties broken toward larger
    IoU."""
    from scipy.optimize import linear_sum_assignment

    if rule not in RULES:
        raise ValueError(f"rule must be one of {RULES}, got {rule!r}")
    if not truth or not pred:
        return []
    score = np.array([[iou(a, b) for b in pred] for a in truth])
    overlap = np.array([[min(a[1], b[1]) - max(a[0], b[0]) > 0 for b in pred] for a in truth])
    allowed = overlap if rule == "overlap" else score >= IOU_MIN - 1e-12
    big = float(len(truth) + len(pred) + 1)
    weight = np.where(allowed, big + score, 0.0)
    rows, cols = linear_sum_assignment(-weight)
    return [(int(r), int(c)) for r, c in zip(rows, cols) if allowed[r, c]]


@dataclass
class Counts:
    """Matched (tp), predicted but unmatched (fp) and missed (fn)."""

    tp: int = 0
    fp: int = 0
    fn: int = 0

    def add(self, other: Counts) -> Counts:
        """The sum of two counts."""
        return Counts(self.tp + other.tp, self.fp + other.fp, self.fn + other.fn)

    @property
    def precision(self) -> float | None:
        return self.tp / (self.tp + self.fp) if self.tp + self.fp else None

    @property
    def recall(self) -> float | None:
        return self.tp / (self.tp + self.fn) if self.tp + self.fn else None

    @property
    def f1(self) -> float | None:
        d = 2 * self.tp + self.fp + self.fn
        return 2 * self.tp / d if d else None

    def to_dict(self) -> dict:
        r = lambda v: None if v is None else round(v, 4)  # noqa: E731
        return {"tp": self.tp, "fp": self.fp, "fn": self.fn, "precision": r(self.precision),
                "recall": r(self.recall), "f1": r(self.f1)}


def count_matches(truth: list, pred: list, rule: str) -> Counts:
    """:class:`Counts` of the matching under ``rule``."""
    m = len(match_intervals(truth, pred, rule))
    return Counts(m, len(pred) - m, len(truth) - m)


def _runs(flags: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) of each run of True."""
    d = np.diff(np.r_[0, flags.astype(np.int8), 0])
    return list(zip(np.nonzero(d == 1)[0], np.nonzero(d == -1)[0] - 1))


@dataclass
class EvalResult:
    """Every figure of one evaluation (or a sum of several: see :func:`combine`)."""

    blinks: dict = field(default_factory=dict)        # rule -> Counts
    frames: int = 0
    frames_correct: int = 0
    ear_sq: float = 0.0
    ear_n: int = 0
    closed_pred_s: float = 0.0
    closed_true_s: float = 0.0
    duration_s: float = 0.0
    perclos_err_sum: float = 0.0
    clips: int = 0
    alarm_delays: list = field(default_factory=list)
    alarms_true: int = 0
    false_alarms: int = 0
    yawns: Counts | None = None

    def to_dict(self) -> dict:
        """The figures (module notes) as plain numbers."""
        hours = self.duration_s / 3600.0
        r = lambda v, d=4: None if v is None else round(float(v), d)  # noqa: E731
        return {
            "blink_overlap": self.blinks["overlap"].to_dict(),
            "blink_iou": self.blinks["iou"].to_dict(),
            "blinks_true": self.blinks["overlap"].tp + self.blinks["overlap"].fn,
            "frame_accuracy": r(self.frames_correct / self.frames if self.frames else None),
            "ear_rmse": r(math.sqrt(self.ear_sq / self.ear_n) if self.ear_n else None),
            "perclos_true": r(self.closed_true_s / self.duration_s if self.duration_s else None),
            "perclos_pred": r(self.closed_pred_s / self.duration_s if self.duration_s else None),
            "perclos_abs_err": r(self.perclos_err_sum / self.clips if self.clips else None),
            "alarms_true": self.alarms_true,
            "alarms_detected": len(self.alarm_delays),
            "alarm_delay_s": r(float(np.mean(self.alarm_delays)) if self.alarm_delays
                               else None, 3),
            "false_alarms": self.false_alarms,
            "false_alarms_per_hour": r(self.false_alarms / hours if hours else None, 2),
            "yawn": None if self.yawns is None else self.yawns.to_dict(),
            "duration_s": r(self.duration_s, 3), "clips": self.clips,
        }


def evaluate(pred: Prediction, truth: Truth, closed_alarm_s: float = 1.6) -> EvalResult:
    """Every figure of the module notes for one clip."""
    n = truth.frames
    closed = np.zeros(n, bool)
    k = min(n, pred.frames)
    closed[:k] = pred.closed[:k]
    res = EvalResult(blinks={rule: count_matches(truth.blinks, pred.closures, rule)
                             for rule in RULES})
    res.frames, res.frames_correct = n, int((closed == truth.closed).sum())
    if truth.ear is not None:
        e = np.full(n, np.nan)
        e[:k] = pred.ear[:k]
        ok = np.isfinite(e) & np.isfinite(truth.ear)
        res.ear_sq, res.ear_n = float(((e[ok] - truth.ear[ok]) ** 2).sum()), int(ok.sum())
    dt = 1.0 / truth.fps
    res.closed_pred_s, res.closed_true_s = closed.sum() * dt, truth.closed.sum() * dt
    res.duration_s, res.clips = n * dt, 1
    res.perclos_err_sum = abs(closed.mean() - truth.closed.mean())
    onsets = sorted(pred.alarm_onsets)
    used = set()
    for first, last in _runs(truth.closed):
        start, end = first * dt, (last + 1) * dt
        if end - start < closed_alarm_s - 1e-9:
            continue
        res.alarms_true += 1
        for j, t in enumerate(onsets):
            if j not in used and start <= t <= end + 1.0:
                used.add(j)
                res.alarm_delays.append(t - (start + closed_alarm_s))
                break
    res.false_alarms = len(onsets) - len(used)
    if truth.yawns is not None:
        res.yawns = count_matches(truth.yawns, pred.yawns, "overlap")
    return res


def combine(results: list[EvalResult]) -> EvalResult:
    """The evaluation of several clips as one: counts and seconds summed, PERCLOS error
    averaged over clips."""
    out = EvalResult(blinks={rule: Counts() for rule in RULES})
    for r in results:
        for rule in RULES:
            out.blinks[rule] = out.blinks[rule].add(r.blinks[rule])
        out.frames += r.frames
        out.frames_correct += r.frames_correct
        out.ear_sq += r.ear_sq
        out.ear_n += r.ear_n
        out.closed_pred_s += r.closed_pred_s
        out.closed_true_s += r.closed_true_s
        out.duration_s += r.duration_s
        out.perclos_err_sum += r.perclos_err_sum
        out.clips += r.clips
        out.alarm_delays += r.alarm_delays
        out.alarms_true += r.alarms_true
        out.false_alarms += r.false_alarms
        if r.yawns is not None:
            out.yawns = r.yawns if out.yawns is None else out.yawns.add(r.yawns)
    return out


def evaluate_session(jsonl: str | os.PathLike, truth: str | os.PathLike,
                     fps: float | None = None, closed_alarm_s: float | None = None) -> dict:
    """:func:`evaluate` of a JSON Lines file against a truth file, as plain numbers; the
    EYES_CLOSED delay uses the session's own ``closed_alarm_s`` unless one is given."""
    from .jsonl import read_jsonl

    path = Path(jsonl)
    if not path.is_file():
        raise DatasetError(f"session file not found: {path}")
    try:
        records = read_jsonl(path)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DatasetError(f"{path}: not a JSON Lines session file ({exc})") from None
    header = next((r for r in records if r.get("type") == "session"), {})
    if fps is None and Path(truth).suffix.lower() == ".tag" and Path(truth).is_file():
        fps = _tag_header_fps(Path(truth)) or (header.get("source") or {}).get("fps")
    t = load_truth(truth, fps)
    alarm_s = closed_alarm_s or (header.get("options") or {}).get("closed_alarm_s", 1.6)
    return evaluate(prediction_from_records(records, t.fps), t, float(alarm_s)).to_dict()


def format_eval(result: dict) -> str:
    """The figures of :meth:`EvalResult.to_dict` as readable lines."""
    def f(v, spec=".3f"):
        return "-" if v is None else format(v, spec)

    lines = []
    for rule, label in (("blink_overlap", "any overlap, 1:1"), ("blink_iou", "IoU >= 0.5, 1:1")):
        b = result[rule]
        lines.append(f"blinks ({label}): P {f(b['precision'])}  R {f(b['recall'])}  "
                     f"F1 {f(b['f1'])}  (tp {b['tp']}, fp {b['fp']}, fn {b['fn']})")
    lines.append(f"frame accuracy (closed/open): {f(result['frame_accuracy'])}")
    lines.append(f"EAR RMSE: {f(result['ear_rmse'], '.4f')}")
    lines.append(f"PERCLOS: true {f(result['perclos_true'])}, predicted "
                 f"{f(result['perclos_pred'])}, abs error {f(result['perclos_abs_err'])}")
    lines.append(f"EYES_CLOSED alarms: {result['alarms_detected']}/{result['alarms_true']} "
                 f"detected, mean onset delay {f(result['alarm_delay_s'])} s, false alarms "
                 f"{result['false_alarms']} ({f(result['false_alarms_per_hour'], '.1f')}/h)")
    y = result["yawn"]
    lines.append("yawns: -" if y is None else
                 f"yawns: P {f(y['precision'])}  R {f(y['recall'])}  (tp {y['tp']}, fp "
                 f"{y['fp']}, fn {y['fn']})")
    return "\n".join(lines)
