"""Where the benchmarks find the real recordings: ``$CBIL_DATA`` (as ``cbil report`` reads it), else the
development checkout's ../shared/data. Never shipped, never needed by the package."""

import os
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def data_root() -> Path:
    """The folder of the recordings (its subfolders as in ../shared/data/README.md)."""
    value = os.environ.get("CBIL_DATA")
    return Path(value) if value else ROOT.parent / "shared" / "data"
