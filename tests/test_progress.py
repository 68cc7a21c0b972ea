"""One progress rule for every command: no bar in a pipe, a bar with --progress, JSON lines with
--progress-json, nothing with --quiet; a last line of what was written (and for a shot, its frame rate)."""

import io
import json

import pytest
from inprocess import run_cbil, run_example

from cbil_taichi import progress


def _shot(tmp_path, *flags):
    out = tmp_path / "shot.npz"
    res = run_cbil("simulate", "--task", "alignment", "--fish", "6", "--seconds", "0.5", "--out", str(out), *flags)
    assert res.returncode == 0, res.stderr
    assert f"wrote {out.resolve()}" in res.stdout  # the last lines say what was written
    return res


def test_no_bar_in_a_pipe_a_bar_with_progress(tmp_path):
    assert _shot(tmp_path).stderr == ""  # in this test standard error is not a terminal
    shown = _shot(tmp_path, "--progress").stderr
    assert "simulate" in shown and "export" in shown and "100%" in shown
    res = run_cbil("simulate", "--out", str(tmp_path / "x.npz"), "--quiet", "--progress")
    assert res.returncode == 2 and "not allowed with" in res.stderr


def test_progress_json_lines_for_a_program_that_runs_the_command(tmp_path):
    lines = [json.loads(line) for line in _shot(tmp_path, "--progress-json").stderr.splitlines()]
    stages = [line["stage"] for line in lines]
    assert stages[0] == "simulate" and "export" in stages
    done = [line for line in lines if line["event"] == "stage_done"]
    assert [d["stage"] for d in done] == ["simulate", "export"] and all(d["fraction"] == 1.0 for d in done)
    assert all(0.0 <= line["fraction"] <= 1.0 for line in lines if line["fraction"] is not None)


def test_the_examples_take_the_same_flags_and_print_the_frame_rate(tmp_path):
    res = run_example("tuna_circle.py", "--out", tmp_path / "t.usda", "--fish", "2", "--seconds", "0.2", "--quiet")
    assert res.returncode == 0 and res.stderr == "", res.stderr
    assert "plays at 30 fps, frames 0-5" in res.stdout


def test_json_progress_throttles_and_closes():
    stream = io.StringIO()
    bar = progress.JsonProgress(100, desc="train", interval=3600, stream=stream)
    for _ in range(100):
        bar.update(1)
    bar.close()
    lines = [json.loads(s) for s in stream.getvalue().splitlines()]
    assert len(lines) == 2 and lines[-1] == {"event": "stage_done", "stage": "train", "done": 100, "total": 100,
                                             "fraction": 1.0, "note": ""}
    with pytest.raises(ValueError, match="progress mode"):
        progress.set_mode("loud")
