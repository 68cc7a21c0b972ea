"""Run an example or the `cbil` command in this test process, as its script would run it.

A subprocess pays Python's, torch's and Taichi's start-up (several seconds on 2 cores) for every
call; in process the same ``main(argv)`` runs behind the same ``run_cli`` (a UserError becomes one
``error:`` line and exit code 2), so only the interpreter's start is skipped. A few tests keep a real
subprocess: the README's first command, and the runs that are killed with SIGKILL.
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
_EXAMPLES: dict[str, object] = {}


def _example(name: str):
    if name not in _EXAMPLES:
        path = ROOT / "examples" / name
        spec = importlib.util.spec_from_file_location(f"example_{path.stem}", path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        _EXAMPLES[name] = module
    return _EXAMPLES[name]


def _run(main, args) -> subprocess.CompletedProcess:
    from cbil_taichi.cli_support import run_cli

    argv = [str(a) for a in args]
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = run_cli(main, argv)
    return subprocess.CompletedProcess(argv, code, out.getvalue(), err.getvalue())


def run_example(name: str, *args) -> subprocess.CompletedProcess:
    """``python examples/<name> ARGS`` in process: returncode, stdout and stderr."""
    return _run(_example(name).main, args)


def run_cbil(*args) -> subprocess.CompletedProcess:
    """``cbil ARGS`` in process: returncode, stdout and stderr."""
    from cbil_taichi.cli import _main

    return _run(_main, args)


def assert_refused_in_one_line(shot_file, out, message: str) -> None:
    """`cbil simulate shot_file --out out` exits 2 with one line containing ``message`` and writes no shot* file
    beside ``out``."""
    result = run_cbil("simulate", shot_file, "--out", out)
    assert result.returncode == 2, result.stdout + result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], result.stderr
    assert not out.exists() and not list(out.parent.glob("shot*"))
