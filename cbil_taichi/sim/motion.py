"""Rigid motion keyed in time: an animated obstacle's pose (a rotation and a translation) between its keys.

Translations are linear between keys and rotations spherical-linear (slerp), held before the first key and after
the last one (``loop`` repeats the keyed span instead), as ``behaviour/keyframes.Keyframes`` does for points.
Keys turned about +Y by yaw angles (a shot file's ``[[obstacle]] keys``) are split so that no two neighbouring
keys differ by more than 90 degrees: slerp about one axis is linear in the angle, so a key pair 0 -> 360 degrees
turns the obstacle once round, as the numbers say, rather than not at all. numpy and scipy only (no Taichi).
"""

from __future__ import annotations

import dataclasses

import numpy as np

RIGID_TOLERANCE = 1e-4
"""Largest |R^T R - I| and |det R - 1| of a pose that counts as rigid (USD matrices are doubles; set units and
axis changes keep them rigid up to rounding)."""
MAX_YAW_STEP_DEG = 90.0


def yaw_matrix(yaw_deg) -> np.ndarray:
    """Rotations [..., 3, 3] about +Y by ``yaw_deg`` degrees (counterclockwise seen from above)."""
    a = np.radians(np.asarray(yaw_deg, np.float64))
    c, s = np.cos(a), np.sin(a)
    m = np.zeros(a.shape + (3, 3))
    m[..., 0, 0], m[..., 0, 2], m[..., 1, 1], m[..., 2, 0], m[..., 2, 2] = c, s, 1.0, -s, c
    return m


@dataclasses.dataclass(frozen=True, eq=False)
class RigidMotion:
    """``pose(t)`` = (rotation [3, 3], translation [3]) mapping an obstacle's own frame to the world:
    ``world = R @ local + T``; keyed at ``times`` (seconds, increasing)."""

    times: np.ndarray
    rotations: np.ndarray
    """[K, 3, 3] proper rotations."""
    translations: np.ndarray
    """[K, 3] metres."""
    loop: bool = False

    def __post_init__(self):
        from scipy.spatial.transform import Rotation, Slerp

        times = np.asarray(self.times, np.float64).reshape(-1)
        rot = np.asarray(self.rotations, np.float64).reshape(-1, 3, 3)
        trans = np.asarray(self.translations, np.float64).reshape(-1, 3)
        if len(times) == 0 or len(rot) != len(times) or len(trans) != len(times):
            raise ValueError(f"a rigid motion needs a rotation and a translation per key time "
                             f"(got {len(times)} times, {len(rot)} rotations, {len(trans)} translations)")
        if np.any(np.diff(times) <= 0) or not np.all(np.isfinite(times)):
            raise ValueError("rigid motion key times must be finite and increase")
        if not (np.all(np.isfinite(rot)) and np.all(np.isfinite(trans))):
            raise ValueError("rigid motion keys must be finite")
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "rotations", rot)
        object.__setattr__(self, "translations", trans)
        rotations = Rotation.from_matrix(rot)
        object.__setattr__(self, "_slerp", Slerp(times, rotations) if len(times) > 1 else None)
        object.__setattr__(self, "_rotations", rotations)

    @classmethod
    def from_matrices(cls, times, matrices, loop: bool = False) -> "RigidMotion":
        """From 4x4 world-from-local matrices [K, 4, 4] (column vectors); ValueError unless each is rigid (a
        rotation and a translation: no scale, shear or mirror)."""
        m = np.asarray(matrices, np.float64).reshape(-1, 4, 4)
        rot = m[:, :3, :3]
        error = np.abs(np.einsum("kji,kjl->kil", rot, rot) - np.eye(3)).max(initial=0.0)
        if error > RIGID_TOLERANCE or np.abs(np.linalg.det(rot) - 1.0).max(initial=0.0) > RIGID_TOLERANCE \
                or np.abs(m[:, 3] - [0, 0, 0, 1]).max(initial=0.0) > RIGID_TOLERANCE:
            raise ValueError("the motion is not rigid (its scale, shear or handedness changes over time)")
        return cls(times, rot, m[:, :3, 3], loop=loop)

    @classmethod
    def from_yaw_keys(cls, keys, loop: bool = False) -> "RigidMotion":
        """From rows (t s, x, y, z m, yaw degrees): linear in position and in yaw between the rows."""
        keys = np.asarray(keys, np.float64).reshape(-1, 5)
        rows = [keys[:1]]
        for a, b in zip(keys[:-1], keys[1:]):
            pieces = max(1, int(np.ceil(abs(b[4] - a[4]) / MAX_YAW_STEP_DEG - 1e-9)))
            w = (np.arange(1, pieces + 1) / pieces)[:, None]
            rows.append(a[None] * (1 - w) + b[None] * w)
        keys = np.concatenate(rows)
        return cls(keys[:, 0], yaw_matrix(keys[:, 4]), keys[:, 1:4], loop=loop)

    @property
    def span(self) -> tuple[float, float]:
        """(first, last) key time, seconds."""
        return float(self.times[0]), float(self.times[-1])

    def _clock(self, t: float) -> float:
        lo, hi = self.span
        if self.loop and hi > lo:
            t = lo + (t - lo) % (hi - lo)
        return float(min(max(t, lo), hi))

    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(R [3, 3], T [3]) at time ``t`` seconds."""
        t = self._clock(t)
        rot = self.rotations[0] if self._slerp is None else self._slerp([t]).as_matrix()[0]
        trans = np.array([np.interp(t, self.times, self.translations[:, j]) for j in range(3)])
        return rot, trans

    def matrix(self, t: float) -> np.ndarray:
        """The 4x4 world-from-local matrix at ``t`` (column vectors)."""
        rot, trans = self.pose(t)
        m = np.eye(4)
        m[:3, :3], m[:3, 3] = rot, trans
        return m
