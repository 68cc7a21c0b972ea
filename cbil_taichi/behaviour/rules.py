"""Per-fish rules of the behaviour layer: each returns, for every fish, an action of its own and the weight
(0-1) with which it replaces the controller's. numpy on the School's state; lengths in metres."""

from __future__ import annotations

import dataclasses

import numpy as np

from ..sim.orientation import forward_from_angles_np
from .keyframes import Keyframes
from .layer import smoothstep


def steer_actions(school, desired: np.ndarray, desired_speed: np.ndarray, rows=None) -> np.ndarray:
    """Actions [M, 3] in [-1, 1] that turn each fish towards ``desired`` [M, 3] and its speed towards
    ``desired_speed`` [M] as fast as the species allows (numpy twin of controllers/steering.steer_towards);
    with ``rows``, for those fish only (``desired`` and ``desired_speed`` then have a row each)."""
    yaw, pitch, speed = school.yaw.to_numpy(), school.pitch.to_numpy(), school.speed.to_numpy()
    if rows is not None:
        yaw, pitch, speed = yaw[rows], pitch[rows], speed[rows]
    target_yaw = np.arctan2(-desired[:, 2], desired[:, 0])
    target_pitch = np.clip(np.arctan2(desired[:, 1], np.hypot(desired[:, 0], desired[:, 2])),
                           -school.pitch_limit, school.pitch_limit)
    d_yaw = (target_yaw - yaw + np.pi) % (2 * np.pi) - np.pi
    return np.stack([np.clip((desired_speed - speed) / max(school.max_dv, 1e-9), -1, 1),
                     np.clip(d_yaw / max(school.max_yaw, 1e-9), -1, 1),
                     np.clip((target_pitch - pitch) / max(school.max_pitch, 1e-9), -1, 1)], axis=1)


@dataclasses.dataclass
class SpeedVariation:
    """No fish swims at exactly one speed: each fish's speed wanders around the one its controller would hold, by
    the factor exp(u), u an Ornstein-Uhlenbeck process of its own (standard deviation ``fraction``, correlation time
    ``seconds``; its own random stream from ``seed``): about 1 +- ``fraction``, and never 0 or below. Speed only:
    turning is left alone.

    The controllers act on each fish's *base* speed, v / exp(u) (:meth:`perceive` puts it in the School for the
    controller call; :meth:`apply` puts the real speeds back, :meth:`restore` too if a controller fails): a
    controller that corrects every deviation from its target at once, as the rule controllers do, would otherwise
    fight the wander, and saturate its acceleration where the wander is larger than one step's change. The speed
    command then asks for the controller's next base speed times exp(u), within the species' acceleration. A rule
    controller, which holds one speed exactly inside a segment, then varies as a school does; a blend between two
    speeds stays within that variation."""

    fraction: float = 0.05
    seconds: float = 2.0
    seed: int = 0

    def __post_init__(self):
        """A ValueError in the shot file's words (``[shot] speed_variation``, ``speed_variation_s``)."""
        number = lambda v: isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v)  # noqa: E731
        if not (number(self.fraction) and 0.0 <= self.fraction <= 0.5):
            raise ValueError(f"speed_variation = {self.fraction!r}: give a fraction in [0, 0.5] "
                             "(0.05: each fish's speed wanders by 5 %)")
        if not (number(self.seconds) and self.seconds > 0):
            raise ValueError(f"speed_variation_s (speed_variation_seconds) = {self.seconds!r}: give a time > 0 "
                             "seconds")

    def bind(self, school) -> None:
        self.school = school
        self.rng = np.random.default_rng([int(self.seed), 0x5EED])
        self.decay = float(np.exp(-school.dt / self.seconds))
        self.u = self.fraction * self.rng.standard_normal(school.num_agents)  # already at its stationary spread
        self.actual = None

    def perceive(self, school) -> None:
        """Show the controllers each fish's base speed (call :meth:`apply` after they acted)."""
        self.actual = school.speed.to_numpy()
        school.speed.from_numpy((self.actual / np.exp(self.u)).astype(np.float32))

    def restore(self, school) -> None:
        """Put the real speeds back without acting (the controllers failed between perceive and apply)."""
        if self.actual is not None:
            school.speed.from_numpy(self.actual)
            self.actual = None

    def apply(self, school, actions: np.ndarray, t: float) -> np.ndarray:
        if self.actual is None:
            raise RuntimeError("SpeedVariation.apply before perceive: the layer calls perceive before the controllers")
        actual, self.actual = self.actual, None
        school.speed.from_numpy(actual)
        max_dv = max(school.max_dv, 1e-9)
        base = actual / np.exp(self.u) + np.asarray(actions[:, 0], np.float64) * max_dv
        self.u = self.decay * self.u + self.fraction * np.sqrt(1.0 - self.decay ** 2) * \
            self.rng.standard_normal(len(self.u))
        out = np.array(actions, np.float32, copy=True)
        out[:, 0] = np.clip((base * np.exp(self.u) - actual) / max_dv, -1.0, 1.0)
        return out


@dataclasses.dataclass
class ObstacleAvoidance:
    """Every fish steers round the shot's obstacles, whatever its controller: Reynolds' containment, as the rule
    controllers meet a wall. The obstacle's push where the fish is and where it will be ``ahead_s`` seconds on, each
    growing quadratically from 0 at ``look_bl`` body lengths to 1 at the surface, along the obstacle's normal there;
    the fish turns towards the heading its controller asked for plus ``weight`` times the push, and that turn replaces
    its controller's by min(1, |push|) (over a floor, a push straight up, a fish keeps its controller's turns and
    pitches up). The probe ahead sees a moving obstacle where it will be. Speed is left to the controller. Walls are not included: every controller, learned or not, meets them on its own. The numbers are the rule controllers' (controllers/task_rules.py: ``walls`` 3, ``wall_look``
    1.5 m for a 1 m tuna). Weighting the probe ahead by how squarely the fish heads into the obstacle, as the rules
    do for walls, held fish at the rock longer (docs/shots.md)."""

    look_bl: float = 1.5
    ahead_s: float = 1.0
    weight: float = 3.0

    def bind(self, school) -> None:
        self.school = school

    def apply(self, school, actions: np.ndarray, t: float) -> np.ndarray:
        if not school.cage.has_obstacles:
            return actions
        pos, fwd, speed = school.pos.to_numpy(), school.fwd.to_numpy(), school.speed.to_numpy()
        look = self.look_bl * school.body_length.to_numpy()
        field = school.cage.obstacles
        push = np.zeros_like(pos)
        for p, when in ((pos, field.time), (pos + self.ahead_s * speed[:, None] * fwd, field.time + self.ahead_s)):
            dist, grad = field.obstacles.sample(p, when)
            normal = grad / np.maximum(np.linalg.norm(grad, axis=1, keepdims=True), 1e-9)
            w = np.clip(1.0 - np.maximum(dist, 0.0) / look, 0.0, 1.0) ** 2
            push += normal * w[:, None]
        if school.walking:
            push[:, 1] = 0.0  # on the ground: round the obstacle, never up
        strength = np.linalg.norm(push, axis=1)
        rows = np.flatnonzero(strength > 1e-6)
        if len(rows) == 0:
            return actions
        # the heading the controller asked for, pushed off the obstacle: a push straight up (a floor) keeps its turn
        yaw = school.yaw.to_numpy()[rows] + actions[rows, 1] * school.max_yaw
        pitch = np.clip(school.pitch.to_numpy()[rows] + actions[rows, 2] * school.max_pitch,
                        -school.pitch_limit, school.pitch_limit)
        wanted = forward_from_angles_np(yaw, pitch)
        turn = steer_actions(school, wanted + self.weight * push[rows], speed[rows], rows=rows)
        w = np.minimum(strength[rows], 1.0)[:, None]
        out = np.array(actions, np.float32, copy=True)
        out[rows, 1:] = (1.0 - w) * out[rows, 1:] + w * turn[:, 1:]
        return out


@dataclasses.dataclass
class PredatorFlight:
    """Fish that come within ``alert_distance`` of a predator's surface (its centre on ``path``, ``radius``
    around it) turn away and speed up to the species' top speed: their weight rises smoothly from 0 at the
    alert distance to 1 halfway to ``flight_distance``, the distance they keep. They escape away from the predator and
    out of its path (its direction of travel taken out of the escape: the school opens sideways, the
    'fountain' of fish schools), mostly in the horizontal (``vertical_share`` of the vertical offset); the
    controller closes the school again behind it. ``alert_distance`` defaults to twice the flight distance."""

    path: Keyframes
    radius: float = 0.5
    flight_distance: float = 3.0
    alert_distance: float | None = None
    vertical_share: float = 0.3
    enabled: bool = True

    def bind(self, school) -> None:
        self.school = school

    def distances(self, positions: np.ndarray, t: float) -> np.ndarray:
        """Each fish's distance [M] to the predator's surface at time ``t``."""
        return np.linalg.norm(positions - self.path(t)[None, :3], axis=1) - self.radius

    def apply(self, school, actions: np.ndarray, t: float) -> np.ndarray:
        if not self.enabled:
            return actions
        positions = school.pos.to_numpy()
        centre = self.path(t)[:3]
        offset = positions - centre[None, :]
        dist = np.linalg.norm(offset, axis=1) - self.radius
        alert = self.alert_distance if self.alert_distance is not None else 2.0 * self.flight_distance
        # full flight from halfway between the alert and the flight distance: a fish turning at the species'
        # rate needs the rest of the band to clear the predator's path
        w = smoothstep(2.0 * (alert - dist) / max(alert - self.flight_distance, 1e-6))
        if not w.any():
            return actions
        rows = np.flatnonzero(w)  # only the fish near the predator steer away
        heading = self.path.velocity(t)[:3]
        norm = np.linalg.norm(heading)
        away = offset[rows] / np.maximum(np.linalg.norm(offset[rows], axis=1, keepdims=True), 1e-6)
        if norm > 1e-6:
            v = heading / norm
            ahead = np.clip(away @ v, 0.0, None)  # fish in front: out of the path, not along it
            away = away - ahead[:, None] * v[None, :]
        away = away * np.array([1.0, self.vertical_share, 1.0])
        flee = steer_actions(school, away, np.full(len(rows), school.species.max_speed), rows=rows)
        out = np.array(actions, np.float32)
        wr = w[rows, None]
        out[rows] = (1.0 - wr) * out[rows] + wr * flee
        return out


CHASE_TARGETS = ("nearest", "centroid")
"""What a hunting group steers towards (``Chase.target``): each hunter its nearest prey fish, or the prey's centroid."""


@dataclasses.dataclass
class Chase:
    """Hunters steer towards their prey, which they see only as points (``prey.positions`` [M, 3], read after each
    step: a ``groups.SchoolPoints``), never as neighbours: each hunter towards its nearest prey fish (``target``
    'nearest') or the prey's centroid ('centroid'), at ``speed`` (m/s; default the hunter species' top speed),
    replacing ``weight`` (0-1) of its controller's action, so that the controller's wall avoidance keeps the rest."""

    prey: object
    target: str = "nearest"
    weight: float = 0.8
    speed: float | None = None
    enabled: bool = True

    def __post_init__(self):
        if self.target not in CHASE_TARGETS:
            raise ValueError(f"chase target must be one of {', '.join(CHASE_TARGETS)}, got {self.target!r}")

    def bind(self, school) -> None:
        self.school = school

    def goals(self, positions: np.ndarray) -> np.ndarray:
        """The point [M, 3] each hunter at ``positions`` [M, 3] steers towards."""
        prey = np.asarray(self.prey.positions, np.float64)
        if self.target == "centroid":
            return np.broadcast_to(prey.mean(axis=0), positions.shape)
        d = np.linalg.norm(positions[:, None, :] - prey[None, :, :], axis=2)
        return prey[np.argmin(d, axis=1)]

    def apply(self, school, actions: np.ndarray, t: float) -> np.ndarray:
        if not self.enabled or self.weight <= 0 or len(self.prey.positions) == 0:
            return actions
        positions = school.pos.to_numpy().astype(np.float64)
        speed = school.species.max_speed if self.speed is None else self.speed
        chase = steer_actions(school, self.goals(positions) - positions, np.full(len(positions), speed))
        return ((1.0 - self.weight) * np.asarray(actions, np.float32) + self.weight * chase).astype(np.float32)
