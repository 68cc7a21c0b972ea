"""The README's two set-up commands are the ones CI runs, and every other command it shows parses as written."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def readme_commands() -> list[str]:
    text = (ROOT / "README.md").read_text()
    block = re.search(r"## Quickstart.*?```(?:bash|sh)?\n(.*?)```", text, re.S).group(1)
    return [line for line in block.splitlines() if line.strip() and not line.startswith("#")]


def test_ci_runs_the_readme_commands():
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    commands = readme_commands()
    assert len(commands) == 2, commands  # install-and-run, test
    install, test = commands
    assert install in ci and test in ci
    assert install.startswith("python3 -m venv .venv && . .venv/bin/activate && pip install torch==2.13.0 && ")
    assert "examples/tuna_circle.py --out" in install
    assert "pytest" in test


class _Parsed(BaseException):
    """Raised after a command's arguments parsed: nothing past parsing runs."""


def fenced_commands() -> list[str]:
    """Every command line in the README's fenced bash blocks but the Quickstart's (CI runs those)."""
    text = (ROOT / "README.md").read_text()
    quickstart = re.search(r"## Quickstart.*?```(?:bash|sh)?\n(.*?)```", text, re.S).group(1)
    commands = []
    for block in re.findall(r"```(?:bash|sh)\n(.*?)```", text, re.S):
        if block == quickstart:
            continue
        for line in block.splitlines():
            line = re.sub(r"\s+#.*$", "", line).strip()
            if line and not line.startswith("#"):
                commands.append(line)
    return commands


def _parse_only(command: str, monkeypatch) -> None:
    """Run ``command`` (``cbil ...`` or ``python path.py ...``) in this process up to the end of its
    argument parsing; an unknown option or a bad value fails as argparse reports it."""
    import argparse
    import runpy
    import shlex
    import sys

    words = shlex.split(command)
    original = argparse.ArgumentParser.parse_args

    def parse_args(self, args=None, namespace=None):
        original(self, args, namespace)
        raise _Parsed

    monkeypatch.setattr(argparse.ArgumentParser, "parse_args", parse_args)
    if words[0] == "cbil":
        from cbil_taichi.cli import main

        run = lambda: main(words[1:])  # noqa: E731
    elif words[0] == "python" and words[1].endswith(".py"):
        script = ROOT / words[1]
        assert script.is_file(), f"the README runs {words[1]}, which does not exist"
        monkeypatch.setattr(sys, "argv", [str(script), *words[2:]])
        monkeypatch.syspath_prepend(str(script.parent))
        run = lambda: runpy.run_path(str(script), run_name="__main__")  # noqa: E731
    else:
        raise AssertionError(f"README command {command!r}: only `cbil ...` and `python X.py ...` are checked")
    try:
        run()
    except _Parsed:
        return
    except SystemExit as exc:
        raise AssertionError(f"README command {command!r} does not parse (exit {exc.code})") from None
    raise AssertionError(f"README command {command!r} finished without parsing its arguments")


def test_the_readme_shows_commands():
    assert len(fenced_commands()) >= 5


def test_every_readme_command_parses_as_written(monkeypatch, capsys):
    for command in fenced_commands():
        with monkeypatch.context() as m:
            _parse_only(command, m)


def test_a_wrong_option_in_a_readme_command_fails(monkeypatch, capsys):
    import pytest

    with pytest.raises(AssertionError, match="does not parse"):
        _parse_only("python examples/tuna_circle.py --out x.usda --no-such-option", monkeypatch)


def test_the_readme_python_example_runs_as_written(tmp_path):
    import subprocess
    import sys

    text = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert len(blocks) == 1, "the README shows one Python example"
    (tmp_path / "example.py").write_text(blocks[0])
    proc = subprocess.run([sys.executable, "example.py"], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    from pxr import Usd, UsdSkel

    stage = Usd.Stage.Open(str(tmp_path / "tuna.usda"))
    assert sum(1 for p in stage.Traverse() if p.IsA(UsdSkel.Root)) == 50
    import json

    meta = json.loads((tmp_path / "runs" / "c" / "prior.json").read_text())  # the training lines ran too
    assert meta["task"] == "circling" and meta["steps"] >= 10_000 and meta["final_task_return"] is not None


def test_the_readme_stays_user_documentation_sized():
    # 240 since shot files and fish detection joined the product, each with one results table
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= 240, f"README.md has {len(lines)} lines; move history and detail to docs/"
