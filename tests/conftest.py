"""Shared pytest fixtures."""

from __future__ import annotations

from pathlib import Path

import pytest

SHARED_MOTIONS = Path(__file__).resolve().parents[1].parent / "shared" / "motions"


@pytest.fixture(scope="session")
def shared_motions() -> Path:
    """The folder of real reference motion files (skips the test when it is not available)."""
    if not SHARED_MOTIONS.is_dir():
        pytest.skip(f"reference motions not available: {SHARED_MOTIONS} does not exist")
    return SHARED_MOTIONS
