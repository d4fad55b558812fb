"""One writer per run folder: an exclusive `fcntl` lock on RUN_DIR/.lock, held while train.py runs.

The kernel releases the lock when the process ends, however it ends (kill -9 included), so no
stale lock outlives its holder; the file keeps the holder's pid for the message a second writer
gets. Readers (evaluate, export, the viewer) never take it.

    lock = acquire(run_dir)   # RunLocked if another process holds it
    ...
    lock.close()              # or let the process end
    check(run_dir)            # RunLocked if a process holds it now; takes nothing
"""

from __future__ import annotations

import fcntl
import os
import pathlib

LOCK = ".lock"


class RunLocked(RuntimeError):
    """Another live process writes this run folder."""


def _take(fh, run_dir) -> None:
    """flock's exclusive lock on the open lock file, or RunLocked naming the pid it holds."""
    try:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        fh.seek(0)
        holder = fh.read().strip() or "unknown"
        fh.close()
        raise RunLocked(
            f"{run_dir} is being written by another train.py (pid {holder}); wait for it to end or stop it first"
        ) from None


def acquire(run_dir: pathlib.Path):
    """Takes RUN_DIR/.lock (the folder must exist); returns the open file that holds the lock."""
    fh = open(pathlib.Path(run_dir) / LOCK, "a+")  # noqa: SIM115 - held open for the run's lifetime
    _take(fh, run_dir)
    fh.seek(0)
    fh.truncate()
    fh.write(f"{os.getpid()}\n")
    fh.flush()
    return fh


def check(run_dir: pathlib.Path) -> None:
    """RunLocked if another live process holds RUN_DIR's lock; nothing is made or kept."""
    path = pathlib.Path(run_dir) / LOCK
    if path.exists():
        with open(path) as fh:
            _take(fh, run_dir)  # released when the file closes
