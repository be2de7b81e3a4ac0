"""The driver's own open-eye EAR, and from it the closure fraction of each frame.

Eyes differ: one driver's open EAR is 0.24, another's 0.33.  The baseline is a high
percentile (``open_ear_percentile``) of the certain EAR values of a calibration period:

- ``calibrate``: the first ``calibrate_s`` seconds of the session (fixed afterwards; if no
  certain frame was seen by then, the first ``calibrate_s`` seconds that have one);
- ``rolling``: the last ``calibrate_s`` seconds, at every frame once that much time has passed.

closure = (open - EAR) / (open - closed_ear_ratio * open), clipped to [0, 1]: 0 for an eye as
open as the baseline, 1 for one at ``closed_ear_ratio`` of it or below.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from .options import DSMOptions
from .windows import EPS


class Baseline:
    """The calibration state of one session (see the module notes)."""

    def __init__(self, options: DSMOptions):
        self.options = options
        self.open_ear: float | None = None
        self.calibrated_at: float | None = None
        self._samples: deque = deque()
        self._start: float | None = None

    def update(self, t: float, ear: float | None) -> dict | None:
        """Add a frame (``ear`` None when the eye state is uncertain or there is no face);
        returns the ``calibrated`` event the first time the baseline is known, else None."""
        o = self.options
        if self._start is None:
            self._start = t
        if ear is not None:
            self._samples.append((t, ear))
        if o.baseline == "rolling":
            while self._samples and self._samples[0][0] < t - o.calibrate_s - EPS:
                self._samples.popleft()
            if t - self._start >= o.calibrate_s - EPS and self._samples:
                self.open_ear = self._percentile()
                if self.calibrated_at is None:
                    self.calibrated_at = t
                    return self._event(t)
            return None
        if self.open_ear is None and t - self._start >= o.calibrate_s - EPS and self._samples:
            self.open_ear = self._percentile()
            self.calibrated_at = t
            self._samples.clear()
            return self._event(t)
        if self.open_ear is None and not self._samples:
            self._start = t  # nothing certain yet: the calibration period starts later
        return None

    def _percentile(self) -> float:
        return float(np.percentile([e for _, e in self._samples],
                                   self.options.open_ear_percentile))

    def _event(self, t: float) -> dict:
        return {"event": "calibrated", "t": t, "open_ear": self.open_ear,
                "closed_ear": self.open_ear * self.options.closed_ear_ratio}

    def closure(self, ear: float | None) -> float | None:
        """The closure fraction of ``ear`` (None before calibration or without an EAR)."""
        if ear is None or self.open_ear is None or self.open_ear <= 0:
            return None
        span = self.open_ear * (1.0 - self.options.closed_ear_ratio)
        return float(min(1.0, max(0.0, (self.open_ear - ear) / span)))

    def to_dict(self) -> dict:
        """The calibration for the session's records."""
        o = self.options
        return {"mode": o.baseline, "seconds": o.calibrate_s,
                "percentile": o.open_ear_percentile, "open_ear": self.open_ear,
                "closed_ear_ratio": o.closed_ear_ratio, "calibrated_at": self.calibrated_at}
