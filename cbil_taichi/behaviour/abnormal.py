"""Abnormal fish as per-fish rules of the behaviour layer (synthetic data for abnormal-behaviour detection, the
paper's section 8): a fraction of the fish, chosen by a seed, behave as sick or stressed fish do, whatever the
controller and the species. Lengths in body lengths (BL) of each fish.

| behaviour | what the fish do | parameters |
|---|---|---|
| ``isolated`` | moved ``distance_bl`` further from the group's centre at the start, keeping their velocity (the paper moves 10 % of the fish 2 m), then held apart: they turn away as they come within 1.25 times that of the centre of the others | distance_bl 4 |
| ``lethargic`` | slow (their speed range and cruise ``speed_fraction`` of the species'), turning little (``turn_fraction`` of their controller's turns), drifting down a little | speed_fraction 0.35, turn_fraction 0.3, sink_pitch_deg 6 |
| ``erratic`` | bursts of a sudden full-rate turn to a random side at top speed, ``bursts_per_s`` on average, each ``burst_s`` long | bursts_per_s 0.5, burst_s 0.6 |
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..sim.orientation import forward_from_angles_np
from .layer import smoothstep
from .rules import steer_actions

BEHAVIOURS = ("isolated", "lethargic", "erratic")


def choose_fish(num_agents: int, fraction: float, seed: int, taken: np.ndarray | None = None) -> np.ndarray:
    """Indices of ``round(fraction * num_agents)`` fish drawn with ``seed``, none of those ``taken``."""
    if not 0.0 <= fraction <= 1.0 or not math.isfinite(fraction):
        raise ValueError(f"an abnormal fraction must be in [0, 1], got {fraction}")
    free = np.setdiff1d(np.arange(num_agents), np.asarray(taken if taken is not None else [], int))
    count = min(int(round(fraction * num_agents)), len(free))
    return np.sort(np.random.default_rng(seed).choice(free, size=count, replace=False)) if count else \
        np.zeros(0, int)


def _cruise(species) -> float:
    return species.min_speed + 0.4 * (species.max_speed - species.min_speed)


@dataclasses.dataclass
class AbnormalFish:
    """``behaviour`` (one of BEHAVIOURS) for the fish ``indices`` (rows of the school: several environments
    may hold abnormal fish, each isolated from its own group); the other fish are left to their controller."""

    behaviour: str
    indices: np.ndarray
    seed: int = 0
    distance_bl: float = 4.0
    speed_fraction: float = 0.35
    turn_fraction: float = 0.3
    sink_pitch_deg: float = 6.0
    bursts_per_s: float = 0.5
    burst_s: float = 0.6

    def __post_init__(self):
        if self.behaviour not in BEHAVIOURS:
            raise ValueError(f"unknown abnormal behaviour {self.behaviour!r}; choose one of {', '.join(BEHAVIOURS)}")
        self.indices = np.asarray(self.indices, int)

    def bind(self, school) -> None:
        self.school = school
        self.rng = np.random.default_rng(self.seed)
        self.burst_left = np.zeros(len(self.indices))
        self.burst_side = np.ones(len(self.indices))
        self.started = False

    def mask(self, num_agents: int) -> np.ndarray:
        """bool [M]: the abnormal fish."""
        m = np.zeros(num_agents, bool)
        m[self.indices] = True
        return m

    def _others_centres(self, school, positions: np.ndarray) -> np.ndarray:
        """[len(indices), 3]: the centre of the other fish of each chosen fish's own environment (of all its
        fish when every one of them is chosen)."""
        n = school.agents_per_env
        others = np.ones(len(positions), bool)
        others[self.indices] = False
        pos = positions.reshape(-1, n, 3)
        others = others.reshape(-1, n)
        count = others.sum(axis=1)
        centres = np.where(count[:, None] > 0, (pos * others[..., None]).sum(axis=1) / np.maximum(count, 1)[:, None],
                           pos.mean(axis=1))
        return centres[self.indices // n]

    def _isolate(self, school) -> None:
        """Move the chosen fish ``distance_bl`` further from the group's centre, inside the cage."""
        positions = school.pos.to_numpy()
        centres = self._others_centres(school, positions)
        lengths = school.body_length.to_numpy()
        for i, centre in zip(self.indices, centres):
            offset = positions[i] - centre
            offset[1] = 0.0
            norm = np.linalg.norm(offset)
            direction = offset / norm if norm > 1e-6 else np.array([1.0, 0.0, 0.0])
            target = positions[i] + direction * self.distance_bl * lengths[i]
            positions[i] = _inside(school, target, margin=2.0 * lengths[i])
        school.pos.from_numpy(positions.astype(np.float32))

    def apply(self, school, actions: np.ndarray, t: float) -> np.ndarray:
        if len(self.indices) == 0:
            return actions
        if not self.started and t >= 0.0:
            self.started = True
            if self.behaviour == "isolated":
                self._isolate(school)
            elif self.behaviour == "lethargic":  # their speed range shrinks with them (School.speed_scale)
                scales = school.speed_scale.to_numpy()
                scales[self.indices] = self.speed_fraction
                school.speed_scale.from_numpy(scales)
        idx = self.indices
        out = actions.copy()
        species = school.species
        if self.behaviour == "isolated":
            positions = school.pos.to_numpy()
            lengths = school.body_length.to_numpy()[idx]
            offset = positions[idx] - self._others_centres(school, positions)
            offset[:, 1] = 0.0
            dist = np.linalg.norm(offset, axis=1)
            keep = self.distance_bl * lengths
            w = smoothstep((1.25 * keep - dist) / (0.25 * keep))  # full at the distance, none beyond 1.25 x
            away = steer_actions(school, offset, np.full(len(idx), species.max_speed), rows=idx)
            out[idx] = (1 - w[:, None]) * out[idx] + w[:, None] * away
        elif self.behaviour == "lethargic":
            slow = np.full(len(idx), self.speed_fraction * _cruise(species))
            ahead_and_down = forward_from_angles_np(school.yaw.to_numpy()[idx],
                                                    np.full(len(idx), -math.radians(self.sink_pitch_deg)))
            drift = steer_actions(school, ahead_and_down, slow, rows=idx)
            out[idx, 0] = drift[:, 0]
            out[idx, 1] = self.turn_fraction * actions[idx, 1]
            out[idx, 2] = drift[:, 2]
        else:  # erratic
            dt = school.dt
            start = (self.burst_left <= 0) & (self.rng.random(len(idx)) < self.bursts_per_s * dt)
            self.burst_side[start] = self.rng.choice([-1.0, 1.0], size=int(start.sum()))
            self.burst_left[start] = self.burst_s
            on = self.burst_left > 0
            out[idx[on], 0] = 1.0
            out[idx[on], 1] = self.burst_side[on]
            self.burst_left[on] -= dt
        return out.astype(np.float32)


def _inside(school, point: np.ndarray, margin: float) -> np.ndarray:
    """``point`` pulled back inside the school's cage by ``margin`` (box, cylinder or ring; depth kept)."""
    cage = school.cage_config
    p = np.array(point, np.float64)
    bottom, top = cage.bounds_y(school.species.kind)
    p[1] = np.clip(p[1], bottom + margin, top - margin)
    if cage.is_round:
        r = math.hypot(p[0], p[2])
        limit = max(cage.radius - margin, 0.0)
        if r > limit and r > 0:
            p[[0, 2]] *= limit / r
        inner = cage.inner_radius + margin if cage.shape == "ring" else 0.0
        r = math.hypot(p[0], p[2])
        if cage.shape == "ring" and r < inner:
            p[[0, 2]] = p[[0, 2]] * (inner / max(r, 1e-6)) if r > 1e-6 else [inner, 0.0]
    else:
        hx, _, hz = cage.half_extents
        p[0] = np.clip(p[0], -hx + margin, hx - margin)
        p[2] = np.clip(p[2], -hz + margin, hz - margin)
    return p
