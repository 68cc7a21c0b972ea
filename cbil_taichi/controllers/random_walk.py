"""A disordered school: every agent turns and changes speed at random, smoothly, avoiding walls.

Used to render the 'disordered' end of the collective-order spectrum for MVAE training data and
probes (polarised and milling come from Boids and circling).
"""

import dataclasses

import numpy as np
import taichi as ti

from .base import Controller
from .steering import steer_towards


@dataclasses.dataclass(frozen=True)
class RandomWalkParams:
    persistence_s: float = 1.5
    """Correlation time of the wandering, seconds."""
    wall_look: float = 1.5
    """Distance, metres, at which walls start to repel."""


@ti.data_oriented
class RandomWalkController(Controller):
    """Each agent follows its own slowly wandering random direction (Ornstein-Uhlenbeck noise)."""

    name = "random"

    def __init__(self, seed: int = 0, params: RandomWalkParams = RandomWalkParams()):
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self.persistence_s = float(params.persistence_s)
        self.wall_look = float(params.wall_look)

    def bind(self, school) -> None:
        super().bind(school)
        self._wander = self.rng.normal(size=(school.num_agents, 3)).astype(np.float32)

    def reset(self) -> None:
        self.rng = np.random.default_rng(self.seed)
        self._wander = self.rng.normal(size=(self.school.num_agents, 3)).astype(np.float32)

    def act(self, school) -> np.ndarray:
        a = school.dt / self.persistence_s
        self._wander *= (1 - a)
        self._wander += np.sqrt(2 * a) * self.rng.normal(size=self._wander.shape).astype(np.float32)
        self._wander[:, 1] *= 0.3  # mostly horizontal
        self._kernel(school, self._wander, self._actions)
        return self._actions

    @ti.kernel
    def _kernel(self, school: ti.template(), wander: ti.types.ndarray(), actions: ti.types.ndarray()):
        for i in school.pos:
            w = ti.Vector([wander[i, 0], wander[i, 1], wander[i, 2]])
            desired = school.fwd[i] + w + 3.0 * school.cage.avoidance(school.pos[i], self.wall_look)
            speed = school.min_speed + 0.5 * (1.0 + ti.math.tanh(wander[i, 0])) * (school.max_speed - school.min_speed)
            a = steer_towards(school.yaw[i], school.pitch[i], school.speed[i], desired, speed,
                              school.max_yaw, school.max_pitch, school.max_dv, school.pitch_limit)
            for c in ti.static(range(3)):
                actions[i, c] = a[c]
