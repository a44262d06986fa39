"""Where a command writes when it is not told: a new folder under ``runs/``, named after the command
and the time it started, so that two runs never write into one folder and a user who left out
``--out`` or ``--run-dir`` still finds everything in one place."""

from __future__ import annotations

from datetime import datetime
from pathlib import Path


def new_run_dir(name: str) -> Path:
    """``runs/<name>-<YYYYmmdd-HHMMSS>`` (relative to the working directory)."""
    return Path("runs") / f"{name}-{datetime.now().strftime('%Y%m%d-%H%M%S')}"
