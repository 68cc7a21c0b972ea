"""Where the benchmarks find the real recordings: ``$CBIL_DATA`` (read by the package's
``report.references.data_folder``, as ``cbil report`` reads it), else the development checkout's
../shared/data. Never shipped, never needed by the package."""

from pathlib import Path

from cbil_taichi.report.references import data_folder

ROOT = Path(__file__).resolve().parents[1]


def data_root() -> Path:
    """The folder of the recordings (its subfolders as in ../shared/data/README.md)."""
    return data_folder(None) or ROOT.parent / "shared" / "data"
