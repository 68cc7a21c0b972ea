"""One trial of a sweep, wherever it runs (a Ray worker, or a test): train in its folder with the project's
Trainer (resuming from the folder's checkpoint), run the sweep's evaluations on the prior, then write
``result.json``, whose presence is what makes the trial finished. No Ray here.

A trial folder is a `cbil train` run folder (run.json, log.csv, checkpoint.npz, prior.npz and .json,
training_curve.png) plus trial.log (everything the trial printed), the evaluations' outputs and one of
result.json (finished), stopped.json (ended early by the scheduler) or failed.json (its retries spent).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

from ..atomic import atomic_path
from .spec import Evaluation, Trial, command_parser, option_argv, trial_args

RESULT, STOPPED, FAILED, LOG = "result.json", "stopped.json", "failed.json", "trial.log"
REPORTED = ("update", "agent_steps", "seconds", "agent_steps_per_s", "reward", "task_return", "style_reward",
            "disc_acc_policy", "disc_acc_reference", "disc_loss", "collisions_per_agent_step")
"""The log.csv columns a trial reports at every logged update (Ray Tune's metrics)."""


def write_json(path: Path, data: dict) -> None:
    """``data`` as JSON at ``path``, atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(data, indent=1, default=_plain))


def _plain(value):
    if hasattr(value, "item"):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"{type(value).__name__} is not JSON")


def reported_metrics(row: dict) -> dict:
    """The numeric REPORTED fields of a log row (None and missing ones left out)."""
    out = {}
    for key in REPORTED:
        value = row.get(key)
        if value is not None:
            try:
                out[key] = float(value)
            except (TypeError, ValueError):
                continue
    return out


def run_trial(trial: Trial, folder: Path, threads: int, evaluations: tuple[Evaluation, ...] = (),
              report=None) -> dict:
    """Train ``trial`` in ``folder`` (resumed from its checkpoint where it has one, else from the start), run the
    ``evaluations`` on its prior and write result.json; ``report(metrics)`` sees every logged update. Returns the
    result (a finished trial's saved one without training again)."""
    folder = Path(folder)
    if (folder / RESULT).is_file():
        return json.loads((folder / RESULT).read_text())
    folder.mkdir(parents=True, exist_ok=True)
    resume = (folder / "run.json").is_file() and (folder / "checkpoint.npz").is_file()
    if not resume:  # killed before its first checkpoint: nothing to keep but the log of what happened
        for entry in folder.iterdir():
            if entry.name != LOG:
                shutil.rmtree(entry) if entry.is_dir() else entry.unlink()
    for stale in (STOPPED, FAILED):
        (folder / stale).unlink(missing_ok=True)
    args = trial_args(trial, folder, threads)
    args.resume = resume
    from ..commands.train import check_arguments, train

    started = time.perf_counter()
    done = train(args, check_arguments(args),
                 on_log=None if report is None else (lambda row: report(reported_metrics(row))))
    trainer = done["trainer"]
    figures = {}
    for i, evaluation in enumerate(evaluations):
        figures.update(run_evaluation(evaluation, Path(done["prior"]), folder, threads, i))
    result = {"trial": trial.id, "status": "finished", "settings": trial.settings,
              "final": reported_metrics(done["row"]),
              "final_task_return": done["evaluation"]["task_return"],
              "final_collisions_per_fish_minute": done["evaluation"]["collisions_per_fish_minute"],
              "evaluation": figures, "agent_steps": int(trainer.ppo.global_step),
              "training_seconds": round(trainer.elapsed, 1),
              "wall_seconds": round(time.perf_counter() - started, 1), "resumed": resume,
              "prior": str(Path(done["prior"]).resolve())}
    write_json(folder / RESULT, result)
    return result


def run_evaluation(evaluation: Evaluation, prior: Path, folder: Path, threads: int, index: int = 0) -> dict:
    """Run one evaluation command on ``prior`` in a process of its own with ``threads`` threads; returns its
    figures as ``<command>.<figure>`` (evaluate: task return, its spread, collisions, speed; compare: the prior's
    mean JS divergence with its interval and each MVAE's latent JS)."""
    parser = command_parser(evaluation.command)
    argv = [sys.executable, "-m", "cbil_taichi.cli", evaluation.command, *option_argv(parser, evaluation.options),
            "--prior", str(prior), "--quiet"]
    out = folder / f"{evaluation.command}_{index}.json"
    if evaluation.command == "evaluate":
        argv.append("--json")
    else:
        argv += ["--json", str(out)]
        if "controllers" not in evaluation.options:
            argv += ["--controllers", ""]  # the prior's row only: the rules' rows are the same in every trial
    env = {**os.environ, "CBIL_THREADS": str(threads), "OMP_NUM_THREADS": str(threads)}
    proc = subprocess.run(argv, capture_output=True, text=True, env=env)
    with open(folder / LOG, "a") as log:
        log.write(f"$ {' '.join(argv)}\n{proc.stdout}{proc.stderr}")
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or ["(no output)"])[-1]
        raise RuntimeError(f"cbil {evaluation.command} failed on {prior}: {last}")
    prefix = f"{evaluation.command}{'' if index == 0 else f'_{index}'}"
    if evaluation.command == "evaluate":
        result = json.loads(proc.stdout.strip().splitlines()[-1])
        write_json(out, result)
        keys = ("task_return", "task_return_std", "collisions_per_fish_minute", "mean_speed")
        return {f"{prefix}.{k}": result[k] for k in keys if k in result}
    table = json.loads(out.read_text())
    row = next(r for r in table["rows"] if r["controller"] not in ("recording", "floor") and
               Path(r["controller"]).name == prior.stem)
    figures = {f"{prefix}.mean": row["mean"][0], f"{prefix}.mean_lo": row["mean"][1],
               f"{prefix}.mean_hi": row["mean"][2]}
    for key, value in row.items():
        if key.startswith("latent_") and isinstance(value, dict) and "latent_js" in value:
            figures[f"{prefix}.{key}_js"] = value["latent_js"][0]
    return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in figures.items()}
