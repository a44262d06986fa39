"""One training process per run folder.

Runs are resumed across sessions, and a run started again while an earlier process of it still
trains (an orphan left by a shell, a second terminal) would append its logs and checkpoints among
the first one's, silently. The trainer holds an exclusive lock on ``RUN/.train.lock`` while it
trains; a second one fails at once, naming the first. The lock is the OS's (``flock``): it goes
with the process, so a killed run leaves nothing to clean up. Where there is no ``flock``
(Windows) or the filesystem refuses it, training goes on unlocked.
"""

from __future__ import annotations

import contextlib
import os
import socket
from pathlib import Path

try:
    import fcntl
except ImportError:  # Windows
    fcntl = None

LOCK_NAME = ".train.lock"


class RunFolderBusy(RuntimeError):
    """Another process is training into this run folder."""


@contextlib.contextmanager
def run_lock(run_dir: str | Path, enabled: bool = True):
    """Hold ``run_dir``'s training lock for the ``with`` block; :class:`RunFolderBusy` if another process has it."""
    if not enabled or fcntl is None:
        yield
        return
    path = Path(run_dir) / LOCK_NAME
    path.parent.mkdir(parents=True, exist_ok=True)
    f = open(path, "a+")
    try:
        locked = True
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            f.seek(0)
            holder = f.read().strip() or "another process"
            raise RunFolderBusy(f"{run_dir} is being trained into by {holder}: stop that run first (SIGTERM ends it "
                                f"with a checkpoint) or give this one another --run-dir") from None
        except OSError:  # e.g. a network filesystem without locks
            locked = False
        if locked:
            f.seek(0)
            f.truncate()
            f.write(f"pid {os.getpid()} on {socket.gethostname()}\n")
            f.flush()
        try:
            yield
        finally:
            if locked:
                fcntl.flock(f, fcntl.LOCK_UN)
    finally:
        f.close()
