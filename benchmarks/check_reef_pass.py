"""Does examples/shots/reef_pass.toml do what its segments say, and do controllers that should fail, fail?

    python benchmarks/check_reef_pass.py [--shot examples/shots/reef_pass.toml] [--json out.json]

The shot as `cbil simulate` runs it, then the same shot (same layout and seed) with: a do-nothing controller
(zero actions for the whole shot), the path ignored (the path's steering weight 0), the predator response
switched off, the transition made abrupt (blend 0), and the fish's speed variation off (the rule controllers then
hold one speed exactly inside a segment, so that any change of speed in a blend is infinitely larger). Checks
(docs/shots.md): streaming: median polarisation
>= 0.8 and median distance to the path under half its (full) width; milling (after its blend): circling fraction >= 0.8;
no fish's head, middle or tail inside an obstacle in any frame (the distance grid; trimesh ``contains`` on 12
random frames); the predator: at most 5 % of the fish within the flight distance in any frame, the median
nearest-neighbour distance back within 20 % of its value before the pass within 5 s after it (where it left
that band during the pass); the transition:
p99 of the step-to-step change in turning rate and speed during the blend at most 1.5 times the segments'.
Exit 1 if the shot fails a check or a control passes all of those it must fail.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import sys
from pathlib import Path
from unittest import mock

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def run(settings, controller=None, respond: bool = True):
    from cbil_taichi.behaviour.rules import PredatorFlight
    from cbil_taichi.shot import simulate_shot

    off = mock.patch.object(PredatorFlight, "apply", lambda self, school, actions, t: actions)
    with contextlib.nullcontext() if respond else off:
        cache, _ = simulate_shot(settings, controller)
    return cache


def checks(settings, cache) -> dict:
    from cbil_taichi.behaviour.paths import Path as PolylinePath
    from cbil_taichi.config import load_species
    from cbil_taichi.behaviour.checks import (body_points, circling_fraction, predator_statistics,
                                              stream_statistics, transition_smoothness)
    from cbil_taichi.shot import obstacle_grid, shot_cage

    fps, pos = cache.fps, cache.positions
    t = np.arange(len(pos)) / fps
    out = {}
    schedule = settings.schedule
    ends = [s.start for s in schedule[1:]] + [settings.seconds]
    paths = {p.name: p for p in settings.paths}
    for k, (seg, end) in enumerate(zip(schedule, ends)):
        frames = (t >= seg.start + seg.blend) & (t < end)
        name = f"segment {k + 1} ({seg.task}{', path' if seg.path else ''})"
        if seg.path is not None:
            spec = paths[seg.path]
            stats = stream_statistics(pos[frames], fps, cache.body_lengths, PolylinePath(spec.points, spec.closed))
            # inside the stream: under half its (full) width, stricter than the "under its width"
            out[name] = {**stats, "pass": stats["polarisation"] >= 0.8 and stats["path_distance"] < 0.5 * spec.width}
        elif seg.task == "circling":
            fraction = circling_fraction(pos[frames], fps, seg.direction, window_seconds=(frames.sum() - 1) / fps)
            out[name] = {"circling_fraction": fraction, "pass": fraction >= 0.8}
        if k > 0:
            smooth = transition_smoothness(cache.turn_rates, cache.speeds, fps, seg.start, seg.blend)
            out[f"blend into segment {k + 1} ({seg.blend:g} s)"] = {
                "turning_ratio": smooth["turning"][2], "speed_ratio": smooth["speed"][2],
                "pass": smooth["turning"][2] <= 1.5 and smooth["speed"][2] <= 1.5}
    if settings.obstacles:
        species = load_species(settings.species)
        obstacles, _ = obstacle_grid(settings, shot_cage(settings, species), species)
        points = body_points(pos, cache.orientations, cache.body_lengths)
        inside_grid = sum(int((obstacles.distance(points[k].reshape(-1, 3), t[k]) <= 0.0).sum())
                          for k in range(len(points)))
        sample = np.random.default_rng(0).choice(len(points), min(12, len(points)), replace=False)
        inside_mesh = 0
        for spec in settings.obstacles:
            for mesh, motion in (spec.parts() if hasattr(spec, "parts") else []):  # floor planes have no mesh
                for k in sample:
                    placed = mesh if motion is None else mesh.copy().apply_transform(motion.matrix(t[k]))
                    inside_mesh += int(placed.contains(points[k].reshape(-1, 3)).sum())
        out["obstacles"] = {"points_inside_grid": inside_grid, "points_inside_mesh_sample": inside_mesh,
                            "pass": inside_grid == 0 and inside_mesh == 0}
    for i, p in enumerate(settings.predators):
        path = p.path()
        centres = np.array([path(x)[:3] for x in t])
        alert = p.alert_distance if p.alert_distance is not None else 2 * p.flight_distance
        stats = predator_statistics(pos, fps, cache.body_lengths, centres, p.radius, p.flight_distance, alert)
        # a school that never opened beyond the 20 % band has nothing to recover from: only the share counts then
        out[f"predator {i}"] = {**stats, "pass": stats["inside_share"] <= 0.05 and stats["recovered"] is not False}
    return out


def controls(settings):
    """(name, settings, controller, respond, names of the checks it must fail)."""
    from cbil_taichi.controllers.base import ZeroController

    no_path = dataclasses.replace(settings, paths=tuple(dataclasses.replace(p, follow=0.0) for p in settings.paths))
    abrupt = dataclasses.replace(settings, schedule=tuple(dataclasses.replace(s, blend=0.0) for s in settings.schedule))
    return [("do-nothing controller", settings, ZeroController(), True, ("segment",)),
            ("path ignored", no_path, None, True, ("path",)),
            ("predator response off", settings, None, False, ("predator",)),
            ("abrupt switch (blend 0)", abrupt, None, True, ("blend",)),
            ("speed variation off", dataclasses.replace(settings, speed_variation=0.0), None, True, ("blend",))]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shot", default=str(ROOT / "examples" / "shots" / "reef_pass.toml"))
    ap.add_argument("--json", help="write the figures here")
    args = ap.parse_args()
    from cbil_taichi.runtime import init_taichi
    from cbil_taichi.shotfile import load_shot_file

    init_taichi()
    settings = load_shot_file(args.shot, Path("unused.npz"))
    report, failed = {}, []
    shot = checks(settings, run(settings))
    report["shot"] = shot
    print(f"{args.shot}:")
    for name, row in shot.items():
        print(f"  {'PASS' if row['pass'] else 'FAIL'}  {name}: {_figures(row)}")
        failed += [] if row["pass"] else [f"shot: {name}"]
    for label, variant, controller, respond, must_fail in controls(settings):
        rows = checks(variant, run(variant, controller, respond))
        report[label] = rows
        relevant = {n: r for n, r in rows.items() if any(n.startswith(m) or m in n for m in must_fail)}
        caught = [n for n, r in relevant.items() if not r["pass"]]
        print(f"{label}: fails {len(caught)} of the {len(relevant)} checks it must fail")
        for name, row in relevant.items():
            print(f"  {'PASS' if row['pass'] else 'FAIL'}  {name}: {_figures(row)}")
        if not caught:
            failed.append(f"{label} passes every check it must fail")
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2, default=float))
    for line in failed:
        print("NOT MET:", line)
    return 1 if failed else 0


def _figures(row: dict) -> str:
    return ", ".join(f"{k} {v:.3g}" if isinstance(v, float) else f"{k} {v}" for k, v in row.items() if k != "pass")

if __name__ == "__main__":
    sys.exit(main())
