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


def needs_cpu(feature: str) -> None:
    """Skip a test of vector kernels the CPU lacks; under ``CI=true``, fail instead when the CPU
    has the feature but this build of voxray cannot use it (the test would report a pass it
    never ran)."""
    import os

    from voxray import _core

    if feature in _core.cpu_features():
        return
    flags = ""
    try:
        flags = Path("/proc/cpuinfo").read_text()
    except OSError:
        pass
    cpu_has = f" {feature}" in flags or (feature == "avx512" and " avx512f" in flags)
    if os.environ.get("CI") == "true" and cpu_has:
        pytest.fail(f"the CPU has {feature} but voxray's {feature} kernels are not there: the test cannot run")
    pytest.skip(f"no {feature} on this CPU: the vector kernels are not exercised")
