"""Command-line plumbing shared by `cbil` and the examples: one-line errors, exit code 2."""

import argparse
import sys
from typing import Callable, Sequence

from .errors import UserError

EXIT_USAGE = 2


class ArgumentParser(argparse.ArgumentParser):
    """argparse that reports bad arguments in one line (``prog: error: ...``) and exits with 2."""

    def error(self, message: str):  # noqa: D401 - argparse API
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}; see --help\n")


def number_type(convert, low: float, high: float = float("inf"), low_open: bool = False,
                high_open: bool = False, what: str = "a number"):
    """An argparse ``type=`` that converts with ``convert`` (int or float) and checks the range;
    the error names the value and what to pass instead."""
    def parse(text: str):
        try:
            value = convert(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"'{text}' is not {what}")
        too_low = value <= low if low_open else value < low
        too_high = value >= high if high_open else value > high
        if too_low or too_high or value != value:
            raise argparse.ArgumentTypeError(f"{text} is out of range; pass {what}")
        return value
    return parse


positive_int = number_type(int, 1, what="a positive whole number such as 100")
"""argparse type: an integer >= 1."""
non_negative_int = number_type(int, 0, what="a whole number >= 0")
"""argparse type: an integer >= 0."""
positive_float = number_type(float, 0.0, float("inf"), low_open=True, high_open=True,
                             what="a positive finite number")
"""argparse type: a finite number > 0."""
non_negative_float = number_type(float, 0.0, float("inf"), high_open=True, what="a finite number >= 0")
"""argparse type: a finite number >= 0."""


def prepare_output(out: str, extensions: Sequence[str], flag: str = "--out") -> "Path":
    """Check an output path before any work: known extension, folder creatable and writable.

    A missing folder is created; nothing else is written. ``flag`` names the option in errors.
    """
    import os
    import tempfile
    from pathlib import Path

    path = Path(out)
    if path.suffix.lower() not in extensions:
        raise UserError(f"{flag} {out}: unknown extension '{path.suffix}'; use one of {', '.join(extensions)}")
    if path.is_dir():
        raise UserError(f"{flag} {out} is a folder; give a file name such as {path / ('shot' + extensions[0])}")
    folder = path.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".cbil-write-test-", dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise UserError(f"cannot write to folder {folder} ({exc.strerror or exc}); choose another {flag}") from exc
    return path


def _stop_on_terminate():
    """Make SIGTERM (a Cancel from the Blender add-on, a job scheduler) unwind like Ctrl-C, so that every
    temporary file is removed on the way out; returns the previous handler (None off the main thread)."""
    import signal

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    try:
        return signal.signal(signal.SIGTERM, interrupt)
    except ValueError:  # not the main thread: leave signals alone
        return None


def run_cli(main: Callable[[Sequence[str] | None], int], argv: Sequence[str] | None = None) -> int:
    """Run ``main``; a UserError becomes ``error: <message>`` on stderr and exit code 2; Ctrl-C and SIGTERM
    remove what was being written and exit with 130."""
    import signal

    previous = _stop_on_terminate()
    try:
        return main(argv) or 0
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except SystemExit as exc:  # argparse has printed its one line (or --help); hand back the code
        return exc.code if isinstance(exc.code, int) else EXIT_USAGE
    except KeyboardInterrupt:
        print("error: interrupted; nothing was written", file=sys.stderr)
        return 130
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
