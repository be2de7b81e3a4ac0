"""Moving windows in seconds of frame time: time-weighted fractions (PERCLOS) and event rates
(blinks per minute), both independent of the frame rate.

A frame's state holds from its timestamp until the next frame's, so a window's fraction is a
ratio of durations, not of frame counts: the same signal sampled at 30, 15 or 5 fps gives the
same fraction wherever its changes fall on the common frame times.
"""

from __future__ import annotations

from collections import deque

#: tolerance of every comparison of times (s): frame times are sums and quotients of floats
EPS = 1e-6


class TimeFraction:
    """Fractions of time over the last ``window_s`` seconds.

    ``add(t0, t1, weights)`` records the interval [t0, t1) of one frame with a tuple of
    per-channel flags (0/1 or fractions); channel 0 is the denominator (e.g. "the eye state
    is certain") and the others numerators (e.g. "closed while certain").  ``fractions(now)``
    gives, per numerator channel, its time over the denominator's time within [now - window,
    now], or None where the denominator's time is zero.
    """

    def __init__(self, window_s: float, channels: int):
        self.window_s, self.channels = float(window_s), channels
        self._segments: deque = deque()
        self._totals = [0.0] * channels
        self._start: float | None = None

    def add(self, t0: float, t1: float, weights: tuple) -> None:
        """Record one frame's interval [t0, t1) with ``weights`` (one per channel)."""
        if self._start is None:
            self._start = t0
        length = t1 - t0
        if length <= 0:
            return
        self._segments.append((t0, t1, weights))
        for k in range(self.channels):
            self._totals[k] += length * weights[k]

    def is_full(self, now: float) -> bool:
        """Whether the window has filled: ``window_s`` seconds have passed since the first
        frame."""
        return self._start is not None and now - self._start >= self.window_s - EPS

    def fractions(self, now: float) -> list:
        """Per numerator channel, its fraction of the denominator's time in the window."""
        begin = now - self.window_s
        while self._segments and self._segments[0][1] <= begin + EPS:
            t0, t1, w = self._segments.popleft()
            for k in range(self.channels):
                self._totals[k] -= (t1 - t0) * w[k]
        sums = list(self._totals)
        if self._segments and self._segments[0][0] < begin:
            t0, _, w = self._segments[0]
            for k in range(self.channels):  # only the part of the oldest frame in the window
                sums[k] -= (begin - t0) * w[k]
        if not self._segments:
            self._totals = [0.0] * self.channels  # no drift from many subtractions
        denominator = sums[0]
        if denominator <= EPS:
            return [None] * (self.channels - 1)
        return [min(1.0, max(0.0, s / denominator)) for s in sums[1:]]


class EventTimes:
    """Times of events within the last ``window_s`` seconds (blinks, yawns)."""

    def __init__(self, window_s: float):
        self.window_s = float(window_s)
        self._times: deque = deque()

    def add(self, t: float) -> None:
        """Record an event at time ``t``."""
        self._times.append(t)

    def count(self, now: float) -> int:
        """Events in (now - window, now]."""
        while self._times and self._times[0] <= now - self.window_s + EPS:
            self._times.popleft()
        return len(self._times)

    def clear(self) -> None:
        """Forget every event."""
        self._times.clear()
