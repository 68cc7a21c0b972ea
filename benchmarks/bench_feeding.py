"""Pellets eaten per minute by the shipped feeding prior and by the feeding rules, in the same shots.

    python benchmarks/bench_feeding.py [--seeds 0 1 2 3 4] [--shots frenzy example]

frenzy: examples/shots/feeding_frenzy.toml (60 tuna mill, three drops of 25 pellets at the surface at 6, 8 and
10 s, feeding from 6 to 18 s, then milling) with its feeding segment's controller set to the prior, the rules
and Boids (a school that ignores the food: what chance alone eats); pellets per minute over the feeding segment.
Pellets are counted from the exported point set (``food``: hidden from the frame a pellet is eaten), at the
shot's frame rate.
example: examples/feeding.py's shot (60 tuna, feeding for 20 s, 12 pellets dropped at the surface every 2 s at
a point drawn from the seed); pellets per minute over the whole shot. Each seed sets the fish's layout, sizes
and the scatter of the pellets (and the example's drop points), the same for every controller; the table gives
the mean, the spread (sample standard deviation) and the range over the seeds, the share of the pellets eaten
by the end of the shot and the median time from a pellet's drop to its being eaten.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

CONTROLLERS = ("learned", "rules", "boids")
FRENZY = ROOT / "examples" / "shots" / "feeding_frenzy.toml"


def shot(name: str, controller: str, seed: int):
    """(ShotSettings, feeding window (start, end) s) of ``name`` with the feeding driven by ``controller``."""
    from cbil_taichi.shot import ShotSettings
    from cbil_taichi.shotfile import load_shot_file

    if name == "example":
        return ShotSettings(out=Path("bench.npz"), task="feeding", species="tuna", fish=60, seconds=20.0,
                            controller=controller, seed=seed), (0.0, 20.0)
    settings = load_shot_file(FRENZY, Path("bench.npz"))
    k = next(i for i, seg in enumerate(settings.schedule) if seg.task == "feeding")
    schedule = list(settings.schedule)
    schedule[k] = dataclasses.replace(schedule[k], controller=controller)
    end = schedule[k + 1].start if k + 1 < len(schedule) else settings.seconds
    return dataclasses.replace(settings, schedule=tuple(schedule), seed=seed), (schedule[k].start, end)



def eaten_times(cache, drop_times: np.ndarray, bottom_y: float) -> np.ndarray:
    """When each pellet was eaten, from the exported point set: the first frame at or after its drop where it is
    hidden, unless it was last seen on the bottom (dissolved); NaN for a pellet never eaten."""
    food = cache.extra_points["food"]
    shown = np.all(np.isfinite(food), axis=2)  # [T, P]
    t = np.arange(len(food)) / cache.fps
    out = np.full(food.shape[1], np.nan)
    for k, drop in enumerate(drop_times):
        after = t >= drop - 0.5 / cache.fps
        hidden = np.flatnonzero(after & ~shown[:, k])
        if len(hidden):
            seen = np.flatnonzero(after[: hidden[0]] & shown[: hidden[0], k])
            if not len(seen) or food[seen[-1], k, 1] > bottom_y + 1e-3:
                out[k] = t[hidden[0]]
    return out


def run(name: str, controller: str, seed: int) -> dict:
    from cbil_taichi.config import load_species
    from cbil_taichi.shot import shot_cage, shot_drops, simulate_shot

    settings, (start, end) = shot(name, controller, seed)
    species = load_species(settings.species)
    drops = np.concatenate([np.full(d.count, d.time) for d in shot_drops(settings, species)])
    cache, _ = simulate_shot(settings)
    eaten = eaten_times(cache, drops, shot_cage(settings, species).bounds_y()[0])
    within = np.sum((eaten >= start) & (eaten < end))
    return {"per_minute": 60.0 * within / (end - start), "share": float(np.mean(np.isfinite(eaten))),
            "latency": float(np.nanmedian(eaten - drops)) if np.isfinite(eaten).any() else float("nan")}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    ap.add_argument("--shots", nargs="+", default=["frenzy", "example"], choices=["frenzy", "example"])
    ap.add_argument("--controllers", nargs="+", default=list(CONTROLLERS), choices=CONTROLLERS)
    args = ap.parse_args()
    import torch

    from benchmarks.machine import cpu_description

    torch.set_num_threads(1)
    print(cpu_description())
    print("| shot | feeding controller | pellets per minute, mean +- sd (range) | eaten by the end | median drop to eaten |")
    print("|---|---|---:|---:|---:|")
    for name in args.shots:
        for controller in args.controllers:
            t0 = time.perf_counter()
            rows = [run(name, controller, seed) for seed in args.seeds]
            rate = np.array([r["per_minute"] for r in rows])
            share = np.array([r["share"] for r in rows])
            latency = np.array([r["latency"] for r in rows])
            latency_text = f"{np.nanmean(latency):.1f} s" if np.isfinite(latency).any() else "none eaten"
            sd = rate.std(ddof=1) if len(rate) > 1 else 0.0
            label = {"learned": "shipped prior", "rules": "feeding rules", "boids": "Boids (ignores food)"}[controller]
            print(f"| {name} | {label} | {rate.mean():.0f} +- {sd:.0f} ({rate.min():.0f} to {rate.max():.0f}) | "
                  f"{100 * share.mean():.0f} % | {latency_text} |", flush=True)
            print(f"  per seed {args.seeds}: {np.round(rate, 1).tolist()} ({time.perf_counter() - t0:.0f} s)",
                  file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
