"""How smooth the behaviour layer's transitions are, and how far a school keeps from a passing predator.

    python benchmarks/bench_transitions.py [--fish 50] [--blends 0 1 2 3] [--speed-variations 0 0.03]

Transitions: 50 tuna circle the sea cage, then at 8 s switch to alignment with each blend, with the rule
controllers and with the shipped priors. For the 2 s after the switch against the segments around it (4-8 s and
10-14 s): the 99th percentile of the step-to-step change in turning rate and in speed, as a ratio (the bound is
1.5: at most 1.5 times the segments'), and the raw percentiles; without and with each fish's speed variation
(behaviour/rules.py SpeedVariation, over 2 s: the rules hold one speed exactly without it). Predator: a 0.7 m predator crosses the cage at
0.64 m/s and at 2.7 m/s through the circling school (flight 1.5 m, alert 6 m): the largest share of fish within
the flight distance in any frame, with the response and without it.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def school(fish: int, seed: int = 1):
    from cbil_taichi.config import CageConfig, SimConfig, load_species
    from cbil_taichi.sim.school import School

    s = School(load_species("tuna"), CageConfig(), SimConfig(num_agents=fish, seed=seed))
    s.reset(seed, heading="clockwise")
    return s


def controller(kind: str, task: str):
    from cbil_taichi.config import TaskConfig
    from cbil_taichi.controllers.registry import shot_controller
    from cbil_taichi.learn.prior import load_prior
    from cbil_taichi.shot import shipped_prior

    prior = load_prior(shipped_prior(task, "tuna")) if kind == "learned" else None
    return shot_controller(kind, TaskConfig(name=task, direction="clockwise"), prior=prior)


def transition(kind: str, blend: float, fish: int, variation: float = 0.0) -> dict:
    from cbil_taichi.animate import record
    from cbil_taichi.behaviour.layer import BehaviourLayer, Segment
    from cbil_taichi.behaviour.rules import SpeedVariation

    layer = BehaviourLayer([Segment(0.0, controller(kind, "circling")),
                            Segment(8.0, controller(kind, "alignment"), blend=blend)],
                           [SpeedVariation(variation, 2.0, seed=1)] if variation > 0 else [])
    cache = record(school(fish), layer, 14.0, fps=30)
    t = np.arange(1, cache.num_frames) / 30.0
    during = (t >= 8) & (t < 8 + max(blend, 2.0))
    around = ((t >= 4) & (t < 8)) | ((t >= 8 + max(blend, 2.0)) & (t < 14))
    out = {}
    for name, series in (("turning", cache.turn_rates), ("speed", cache.speeds)):
        change = np.abs(np.diff(series, axis=0))
        p_during, p_around = np.percentile(change[during], 99), np.percentile(change[around], 99)
        out[name] = (p_during, p_around, p_during / p_around if p_around > 0 else float("inf"))
    return out


def predator(speed: float, enabled: bool, fish: int) -> float:
    from cbil_taichi.animate import record
    from cbil_taichi.behaviour.keyframes import Keyframes
    from cbil_taichi.behaviour.layer import BehaviourLayer, Segment
    from cbil_taichi.behaviour.rules import PredatorFlight

    seconds = 14.0 / speed
    path = Keyframes([0.0, seconds], [[-7.0, -4.5, 0.0], [7.0, -4.5, 0.0]])
    rule = PredatorFlight(path, radius=0.7, flight_distance=1.5, alert_distance=6.0, enabled=enabled)
    layer = BehaviourLayer([Segment(0.0, controller("rules", "circling"))], [rule])
    cache = record(school(fish), layer, seconds, fps=10)
    t = np.arange(cache.num_frames) / 10.0
    return max(float(np.mean(rule.distances(p, tk) < rule.flight_distance)) for p, tk in zip(cache.positions, t))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fish", type=int, default=50)
    ap.add_argument("--blends", type=float, nargs="+", default=[0.0, 1.0, 2.0, 3.0])
    ap.add_argument("--speed-variations", type=float, nargs="+", default=[0.0, 0.03])
    args = ap.parse_args()
    from cbil_taichi.runtime import init_taichi

    init_taichi()
    print("controllers  variation  blend s  turning p99 during / around = ratio   speed p99 during / around = ratio")
    for kind in ("rules", "learned"):
        for variation in args.speed_variations:
            for blend in args.blends:
                r = transition(kind, blend, args.fish, variation)
                cells = [f"{r[k][0]:.4g} / {r[k][1]:.4g} = {r[k][2]:.2f}" for k in ("turning", "speed")]
                print(f"{kind:<12} {variation:>9g} {blend:>7g}  {cells[0]:<37} {cells[1]}", flush=True)
    print("predator speed m/s  largest share within the flight distance: with the response / without")
    for speed in (0.64, 2.7):
        print(f"{speed:>18g}  {predator(speed, True, args.fish):.2f} / {predator(speed, False, args.fish):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
