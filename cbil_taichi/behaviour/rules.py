"""Per-fish rules of the behaviour layer: each returns, for every fish, an action of its own and the weight
(0-1) with which it replaces the controller's. numpy on the School's state; lengths in metres."""

from __future__ import annotations

import dataclasses

import numpy as np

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
