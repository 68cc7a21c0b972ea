"""What both training loops (PPO in ``learn/trainer.py``, the MVAE in ``mvae/train.py``) keep in a
run folder besides their weights: a CSV log that survives a kill and is cut back on resume, a timer
for periodic checkpoints (their progress display: cbil_taichi/progress.py).
"""

from __future__ import annotations

import csv
import os
import time
from pathlib import Path
from typing import Iterable

from .atomic import atomic_path


class CsvLog:
    """A run's log.csv: one row per call, flushed and fsynced (a killed run keeps every row it
    wrote). ``fields`` come first; with ``extra=True`` the first row's other keys follow, sorted,
    and a resumed log keeps its own header."""

    def __init__(self, path: str | Path, fields: Iterable[str], extra: bool = False):
        self.path, self.fields, self.extra = Path(path), list(fields), extra
        self.header: list[str] | None = None

    def _read_header(self) -> list[str] | None:
        if not self.path.is_file():
            return None
        with open(self.path, newline="") as fh:
            return next(csv.reader(fh), None)

    def start(self) -> None:
        """Begin a new log (an empty file with no header yet when the header depends on the first row)."""
        with atomic_path(self.path) as tmp:
            with open(tmp, "w", newline="") as fh:
                if not self.extra:
                    csv.writer(fh).writerow(self.fields)
        self.header = None if self.extra else list(self.fields)

    def truncate(self, key: str, last: int) -> None:
        """On resume: keep the rows whose ``key`` is at most ``last`` (those of the checkpoint)."""
        if not self.path.is_file():
            return
        with open(self.path, newline="") as fh:
            rows = list(csv.reader(fh))
        if not rows:
            return
        col = rows[0].index(key)
        kept = [rows[0]] + [r for r in rows[1:] if len(r) > col and r[col].isdigit() and int(r[col]) <= last]
        with atomic_path(self.path) as tmp:
            with open(tmp, "w", newline="") as fh:
                csv.writer(fh).writerows(kept)
        self.header = rows[0]

    def write(self, row: dict) -> None:
        """Append ``row`` (missing fields are written as nan; floats with 6 significant digits)."""
        if self.header is None:
            self.header = self._read_header()
        new = not self.header
        if new:
            self.header = self.fields + (sorted(k for k in row if k not in self.fields) if self.extra else [])
        with open(self.path, "a", newline="") as fh:
            writer = csv.writer(fh)
            if new:
                writer.writerow(self.header)
            writer.writerow([_fmt(row.get(k, float("nan"))) for k in self.header])
            fh.flush()
            os.fsync(fh.fileno())


def read_log(path: str | Path) -> list[dict]:
    """A log.csv's rows with numbers as floats (nan where a cell is empty or not a number); [] without a file."""
    path = Path(path)
    if not path.is_file():
        return []
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    out = []
    for row in rows:
        parsed = {}
        for key, value in row.items():
            try:
                parsed[key] = float(value)
            except (TypeError, ValueError):
                parsed[key] = float("nan")
        out.append(parsed)
    return out


def _fmt(value) -> str:
    return f"{value:.6g}" if isinstance(value, float) else str(value)


class CheckpointTimer:
    """``due()`` once every ``seconds`` of wall time (0: every time it is asked)."""

    def __init__(self, seconds: float):
        self.seconds = float(seconds)
        self.last = time.monotonic()

    def due(self) -> bool:
        return time.monotonic() - self.last >= self.seconds

    def reset(self) -> None:
        self.last = time.monotonic()
