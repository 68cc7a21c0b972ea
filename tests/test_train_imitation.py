"""`cbil train --method cbil|amp` end to end on a tiny scene and synthetic reference tracks (no
../shared data needed): D, clusters and the style reward in log.csv, --resume after a kill, the
prior's imitation metadata, and the bad inputs that must exit 2 writing nothing."""

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

SCENE = """
[scene]
name = "tiny_tank"
species = "zebrafish"
fish = 4
res = {res}
frame_size = [160, 160]
tank_px = [0.0, 0.0, 160.0, 160.0]
body_length_px = 10.0
supersample = 2

[cage]
shape = "box"
width = 0.592
length = 0.592
depth = 0.5
"""


def _tracks(path: Path, frames: int = 150, fish: int = 4) -> Path:
    """Fish milling around the tank centre in pixels at 30 fps."""
    t = np.arange(frames)[:, None] / 30.0
    phase = 2 * np.pi * np.arange(fish)[None, :] / fish
    r = 40.0 + 5.0 * np.arange(fish)[None, :]
    pos = np.stack([80 + r * np.cos(0.8 * t + phase), 80 + r * np.sin(0.8 * t + phase)], axis=-1)
    np.save(path, {"trajectories": pos, "frames_per_second": 30.0, "body_length": 10.0}, allow_pickle=True)
    return path


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    d = tmp_path_factory.mktemp("imitation")
    (d / "scene.toml").write_text(SCENE.format(res=64))
    (d / "scene32.toml").write_text(SCENE.format(res=32).replace("tiny_tank", "tiny_tank_32"))
    _tracks(d / "tracks.npy")
    np.save(d / "empty.npy", np.zeros((0, 4, 2)))
    return d


def _train_args(d: Path, out: Path, *extra) -> list[str]:
    return [sys.executable, "-m", "cbil_taichi.cli", "train", "--task", "none", "--method", "cbil",
            "--scene", str(d / "scene.toml"), "--reference", str(d / "tracks.npy"), "--out", str(out),
            "--envs", "4", "--threads", "1", "--eval-seconds", "0", "--quiet", *extra]


def _rows(path: Path) -> list[dict]:
    return list(csv.DictReader(path.open()))


def test_cbil_train_logs_the_discriminator_and_resumes_after_a_kill(inputs, tmp_path):
    out = tmp_path / "run"
    # 4 envs x 4 fish x 64 steps = 1,024 agent-steps per update; checkpoint after every update
    proc = subprocess.Popen(_train_args(inputs, out, "--steps", "200000", "--checkpoint-seconds", "0"),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 240
    while time.time() < deadline:
        if (out / "log.csv").is_file() and len(_rows(out / "log.csv")) >= 3 and (out / "checkpoint.json").is_file():
            break
        if proc.poll() is not None:
            pytest.fail(f"training exited early: {proc.stderr.read()[-2000:]}")
        time.sleep(0.5)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    rows = _rows(out / "log.csv")
    assert len(rows) >= 3
    saved = json.loads((out / "checkpoint.json").read_text())["extra"]["update"]
    assert len(rows) - saved <= 1  # at most the update after the last checkpoint is lost
    for key in ("disc_loss", "disc_acc_reference", "disc_acc_policy", "style_reward", "reward/style"):
        assert key in rows[0], key
        assert np.isfinite(float(rows[-1][key])), key
    assert 0.0 < float(rows[-1]["reward/style"]) < 1.0
    summary = json.loads((out / "imitation.json").read_text())
    assert summary["method"] == "cbil" and 1 <= summary["clusters"]["k"] <= 10
    assert sum(summary["clusters"]["frequencies"]) == pytest.approx(1.0, abs=1e-3)
    ref = summary["references"][0]
    assert ref["train_source_frames"][1] == ref["test_source_frames"][0]   # disjoint time blocks

    done = int(rows[-1]["agent_steps"])
    target = done + 2 * 1024
    res = subprocess.run(_train_args(inputs, out, "--steps", str(target), "--resume"), capture_output=True,
                         text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    rows = _rows(out / "log.csv")
    steps = [int(r["agent_steps"]) for r in rows]
    assert steps == sorted(steps) and steps[-1] >= target
    updates = [int(r["update"]) for r in rows]
    assert updates == list(range(1, len(updates) + 1))  # no update lost twice or kept twice
    meta = json.loads((out / "prior.json").read_text())
    assert meta["method"] == "cbil" and meta["task"] == "none"
    assert meta["imitation"]["clusters"]["k"] == summary["clusters"]["k"]
    assert meta["imitation"]["references"][0]["train_source_frames"] == ref["train_source_frames"]
    assert meta["species"] == "zebrafish" and meta["fish"] == 4


@pytest.mark.parametrize("case", ["missing", "empty", "size", "no_reference", "no_scene", "disc", "fish"])
def test_bad_imitation_inputs_exit_2_with_one_line_and_write_nothing(inputs, tmp_path, capsys, case):
    from cbil_taichi.cli import main

    out = tmp_path / "run"
    args = _train_args(inputs, out, "--steps", "1000")[3:]   # in process: drop python -m cbil_taichi.cli
    i = args.index("--threads")
    del args[i:i + 2]   # keep this process's thread settings
    if case == "missing":
        args[args.index(str(inputs / "tracks.npy"))] = str(inputs / "nope.avi")
    elif case == "empty":
        args[args.index(str(inputs / "tracks.npy"))] = str(inputs / "empty.npy")
    elif case == "size":
        args[args.index(str(inputs / "scene.toml"))] = str(inputs / "scene32.toml")
    elif case == "no_reference":
        i = args.index("--reference")
        del args[i:i + 2]
    elif case == "no_scene":
        i = args.index("--scene")
        del args[i:i + 2]
    elif case == "disc":
        args += ["--disc-params", '{"w_gpp": 1}']
    elif case == "fish":
        args += ["--fish", "9"]
    assert main(args) == 2
    err = capsys.readouterr().err
    lines = [line for line in err.strip().splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert not out.exists()
