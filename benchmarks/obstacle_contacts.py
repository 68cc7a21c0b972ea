"""What the controllers do near an obstacle: examples/shots/rock_mill.toml (60 tuna circle past a rock, then
stream aligned) with its rule controllers, with the shipped priors in their place, and with zero actions.

    python benchmarks/obstacle_contacts.py [--seeds 0 1 2] [--prior circling=P.npz alignment=P.npz ...]

``--prior TASK=PATH`` adds a row with those priors in place of the shipped ones for the learned segments (a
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
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--prior", nargs="+", default=[], metavar="TASK=PATH",
                    help="candidate priors for the learned segments, by task")
    args = ap.parse_args()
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
    species = load_species(base.species)
    grid, _ = obstacle_grid(base, shot_cage(base, species), species)
    learned = dataclasses.replace(base, controller="learned",
                                  schedule=tuple(dataclasses.replace(s, controller="learned") for s in base.schedule))
    rows = [("rules (the example)", base, None), ("shipped priors", learned, None)]
    if candidate:
        missing = sorted({s.task for s in base.schedule} - set(candidate))
        if missing:
            ap.error(f"--prior: give a prior for every task of the shot; missing {', '.join(missing)}")
        given = dataclasses.replace(learned, prior=Path(candidate[base.schedule[0].task]), schedule=tuple(
            dataclasses.replace(s, prior=Path(candidate[s.task])) for s in learned.schedule))
        rows.append(("candidate priors", given, None))
    rows.append(("zero actions", base, ZeroController()))
    print("controller                   pressed against the rock (% of fish-frames)   within 3 m (%)   inside")
    for name, settings, controller in rows:
        pressed, near, inside = [], [], 0
        for seed in args.seeds:
            cache, _ = simulate_shot(dataclasses.replace(settings, seed=seed), controller)
            points = body_points(cache.positions, cache.orientations, cache.body_lengths)
            d = grid.distance(points.reshape(-1, 3)).reshape(points.shape[:3]).min(axis=2)  # [T, N]
            pressed.append(100 * np.mean(d < WALL_MARGIN_BL * cache.body_lengths[None, :] + 0.01))
            near.append(100 * np.mean(d < 3.0))
            inside += int((d <= 0).sum())
        print(f"{name:<28} {np.mean(pressed):6.2f} +- {np.std(pressed):.2f}  "
              f"({', '.join(f'{p:.2f}' for p in pressed)})            {np.mean(near):5.1f}        {inside}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
