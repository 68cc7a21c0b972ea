"""Shared test set-up: Taichi on the CPU once per session, paths to optional reference data."""

import os
from pathlib import Path

import pytest

# kernels compile at Taichi's opt_level 0 here and in every subprocess the tests start (the suite makes
# hundreds of Schools of different sizes, each compiled anew; cbil_taichi/runtime.py)
os.environ.setdefault("CBIL_FAST_COMPILE", "1")

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = ROOT.parent / "shared" / "data"


def pytest_configure(config):
    config.addinivalue_line("markers", "blender: imports an exported shot into Blender (bpy venv)")
    config.addinivalue_line("markers", "slow: takes more than a few seconds")
    from cbil_taichi.runtime import init_taichi

    init_taichi()


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """../shared/data, or skip when this checkout has no reference data beside it."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"reference data not found at {SHARED_DATA}")
    return SHARED_DATA
