"""One progress rule for every command (`cbil ...` and the examples' shot commands).

* default (``auto``): a tqdm bar on standard error when it is a terminal, nothing in a pipe or a log file;
* ``--progress``: the bar even in a pipe; ``--quiet``: never a bar;
* ``--progress-json``: one JSON object a line on standard error instead of a bar, for a program that runs
  the command (the Blender add-on): ``{"event": "progress", "stage": ..., "done": ..., "total": ...,
  "fraction": ..., "note": ...}`` at most every half second and at the end of each stage.

Whatever the mode, a command ends with a line of what it wrote. :func:`add_progress_arguments` gives a parser
the three flags; :func:`set_mode` applies them for the process (the CLI does it for every command it runs).
"""

from __future__ import annotations

import json
import sys
import time

MODES = ("auto", "bar", "json", "none")
_MODE = ["auto"]


def set_mode(mode: str) -> None:
    """The progress mode of this process (one of MODES) until the next call."""
    if mode not in MODES:
        raise ValueError(f"progress mode {mode!r}: choose one of {', '.join(MODES)}")
    _MODE[0] = mode


def mode() -> str:
    return _MODE[0]


def add_progress_arguments(parser) -> None:
    """``--progress``, ``--progress-json`` and ``--quiet`` (mutually exclusive) on ``parser``."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--progress", action="store_true", help="a progress bar even when standard error is not "
                       "a terminal")
    group.add_argument("--progress-json", action="store_true", help="progress as JSON lines on standard error "
                       "(for programs that run this command)")
    group.add_argument("--quiet", action="store_true", help="no progress bar")


def mode_from_args(args) -> str:
    """The mode the flags of :func:`add_progress_arguments` ask for."""
    if getattr(args, "quiet", False):
        return "none"
    if getattr(args, "progress_json", False):
        return "json"
    return "bar" if getattr(args, "progress", False) else "auto"


class JsonProgress:
    """tqdm's calls that the project uses (``update``, ``set_postfix_str``, ``set_description``, ``close``,
    ``n``), written as JSON lines on standard error."""

    def __init__(self, total, desc: str = "", initial: float = 0, interval: float = 0.5, stream=None):
        self.total, self.desc, self.n, self.note = total, desc, initial, ""
        self.interval, self.stream, self._last = interval, stream or sys.stderr, 0.0
        self._emit(force=True)

    def _emit(self, force: bool = False, event: str = "progress") -> None:
        now = time.monotonic()
        if not force and now - self._last < self.interval:
            return
        self._last = now
        total = self.total if self.total else None
        line = {"event": event, "stage": self.desc, "done": self.n, "total": total,
                "fraction": None if not total else round(min(1.0, self.n / total), 4), "note": self.note}
        self.stream.write(json.dumps(line) + "\n")
        self.stream.flush()

    def update(self, n: float = 1) -> None:
        self.n += n
        self._emit()

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> None:
        self.note = str(s)

    def set_description(self, desc: str = "", refresh: bool = True) -> None:
        self.desc = str(desc)
        self._emit(force=True)

    def close(self) -> None:
        self._emit(force=True, event="stage_done")

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def progress_bar(total: float, enabled: bool = True, unit: str = "it", unit_scale: bool = False, initial: float = 0,
                 desc: str = ""):
    """A progress display of ``total`` steps by the process's mode (module notes): a tqdm bar, JSON lines or a
    silent bar; ``enabled`` False is always silent (a caller's own quiet setting)."""
    from tqdm import tqdm

    current = mode()
    if enabled and current == "json":
        return JsonProgress(total, desc=desc, initial=initial)
    show = enabled and (current == "bar" or (current == "auto" and sys.stderr.isatty()))
    return tqdm(total=total, initial=initial, unit=unit, unit_scale=unit_scale, disable=not show, desc=desc or None,
                file=sys.stderr, dynamic_ncols=True, smoothing=0.1, mininterval=0.5)
