"""Shared fixtures: the real data folder beside the project."""

from __future__ import annotations

from pathlib import Path

import pytest

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """``../shared/data``; tests that need it skip with a message where it is absent."""
    if not DATA.is_dir():
        pytest.skip(f"real data folder {DATA} is absent (a clone outside the workspace)")
    return DATA


def data_file(shared_data: Path, name: str) -> Path:
    p = shared_data / name
    if not p.exists():
        pytest.skip(f"{p} is absent")
    return p
