"""One run at a time per profile: an exclusive lock on artifacts/<profile>/.lock.

The lock is a POSIX record lock (fcntl.lockf): the kernel drops it when the holding process
exits or is killed, so a lock left by a killed run is simply taken over, and it is not inherited
by the worker processes a stage forks. The file holds the holder's pid, stage and start time,
which a second run prints when it stops.
"""
from __future__ import annotations

import datetime as dt
import fcntl
import json
import os
from pathlib import Path

from socialwm.errors import LockedError


def acquire(artifacts_root: str | Path, stage: str):
    """Lock artifacts_root/.lock for this process (released when it exits); returns the open file.
    LockedError naming the holder when another process has it."""
    path = Path(artifacts_root) / ".lock"
    path.parent.mkdir(parents=True, exist_ok=True)
    fh = open(path, "a+")
    try:
        fcntl.lockf(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        fh.seek(0)
        try:
            holder = json.loads(fh.read() or "{}")
        except ValueError:
            holder = {}
        fh.close()
        raise LockedError(f"{path}: profile '{Path(artifacts_root).name}' is in use by pid {holder.get('pid', '?')} "
                          f"(stage {holder.get('stage', '?')}, started {holder.get('started', '?')}); "
                          f"wait for it to finish or stop it, then rerun") from None
    fh.seek(0)
    fh.truncate()
    fh.write(json.dumps({"pid": os.getpid(), "stage": stage,
                         "started": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")}) + "\n")
    fh.flush()
    return fh


def release(fh) -> None:
    """Drop the lock (the file stays: truncating it would race with the next holder)."""
    fcntl.lockf(fh, fcntl.LOCK_UN)
    fh.close()
