"""A training run's curve as a PNG (matplotlib, off-screen)."""

import csv
from pathlib import Path

import numpy as np

from ..atomic import atomic_path


def read_training_curve(log_csv: str | Path, most: int | None = 200) -> dict | None:
    """{'agent_steps': [...], 'task_return': [...]} from a run's log.csv, at most ``most`` points evenly
    spread over the run (first and last kept; None: every row), or None when the log has no task return."""
    log_csv = Path(log_csv)
    if not log_csv.is_file():
        return None
    with open(log_csv, newline="") as fh:
        rows = list(csv.DictReader(fh))
    points = []
    for r in rows:
        try:
            step, ret = float(r["agent_steps"]), float(r["task_return"])
        except (KeyError, TypeError, ValueError):
            continue
        if np.isfinite(step) and np.isfinite(ret):
            points.append((step, ret))
    if not points:
        return None
    count = len(points) if most is None else min(int(most), len(points))
    keep = np.unique(np.linspace(0, len(points) - 1, count).round().astype(int))
    return {"agent_steps": [int(points[i][0]) for i in keep], "task_return": [round(points[i][1], 4) for i in keep]}


def plot_training_log(log_csv: str | Path, png: str | Path, keys=("task_return", "reward"),
                      target: float | None = 0.9, title: str = "") -> Path:
    """Plot ``keys`` of a run's log.csv against training minutes (and agent-steps) into ``png``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(log_csv, newline="") as fh:
        rows = list(csv.DictReader(fh))
    minutes = np.array([float(r["seconds"]) / 60 for r in rows])
    steps = np.array([float(r["agent_steps"]) for r in rows])
    fig, ax = plt.subplots(figsize=(7.2, 4.0), dpi=100)
    for key in keys:
        ys = np.array([float(r.get(key) or "nan") for r in rows])
        ok = np.isfinite(ys)
        ax.plot(minutes[ok], ys[ok], label=key, linewidth=1.8)
    if target is not None:
        ax.axhline(target, color="tab:red", linewidth=0.8, linestyle="--", label=f"target {target:g}")
    ax.set_xlabel(f"training minutes ({steps.max(initial=0) / 1e6:.1f} M agent-steps in all)")
    ax.set_ylim(0.0, 1.0)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    if title:
        ax.set_title(title, fontsize=10)
    fig.tight_layout()
    png = Path(png)
    with atomic_path(png) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return png
