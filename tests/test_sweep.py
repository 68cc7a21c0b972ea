"""`cbil sweep`: sweep-file validation (one line, exit 2, nothing written), grid and random expansion, the
missing-Ray message, result tables and resume bookkeeping with a fake trainable on a real local Ray, and one
real 2-trial sweep end to end. The Ray tests share one xdist worker (each starts a Ray instance of its own)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from pathlib import Path

import pytest

from inprocess import ROOT, run_cbil

TINY = ROOT / "examples" / "sweeps" / "tiny.toml"

BASE = """
[sweep]
name = "t"
{sweep}

[resources]
{resources}

[train]
task = "aggregation"
species = "zebrafish"
envs = 2
fish = 4
steps = 512
eval-seconds = 0
{train}

[grid]
{grid}
{rest}
"""


def _write(tmp_path: Path, sweep="", resources="cpus = 1", train="", grid="seed = [0, 1]", rest="") -> Path:
    path = tmp_path / "s.toml"
    path.write_text(BASE.format(sweep=sweep, resources=resources, train=train, grid=grid, rest=rest))
    return path


BAD = {
    "unknown option": (dict(train="learning_rat = 1e-4"), "unknown cbil train option 'learning_rat'"),
    "empty axis": (dict(grid="seed = []"), "[grid] seed is empty"),
    "axis not a list": (dict(grid="seed = 3"), "[grid] seed: give a list"),
    "bad cpus": (dict(resources="cpus = 0"), "[resources] cpus = 0"),
    "more cpus than there are": (dict(resources="cpus = 64"), "a trial would never start"),
    "bad threads": (dict(resources="cpus = 1\nthreads = 1.5"), "[resources] threads = 1.5"),
    "unknown resource": (dict(resources="gpus = 1"), "unknown field 'gpus'"),
    "set by the sweep": (dict(train="out = \"x\""), "out cannot be set in a sweep"),
    "missing reference": (dict(rest='[[evaluate]]\ncommand = "compare"\nscene = "zebrafish_tank"\n'
                                    'reference = ["no_such.npy"]'), "does not exist"),
    "unknown evaluation": (dict(rest='[[evaluate]]\ncommand = "report"'), "command = 'report'"),
    "bad option value": (dict(train="clone-steps = 0"), "trial t000: argument --clone-steps"),
    "axis and base": (dict(train="seed = 3"), "set in [train] and varied"),
    "bad random": (dict(rest="[random]\ncount = 2\nlearning-rate = {loguniform = [0, 1e-3]}"),
                   "the bounds must be positive"),
    "unknown section": (dict(rest="[sweeps]\nx = 1"), "unknown section [sweeps]"),
    "bad group_by": (dict(sweep='group_by = ["method"]'), "group_by"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_sweep_files_get_one_line_and_exit_2_writing_nothing(tmp_path, case):
    fields, message = BAD[case]
    path = _write(tmp_path, **fields)
    out = tmp_path / "out"
    result = run_cbil("sweep", path, "--out", out)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and message in lines[0], result.stderr
    assert not out.exists()


def test_grid_and_random_expansion_is_deterministic(tmp_path):
    from cbil_taichi.sweep.spec import load_sweep

    path = _write(tmp_path, grid='seed = [0, 1]\nmethod = ["task"]\nbio-weight = [0.1, 0.2, 0.3]',
                  rest="[random]\ncount = 4\nseed = 7\nlearning-rate = {loguniform = [1e-5, 1e-3]}\n"
                       "clone-steps = {randint = [100, 200]}\ndirection = {choice = [\"both\", \"clockwise\"]}")
    spec = load_sweep(path)
    trials = spec.expand()
    assert len(trials) == 2 * 1 * 3 * 4
    assert [t.id for t in trials[:3]] == ["t000", "t001", "t002"]
    assert [t.settings for t in trials] == [t.settings for t in load_sweep(path).expand()]
    draws = [t.settings["learning-rate"] for t in trials[:4]]
    assert len(set(draws)) == 4 and all(1e-5 <= d <= 1e-3 for d in draws)
    assert draws == [t.settings["learning-rate"] for t in trials[4:8]]  # the same draws at every grid point
    assert all(100 <= t.settings["clone-steps"] < 200 for t in trials)
    assert {t.settings["seed"] for t in trials} == {0, 1}
    assert trials[0].options["species"] == "zebrafish" and trials[0].options["envs"] == 2
    # groups: every axis but the seed
    assert spec.group_of(trials[0].settings) == spec.group_of(trials[12].settings)  # seeds 0 and 1
    other = load_sweep(_write(tmp_path, rest="[random]\ncount = 4\nseed = 8\n"
                                             "learning-rate = {loguniform = [1e-5, 1e-3]}")).expand()
    assert [t.settings["learning-rate"] for t in other[:4]] != draws


def test_several_grids_are_a_union_and_paths_may_start_from_an_environment_variable(tmp_path, monkeypatch):
    from cbil_taichi.errors import UserError
    from cbil_taichi.sweep.spec import load_sweep

    (tmp_path / "data").mkdir()
    path = tmp_path / "u.toml"
    path.write_text('[train]\ntask = "none"\nspecies = "zebrafish"\n'
                    '[[grid]]\nmethod = ["cbil", "amp"]\nseed = [0, 1, 2]\nreference = [["$DATA_DIR/a.txt"]]\n'
                    '[[grid]]\nmethod = ["task"]\nseed = [0, 1]\n')
    monkeypatch.delenv("DATA_DIR", raising=False)
    with pytest.raises(UserError, match="DATA_DIR, which is not set"):
        load_sweep(path)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("DATA_DIR", "data")  # relative to the working folder, as in a shell
    trials = load_sweep(path).expand()
    assert [t.settings["method"] for t in trials] == ["cbil"] * 3 + ["amp"] * 3 + ["task"] * 2
    assert trials[0].settings["reference"] == [str(tmp_path / "data" / "a.txt")]
    assert "reference" not in trials[-1].settings


def test_dry_run_prints_each_trial_command_and_writes_nothing(tmp_path):
    out = tmp_path / "out"
    result = run_cbil("sweep", TINY, "--out", out, "--dry-run")
    assert result.returncode == 0, result.stderr
    assert result.stdout.count("cbil train ") == 4 and "--method amp" in result.stdout
    assert str(ROOT / "examples" / "sweeps" / "milling_tracks.txt") in result.stdout  # relative to the file
    assert not out.exists()


def test_without_ray_one_line_says_how_to_install_it(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    out = tmp_path / "out"
    result = run_cbil("sweep", _write(tmp_path), "--out", out)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        "error: cbil sweep runs on Ray Tune, which is not installed: pip install 'cbil-taichi[sweep]' "
        "(or 'ray[tune]')"]
    assert not out.exists()


# ----------------------------------------------------------------------------------------- fake trainable
def fake_trial(trial, folder, threads, evaluations=(), report=None):
    """Three logged updates whose task return is 0.1 * seed + 0.01 * update; trial seed 3 always fails."""
    from cbil_taichi.sweep.trial import RESULT, write_json

    folder = Path(folder)
    calls = folder / "calls.txt"
    with open(calls, "a") as fh:
        fh.write("call\n")
    seed = trial.settings["seed"]
    if seed == 3:
        raise RuntimeError("the fake trial of seed 3 always fails")
    log = folder / "log.csv"
    start = 0
    if log.is_file():
        start = len(log.read_text().splitlines()) - 1  # resumed: the updates it had logged
    else:
        log.write_text("update,agent_steps,task_return\n")
    for update in range(start + 1, 4):
        ret = 0.1 * seed + 0.01 * update
        with open(log, "a") as fh:
            fh.write(f"{update},{update * 100},{ret}\n")
        report({"update": update, "agent_steps": update * 100, "task_return": ret})
    (folder / "prior.npz").write_bytes(b"weights of " + trial.id.encode())
    (folder / "prior.json").write_text(json.dumps({"task": "aggregation"}))
    result = {"trial": trial.id, "status": "finished", "settings": trial.settings, "final_task_return": ret,
              "evaluation": {"evaluate.task_return": ret / 2}, "wall_seconds": 1.0,
              "prior": str(folder / "prior.npz"), "resumed_from_update": start}
    write_json(folder / RESULT, result)
    return result


@pytest.mark.xdist_group("ray")
def test_fake_sweep_tables_resume_retries_and_no_ray_left(tmp_path):
    import ray.cloudpickle

    from cbil_taichi.sweep.ray_runner import run_trials
    from cbil_taichi.sweep.results import trial_status, write_results
    from cbil_taichi.sweep.spec import load_sweep

    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the workers cannot import tests/
    path = _write(tmp_path, sweep="retries = 1\nmax_concurrent = 2", grid="seed = [0, 1, 2, 3]")
    spec = load_sweep(path)
    trials = spec.expand()
    out = tmp_path / "out"
    folders = {t.id: out / "trials" / t.id for t in trials}
    # t000 finished before; t001 was interrupted after one update; t002 and t003 never started
    fake_trial(trials[0], _mkdir(folders["t000"]), 1, report=lambda m: None)
    _mkdir(folders["t001"])
    (folders["t001"] / "log.csv").write_text("update,agent_steps,task_return\n1,100,0.11\n")
    before = (folders["t000"] / "result.json").read_bytes()
    pending = [t for t in trials if trial_status(folders[t.id]) != "finished"]
    assert [t.id for t in pending] == ["t001", "t002", "t003"]
    status = run_trials(spec, pending, out, cpus=2, trial_function=fake_trial)
    assert status == {"t001": "finished", "t002": "finished", "t003": "failed"}
    assert (folders["t000"] / "result.json").read_bytes() == before  # the finished trial was not run again
    assert (folders["t000"] / "calls.txt").read_text().count("call") == 1
    assert json.loads((folders["t001"] / "result.json").read_text())["resumed_from_update"] == 1
    assert (folders["t003"] / "calls.txt").read_text().count("call") == 2  # tried, then retried once
    assert "always fails" in json.loads((folders["t003"] / "failed.json").read_text())["error"]
    assert not _ray_processes(out)
    written = write_results(spec, trials, out)
    rows = {r["trial"]: r for r in written["rows"]}
    assert [rows[t]["status"] for t in sorted(rows)] == ["finished", "finished", "finished", "failed"]
    assert math.isclose(rows["t002"]["final_task_return"], 0.23)
    assert math.isclose(rows["t001"]["evaluate.task_return"], 0.13 / 2)
    group = {g["group"]: g for g in _csv(out / "groups.csv")}["all"]
    assert int(group["trials"]) == 3
    assert math.isclose(float(group["final_task_return_mean"]), (0.03 + 0.13 + 0.23) / 3)
    assert math.isclose(float(group["final_task_return_std"]), 0.1, rel_tol=1e-6)
    best = json.loads((out / "best" / "all.json").read_text())
    assert best["sweep"]["trial"] == "t002" and (out / "best" / "all.npz").read_bytes() == b"weights of t002"
    table = _csv(out / "results.csv")
    assert table[0]["git_commit"] and table[0]["version_torch"]
    assert "| t003 | failed |" in (out / "results.md").read_text()
    assert written["curves"] is not None and written["curves"].stat().st_size > 0


def slow_trial(trial, folder, threads, evaluations=(), report=None):
    """Eight updates, half a second apart, whose task return falls with the seed (later trials are worse); a trial
    starts a second after the one before it, so that the better ones reach each rung first (asynchronous halving
    judges a trial against those already at the rung: a worse trial arriving first would go on)."""
    from cbil_taichi.sweep.trial import RESULT, write_json

    time.sleep(1.0 * trial.settings["seed"])
    for update in range(1, 9):
        ret = 0.5 - 0.1 * trial.settings["seed"] + 0.01 * update
        report({"update": update, "agent_steps": update * 100, "task_return": ret})
        time.sleep(0.5)
    write_json(Path(folder) / RESULT, {"trial": trial.id, "status": "finished", "settings": trial.settings,
                                       "final_task_return": ret})
    return {"final": {"task_return": ret}}


@pytest.mark.xdist_group("ray")
def test_asha_stops_the_trials_behind_at_a_rung(tmp_path):
    import ray.cloudpickle

    from cbil_taichi.sweep.ray_runner import run_trials
    from cbil_taichi.sweep.spec import load_sweep

    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    path = _write(tmp_path, sweep="max_concurrent = 4", resources="cpus = 0.5", grid="seed = [0, 1, 2, 3]",
                  rest='[scheduler]\nmetric = "task_return"\nmode = "max"\ngrace_updates = 2\nreduction_factor = 2')
    spec = load_sweep(path)
    status = run_trials(spec, spec.expand(), tmp_path / "out", cpus=2, trial_function=slow_trial)
    assert status["t000"] == "finished" and "stopped" in status.values()
    stopped = [t for t, s in status.items() if s == "stopped"]
    for tid in stopped:
        assert json.loads((tmp_path / "out" / "trials" / tid / "stopped.json").read_text())["by"] == "asha"
    assert not _ray_processes(tmp_path / "out")


def _mkdir(path: Path) -> Path:
    path.mkdir(parents=True, exist_ok=True)
    return path


def _csv(path: Path) -> list[dict]:
    import csv

    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _ray_processes(out: Path) -> list[int]:
    """Processes left of the sweep in ``out``'s Ray instance (its marker in their environment)."""
    from cbil_taichi.sweep.ray_runner import SESSION_FILE, marked_processes

    session = json.loads((out / SESSION_FILE).read_text())
    assert session["ended"]
    return marked_processes(session["marker"])


@pytest.mark.xdist_group("ray")
@pytest.mark.slow
def test_a_real_two_trial_sweep_trains_evaluates_and_tabulates(tmp_path):
    path = _write(tmp_path, sweep="max_concurrent = 2", train="checkpoint-seconds = 5",
                  rest='[[evaluate]]\ncommand = "evaluate"\nepisodes = 1\nseconds = 2\nfish = 4\nspecies = "zebrafish"')
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "cbil_taichi.cli", "sweep", str(path), "--out", "out", "--cpus", "2"],
                          capture_output=True, text=True, timeout=600, cwd=tmp_path)  # a relative --out
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "trials: 2 finished" in proc.stdout
    rows = _csv(out / "results.csv")
    assert [r["status"] for r in rows] == ["finished", "finished"]
    for row in rows:
        assert float(row["agent_steps"]) >= 512
        assert math.isfinite(float(row["evaluate.task_return"]))
        assert Path(row["prior"]).is_file()
    from cbil_taichi.learn.prior import load_prior

    assert load_prior(out / "best" / "all.npz").metadata["sweep"]["trial"] in ("t000", "t001")
    seeds = [json.loads((out / "trials" / t / "run.json").read_text())["run"]["seed"] for t in ("t000", "t001")]
    assert seeds == [0, 1]
    assert not _ray_processes(out)
