"""The driver-state machine: per-frame observations (time, EAR, MAR, pose) in, per-frame flags,
PERCLOS, events and alarms out.  Everything is in seconds of frame time (thresholds in
:class:`~hwcodesign.dsm.options.DSMOptions`), so the event times do not depend on the frame
rate; a time threshold is reached at the first frame whose time is at or past it.

Eye state per frame: ``none`` (no face), ``uncertain`` (head turned or pitched beyond the
``uncertain_*`` limits, or no pose), else ``closed`` (EAR < ``ear_closed``) or ``open``.  An
uncertain frame is excluded from PERCLOS and never counted as closed: it ends a closure
without counting it (nothing is known about the eyes meanwhile).

A closure ends at its first open frame once the eyes have stayed open ``reopen_min_s``, that is
at the first frame, open or closed, that comes ``reopen_min_s`` or more after it.  Open frames
shorter than that inside a closure are a flicker of the landmarks: the closure goes on, and so
does the EYES_CLOSED alarm (which comes on only at a closed frame; ``closed_alarm_frames``, the
deliverable's counter, counts consecutive closed frames instead).  An uncertain or faceless
frame before that ends it there.

Events (dicts with ``event`` and ``t``): ``blink`` / ``long_closure`` (``t`` the first open
frame, with ``start`` and ``duration``; reported at the frame that ends the closure),
``yawn`` (at its end, with ``start`` and ``duration``), ``calibrated`` (the open-eye
baseline), and ``alarm`` with ``alarm`` (EYES_CLOSED, DROWSY, DISTRACTED, NO_FACE,
BREAK_SUGGESTED) and ``state`` ``on`` / ``off``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .baseline import Baseline
from .options import DSMOptions
from .windows import EPS, EventTimes, TimeFraction

ALARMS = ("EYES_CLOSED", "DROWSY", "DISTRACTED", "NO_FACE", "BREAK_SUGGESTED")
EYE_STATES = ("open", "closed", "uncertain", "none")


@dataclass(frozen=True)
class Observation:
    """What one frame shows: its time (s) and, with a face, EAR (mean and per eye), MAR and
    pose in degrees (None where the pose solver failed)."""

    t: float
    face: bool
    ear: float | None = None
    mar: float | None = None
    yaw: float | None = None
    pitch: float | None = None
    roll: float | None = None


@dataclass
class FrameState:
    """The machine's verdict on one frame."""

    eye_state: str
    eyes_closed: bool
    closure: float | None
    yawning: bool
    looking_left: bool
    looking_right: bool
    distracted: bool
    perclos: dict
    blinks: int
    blink_rate_per_min: float | None
    yawns: int
    events: list = field(default_factory=list)
    alarms: list = field(default_factory=list)

    @property
    def alert(self) -> bool:
        """Whether any alarm is on."""
        return bool(self.alarms)


class _Timer:
    """A condition that must hold without a break for some time: when it started, and
    whether it has lasted long enough."""

    def __init__(self):
        self.since: float | None = None

    def update(self, condition: bool, t: float) -> None:
        if not condition:
            self.since = None
        elif self.since is None:
            self.since = t

    def lasted(self, t: float, seconds: float) -> bool:
        return self.since is not None and t - self.since >= seconds - EPS


class DriverStateMachine:
    """Feed :meth:`update` one :class:`Observation` per frame in time order; call
    :meth:`finish` at the end (it closes what is open and returns the last events)."""

    def __init__(self, options: DSMOptions | None = None):
        self.options = o = options or DSMOptions()
        self.baseline = Baseline(o)
        self.perclos = TimeFraction(o.perclos_window_s, 2)  # certain; closed by EAR
        self.perclos_closure = TimeFraction(o.perclos_window_s, 3)  # calibrated; P70, P80
        self.blink_times = EventTimes(o.perclos_window_s)
        self.yawn_times = EventTimes(o.yawn_break_window_s)
        self._closed, self._distracted, self._no_face = _Timer(), _Timer(), _Timer()
        self._reopened: float | None = None  # first open frame after a closure, not yet final
        self._closed_run = 0  # consecutive closed frames (closed_alarm_frames counts these)
        self._yawn_since: float | None = None
        self._yawn_counted = False
        self._alarms: dict[str, float] = {}
        self._break_until: float | None = None
        self._prev: tuple | None = None  # (t, weights) of the previous frame
        self._start: float | None = None
        self.last_t: float | None = None
        self.counts = {"blinks": 0, "long_closures": 0, "yawns": 0}
        self.blink_durations: list[float] = []
        self.alarm_log: list[dict] = []

    # -- per frame ---------------------------------------------------------------------
    def eye_state(self, obs: Observation) -> str:
        """``none``, ``uncertain``, ``closed`` or ``open`` (module notes)."""
        o = self.options
        if not obs.face or obs.ear is None:
            return "none"
        if obs.yaw is None or obs.pitch is None or abs(obs.yaw) > o.uncertain_yaw_deg \
                or abs(obs.pitch) > o.uncertain_pitch_deg:
            return "uncertain"
        return "closed" if obs.ear < o.ear_closed else "open"

    def update(self, obs: Observation) -> FrameState:
        """The state after the frame ``obs``."""
        o, t, events = self.options, float(obs.t), []
        if self.last_t is not None and t < self.last_t:
            t = self.last_t  # a timestamp that goes back is held at the last one
        if self._start is None:
            self._start = t
        state = self.eye_state(obs)
        certain = state in ("open", "closed")
        calibrated = self.baseline.update(t, obs.ear if certain else None)
        if calibrated:
            events.append(calibrated)
        closure = self.baseline.closure(obs.ear) if certain else None
        # PERCLOS: the previous frame's state held until now
        if self._prev is not None:
            self.perclos.add(self._prev[0], t, self._prev[1])
            self.perclos_closure.add(self._prev[0], t, self._prev[2])
        known = closure is not None
        self._prev = (t, (1.0 if certain else 0.0, 1.0 if state == "closed" else 0.0),
                      (1.0 if known else 0.0, 1.0 if known and closure >= 0.7 else 0.0,
                       1.0 if known and closure >= 0.8 else 0.0))
        self._eyes(state, t, events)
        self._yawn(obs, t, events)
        looking_left, looking_right, distracted = self._head(obs, t, events)
        self._no_face.update(not obs.face, t)
        self._switch("NO_FACE", self._no_face.lasted(t, o.no_face_s), t, events)
        full = self.perclos.is_full(t)
        (ear_f,) = self.perclos.fractions(t)
        p70, p80 = self.perclos_closure.fractions(t)
        perclos = {"ear": ear_f, "p70": p70, "p80": p80, "valid": full}
        self._switch("DROWSY", full and ear_f is not None and ear_f > o.perclos_alarm, t, events)
        blinks_in_window = self.blink_times.count(t)
        rate = blinks_in_window / (o.perclos_window_s / 60.0) if full else None
        self.last_t = t
        return FrameState(
            eye_state=state, eyes_closed=state == "closed", closure=closure,
            yawning=self._yawn_counted, looking_left=looking_left, looking_right=looking_right,
            distracted=distracted, perclos=perclos, blinks=self.counts["blinks"],
            blink_rate_per_min=rate, yawns=self.counts["yawns"], events=events,
            alarms=sorted(self._alarms))

    def _eyes(self, state: str, t: float, events: list) -> None:
        o, timer = self.options, self._closed
        if state == "closed":
            if self._reopened is not None and t - self._reopened >= o.reopen_min_s - EPS:
                self._closure(timer.since, self._reopened, events)  # open long enough: ended
                timer.update(False, t)
            self._reopened = None  # else open shorter than reopen_min_s: the closure goes on
            timer.update(True, t)
        elif timer.since is not None:
            if self._reopened is None:
                self._reopened = t
            if state != "open" or t - self._reopened >= o.reopen_min_s - EPS:
                if self._reopened < t or state == "open":  # the eyes were seen open
                    self._closure(timer.since, self._reopened, events)
                timer.update(False, t)
                self._reopened = None
        self._closed_run = self._closed_run + 1 if state == "closed" else 0
        if o.closed_alarm_frames is not None:  # the deliverable's counter: consecutive frames
            on = self._closed_run >= o.closed_alarm_frames
        else:  # on at a closed frame, and on through a flicker until the closure ends
            on = timer.lasted(t, o.closed_alarm_s) \
                and (state == "closed" or "EYES_CLOSED" in self._alarms)
        self._switch("EYES_CLOSED", on, t, events)

    def _closure(self, start: float, end: float, events: list) -> None:
        """Count the closure ``[start, end)`` (end: its first open frame) as a blink or a long
        closure (shorter than ``blink_min_s``: neither)."""
        o, duration = self.options, end - start
        if duration >= o.long_closure_s - EPS:
            self.counts["long_closures"] += 1
            events.append({"event": "long_closure", "t": end, "start": start,
                           "duration": duration})
        elif duration >= o.blink_min_s - EPS:
            self.counts["blinks"] += 1
            self.blink_durations.append(duration)
            self.blink_times.add(end)
            events.append({"event": "blink", "t": end, "start": start, "duration": duration})

    def _yawn(self, obs: Observation, t: float, events: list) -> None:
        o = self.options
        mar = obs.mar if obs.face else None
        if self._yawn_since is None:
            if mar is not None and mar > o.yawn_mar_open:
                self._yawn_since, self._yawn_counted = t, False
        elif mar is None or mar < o.yawn_mar_close:
            if self._yawn_counted:
                events.append({"event": "yawn", "t": t, "start": self._yawn_since,
                               "duration": t - self._yawn_since})
            self._yawn_since, self._yawn_counted = None, False
        if self._yawn_since is not None and not self._yawn_counted \
                and t - self._yawn_since >= o.yawn_min_s - EPS:
            self._yawn_counted = True
            self.counts["yawns"] += 1
            self.yawn_times.add(t)
            if self.yawn_times.count(t) >= o.yawn_break_count:
                self._break_until = t + o.break_alarm_s
                self.yawn_times.clear()
        on = self._break_until is not None and t < self._break_until - EPS
        self._switch("BREAK_SUGGESTED", on, t, events)

    def _head(self, obs: Observation, t: float, events: list) -> tuple[bool, bool, bool]:
        o = self.options
        posed = obs.face and obs.yaw is not None and obs.pitch is not None
        left = posed and obs.yaw > o.look_yaw_deg
        right = posed and obs.yaw < -o.look_yaw_deg
        away = posed and (abs(obs.yaw) > o.distraction_yaw_deg
                          or abs(obs.pitch) > o.distraction_pitch_deg)
        self._distracted.update(away, t)
        distracted = self._distracted.lasted(t, o.distraction_s)
        self._switch("DISTRACTED", distracted, t, events)
        return left, right, distracted

    def _switch(self, alarm: str, on: bool, t: float, events: list) -> None:
        if on and alarm not in self._alarms:
            self._alarms[alarm] = t
            event = {"event": "alarm", "alarm": alarm, "state": "on", "t": t}
        elif not on and alarm in self._alarms:
            start = self._alarms.pop(alarm)
            event = {"event": "alarm", "alarm": alarm, "state": "off", "t": t,
                     "start": start, "duration": t - start}
        else:
            return
        events.append(event)
        self.alarm_log.append(event)

    # -- the end -------------------------------------------------------------------------
    def finish(self) -> list:
        """Close every open alarm and yawn at the last frame's time, and count a closure whose
        eyes had reopened (for less than ``reopen_min_s``) when the frames ran out; the events
        this makes."""
        events: list = []
        if self.last_t is None:
            return events
        t = self.last_t
        if self._reopened is not None and self._closed.since is not None:
            self._closure(self._closed.since, self._reopened, events)
            self._closed.update(False, t)
            self._reopened = None
        if self._yawn_since is not None and self._yawn_counted:
            events.append({"event": "yawn", "t": t, "start": self._yawn_since,
                           "duration": t - self._yawn_since})
        self._yawn_since = None
        for alarm in list(self._alarms):
            self._switch(alarm, False, t, events)
        return events

    def summary(self) -> dict:
        """Counts, rates and the alarm log of the session so far."""
        duration = 0.0 if self._start is None else (self.last_t or 0.0) - self._start
        minutes = duration / 60.0
        durations = self.blink_durations
        alarms: dict[str, int] = {}
        for e in self.alarm_log:
            if e["state"] == "on":
                alarms[e["alarm"]] = alarms.get(e["alarm"], 0) + 1
        return {
            "duration_s": duration,
            "blinks": self.counts["blinks"],
            "blink_rate_per_min": self.counts["blinks"] / minutes if minutes > 0 else None,
            "mean_blink_s": sum(durations) / len(durations) if durations else None,
            "long_closures": self.counts["long_closures"],
            "yawns": self.counts["yawns"],
            "alarms": alarms,
            "alarm_log": list(self.alarm_log),
            "calibration": self.baseline.to_dict(),
        }
