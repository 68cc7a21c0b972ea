"""Paths a school streams along, and keyframed points it gathers at: rules of one schedule segment.

A ``Path`` is a polyline in metres (from a shot file's points or a set's BasisCurves), open or closed, with a
direction of travel. ``PathFollow`` turns each fish along the path's tangent a little ahead of its nearest
point, pulled back towards the centre line as it nears the edge of the path's width, at the path's speed;
``TargetSeek`` turns fish towards a keyframed point (a moving aggregation point). Both return actions blended
into the segment controller's by a weight, so the controller keeps its own separation and wall avoidance in
the rest (the same action blending as the behaviour layer's transitions).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .keyframes import Keyframes
from .layer import smoothstep
from .rules import steer_actions


class Path:
    """A polyline ``points`` [n, 3] (metres), travelled from the first point to the last (``reverse``: the other
    way); ``closed`` joins the last point to the first."""

    def __init__(self, points, closed: bool = False, reverse: bool = False):
        points = np.asarray(points, np.float64)
        if points.ndim != 2 or points.shape[1] != 3 or len(points) < 2 or not np.isfinite(points).all():
            raise ValueError("a path needs at least two finite [x, y, z] points")
        if reverse:
            points = points[::-1]
        if closed and np.linalg.norm(points[0] - points[-1]) > 1e-9:
            points = np.vstack([points, points[:1]])
        seg = np.diff(points, axis=0)
        keep = np.linalg.norm(seg, axis=1) > 1e-9  # repeated points make no segment
        if not keep.any():
            raise ValueError("a path's points must not all be the same")
        points = np.vstack([points[:1], points[1:][keep]])
        self.points, self.closed = points, bool(closed)
        self.starts, self.vectors = points[:-1], np.diff(points, axis=0)
        self.lengths = np.linalg.norm(self.vectors, axis=1)
        self.arc = np.concatenate([[0.0], np.cumsum(self.lengths)])

    @property
    def length(self) -> float:
        return float(self.arc[-1])

    def nearest(self, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each position's nearest point on the path [M, 3] and its arc length [M] (metres from the start)."""
        p = np.asarray(positions, np.float64)
        rel = p[:, None, :] - self.starts[None, :, :]
        u = np.clip(np.einsum("msk,sk->ms", rel, self.vectors) / self.lengths**2, 0.0, 1.0)
        foot = self.starts[None] + u[..., None] * self.vectors[None]
        k = np.argmin(np.einsum("msk,msk->ms", p[:, None] - foot, p[:, None] - foot), axis=1)
        rows = np.arange(len(p))
        return foot[rows, k], self.arc[k] + u[rows, k] * self.lengths[k]

    def distance(self, positions: np.ndarray) -> np.ndarray:
        """Each position's distance [M] to the path (metres)."""
        foot, _ = self.nearest(positions)
        return np.linalg.norm(np.asarray(positions, np.float64) - foot, axis=1)

    def at(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Points [M, 3] and unit tangents [M, 3] at arc lengths ``s`` (wrapped on a closed path, held at the ends
        of an open one: past its end a path goes on straight)."""
        s = np.asarray(s, np.float64)
        s = np.mod(s, self.length) if self.closed else np.clip(s, 0.0, self.length)
        k = np.clip(np.searchsorted(self.arc, s, side="right") - 1, 0, len(self.lengths) - 1)
        u = (s - self.arc[k]) / self.lengths[k]
        tangent = self.vectors[k] / self.lengths[k, None]
        return self.starts[k] + u[:, None] * self.vectors[k], tangent


def path_layout(path: Path, lengths: np.ndarray, width: float, rng: np.random.Generator):
    """A school of fish with body ``lengths`` [M] at the start of ``path``, inside the middle of its ``width``,
    about 1.2 body lengths apart and headed along it: (positions [M, 3], yaw [M], pitch [M])."""
    m, bl = len(lengths), float(np.mean(lengths))
    radius = 0.35 * width
    # a disc of the radius, half as tall as wide (a flattened school), long enough for the fish
    stretch = float(np.clip(m * (1.2 * bl) ** 3 / (0.5 * np.pi * radius**2), 2.0 * bl, path.length))
    min_gap = 0.8 * bl
    positions = np.zeros((m, 3))
    tangents = np.zeros((m, 3))
    placed = 0
    for _ in range(200 * m):  # rejection sampling: no two fish closer than min_gap
        s = rng.uniform(0.0, stretch)
        point, t = path.at(np.array([s]))
        side = np.cross(t[0], [0.0, 1.0, 0.0])
        side = side / np.linalg.norm(side) if np.linalg.norm(side) > 1e-6 else np.array([1.0, 0.0, 0.0])
        up = np.cross(side, t[0])
        r, a = radius * np.sqrt(rng.uniform()), rng.uniform(0.0, 2 * np.pi)
        candidate = point[0] + r * (np.cos(a) * side + 0.5 * np.sin(a) * up)  # a flattened school
        if placed and np.min(np.linalg.norm(positions[:placed] - candidate, axis=1)) < min_gap:
            continue
        positions[placed], tangents[placed] = candidate, t[0]
        placed += 1
        if placed == m:
            break
    if placed < m:  # a crowded start: the rest anywhere in the stretch (the School separates overlaps)
        s = rng.uniform(0.0, stretch, m - placed)
        positions[placed:], tangents[placed:] = path.at(s)
    yaw = np.arctan2(-tangents[:, 2], tangents[:, 0]) + rng.normal(0.0, 0.1, m)
    pitch = np.arcsin(np.clip(tangents[:, 1], -1.0, 1.0))
    return positions, yaw, pitch


@dataclasses.dataclass
class PathFollow:
    """Fish stream along ``path`` at ``speed`` (m/s) within ``width`` (m, the stream's full width): each turns
    along the path's tangent ``look_ahead_s`` ahead of its nearest point (so bends are anticipated), plus a pull
    back to the centre line that grows from the middle of the stream to its edge. ``follow`` is the weight of
    this steering against the segment's controller, which keeps the school's spacing and its wall and obstacle
    avoidance in the rest."""

    path: Path
    speed: float = 1.0
    width: float = 4.0
    follow: float = 0.6
    look_ahead_s: float = 1.5

    def bind(self, school) -> None:
        self.school = school

    def desired(self, positions: np.ndarray, speed: float) -> np.ndarray:
        """Each fish's desired direction [M, 3] (not normalised)."""
        foot, s = self.path.nearest(positions)
        _, here = self.path.at(s)
        _, tangent = self.path.at(s + max(self.look_ahead_s * speed, 1e-3))  # its bends anticipated
        offset = positions - foot
        offset -= np.sum(offset * here, axis=1, keepdims=True) * here  # across the path only (past an open end too)
        half = 0.5 * self.width
        off_norm = np.linalg.norm(offset, axis=1, keepdims=True)
        pull = 2.0 * smoothstep((off_norm / half - 0.5) / 0.5)  # 0 in the middle half, 2 at the edge
        back = -offset / np.maximum(off_norm, 1e-9)
        return tangent + pull * back

    def apply(self, school, actions: np.ndarray, t: float) -> np.ndarray:
        positions = school.pos.to_numpy().astype(np.float64)
        speed = float(np.clip(self.speed, school.min_speed, school.max_speed))
        steer = steer_actions(school, self.desired(positions, speed), np.full(len(positions), speed))
        return ((1.0 - self.follow) * actions + self.follow * steer).astype(np.float32)


@dataclasses.dataclass
class TargetSeek:
    """Fish farther than ``radius`` (m) from a keyframed point ``target`` turn towards it, by a weight rising to
    ``follow`` at twice the radius; nearer ones are left to the segment's controller (aggregation gathers them)."""

    target: Keyframes
    radius: float = 2.0
    follow: float = 0.7

    def bind(self, school) -> None:
        self.school = school

    def apply(self, school, actions: np.ndarray, t: float) -> np.ndarray:
        positions = school.pos.to_numpy().astype(np.float64)
        offset = self.target(t)[None, :3] - positions
        dist = np.linalg.norm(offset, axis=1)
        w = self.follow * smoothstep((dist - self.radius) / max(self.radius, 1e-6))
        rows = np.flatnonzero(w)
        if len(rows) == 0:
            return actions
        speed = np.full(len(rows), school.min_speed + 0.5 * (school.max_speed - school.min_speed))
        steer = steer_actions(school, offset[rows], speed, rows=rows)
        out = np.array(actions, np.float32)
        out[rows] = (1.0 - w[rows, None]) * out[rows] + w[rows, None] * steer
        return out
