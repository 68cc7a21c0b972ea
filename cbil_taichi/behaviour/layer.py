"""One per-fish behaviour layer between the controllers and ``School.step``.

A shot's behaviour is a schedule of segments, each a controller from its start time on. In a segment's first
``blend`` seconds the fish's action is the smoothstep blend of the outgoing and the incoming controller's
actions (both act in those steps) for turning, and the incoming controller's speed command held to the
acceleration that crosses the species' speed range within the blend (:func:`blend_speed_share`), so that turning
rate and speed change as gradually as inside a segment;
the swim and flap cycles are integrated from the speeds afterwards (rigs/swim.py), so they stay continuous.
After the blend, each per-fish rule (rules.py: speed variation, predator flight; abnormal fish) replaces part of
each fish's action by its own, by a weight in [0, 1] per fish; a rule with a ``perceive`` method also sets what the
controllers see before they act (speed variation: each fish's base speed).

Why blending actions, not one behaviour-conditioned policy: every shipped prior and rule controller stays as
it is, with no retraining, and a blend of two controllers' actions is itself inside the species' limits
(actions are rate commands, [-1, 1] scaled by the maximum turn and acceleration per step).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..controllers.base import Controller


def smoothstep(x):
    """0 below 0, 1 above 1, 3x^2 - 2x^3 between (zero slope at both ends)."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


BLEND_RATE = 1.6
"""At its peak, mid-blend, a blend may change speed this many times as fast as crossing the species' whole speed
range over the blend would: the smoothstep's steepest slope (1.5) and a little room, so that the whole range is
crossed within the blend."""


def blend_speed_share(school, blend: float, x: float) -> float:
    """The share of the species' acceleration a blend of ``blend`` seconds may use at ``x`` (0-1) of its way: shaped
    as the smoothstep's slope, 0 at both ends and ``BLEND_RATE`` times the whole speed range over the blend in the
    middle (at most 1), so that any change of speed starts and ends gently and is done within the blend. In a blend
    the fish takes the incoming controller's speed command within that share (turning is blended): blending the two
    speed commands instead makes the speed lag while the outgoing controller holds on to its own, then jump at full
    acceleration at the blend's end (the mix of two saturated commands), or after it."""
    accel = school.max_dv / max(school.dt, 1e-9)
    peak = BLEND_RATE * (school.max_speed - school.min_speed) / (max(blend, 1e-9) * max(accel, 1e-9))
    x = min(max(float(x), 0.0), 1.0)
    return float(min(1.0, peak * 4.0 * x * (1.0 - x)))


@dataclasses.dataclass
class Segment:
    """From ``start`` seconds on, ``controller`` drives the school, blended in over ``blend`` seconds; the
    segment's own ``rules`` (a path to stream along, a point to gather at: paths.py) act on its actions before
    the blend, so that they blend in and out with it."""

    start: float
    controller: Controller
    blend: float = 0.0
    name: str = ""
    rules: tuple = ()

    def act(self, school, t: float) -> np.ndarray:
        actions = np.asarray(self.controller.act(school), np.float32)
        for rule in self.rules:
            actions = rule.apply(school, actions, t)
        return actions


class BehaviourLayer(Controller):
    """A schedule of segments blended into one another, then per-fish ``rules``; a Controller itself, so that
    it runs wherever a controller does (``record``, evaluation). ``time`` is ``start_time`` at the first
    ``act`` (a shot's -preroll: the schedule counts from its first frame; before 0 the first segment holds)."""

    name = "behaviour layer"

    def __init__(self, segments: list[Segment], rules=(), start_time: float = 0.0):
        if not segments:
            raise ValueError("a behaviour layer needs at least one segment")
        starts = [s.start for s in segments]
        if starts[0] != 0.0 or any(b <= a for a, b in zip(starts, starts[1:])):
            raise ValueError(f"segment starts must begin at 0 and increase, got {starts}")
        if any(s.blend < 0 for s in segments):
            raise ValueError("a segment's blend must be >= 0 seconds")
        self.segments, self.rules, self.start_time = list(segments), list(rules), float(start_time)
        self.steps = 0

    def bind(self, school) -> None:
        super().bind(school)
        for segment in self.segments:
            segment.controller.bind(school)
            for rule in segment.rules:
                rule.bind(school)
        for rule in self.rules:
            rule.bind(school)
        self.steps = 0

    def reset(self) -> None:
        for segment in self.segments:
            segment.controller.reset()
        if getattr(self, "school", None) is not None:
            for rule in self.rules:  # their state (a speed variation's wander) starts again too
                rule.bind(self.school)
        self.steps = 0

    @property
    def time(self) -> float:
        return self.start_time + self.steps * self.school.dt

    def segment_at(self, t: float) -> int:
        """Index of the segment that holds time ``t``."""
        return max(0, int(np.searchsorted([s.start for s in self.segments], t + 1e-9, side="right") - 1))

    def blend_weight(self, t: float) -> float:
        """The incoming segment's weight at ``t`` (1 outside a blend)."""
        k = self.segment_at(t)
        seg = self.segments[k]
        if k == 0 or seg.blend <= 0:
            return 1.0
        return float(smoothstep((t - seg.start) / seg.blend))

    def act(self, school) -> np.ndarray:
        t = self.time
        seeing = [rule for rule in self.rules if hasattr(rule, "perceive")]  # rules.SpeedVariation
        for rule in seeing:
            rule.perceive(school)
        try:
            k = self.segment_at(t)
            actions = self.segments[k].act(school, t)
            w = self.blend_weight(t)
            if w < 1.0:
                before = self.segments[k - 1].act(school, t)
                seg = self.segments[k]
                share = blend_speed_share(school, seg.blend, (t + 0.5 * school.dt - seg.start) / seg.blend)
                speed = np.clip(actions[:, 0], -share, share)  # the incoming speed, at a bounded acceleration
                actions = (1.0 - w) * before + w * actions
                actions[:, 0] = speed
        except BaseException:
            for rule in seeing:  # the School as it was: a caller that goes on sees its real state
                if hasattr(rule, "restore"):
                    rule.restore(school)
            raise
        for rule in self.rules:
            actions = rule.apply(school, actions, t)
        self.steps += 1
        return np.ascontiguousarray(actions, np.float32)
