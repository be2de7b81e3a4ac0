"""One monitoring session: frames in, per-frame records out to the sinks (JSON Lines, annotated
video, report, console), and a summary.

Per frame: decode -> detect or track (:class:`~hwcodesign.dsm.tracking.FaceTracker`) ->
landmarks (the backend) -> metrics (EAR, MAR, pose) and the state machine -> write.  The time of
each stage is measured and recorded (``latency_ms``: decode, detect, track, landmarks, metrics,
write; ``write`` is this frame's video/console output and the previous frame's JSON line,
the current one's not being known when it is written).

The record of a frame (:data:`FRAME_KEYS`) carries the deliverable's Figure 8 fields as JSON keys
(session UUID, frame number from 1, frame UUID, frame timestamp, number of faces, eyes closed,
yawning, looking left / right, alert) and the numbers behind them.  ``faces`` is the number the
detector found on a detection frame, and 1 on a frame where the driver's face is followed
(between detections, or through a detection that missed it); ``detected`` says whether the
detector ran.
"""

from __future__ import annotations

import datetime as _dt
import math
import time
import uuid
from collections.abc import Callable, Sequence

from .. import __version__
from .events import DriverStateMachine, Observation
from .metrics import face_metrics
from .options import DSMOptions

STAGES = ("decode", "detect", "track", "landmarks", "metrics", "write")
#: every key of a frame record, in order
FRAME_KEYS = ("type", "session_uuid", "frame_number", "frame_uuid", "frame_timestamp", "t",
              "faces", "eyes_closed", "yawning", "looking_left", "looking_right", "alert",
              "eye_state", "detected", "box", "ear_left", "ear_right", "ear", "mar", "yaw",
              "pitch", "roll", "closure", "perclos", "blinks", "blink_rate_per_min", "yawns",
              "events", "alarms", "latency_ms")


def _iso(moment: _dt.datetime) -> str:
    return moment.astimezone(_dt.UTC).isoformat(timespec="milliseconds") \
        .replace("+00:00", "Z")


def _r(value, digits: int = 4):
    """A number rounded for JSON; None for none or a non-finite value (JSON has no NaN)."""
    if value is None or not math.isfinite(float(value)):
        return None
    return round(float(value), digits)


class Session:
    """Identity and clock of one session: a UUID, the wall time it started, and each frame's
    wall time (the start plus the frame's own time)."""

    def __init__(self):
        self.uuid = str(uuid.uuid4())
        self.started = _dt.datetime.now(_dt.UTC)

    @property
    def timestamp(self) -> str:
        """The session's start, ISO 8601 UTC."""
        return _iso(self.started)

    def frame_timestamp(self, t: float) -> str:
        """The wall time of frame time ``t`` (s), ISO 8601 UTC."""
        return _iso(self.started + _dt.timedelta(seconds=float(t)))


def header_record(session: Session, source, tracker, backend, options: DSMOptions) -> dict:
    """The session's first JSON line: what ran on what, with which thresholds."""
    return {"type": "session", "session_uuid": session.uuid,
            "session_timestamp": session.timestamp, "hwcodesign": __version__,
            "source": source.describe(), **backend.describe(),
            "detector": tracker.detector.describe(), "options": options.to_dict(),
            "calibration": {"mode": options.baseline, "seconds": options.calibrate_s,
                            "percentile": options.open_ear_percentile,
                            "closed_ear_ratio": options.closed_ear_ratio}}


def frame_record(session: Session, frame, track, metrics, state, latency: dict) -> dict:
    """The JSON object of one frame (:data:`FRAME_KEYS`)."""
    pose = metrics.pose if metrics is not None else None
    # faces the detector found, or 1 for a face followed between (or despite) detections
    faces = max(track.faces or 0, int(track.landmarks is not None))
    return {
        "type": "frame", "session_uuid": session.uuid, "frame_number": frame.index + 1,
        "frame_uuid": str(uuid.uuid4()), "frame_timestamp": session.frame_timestamp(frame.t),
        "t": round(frame.t, 6), "faces": faces, "eyes_closed": state.eyes_closed,
        "yawning": state.yawning, "looking_left": state.looking_left,
        "looking_right": state.looking_right, "alert": state.alert,
        "eye_state": state.eye_state, "detected": track.detected,
        "box": None if track.box is None else [int(v) for v in track.box],
        "ear_left": _r(metrics and metrics.ear_left),
        "ear_right": _r(metrics and metrics.ear_right),
        "ear": _r(metrics and metrics.ear), "mar": _r(metrics and metrics.mar),
        "yaw": _r(pose and pose.yaw, 2), "pitch": _r(pose and pose.pitch, 2),
        "roll": _r(pose and pose.roll, 2), "closure": _r(state.closure),
        "perclos": {k: (_r(v) if k != "valid" else v) for k, v in state.perclos.items()},
        "blinks": state.blinks, "blink_rate_per_min": _r(state.blink_rate_per_min, 2),
        "yawns": state.yawns, "events": [_round_event(e) for e in state.events],
        "alarms": list(state.alarms),
        "latency_ms": {k: round(latency.get(k, 0.0), 3) for k in STAGES},
    }


def _round_event(event: dict) -> dict:
    return {k: (round(v, 6) if isinstance(v, float) else v) for k, v in event.items()}


def console_line(record: dict) -> str:
    """One line for the console: time, EAR, MAR, pose, PERCLOS, blinks, alarms."""
    def num(v, fmt):
        return format(v, fmt) if v is not None else "-".rjust(len(format(0.0, fmt)))

    p = record["perclos"]
    perclos = f"{100 * p['ear']:5.1f}%" if p["ear"] is not None else "    - "
    state = "" if p["valid"] else " (filling)"
    alarms = ", ".join(record["alarms"]) or "-"
    return (f"[{record['t']:8.2f} s] faces {record['faces']}  EAR {num(record['ear'], '.3f')}  "
            f"MAR {num(record['mar'], '.3f')}  yaw {num(record['yaw'], '+5.1f')}  "
            f"pitch {num(record['pitch'], '+5.1f')}  PERCLOS {perclos}{state}  "
            f"blinks {record['blinks']}  yawns {record['yawns']}  alarms: {alarms}")


def observe(frame, track, focal_px: float | None = None):
    """(FaceMetrics or None, Observation) of a frame and its tracked face."""
    if track.landmarks is None:
        return None, Observation(frame.t, False)
    height, width = frame.gray.shape[:2]
    m = face_metrics(track.landmarks, width, height, focal_px)
    pose = m.pose
    return m, Observation(frame.t, True, m.ear, m.mar, pose.yaw if pose else None,
                          pose.pitch if pose else None, pose.roll if pose else None)


def run_session(source, tracker, options: DSMOptions, *, sinks: Sequence = (),
                console: Callable[[str], None] | None = None,
                clock: Callable[[], float] = time.perf_counter,
                focal_px: float | None = None) -> dict:
    """Run the monitor over ``source``; every sink gets ``header(record)``, then
    ``frame(record, frame, track, metrics)`` per frame, then ``close(summary)`` (or
    ``abort()`` when the session fails, so that nothing half-written is left).  Ctrl-C
    (KeyboardInterrupt) ends the session as the end of the input would, outputs complete,
    with ``interrupted`` in the summary: it is how a camera session stops.  ``console`` gets
    one line per second of video time.  Returns the summary record."""
    session = Session()
    machine = DriverStateMachine(options)
    header = header_record(session, source, tracker, tracker.backend, options)
    totals = dict.fromkeys(STAGES, 0.0)
    frames = with_face = 0
    next_console, pending_write = None, 0.0
    started = clock()
    try:
        for sink in sinks:
            sink.header(header)
        iterator = iter(source)
        interrupted = False
        try:
            while True:
                t0 = clock()
                frame = next(iterator, None)
                decode_ms = (clock() - t0) * 1e3
                if frame is None:
                    break
                track = tracker.step(frame.gray, frame.bgr)
                t1 = clock()
                metrics, obs = observe(frame, track, focal_px)
                state = machine.update(obs)
                metrics_ms = (clock() - t1) * 1e3
                latency = {"decode": decode_ms, "detect": track.detect_ms, "track": track.track_ms,
                           "landmarks": track.landmarks_ms, "metrics": metrics_ms,
                           "write": pending_write}
                record = frame_record(session, frame, track, metrics, state, latency)
                t2 = clock()
                for sink in sinks:
                    sink.frame(record, frame, track, metrics)
                if console is not None and (next_console is None or frame.t >= next_console):
                    console(console_line(record))
                    next_console = (frame.t if next_console is None else next_console) + 1.0
                    while next_console <= frame.t:  # after a gap in the timestamps
                        next_console += 1.0
                pending_write = (clock() - t2) * 1e3
                for k in STAGES:
                    totals[k] += latency[k]
                frames += 1
                with_face += metrics is not None
        except KeyboardInterrupt:  # the user stopped it: end as if the input had ended
            interrupted = True
        closing = machine.finish()
        summary = summary_record(session, machine, frames, with_face, totals,
                                 clock() - started, tracker, source, closing, interrupted)
        for sink in sinks:
            sink.close(summary)
    except BaseException:
        for sink in sinks:
            sink.abort()
        raise
    return summary


def summary_record(session: Session, machine: DriverStateMachine, frames: int, with_face: int,
                   totals: dict, seconds: float, tracker, source, closing: list,
                   interrupted: bool = False) -> dict:
    """The session's last JSON line: counts, rates, alarms, mean latency per stage, fps."""
    warnings = [w for w in (getattr(source, "warning", None),) if w]
    if interrupted:
        warnings.append(f"stopped by the user (Ctrl-C) after {frames} frames")
    if frames == 0:
        warnings.append("no frame was processed")
    per_frame = {k: round(v / frames, 3) if frames else None for k, v in totals.items()}
    state = machine.summary()
    return {"type": "summary", "session_uuid": session.uuid, "interrupted": interrupted,
            "frames": frames,
            "frames_with_face": with_face, "processing_s": round(seconds, 3),
            "fps": round(frames / seconds, 2) if seconds > 0 and frames else None,
            **{**state, "alarm_log": [_round_event(e) for e in state["alarm_log"]]},
            "closing_events": [_round_event(e) for e in closing],
            "latency_ms": per_frame,
            "tracker": {"detections": tracker.detections,
                        "redetections": tracker.redetections},
            "warnings": warnings}
