"""Collisions per agent-step in the ring in training mode, by what was hit, for rule controllers.

    python experiments/ring_collisions.py [--controllers random,zeros,boids] [--steps 300] [--glancing-deg 0]

Each controller drives 32 rings of 6 zebrafish in training mode (a collision flags the agent, which then
respawns, as in `cbil train`); a collision is counted as side wall, surface, bottom or fish. --glancing-deg
overrides the scene's (90, walls hold a fish); 0, the default here, is the paper's rule the figures were taken with. Found: before
the respawn fix a ring respawn sat inside the inner wall's margin (random walk 0.29 side-wall collisions per
agent-step, 0.014 after; docs/ring.md).
"""

import argparse

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controllers", default="random,zeros,boids")
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--glancing-deg", type=float, default=0.0)
    args = ap.parse_args()
    from cbil_taichi.runtime import init_taichi

    init_taichi()
    from cbil_taichi.config import SimConfig
    from cbil_taichi.report.compare_run import make_controller
    from cbil_taichi.sim.school import WALL_MARGIN_BL, School
    from cbil_taichi.video.scene import load_scene

    import dataclasses

    scene = load_scene("zebrafish_ring")
    cage = dataclasses.replace(scene.cage, glancing_deg=args.glancing_deg)
    bottom, top = cage.bounds_y(scene.species_config.kind)
    for name in args.controllers.split(","):
        school = School(scene.species_config, cage, SimConfig(num_agents=6, num_envs=32, seed=0, mode="training"))
        school.reset(0)
        ctrl = make_controller(name, scene)
        ctrl.bind(school)
        kinds = dict.fromkeys(("side wall", "surface", "bottom", "fish"), 0)
        rng = np.random.default_rng(0)
        for _ in range(args.steps):
            school.step(ctrl.act(school))
            hit = school.collided.to_numpy().astype(bool)
            if not hit.any():
                continue
            pos = school.pos.to_numpy()[hit]
            margin = WALL_MARGIN_BL * school.body_length.to_numpy()[hit] + 1e-3
            for side, p, m in zip(cage.side_clearance(pos), pos, margin):
                kinds["side wall" if side < m else "surface" if top - p[1] < m else
                      "bottom" if p[1] - bottom < m else "fish"] += 1
            school.respawn(np.nonzero(hit)[0], rng)
            school.refresh_neighbours()
        per = {k: round(v / (args.steps * school.num_agents), 5) for k, v in kinds.items()}
        print(f"{name}: collisions per agent-step {per}")


if __name__ == "__main__":
    main()
