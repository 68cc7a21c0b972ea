"""Schools with abnormal fish, simulated and cut into clips of K frames.

One School of ``ENVS`` environments runs at a time (one kernel launch steps them all). Each run: a new layout
from the run's seed, the abnormal fish of every environment drawn by their fractions, ``PREROLL_S`` of normal
swimming (the school forms), then the behaviour layer's abnormal rules start (behaviour/abnormal.py: at that
moment isolated fish are moved away from their group), ``SETTLE_S`` more, and then ``clips_per_school`` clips per
environment, one every ``gap`` seconds, each ``frames`` frames ``interval_steps`` simulation steps apart.
Every run is seeded by (seed, split, run), so a dataset's clips do not depend on anything but its settings.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..behaviour.abnormal import BEHAVIOURS, AbnormalFish, choose_fish
from ..behaviour.layer import BehaviourLayer, Segment
from ..config import SimConfig
from ..rigs.swim import tail_beat_frequency
from .spec import CATEGORY_ID

ENVS = 8
"""Schools simulated side by side (a constant, so that the clips never depend on the machine)."""
PREROLL_S = 1.0
SETTLE_S = 2.0
MIN_GAP_S = 1.0
"""Clips of one school start at least this far apart (and never overlap)."""


@dataclasses.dataclass
class Clip:
    """One clip of one school: K frames of N fish, oldest first."""

    positions: np.ndarray
    """[K, N, 3] metres."""
    orientations: np.ndarray
    """[K, N, 4] (w, x, y, z) body to world."""
    speeds: np.ndarray
    """[K, N] m/s."""
    turn_rates: np.ndarray
    """[K, N] rad/s."""
    phases: np.ndarray
    """[K, N] swim phase, rad."""
    body_lengths: np.ndarray
    """[N] metres."""
    colours: np.ndarray
    """[N, 3] linear RGB of each fish (the species' colour with its jitter)."""
    categories: np.ndarray
    """[N] category id of each fish (spec.CATEGORIES): 1 normal, else its abnormal behaviour."""


def abnormal_counts(num_fish: int, fractions: dict, rng: np.random.Generator) -> dict[str, int]:
    """Abnormal fish per behaviour in one school: fraction x N, rounded up or down at random so that the expected
    count is exactly fraction x N (8 fish at 0.05 make a lethargic fish in 40 % of the schools, not never)."""
    counts, left = {}, num_fish
    for behaviour in BEHAVIOURS:
        f = fractions.get(behaviour, 0.0)
        expected = f * num_fish
        n = int(math.floor(expected)) + int(rng.random() < expected - math.floor(expected))
        counts[behaviour] = min(n, left)
        left -= counts[behaviour]
    return counts


class ClipSimulator:
    """Clips of ``world``'s schools (synth/world.py) with ``fractions`` of abnormal fish."""

    def __init__(self, world, frames: int, frame_interval_s: float, fractions: dict, seed: int,
                 clips_per_school: int = 4, envs: int = ENVS, isolation_bl: float = 4.0):
        from ..sim.school import School

        self.world, self.frames, self.fractions, self.seed = world, frames, dict(fractions), seed
        self.clips_per_school, self.envs, self.isolation_bl = clips_per_school, envs, float(isolation_bl)
        sim = SimConfig(num_agents=world.fish, num_envs=envs, seed=seed)
        self.interval_steps = max(1, int(round(frame_interval_s / sim.dt)))
        self.frame_interval_s = self.interval_steps * sim.dt
        span = (frames - 1) * self.frame_interval_s
        self.gap_steps = int(round(max(MIN_GAP_S, span + self.frame_interval_s) / sim.dt))
        self.school = School(world.species, world.cage, sim,
                             neighbour_radius=max(world.species.neighbour_radius, world.task.radius))
        self.school.reset(seed)
        self.controller = world.make_controller(seed)
        self.layer = BehaviourLayer([Segment(0.0, self.controller)], [], start_time=-PREROLL_S)
        self.layer.bind(self.school)
        self.swim = world.species.swim_params()

    @property
    def clips_per_run(self) -> int:
        return self.envs * self.clips_per_school

    def run(self, split: int, index: int) -> list[Clip]:
        """The clips of run ``index`` of split ``split`` (0 train, 1 val): environment by environment, each
        environment's clips in time order."""
        school, n, e = self.school, self.world.fish, self.envs
        rng = np.random.default_rng([self.seed, split, index])
        school.reset(int(rng.integers(2**31)))
        categories = np.full(e * n, CATEGORY_ID["normal"], np.int32)
        chosen = {b: [] for b in BEHAVIOURS}
        for env in range(e):
            taken = np.zeros(0, int)
            for behaviour, count in abnormal_counts(n, self.fractions, rng).items():
                if count:
                    pick = choose_fish(n, count / n, int(rng.integers(2**31)), taken=taken)
                    taken = np.concatenate([taken, pick])
                    chosen[behaviour].extend(env * n + pick)
                    categories[env * n + pick] = CATEGORY_ID[behaviour]
        self.layer.rules = [AbnormalFish(b, np.array(rows, int), seed=int(rng.integers(2**31)),
                                         distance_bl=self.isolation_bl)
                            for b, rows in chosen.items() if rows]
        for rule in self.layer.rules:
            rule.bind(school)
        self.layer.reset()
        self.layer.start_time = -PREROLL_S

        dt = float(school.dt)
        max_freq = min(float(self.swim.max_frequency), 0.4 / dt)
        lengths = school.variation.body_lengths.astype(np.float64)
        phases = school.variation.phase_offsets.astype(np.float64)
        speeds = school.speed.to_numpy().astype(np.float64)

        def step():
            nonlocal phases, speeds
            school.step(self.layer.act(school))
            speeds = school.speed.to_numpy().astype(np.float64)
            f = np.clip(tail_beat_frequency(speeds, lengths, self.swim), self.swim.min_frequency, max_freq)
            phases = (phases + 2.0 * np.pi * f * dt) % (2.0 * np.pi)

        for _ in range(int(round((PREROLL_S + SETTLE_S) / dt))):
            step()
        frames = {k: [] for k in ("positions", "orientations", "speeds", "turn_rates", "phases")}
        per_clip = []
        for c in range(self.clips_per_school):
            grabbed = {k: [] for k in frames}
            for k in range(self.frames):
                if k:
                    for _ in range(self.interval_steps):
                        step()
                state = school.state_numpy()
                for key in ("positions", "orientations", "speeds", "turn_rates"):
                    grabbed[key].append(state[key])
                grabbed["phases"].append(phases.astype(np.float32))
            per_clip.append({k: np.stack(v) for k, v in grabbed.items()})
            if c + 1 < self.clips_per_school:
                for _ in range(self.gap_steps - (self.frames - 1) * self.interval_steps):
                    step()
        colours = school.variation.colors
        out = []
        for env in range(e):
            rows = slice(env * n, (env + 1) * n)
            for arrays in per_clip:
                out.append(Clip(positions=arrays["positions"][:, rows], orientations=arrays["orientations"][:, rows],
                                speeds=arrays["speeds"][:, rows], turn_rates=arrays["turn_rates"][:, rows],
                                phases=arrays["phases"][:, rows], body_lengths=lengths[rows].astype(np.float32),
                                colours=colours[rows].copy(), categories=categories[rows].copy()))
        return out
