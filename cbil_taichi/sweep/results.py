"""A sweep's results from its trial folders (and imported `cbil train` runs): one table with a row per trial
(results.csv, results.md), grouped means and spreads over seeds, a plot of each metric over training per
group (curves.png), and the best prior of each group copied to ``best/`` with a .json naming the sweep and
trial. Reads files only: it works the same after an interrupted sweep, for `--status`, and in tests.
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
import shutil
import subprocess
from importlib import metadata
from pathlib import Path

import numpy as np

from ..atomic import atomic_path
from ..rundir import read_log
from .spec import SweepSpec, format_value
from .trial import FAILED, RESULT, STOPPED, write_json

FINAL = ("task_return", "reward", "style_reward", "disc_acc_policy", "disc_acc_reference")
"""Log columns whose last value goes into the table (the training's state at its end)."""
PLOTTED = ("task_return", "reward", "style_reward", "disc_acc_policy")
PACKAGES = ("cbil-taichi", "taichi", "torch", "numpy", "ray")


def provenance() -> dict:
    """The project's git commit (where it runs from a checkout) and the versions of the packages that decide
    a trial's numbers."""
    root = Path(__file__).resolve().parents[2]
    try:
        commit = subprocess.run(["git", "-C", str(root), "rev-parse", "--short=12", "HEAD"], capture_output=True,
                                text=True, timeout=10).stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        commit = "unknown"
    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return {"git_commit": commit, "versions": versions}


def trial_status(folder: Path) -> str:
    """finished, stopped, failed, started (a log but no end: running, or interrupted) or pending."""
    for name, status in ((RESULT, "finished"), (STOPPED, "stopped"), (FAILED, "failed")):
        if (folder / name).is_file():
            return status
    return "started" if (folder / "log.csv").is_file() else "pending"


def _row_from_log(log: list[dict]) -> dict:
    row = {}
    if log:
        last = log[-1]
        row.update({k: last.get(k) for k in FINAL if k in last})
        row["agent_steps"] = last.get("agent_steps")
        rates = [r.get("agent_steps_per_s", math.nan) for r in log]
        rates = [r for r in rates if math.isfinite(r)]
        row["agent_steps_per_s"] = float(np.mean(rates)) if rates else None
    return row


def trial_rows(spec: SweepSpec, trials: list, out: Path) -> list[dict]:
    """A row per trial of the sweep: id, status, group, its axis values, final log metrics, final evaluation,
    the evaluations' figures, wall time and its prior's path."""
    rows = []
    for trial in trials:
        folder = out / "trials" / trial.id
        status = trial_status(folder)
        row = {"trial": trial.id, "status": status, "group": spec.group_of(trial.settings)}
        row.update({k: trial.settings.get(k) for k in spec.axes})
        row.update(_row_from_log(read_log(folder / "log.csv")))
        if status == "finished":
            result = json.loads((folder / RESULT).read_text())
            row["final_task_return"] = result.get("final_task_return")
            row.update(result.get("evaluation", {}))
            row["wall_seconds"] = result.get("wall_seconds")
            row["training_seconds"] = result.get("training_seconds")
            row["prior"] = result.get("prior")
        elif status == "failed":
            row["error"] = json.loads((folder / FAILED).read_text()).get("error")
        rows.append(row)
    return rows


def imported_rows(spec: SweepSpec) -> list[dict]:
    """A row per imported `cbil train` run folder, its axis values read from its run.json."""
    rows = []
    for i, run_dir in enumerate(spec.import_runs):
        folder = Path(run_dir)
        run = json.loads((folder / "run.json").read_text()).get("run", {})
        settings = {axis: _run_value(run, axis) for axis in spec.axes}
        row = {"trial": f"import{i:02d}", "status": "imported", "group": spec.group_of(settings), **settings}
        row.update(_row_from_log(read_log(folder / "log.csv")))
        prior = folder / "prior.npz"
        if prior.is_file() and prior.with_suffix(".json").is_file():
            meta = json.loads(prior.with_suffix(".json").read_text())
            row["final_task_return"] = meta.get("final_task_return")
            row["training_seconds"] = meta.get("training_seconds")
            row["prior"] = str(prior.resolve())
        row["source"] = str(folder)
        rows.append(row)
    return rows


def _run_value(run: dict, option: str):
    """A `cbil train` option's value as a run.json records it (its RunConfig field, or a PPO setting)."""
    key = option.replace("-", "_")
    if key in run:
        value = run[key]
        return list(value) if isinstance(value, tuple) else value
    ppo = run.get("ppo", {})
    if key in ppo:
        return ppo[key]
    if key == "disc_params":
        return run.get("disc")
    return None


def _numeric(rows: list[dict], skip) -> list[str]:
    keys = []
    for row in rows:
        for key, value in row.items():
            if key in skip or key in keys:
                continue
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                keys.append(key)
    return keys


def group_rows(spec: SweepSpec, rows: list[dict]) -> list[dict]:
    """Per group: the number of finished (or imported) trials and, for every numeric column, the mean and the
    standard deviation over them (the spread over seeds where seeds are the ungrouped axis)."""
    done = [r for r in rows if r["status"] in ("finished", "imported")]
    skip = set(spec.axes) | {"trial", "status", "group"}
    keys = _numeric(done, skip)
    out = []
    for group in dict.fromkeys(r["group"] for r in rows):
        members = [r for r in done if r["group"] == group]
        row = {"group": group, "trials": len(members)}
        for key in keys:
            values = np.array([r[key] for r in members if isinstance(r.get(key), (int, float))
                               and r.get(key) is not None and math.isfinite(r[key])], float)
            row[f"{key}_mean"] = float(values.mean()) if len(values) else None
            row[f"{key}_std"] = float(values.std(ddof=1)) if len(values) > 1 else None
        out.append(row)
    return out


def best_value(row: dict, metric: str):
    """A row's figure for ``metric``: an evaluation figure by its name, the final evaluation's task return for
    "task_return" where there is one, else the training log's last value."""
    if metric == "task_return" and row.get("final_task_return") is not None:
        return row["final_task_return"]
    value = row.get(metric)
    return value if isinstance(value, (int, float)) and math.isfinite(value) else None


def copy_best_priors(spec: SweepSpec, rows: list[dict], out: Path) -> list[Path]:
    """Each group's best prior by the sweep's ``best`` metric, copied to out/best/<group>.npz with its .json,
    which gains a ``sweep`` entry (sweep, trial, metric, value)."""
    written = []
    best_dir = out / "best"
    for group in dict.fromkeys(r["group"] for r in rows):
        candidates = [(best_value(r, spec.best_metric), r) for r in rows
                      if r["group"] == group and r.get("prior") and Path(r["prior"]).is_file()]
        candidates = [(v, r) for v, r in candidates if v is not None]
        if not candidates:
            continue
        value, row = (max if spec.best_mode == "max" else min)(candidates, key=lambda c: c[0])
        stem = re.sub(r"[^A-Za-z0-9_.=+-]+", "_", group)
        best_dir.mkdir(parents=True, exist_ok=True)
        source = Path(row["prior"])
        target = best_dir / f"{stem}.npz"
        with atomic_path(target) as tmp:
            shutil.copyfile(source, tmp)
        meta = json.loads(source.with_suffix(".json").read_text())
        meta["sweep"] = {"name": spec.name, "file": str(spec.path), "trial": row["trial"], "group": group,
                         "metric": spec.best_metric, "mode": spec.best_mode, "value": value,
                         "source": str(source)}
        write_json(target.with_suffix(".json"), meta)
        written.append(target)
    return written


def plot_curves(spec: SweepSpec, trials: list, out: Path, png: Path) -> Path | None:
    """Each PLOTTED metric over agent-steps: one thin line per trial, the group's mean (on the steps its trials
    share) thick, a colour per group. None when no trial has logged yet."""
    logs = {t.id: (spec.group_of(t.settings), read_log(out / "trials" / t.id / "log.csv")) for t in trials}
    for i, run_dir in enumerate(spec.import_runs):
        run = json.loads((Path(run_dir) / "run.json").read_text()).get("run", {})
        settings = {axis: _run_value(run, axis) for axis in spec.axes}
        logs[f"import{i:02d}"] = (spec.group_of(settings), read_log(Path(run_dir) / "log.csv"))
    metrics = [m for m in PLOTTED if any(log and m in log[0] for _, log in logs.values())]
    if not metrics:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = list(dict.fromkeys(g for g, _ in logs.values()))
    colours = {g: plt.get_cmap("tab10")(i % 10) for i, g in enumerate(groups)}
    fig, axes = plt.subplots(1, len(metrics), figsize=(4.2 * len(metrics), 3.6), dpi=100, squeeze=False)
    for ax, metric in zip(axes[0], metrics):
        for group in groups:
            curves = []
            for g, log in logs.values():
                if g != group or not log or metric not in log[0]:
                    continue
                x = np.array([r["agent_steps"] for r in log])
                y = np.array([r[metric] for r in log])
                ok = np.isfinite(x) & np.isfinite(y)
                if ok.sum() < 1:
                    continue
                ax.plot(x[ok], y[ok], color=colours[group], linewidth=0.7, alpha=0.45)
                curves.append((x[ok], y[ok]))
            if curves:
                end = min(c[0][-1] for c in curves)
                grid = np.linspace(max(c[0][0] for c in curves), end, 100)
                mean = np.mean([np.interp(grid, cx, cy) for cx, cy in curves], axis=0)
                ax.plot(grid, mean, color=colours[group], linewidth=2.0, label=f"{group} ({len(curves)})")
        ax.set_title(metric, fontsize=10)
        ax.set_xlabel("agent-steps")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7, loc="best")
    fig.suptitle(f"sweep {spec.name}: thin lines trials, thick the group mean", fontsize=10)
    fig.tight_layout()
    with atomic_path(png) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return png


def _cell(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return "-" if not math.isfinite(value) else f"{value:.4g}"
    if isinstance(value, str) and ("/" in value) and Path(value).suffix == ".npz":
        return value
    return format_value(value)


def _markdown(rows: list[dict], columns: list[str]) -> str:
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for row in rows:
        lines.append("| " + " | ".join(_cell(row.get(c)) for c in columns).replace("\n", " ") + " |")
    return "\n".join(lines)


def _columns(rows: list[dict], first) -> list[str]:
    columns = list(first)
    for row in rows:
        columns += [k for k in row if k not in columns]
    return columns


def write_results(spec: SweepSpec, trials: list, out: Path) -> dict:
    """results.csv, results.md, groups.csv, curves.png and best/ for the sweep in ``out``; returns their paths
    and the rows."""
    rows = trial_rows(spec, trials, out) + imported_rows(spec)
    groups = group_rows(spec, rows)
    prov = provenance()
    saved = out / "sweep.json"
    if saved.is_file():
        prov = json.loads(saved.read_text()).get("provenance", prov)  # the code the trials ran with
    columns = _columns(rows, ["trial", "status", "group", *spec.axes])
    csv_rows = [{**r, "git_commit": prov["git_commit"],
                 **{f"version_{k}": v for k, v in prov["versions"].items()}} for r in rows]
    paths = {"csv": out / "results.csv", "md": out / "results.md", "groups": out / "groups.csv"}
    _write_csv(paths["csv"], csv_rows, _columns(csv_rows, columns))
    _write_csv(paths["groups"], groups, _columns(groups, ["group", "trials"]))
    counts = {s: sum(r["status"] == s for r in rows) for s in dict.fromkeys(r["status"] for r in rows)}
    versions = ", ".join(f"{k} {v}" for k, v in prov["versions"].items() if v)
    text = [f"# Sweep {spec.name}", "",
            f"{len(rows)} trials: " + ", ".join(f"{n} {s}" for s, n in counts.items()) + f". Code {prov['git_commit']}; "
            f"{versions}. Each trial: {spec.cpus:g} CPU, {spec.threads} thread(s).", "",
            "## Trials", "", _markdown(rows, [c for c in columns if c not in ("prior", "source")]), "",
            f"## Groups (mean and standard deviation over the trials of a group; best by {spec.best_metric}, "
            f"{spec.best_mode})", ""]
    keys = [k for k in groups[0] if k.endswith("_mean")] if groups else []
    group_table = [{"group": g["group"], "trials": g["trials"],
                    **{k[:-5]: _mean_std(g[k], g[k[:-5] + "_std"]) for k in keys}} for g in groups]
    text.append(_markdown(group_table, _columns(group_table, ["group", "trials"])))
    curves = plot_curves(spec, trials, out, out / "curves.png")
    best = copy_best_priors(spec, rows, out)
    if curves is not None:
        text += ["", "![metrics over training](curves.png)"]
    if best:
        text += ["", "## Best prior per group", ""] + [f"- {p.relative_to(out)}" for p in best]
    with atomic_path(paths["md"]) as tmp:
        tmp.write_text("\n".join(text) + "\n")
    paths.update(curves=curves, best=best, rows=rows)
    return paths


def _mean_std(mean, std) -> str:
    if mean is None:
        return "-"
    return f"{mean:.4g}" + ("" if std is None else f" +- {std:.2g}")


def _write_csv(path: Path, rows: list[dict], columns: list[str]) -> None:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, extrasaction="ignore")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: (json.dumps(v) if isinstance(v, (list, dict)) else v) for k, v in row.items()})
    with atomic_path(path) as tmp:
        tmp.write_text(buffer.getvalue())


def status_text(spec: SweepSpec, trials: list, out: Path) -> str:
    """One line per trial: id, status, settings, agent-steps so far and the last task return."""
    lines = []
    for row in trial_rows(spec, trials, out):
        settings = ", ".join(f"{k}={format_value(row.get(k))}" for k in spec.axes)
        steps = row.get("agent_steps")
        ret = row.get("task_return")
        progress = "" if steps is None else f"  {int(steps):,} steps" + (
            "" if ret is None or not math.isfinite(ret) else f", task return {ret:.3f}")
        error = f"  ({row['error']})" if row.get("error") else ""
        lines.append(f"{row['trial']}  {row['status']:<9} {settings}{progress}{error}")
    return "\n".join(lines)

