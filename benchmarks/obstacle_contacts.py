"""What the controllers do near an obstacle: examples/shots/rock_mill.toml (60 tuna circle past a rock, then
stream aligned) with its rule controllers and with the shipped priors in their place, each with the behaviour
layer's obstacle avoidance (the default) and without it, and with zero actions.

    python benchmarks/obstacle_contacts.py [--seeds 0 1 2 3 4] [--rock X Y Z YAW] [--prior circling=P.npz ...]

``--rock X Y Z YAW`` moves the shot's rock (metres, degrees): a layout the avoidance was not chosen on.
``--prior TASK=PATH`` adds rows with those priors in place of the shipped ones for the learned segments (a
retrained candidate beside the shipped priors, the rules and zero actions, in one run).

Per controller, over seeds (mean and spread): the share of fish-frames in which a fish's head, middle or tail is
pressed against the rock (within 1 cm of the clamp's margin, WALL_MARGIN_BL body lengths from its surface: the
clamp holding it out; no point is ever inside, the clamp sees to that), and the share of fish-frames within 3 m
of it (that the school met the rock at all).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    ap.add_argument("--rock", type=float, nargs=4, default=None, metavar=("X", "Y", "Z", "YAW"))
    ap.add_argument("--prior", nargs="+", default=[], metavar="TASK=PATH",
                    help="candidate priors for the learned segments, by task")
    args = ap.parse_args()
    if any("=" not in item for item in args.prior):
        ap.error("--prior: give TASK=PATH, such as circling=runs/c/prior.npz")
    candidate = dict(item.split("=", 1) for item in args.prior)
    from cbil_taichi.config import load_species
    from cbil_taichi.controllers.base import ZeroController
    from cbil_taichi.behaviour.checks import body_points
    from cbil_taichi.runtime import init_taichi
    from cbil_taichi.shot import obstacle_grid, shot_cage, simulate_shot
    from cbil_taichi.shotfile import load_shot_file
    from cbil_taichi.sim.school import WALL_MARGIN_BL

    init_taichi()
    base = load_shot_file(ROOT / "examples" / "shots" / "rock_mill.toml", Path("unused.npz"))
    if args.rock is not None:
        rock = dataclasses.replace(base.obstacles[0], position=tuple(args.rock[:3]), yaw_deg=args.rock[3])
        base = dataclasses.replace(base, obstacles=(rock,) + base.obstacles[1:])
    species = load_species(base.species)
    grid, _ = obstacle_grid(base, shot_cage(base, species), species)
    learned = dataclasses.replace(base, controller="learned",
                                  schedule=tuple(dataclasses.replace(s, controller="learned") for s in base.schedule))
    rows = [("rules (the example)", base), ("shipped priors", learned)]
    if candidate:
        missing = sorted({s.task for s in base.schedule} - set(candidate))
        if missing:
            ap.error(f"--prior: give a prior for every task of the shot; missing {', '.join(missing)}")
        rows.append(("candidate priors", dataclasses.replace(learned, prior=Path(candidate[base.schedule[0].task]),
                                                             schedule=tuple(dataclasses.replace(s, prior=Path(candidate[s.task]))
                                                                            for s in learned.schedule))))
    rows = [(f"{name}, {'avoidance' if on else 'no avoidance'}", dataclasses.replace(s, avoid_obstacles=on), None)
            for name, s in rows for on in (True, False)]
    rows.append(("zero actions", base, ZeroController()))
    print("controller                             pressed against the rock (% of fish-frames)   within 3 m (%)   inside")
    for name, settings, controller in rows:
        pressed, near, inside = [], [], 0
        for seed in args.seeds:
            cache, _ = simulate_shot(dataclasses.replace(settings, seed=seed), controller)
            points = body_points(cache.positions, cache.orientations, cache.body_lengths)
            d = grid.distance(points.reshape(-1, 3)).reshape(points.shape[:3]).min(axis=2)  # [T, N]
            pressed.append(100 * np.mean(d < WALL_MARGIN_BL * cache.body_lengths[None, :] + 0.01))
            near.append(100 * np.mean(d < 3.0))
            inside += int((d <= 0).sum())
        print(f"{name:<38} {np.mean(pressed):6.2f} +- {np.std(pressed):.2f}  "
              f"({', '.join(f'{p:.2f}' for p in pressed)})            {np.mean(near):5.1f}        {inside}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
