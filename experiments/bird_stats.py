"""Bird flocks against the real jackdaw tracks: JS divergence of the nearest-neighbour distance, speed and
polarisation distributions (and milling, turning rate for reference) for the bird prior, Boids with default
parameters and the alignment rule controller.

    python experiments/bird_stats.py [--data ../shared/data] [--prior cbil_taichi/priors/jackdaw_alignment.npz]
                                    [--episodes 6] [--birds 30] [--seconds 10] [--warmup 3] [--stats]

Reference: Ling et al. 2019, "Behavioural plasticity and the transition to order in jackdaw flocks", Nat
Commun 10:5174 (CC BY 4.0): jackdaw3d/transit_05.mat, the good frames 100-300 of its ReadMe (60 fps,
metres, about 27 birds a frame). Simulated flocks: ``--birds`` jackdaws in the species' own volume (400 m x
400 m, soft ceiling at 60 m), laid out as the prior was trained (one flock, headings within +-45 degrees of
one random direction), ``--warmup`` seconds to settle, then ``--seconds`` recorded at 30 Hz; ``--episodes``
seeds per controller. Statistics: cbil_taichi/metrics/collective.py (distances and speeds in body lengths
of 0.33 m for the real and the simulated birds alike), JS on bins fixed by the reference
(compare_collective). ``--stats`` also prints the reference's percentiles (the numbers behind
cbil_taichi/species/jackdaw.toml).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))  # its helpers
from reference_data import data_root  # noqa: E402

GOOD_FRAMES = (100, 300)
MAIN = ("nearest_neighbour_distance", "speed", "polarisation")
ALL = MAIN + ("milling", "turning_rate")
PCT = [1, 5, 25, 50, 75, 95, 99]


def reference(data: Path):
    """(positions [F, N, 3] of the good frames, fps, body length) of transit_05."""
    from cbil_taichi.video.tracks import load_mat_tracks

    tracks = load_mat_tracks(data / "jackdaw3d" / "transit_05.mat")
    a, b = GOOD_FRAMES
    return tracks.positions[a:b + 1], tracks.fps, tracks.body_length


def make_controller(name: str, prior_path: str | None, school, seed: int):
    """'prior', 'boids' (default parameters), 'rules' (the alignment goal rules, default parameters but the
    wall look-ahead: 2 s of flight), or 'none' (zero actions)."""
    from cbil_taichi.config import TaskConfig
    from cbil_taichi.controllers.boids import BoidsController
    from cbil_taichi.controllers.task_rules import GoalRuleController, GoalRuleParams
    from cbil_taichi.sim.tasks import TaskState

    task = TaskConfig(name="alignment")
    if name == "boids":
        return BoidsController()
    if name == "rules":
        tasks = TaskState(school, task)
        tasks.reset(np.random.default_rng(seed))
        return GoalRuleController(tasks, GoalRuleParams(wall_look=2.0 * school.species.cruise_speed))
    if name == "prior":
        from cbil_taichi.controllers.learned import LearnedController
        from cbil_taichi.learn.prior import load_prior

        return LearnedController(load_prior(prior_path), task, seed=seed)
    if name == "none":
        from cbil_taichi.controllers.base import Controller

        class Zero(Controller):
            name = "none"

            def act(self, school):
                return self._actions
        return Zero()
    raise ValueError(name)


def simulate(name: str, prior_path: str | None, episodes: int, birds: int, seconds: float, warmup: float,
             species_name: str = "jackdaw", seed: int = 0) -> list[np.ndarray]:
    """Positions [F, N, 3] at 30 Hz of each episode's recorded part."""
    from cbil_taichi.config import SimConfig, default_cage, load_species
    from cbil_taichi.runtime import init_taichi
    from cbil_taichi.sim.school import School

    init_taichi()
    species = load_species(species_name)
    cage = default_cage(species)
    out = []
    for ep in range(episodes):
        school = School(species, cage, SimConfig(num_agents=birds, seed=seed + ep),
                        neighbour_radius=max(species.neighbour_radius, 3.0))
        school.reset(seed + ep, heading="spread", spread_deg=45.0)
        ctl = make_controller(name, prior_path, school, seed + ep)
        ctl.bind(school)
        frames = []
        for step in range(int(round((warmup + seconds) / school.dt))):
            school.step(np.ascontiguousarray(ctl.act(school), dtype=np.float32))
            if step * school.dt >= warmup:
                frames.append(school.pos.to_numpy())
        out.append(np.stack(frames))
    return out


def stats_of(runs: list[np.ndarray], fps: float, body_length: float) -> dict:
    from cbil_taichi.metrics.collective import collective_statistics

    parts = [collective_statistics(p, fps, body_length) for p in runs]
    return {k: np.concatenate([s[k] for s in parts]) for k in parts[0]}


def compare(name: str, prior_path: str | None, ref_stats: dict, args, body_length: float) -> dict:
    from cbil_taichi.metrics.collective import compare_collective

    runs = simulate(name, prior_path, args.episodes, args.birds, args.seconds, args.warmup, seed=args.seed)
    st = stats_of(runs, 30.0, body_length)
    js = compare_collective(st, ref_stats)
    medians = {k: float(np.median(v)) for k, v in st.items()}
    return {"js": js, "medians": medians}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(data_root()))
    ap.add_argument("--prior", default=str(ROOT / "cbil_taichi" / "priors" / "jackdaw_alignment.npz"))
    ap.add_argument("--controllers", default="prior,boids,rules")
    ap.add_argument("--episodes", type=int, default=6)
    ap.add_argument("--birds", type=int, default=30)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--warmup", type=float, default=3.0)
    ap.add_argument("--seed", type=int, default=100)
    ap.add_argument("--stats", action="store_true", help="print the reference's percentiles too")
    args = ap.parse_args()
    from cbil_taichi.metrics.collective import collective_statistics, nearest_neighbour_distance

    pos, fps, bl = reference(Path(args.data))
    ref = collective_statistics(pos, fps, bl)
    if args.stats:
        print(f"transit_05 frames {GOOD_FRAMES}: {np.isfinite(pos[..., 0]).sum(1).mean():.1f} birds a frame")
        for k in ALL:
            print(f"  {k:28s} {np.round(np.percentile(ref[k], PCT), 3)} (percentiles {PCT})")
        nn_m = nearest_neighbour_distance(pos, bl) * bl
        print(f"  nearest neighbour, m         {np.round(np.nanpercentile(nn_m, PCT), 2)}")
    rows = []
    for name in args.controllers.split(","):
        r = compare(name, args.prior if name == "prior" else None, ref, args, bl)
        rows.append((name, r))
    print("| controller | " + " | ".join(ALL) + " | mean of NN, speed, polarisation |")
    print("|---|" + "---:|" * (len(ALL) + 1))
    for name, r in rows:
        js = r["js"]
        print(f"| {name} | " + " | ".join(f"{js[k]:.3f}" for k in ALL) + f" | {np.mean([js[k] for k in MAIN]):.3f} |")
    print("medians (NN and speed in body lengths, speed per second; real: "
          + ", ".join(f"{k} {np.median(ref[k]):.3f}" for k in ALL) + ")")
    for name, r in rows:
        print(f"  {name:8s} " + ", ".join(f"{k} {r['medians'][k]:.3f}" for k in ALL))


if __name__ == "__main__":
    main()
