"""When the eyes close and the mouth opens: a renewal process in seconds.

Blinks follow one another after gamma-distributed intervals (a short refractory time, then a
rate that depends on the profile).  Each blink has a closing phase, a hold and a reopening
phase, the reopening slower than the closing (as measured eyelid kinematics show, about 1.5-2.5
times); its peak closure is 1 (a full blink, fully closed during the hold) or, for an
incomplete blink, 0.5-0.8.  Long closures (0.5-1.2 s holds) and microsleeps (1-3 s holds) are
kinds of the same event.  Profiles (:data:`PROFILES`):

- ``alert``: about 17 blinks a minute, 80 ms closing, short holds, few long closures;
- ``drowsy``: about 25 a minute, slower lids, longer holds, more incomplete blinks, long
  closures and microsleeps;
- ``mixed``: alternating alert and drowsy stretches of 20-40 s, starting alert.

Yawns (3-6 s, peak mouth opening 0.8-1), talking (2-4 s of 3-5 Hz small openings) and smiles
(2-3 s) happen at random times, never together; the last two are negatives for the yawn
detector.  Everything is drawn from one ``numpy`` generator, so a seed gives one timeline.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: closure at or above this is "fully closed" (the ``C`` of a ``.tag`` file)
FULLY_CLOSED = 0.8

#: profile -> blink-process parameters (seconds; probabilities of each kind of event)
PROFILES = {
    "alert": {"interval_mean": 3.5, "refractory": 0.3, "closing": (0.06, 0.10),
              "hold": (0.02, 0.06), "reopen_ratio": (1.6, 2.4), "p_incomplete": 0.10,
              "p_long": 0.02, "p_microsleep": 0.0, "long_hold": (0.5, 1.2),
              "microsleep_hold": (1.0, 3.0)},
    "drowsy": {"interval_mean": 2.4, "refractory": 0.4, "closing": (0.09, 0.15),
               "hold": (0.06, 0.25), "reopen_ratio": (1.8, 2.6), "p_incomplete": 0.18,
               "p_long": 0.12, "p_microsleep": 0.05, "long_hold": (0.5, 1.2),
               "microsleep_hold": (1.0, 3.0)},
}
PROFILE_NAMES = ("alert", "drowsy", "mixed")


@dataclass(frozen=True)
class EyeEvent:
    """One closure of both eyes: kind (``blink``, ``incomplete_blink``, ``long_closure``,
    ``microsleep``), when it starts closing, reaches and leaves its peak, and is open again
    (s), and its peak closure."""

    kind: str
    start: float
    peak_start: float
    peak_end: float
    end: float
    peak: float

    def closure(self, t: np.ndarray) -> np.ndarray:
        """Closure in [0, peak] at times ``t`` (smoothstep ramps; 0 outside the event)."""
        t = np.asarray(t, dtype=np.float64)
        up = np.clip((t - self.start) / max(self.peak_start - self.start, 1e-9), 0, 1)
        down = np.clip((self.end - t) / max(self.end - self.peak_end, 1e-9), 0, 1)
        r = np.minimum(up, down)
        return self.peak * r * r * (3 - 2 * r)

    def to_dict(self) -> dict:
        """The event for the JSON sidecar."""
        closed = self.peak >= FULLY_CLOSED
        return {"event": self.kind, "start": round(self.start, 6), "end": round(self.end, 6),
                "peak_start": round(self.peak_start, 6), "peak_end": round(self.peak_end, 6),
                "peak": round(self.peak, 4), "fully_closed": closed}


@dataclass(frozen=True)
class MouthEvent:
    """A yawn, a stretch of talking or a smile: kind, start, end (s) and peak opening."""

    kind: str
    start: float
    end: float
    peak: float
    rate_hz: float = 0.0

    def opening(self, t: np.ndarray) -> np.ndarray:
        """Mouth opening (yawn, talking) at times ``t``."""
        t = np.asarray(t, dtype=np.float64)
        inside = (t >= self.start) & (t < self.end)
        if self.kind == "smile":
            return np.where(inside, 0.08 * self.peak, 0.0)
        if self.kind == "talking":
            phase = np.sin(np.pi * self.rate_hz * (t - self.start)) ** 2
            return np.where(inside, self.peak * phase, 0.0)
        ramp = min(1.0, (self.end - self.start) / 3)
        r = np.minimum(np.clip((t - self.start) / ramp, 0, 1), np.clip((self.end - t) / ramp,
                                                                          0, 1))
        return self.peak * r * r * (3 - 2 * r)

    def smile(self, t: np.ndarray) -> np.ndarray:
        """Smile strength in [0, 1] at times ``t`` (0 unless a smile)."""
        t = np.asarray(t, dtype=np.float64)
        if self.kind != "smile":
            return np.zeros_like(t)
        ramp = 0.3
        r = np.minimum(np.clip((t - self.start) / ramp, 0, 1), np.clip((self.end - t) / ramp,
                                                                          0, 1))
        return self.peak * r * r * (3 - 2 * r)

    def to_dict(self) -> dict:
        """The event for the JSON sidecar."""
        return {"event": self.kind, "start": round(self.start, 6), "end": round(self.end, 6),
                "peak": round(self.peak, 4)}


def _profile_at(profile: str, t: float, stretches: list) -> str:
    if profile != "mixed":
        return profile
    for start, end, name in stretches:
        if start <= t < end:
            return name
    return stretches[-1][2]


def mixed_stretches(duration: float, rng: np.random.Generator) -> list:
    """(start, end, profile) stretches of a ``mixed`` clip: alert first, then alternating,
    each 20-40 s."""
    out, t, name = [], 0.0, "alert"
    while t < duration:
        length = float(rng.uniform(20.0, 40.0))
        out.append((t, min(duration, t + length), name))
        t += length
        name = "drowsy" if name == "alert" else "alert"
    return out


def eye_events(duration: float, profile: str, rng: np.random.Generator,
               stretches: list | None = None) -> list[EyeEvent]:
    """The closures of a clip of ``duration`` s (see the module notes)."""
    if profile not in PROFILE_NAMES:
        from ...errors import ConfigError

        raise ConfigError(f"profile must be one of {', '.join(PROFILE_NAMES)}, got {profile!r}")
    stretches = stretches or [(0.0, duration, profile)]
    events: list[EyeEvent] = []
    t = float(rng.uniform(0.5, 2.0))
    while True:
        p = PROFILES[_profile_at(profile, t, stretches)]
        closing = float(rng.uniform(*p["closing"]))
        u = float(rng.uniform())
        if u < p["p_microsleep"]:
            kind, hold, peak = "microsleep", float(rng.uniform(*p["microsleep_hold"])), 1.0
        elif u < p["p_microsleep"] + p["p_long"]:
            kind, hold, peak = "long_closure", float(rng.uniform(*p["long_hold"])), 1.0
        elif u < p["p_microsleep"] + p["p_long"] + p["p_incomplete"]:
            kind, hold, peak = "incomplete_blink", float(rng.uniform(*p["hold"])), \
                float(rng.uniform(0.5, 0.75))
        else:
            kind, hold, peak = "blink", float(rng.uniform(*p["hold"])), 1.0
        reopen = closing * float(rng.uniform(*p["reopen_ratio"]))
        end = t + closing + hold + reopen
        if end > duration - 0.3:
            break
        events.append(EyeEvent(kind, t, t + closing, t + closing + hold, end, peak))
        shape = 2.0
        gap = float(rng.gamma(shape, (p["interval_mean"] - p["refractory"]) / shape))
        t = end + p["refractory"] + gap
    return events


def mouth_events(duration: float, rng: np.random.Generator, profile: str) -> list[MouthEvent]:
    """Yawns, talking and smiles of a clip, never overlapping (see the module notes)."""
    rate = {"yawn": 1 / 45.0, "talking": 1 / 30.0, "smile": 1 / 40.0}
    if profile == "drowsy":
        rate["yawn"] = 1 / 25.0
    total = sum(rate.values())
    events: list[MouthEvent] = []
    t = float(rng.exponential(1 / total))
    while t < duration:
        kind = str(rng.choice(list(rate), p=np.array(list(rate.values())) / total))
        length = {"yawn": (3.0, 6.0), "talking": (2.0, 4.0), "smile": (2.0, 3.0)}[kind]
        end = t + float(rng.uniform(*length))
        if end > duration - 0.3:
            break
        peak = float(rng.uniform(0.8, 1.0)) if kind == "yawn" else \
            float(rng.uniform(0.15, 0.3)) if kind == "talking" else 1.0
        events.append(MouthEvent(kind, t, end, peak, float(rng.uniform(3, 5))))
        t = end + 1.0 + float(rng.exponential(1 / total))
    return events


def eye_closure(events: list[EyeEvent], t: np.ndarray) -> np.ndarray:
    """Closure at times ``t`` (the events never overlap)."""
    c = np.zeros(np.shape(t))
    for e in events:
        c = np.maximum(c, e.closure(t))
    return c
