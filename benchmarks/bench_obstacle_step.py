"""The 10,000-fish School step with a 10k-triangle obstacle against the same step without one, same run: a static
rock (the shot's one static grid), the same rock moving (a grid of its own, its pose rewritten each step) and a
floor plane; and the distance grid's build time (and its cache read).

    python benchmarks/bench_obstacle_step.py [--fish 10000] [--steps 60] [--rounds 3] [--configs none static ...]

``--configs none static`` also runs on a checkout from before moving obstacles (PYTHONPATH=that checkout), to see
that the static path kept its speed.

The step is an animation-mode ``School.step`` (integration with the clamp that keeps head, middle and tail out of
the obstacles, the grid, k nearest neighbours, the separation passes), under fixed random actions and under the
Boids controller (whose avoidance samples the obstacles too), ``--steps`` steps from the same reset state each. The
configurations are measured in turn, ``--rounds`` times, and each figure is the median of its rounds, so that a load
change on the machine hits all alike.
"""

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh

sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine import cpu_description  # noqa: E402

import cbil_taichi  # noqa: E402
from cbil_taichi.config import SimConfig, default_cage, load_species  # noqa: E402
from cbil_taichi.runtime import init_taichi  # noqa: E402
from cbil_taichi.shot import roomy_cage  # noqa: E402
from cbil_taichi.sim.obstacles import ObstacleField, SignedDistanceGrid  # noqa: E402

CONFIGS = ("none", "static", "moving", "floor")


def bumpy_rock(radius: float) -> trimesh.Trimesh:
    """bench_obstacles.py's rock: a UV sphere of 10,000 triangles with bumps, scaled to ``radius`` metres."""
    mesh = trimesh.creation.uv_sphere(radius=1.0, count=[51, 50])
    v = mesh.vertices
    bumps = 1.0 + 0.15 * np.sin(5 * v[:, 0]) * np.sin(4 * v[:, 1] + 1) * np.sin(3 * v[:, 2] + 2)
    return trimesh.Trimesh(v * bumps[:, None] * [1.0, 0.8, 1.2] * radius, mesh.faces)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fish", type=int, default=10_000)
    ap.add_argument("--steps", type=int, default=60, help="steps per measurement (2 s of simulation)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--configs", nargs="+", choices=CONFIGS, default=list(CONFIGS),
                    help="none and static run on any version of the package (PYTHONPATH=an older checkout)")
    args = ap.parse_args()
    init_taichi()
    import taichi as ti

    from cbil_taichi.controllers.boids import BoidsController
    from cbil_taichi.sim.school import School

    print(f"{cpu_description()}; {ti.cfg.cpu_max_num_threads} taichi threads; cbil_taichi from "
          f"{Path(cbil_taichi.__file__).parent}")
    species = load_species("tuna")
    cage = roomy_cage(default_cage(species), args.fish)
    rock = bumpy_rock(3.0)
    rock.apply_translation([0.0, -4.5, 0.3 * cage.radius])
    builds = []
    for _ in range(3):
        t0 = time.perf_counter()
        grid = SignedDistanceGrid.from_meshes(rock, cache=False)
        builds.append(time.perf_counter() - t0)
    with tempfile.TemporaryDirectory() as folder:
        SignedDistanceGrid.from_meshes(rock, cache_dir=folder)
        t0 = time.perf_counter()
        assert SignedDistanceGrid.from_meshes(rock, cache_dir=folder).from_cache
        read = time.perf_counter() - t0
    print(f"distance grid of a {len(rock.faces):,}-triangle rock, {'x'.join(map(str, grid.shape))}: build "
          f"{np.median(builds):.2f} s (median of 3), cache read {read * 1e3:.0f} ms")
    configs = {"none": None, "static": ObstacleField(grid)}
    if "moving" in args.configs or "floor" in args.configs:
        from cbil_taichi.sim.motion import RigidMotion
        from cbil_taichi.sim.obstacles import FloorPlane, MovingObstacle, ObstacleSet

        local = rock.copy()
        local.apply_translation(-rock.centroid)
        moving = MovingObstacle(SignedDistanceGrid.from_meshes(local, cache=False), RigidMotion.from_yaw_keys(
            [[0.0, -0.5 * cage.radius, -4.5, 0.0, 0.0], [60.0, 0.5 * cage.radius, -4.5, 0.0, 360.0]]))
        configs["moving"] = ObstacleField(ObstacleSet(None, [moving]))
        configs["floor"] = ObstacleField(ObstacleSet(None, (), [FloorPlane((0.0, -7.0, 0.0))]))
    configs = {name: configs[name] for name in dict.fromkeys(["none", *args.configs])}  # none: the peer
    schools, boids = {}, {}
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (args.fish, 3)).astype(np.float32)
    for name, field in configs.items():
        school = School(species, cage, SimConfig(num_agents=args.fish, seed=0), obstacles=field)
        school.reset(0)
        controller = BoidsController()
        controller.bind(school)
        schools[name], boids[name] = school, controller
    rates = {name: {"step": [], "boids": []} for name in configs}
    names = {"none": "no obstacle", "static": "static rock (the one static grid)",
             "moving": "moving rock (its own grid, its pose each step)", "floor": "floor plane"}

    def timed(school, act) -> float:
        """Steps per second over ``--steps`` steps from the same reset state (every configuration alike)."""
        school.reset(0)
        if getattr(school.cage.obstacles, "moving", False):
            school.cage.obstacles.set_time(0.0)
        t0 = time.perf_counter()
        for _ in range(args.steps):
            school.step(act(school))
        ti.sync()
        return args.steps / (time.perf_counter() - t0)

    for r in range(args.rounds + 1):  # round 0 warms up: every kernel (the separation passes too) compiled
        for name, school in schools.items():
            step, boid = timed(school, lambda s: actions), timed(school, boids[name].act)
            if r:
                rates[name]["step"].append(step)
                rates[name]["boids"].append(boid)
    base = {k: float(np.median(v)) for k, v in rates["none"].items()}
    print(f"{args.fish:,} tuna in a {cage.width:.1f} m cage, animation mode, median of {args.rounds} rounds:")
    print("| obstacle | step/s (random actions) | vs none | Boids act + step/s | vs none |")
    print("|---|---:|---:|---:|---:|")
    for name in configs:
        step, boid = (float(np.median(rates[name][k])) for k in ("step", "boids"))
        print(f"| {names[name]} | {step:.1f} | {step / base['step']:.2f} | {boid:.1f} | {boid / base['boids']:.2f} |")


if __name__ == "__main__":
    main()
