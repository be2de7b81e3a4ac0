"""``journal:FILE`` storage with heartbeats, so that a killed worker's trial is failed and
retried there as in an RDB storage (Optuna's journal storage has no heartbeats: a trial whose
worker was killed stayed RUNNING, and ``--resume`` waited for it for ever).

A running trial's heartbeat is its system attribute ``heartbeat`` (seconds since the epoch,
written every ``interval`` seconds by Optuna's heartbeat thread); a RUNNING trial whose last
beat is older than ``grace`` seconds is stale.  Machines sharing a journal over a network file
system must keep their clocks within a few seconds of each other.

The file itself is checked before Optuna opens it: it must be a regular file (or not exist
yet, in a folder that can hold it) whose first line is a journal record, so that
``journal:/dev/null``, a folder or someone else's file is refused instead of being appended to.
"""

from __future__ import annotations

import json
import os
import stat
import time
from pathlib import Path

from optuna.exceptions import UpdateFinishedTrialError
from optuna.storages._heartbeat import BaseHeartbeat
from optuna.storages.journal import JournalFileBackend, JournalStorage
from optuna.trial import TrialState

from ..errors import ConfigError

HEARTBEAT_ATTR = "heartbeat"
_FIRST_LINE_BYTES = 1 << 20  # a journal's first record (the study's creation) is short


def check_journal_file(path: str) -> Path:
    """``path`` as a journal file that may be opened (see the module notes); ConfigError
    otherwise.  The parent folder is created when missing."""
    p = Path(path)
    try:
        info = p.stat()
    except FileNotFoundError:
        try:
            p.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigError(f"--storage journal:{path}: cannot create its folder "
                              f"({exc.strerror or exc})") from None
        return p
    except OSError as exc:
        raise ConfigError(f"--storage journal:{path}: {exc.strerror or exc}") from None
    if stat.S_ISDIR(info.st_mode):
        raise ConfigError(f"--storage journal:{path} is a folder; give a journal file")
    if not stat.S_ISREG(info.st_mode):
        raise ConfigError(f"--storage journal:{path} is not a regular file (a device, FIFO or "
                          "socket)")
    if info.st_size:
        with open(p, "rb") as f:
            first = f.readline(_FIRST_LINE_BYTES)
        try:
            record = json.loads(first)
        except ValueError:
            record = None
        if not isinstance(record, dict) or "op_code" not in record:
            raise ConfigError(f"--storage journal:{path} is not an Optuna journal (its first "
                              "line is no journal record); refusing to append to it")
    return p


class HeartbeatJournalStorage(JournalStorage, BaseHeartbeat):
    """A journal storage whose running trials send heartbeats (see the module notes)."""

    def __init__(self, path: str, interval: int, grace: int, stale_callback) -> None:
        super().__init__(JournalFileBackend(str(check_journal_file(path))))
        self._interval, self._grace, self._stale_callback = interval, grace, stale_callback

    def record_heartbeat(self, trial_id: int) -> None:
        """Write the trial's heartbeat; a trial another worker already failed is left alone."""
        try:
            self.set_trial_system_attr(trial_id, HEARTBEAT_ATTR, time.time())
        except (UpdateFinishedTrialError, KeyError):
            pass

    def _get_stale_trial_ids(self, study_id: int) -> list[int]:
        now = time.time()
        return [t._trial_id for t in self.get_all_trials(study_id, deepcopy=False,
                                                         states=(TrialState.RUNNING,))
                if now - float(t.system_attrs.get(HEARTBEAT_ATTR, now)) > self._grace]

    def get_heartbeat_interval(self) -> int:
        return self._interval

    def get_heartbeat_stale_trial_callback(self):
        return self._stale_callback


def journal_path(url: str) -> str:
    """The file of a ``journal:PATH`` (or ``journal://PATH``) URL; ConfigError when empty."""
    path = url[len("journal:"):]
    path = path[2:] if path.startswith("//") else path
    if not path:
        raise ConfigError("--storage journal:PATH needs a file path")
    return os.fspath(path)

