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
_SCHOOLS: dict = {}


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
        key = (repr(world.species), world.cage, world.fish, envs, world.controller, world.task, world.scene_name,
               world.length_scale, seed)
        if key not in _SCHOOLS:  # Taichi never frees a School's fields: one per world and process
            school = School(world.species, world.cage, sim,
                            neighbour_radius=max(world.species.neighbour_radius, world.task.radius))
            school.reset(seed)
            layer = BehaviourLayer([Segment(0.0, world.make_controller(seed))], [], start_time=-PREROLL_S)
            layer.bind(school)
            _SCHOOLS[key] = school, layer
        self.school, self.layer = _SCHOOLS[key]  # every run resets both (run)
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
        clock = [0, 0]  # steps taken, steps at the last frame

        def steps(count: int) -> None:
            for _ in range(count):
                school.step(self.layer.act(school))
            clock[0] += count

        def grab(into: dict) -> None:
            # the swim clock advances by the elapsed steps at the current speed (the tail wave's look only)
            nonlocal phases
            speeds = school.speed.to_numpy()
            f = np.clip(tail_beat_frequency(speeds.astype(np.float64), lengths, self.swim), self.swim.min_frequency,
                        max_freq)
            phases = (phases + 2.0 * np.pi * f * dt * (clock[0] - clock[1])) % (2.0 * np.pi)
            clock[1] = clock[0]
            into["positions"].append(school.pos.to_numpy())
            into["orientations"].append(school.quat.to_numpy())
            into["speeds"].append(speeds)
            into["turn_rates"].append(school.turn_rate.to_numpy())
            into["phases"].append(phases.astype(np.float32))

        steps(int(round((PREROLL_S + SETTLE_S) / dt)))
        per_clip = []
        for c in range(self.clips_per_school):
            grabbed = {k: [] for k in ("positions", "orientations", "speeds", "turn_rates", "phases")}
            for k in range(self.frames):
                if k:
                    steps(self.interval_steps)
                grab(grabbed)
            per_clip.append({k: np.stack(v) for k, v in grabbed.items()})
            if c + 1 < self.clips_per_school:
                steps(self.gap_steps - (self.frames - 1) * self.interval_steps)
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
