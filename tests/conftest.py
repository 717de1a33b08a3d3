"""Shared fixtures: where the real clips are, and skipping cleanly when they are not."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("PYVSLAM_SHARED_DATA", REPO.parent / "shared" / "data"))
DEMO_DATA = REPO / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """The read-only KITTI/TUM clips in ../shared/data; tests using it skip on a fresh clone."""
    if not (SHARED_DATA / "KITTI").is_dir() and not (SHARED_DATA / "TUM").is_dir():
        pytest.skip(f"real clips not found at {SHARED_DATA} (they ship beside the CI checkout only)")
    return SHARED_DATA


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO
