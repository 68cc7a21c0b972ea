"""Frames per second of the scene renderer (make_scene_renderer) against plain point sampling, per training step.

    python benchmarks/bench_scene_render.py [--scene zebrafish_tank] [--envs 16] [--steps 300] [--threads N]

One call of ``render_school`` draws every environment of a School; training calls it once per simulation step.
The school is stepped by Boids between calls (not timed) so fish move; the figure is environments x calls per
second of rendering alone (the copy of the frames to NumPy included).
"""

import argparse
import dataclasses
import time


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="zebrafish_tank")
    ap.add_argument("--envs", type=int, default=16)
    ap.add_argument("--fish", type=int, default=None, help="fish per environment (default: the scene's)")
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--threads", type=int, default=None, help="Taichi CPU threads (default: all)")
    args = ap.parse_args()
    from cbil_taichi.runtime import init_taichi

    init_taichi(threads=args.threads)
    from cbil_taichi.config import SimConfig
    from cbil_taichi.controllers.boids import BoidsController
    from cbil_taichi.render.silhouette import SilhouetteRenderer
    from cbil_taichi.sim.school import School
    from cbil_taichi.video.scene import load_scene
    from cbil_taichi.render.scene_renderer import make_scene_renderer, scene_camera

    scene = load_scene(args.scene)
    fish = args.fish or scene.fish
    school = School(scene.species_config, scene.cage, SimConfig(num_agents=fish, num_envs=args.envs, seed=0))
    school.reset(0)
    controller = BoidsController()
    controller.bind(school)
    renderers = {
        "scene renderer (any coverage, scene rig)": make_scene_renderer(scene, args.envs, fish),
        "SilhouetteRenderer (point sampling, species rig)": SilhouetteRenderer(
            args.envs, fish, scene_camera(scene), width=scene.res, height=scene.res,
            rig=dataclasses.replace(scene, rig={}).rig_params),
    }
    print(f"scene {scene.name}: {args.envs} environments x {fish} fish, {scene.res} x {scene.res}")
    for name, renderer in renderers.items():
        for _ in range(5):
            school.step(controller.act(school))
            renderer.render_school(school)
        spent, share = 0.0, 0.0
        for _ in range(args.steps):
            school.step(controller.act(school))
            t0 = time.perf_counter()
            frames = renderer.render_school(school)
            spent += time.perf_counter() - t0
            share += frames.mean()
        print(f"{name:>50}: {1e3 * spent / args.steps:6.2f} ms per call, {args.envs * args.steps / spent:8.0f} "
              f"frames/s, {fish * args.envs * args.steps / spent:9.0f} agent-frames/s, foreground "
              f"{100 * share / args.steps:.2f} %")


if __name__ == "__main__":
    main()
