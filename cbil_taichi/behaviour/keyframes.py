"""Values keyed in time and interpolated between (a predator's path, a moving target)."""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass(frozen=True)
class Keyframes:
    """``values[k]`` at ``times[k]`` (seconds, increasing), linear in between, held before the first and after
    the last key; ``loop`` repeats the keyed span instead of holding."""

    times: np.ndarray
    values: np.ndarray
    loop: bool = False

    def __post_init__(self):
        times = np.asarray(self.times, np.float64).reshape(-1)
        values = np.asarray(self.values, np.float64)
        if len(times) == 0 or len(values) != len(times):
            raise ValueError(f"keyframes need as many values as times (got {len(values)} and {len(times)})")
        if np.any(np.diff(times) <= 0):
            raise ValueError("keyframe times must increase")
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "values", values.reshape(len(times), -1))

    def __call__(self, t: float) -> np.ndarray:
        """The value at time ``t``."""
        times = self.times
        if self.loop and len(times) > 1:
            t = times[0] + (t - times[0]) % (times[-1] - times[0])
        return np.array([np.interp(t, times, self.values[:, j]) for j in range(self.values.shape[1])])

    def velocity(self, t: float, dt: float = 1e-3) -> np.ndarray:
        """The value's rate of change at ``t`` (central difference)."""
        return (self(t + dt) - self(t - dt)) / (2 * dt)
