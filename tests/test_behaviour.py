"""The per-fish behaviour layer: keyframes, the schedule's blend (the incoming controller acts only from its
segment's start; turning changes no faster in a blend than inside the segments, where an abrupt switch does),
and predator flight (fish keep their flight distance from a passing predator, which they do not without it)."""

from __future__ import annotations

import numpy as np
import pytest

from cbil_taichi.behaviour.keyframes import Keyframes
from cbil_taichi.behaviour.layer import BehaviourLayer, Segment, smoothstep
from cbil_taichi.controllers.base import Controller


def test_keyframes_interpolate_hold_and_loop():
    k = Keyframes([0.0, 2.0, 4.0], [[0, 0, 0], [2, 0, 0], [2, 2, 0]])
    assert np.allclose(k(1.0), [1, 0, 0]) and np.allclose(k(3.0), [2, 1, 0])
    assert np.allclose(k(-1.0), [0, 0, 0]) and np.allclose(k(9.0), [2, 2, 0])
    looped = Keyframes([0.0, 2.0, 4.0], [[0, 0, 0], [2, 0, 0], [2, 2, 0]], loop=True)
    assert np.allclose(looped(5.0), k(1.0))
    assert np.allclose(k.velocity(1.0), [1, 0, 0])
    with pytest.raises(ValueError, match="increase"):
        Keyframes([0.0, 0.0], [[0, 0, 0], [1, 0, 0]])


def test_smoothstep_and_blend_weights():
    assert smoothstep(-1) == 0 and smoothstep(2) == 1 and np.isclose(smoothstep(0.5), 0.5)

    class Const(Controller):
        def __init__(self, value):
            self.value, self.calls = value, 0

        def act(self, school):
            self.calls += 1
            return np.full((school.num_agents, 3), self.value, np.float32)

    class FakeSchool:
        num_agents, dt, max_dv, min_speed, max_speed = 4, 0.5, 0.5, 0.0, 1.0

    a, b = Const(0.0), Const(1.0)
    layer = BehaviourLayer([Segment(0.0, a), Segment(2.0, b, blend=2.0)])
    layer.bind(FakeSchool())
    out = [float(layer.act(FakeSchool())[0, 1]) for _ in range(10)]  # turning at t = 0, 0.5, ..., 4.5
    assert out[:4] == [0.0] * 4 and b.calls == 6  # the incoming controller acts from its start only
    assert np.allclose(out[4:8], smoothstep(np.array([0.0, 0.25, 0.5, 0.75])))
    assert out[8:] == [1.0, 1.0] and a.calls == 8  # the outgoing one stops after the blend
    with pytest.raises(ValueError, match="begin at 0"):
        BehaviourLayer([Segment(1.0, a)])


def _school(fish=50, seed=1):
    from cbil_taichi.config import CageConfig, SimConfig, load_species
    from cbil_taichi.sim.school import School

    school = School(load_species("tuna"), CageConfig(), SimConfig(num_agents=fish, seed=seed))
    school.reset(seed, heading="clockwise")
    return school


def _turn_change_ratio(blend: float) -> float:
    """p99 of the step-to-step change of turning rate in the 2 s after a circling -> alignment switch at 8 s,
    over the same in the segments around it (4-8 s and 10-14 s)."""
    from cbil_taichi.animate import record
    from cbil_taichi.config import TaskConfig
    from cbil_taichi.controllers.registry import shot_controller

    layer = BehaviourLayer([Segment(0.0, shot_controller("rules", TaskConfig(name="circling", direction="clockwise"))),
                            Segment(8.0, shot_controller("rules", TaskConfig(name="alignment")), blend=blend)])
    cache = record(_school(), layer, 14.0, fps=30)
    change = np.abs(np.diff(cache.turn_rates, axis=0))
    t = np.arange(1, len(cache.turn_rates)) / 30.0
    during = (t >= 8) & (t < 10)
    around = ((t >= 4) & (t < 8)) | ((t >= 10) & (t < 14))
    return float(np.percentile(change[during], 99) / np.percentile(change[around], 99))


@pytest.mark.slow
def test_a_blended_switch_turns_as_smoothly_as_the_segments_and_an_abrupt_one_does_not():
    assert _turn_change_ratio(2.0) <= 1.5
    assert _turn_change_ratio(0.0) > 1.5


def _predator_pass(enabled: bool) -> float:
    """The largest fraction of fish within 1.5 m of a predator (0.7 m radius, alert at 6 m) that crosses the cage at 0.64 m/s
    through a circling school, over the shot."""
    from cbil_taichi.animate import record
    from cbil_taichi.behaviour.rules import PredatorFlight
    from cbil_taichi.config import TaskConfig
    from cbil_taichi.controllers.registry import shot_controller

    path = Keyframes([0.0, 22.0], [[-7.0, -4.5, 0.0], [7.0, -4.5, 0.0]])
    rule = PredatorFlight(path, radius=0.7, flight_distance=1.5, alert_distance=6.0, enabled=enabled)
    layer = BehaviourLayer([Segment(0.0, shot_controller("rules", TaskConfig(name="circling",
                                                                             direction="clockwise")))], [rule])
    cache = record(_school(), layer, 22.0, fps=10)
    t = np.arange(len(cache.positions)) / 10.0
    return max(float(np.mean(rule.distances(p, tk) < rule.flight_distance)) for p, tk in zip(cache.positions, t))


@pytest.mark.slow
def test_fish_keep_their_flight_distance_from_a_passing_predator():
    assert _predator_pass(True) <= 0.05
    assert _predator_pass(False) > 0.05  # the check fails without the response


def test_predator_flight_turns_only_the_fish_near_the_predator():
    from cbil_taichi.behaviour.rules import PredatorFlight

    school = _school(fish=4)
    positions = np.array([[0.0, -4.0, 0.0], [1.5, -4.0, 0.0], [0.0, -4.0, 5.5], [-5.0, -4.0, -5.0]], np.float32)
    school.set_state(positions, yaw=np.zeros(4), pitch=np.zeros(4), speeds=np.full(4, 1.0))
    rule = PredatorFlight(Keyframes([0.0], [[0.0, -4.0, 0.0]]), radius=0.5, flight_distance=1.0, alert_distance=3.0)
    rule.bind(school)
    base = np.zeros((4, 3), np.float32)
    out = rule.apply(school, base, 0.0)
    assert np.all(out[2:] == 0)  # beyond the alert distance: the controller's action
    assert out[1, 0] == pytest.approx(1.0)  # heading +X, 1 m from the surface: full flight, top speed
    assert np.all(np.abs(out) <= 1.0)


class _Field:
    def __init__(self, values):
        self.values = np.asarray(values, np.float32).copy()

    def to_numpy(self):
        return self.values.copy()

    def from_numpy(self, values):
        self.values = np.asarray(values, np.float32).copy()


class _SpeedSchool:
    """Speed only, integrated as School does: v <- clip(v + a0 max_dv, min, max)."""

    def __init__(self, fish=200, dt=1 / 30, speed=1.0):
        self.num_agents, self.dt, self.max_dv, self.min_speed, self.max_speed = fish, dt, 1.0 * dt, 0.8, 1.5
        self.speed = _Field(np.full(fish, speed))

    def step(self, actions):
        v = self.speed.to_numpy() + np.clip(actions[:, 0], -1, 1) * self.max_dv
        self.speed.from_numpy(np.clip(v, self.min_speed, self.max_speed))


class _HoldSpeed(Controller):
    """A rule controller's speed command: reach ``speed`` as fast as the species allows (deadbeat)."""

    def __init__(self, speed):
        self.target = speed

    def act(self, school):
        a0 = np.clip((self.target - school.speed.to_numpy()) / school.max_dv, -1, 1)
        return np.stack([a0, np.zeros_like(a0), np.zeros_like(a0)], axis=1).astype(np.float32)


def _speeds(variation, blend, seconds=30.0, switch=15.0, speeds=(1.0, 1.3)):
    from cbil_taichi.behaviour.rules import SpeedVariation

    school = _SpeedSchool(speed=speeds[0])
    rules = [SpeedVariation(variation, 2.0, seed=4)] if variation else []
    layer = BehaviourLayer([Segment(0.0, _HoldSpeed(speeds[0])), Segment(switch, _HoldSpeed(speeds[1]), blend=blend)],
                           rules)
    layer.bind(school)
    out = []
    for _ in range(int(seconds / school.dt)):
        school.step(layer.act(school))
        out.append(school.speed.to_numpy())
    return np.array(out)


def test_speed_variation_wanders_by_its_fraction_around_the_controllers_speed_without_running_away():
    v = _speeds(0.03, 3.0)
    settled = v[150:440]  # 5-14.7 s: the first segment, after the start
    assert abs(settled.mean() - 1.0) < 0.01  # around the controller's speed
    assert 0.02 < (settled / 1.0).std() < 0.04  # by about its fraction
    assert np.abs(np.diff(v, axis=0)).max() < 1 / 30 + 1e-6  # within the species' acceleration
    assert abs(v[-60:].mean() - 1.3) < 0.02  # and round the next segment's speed after the switch
    assert np.all(_speeds(0.0, 3.0)[150:440] == 1.0)  # off: one speed exactly


def test_with_speed_variation_a_blend_changes_speed_as_the_segments_do_and_an_abrupt_switch_does_not():
    def ratio(v, blend):
        change = np.abs(np.diff(v, axis=0))
        t = np.arange(1, len(v)) / 30.0
        during = (t >= 15) & (t < 15 + max(blend, 2.0))
        around = ((t >= 11) & (t < 15)) | ((t >= 15 + max(blend, 2.0)) & (t < 19 + max(blend, 2.0)))
        low = np.percentile(change[around], 99)
        return np.percentile(change[during], 99) / low if low > 0 else np.inf

    assert ratio(_speeds(0.03, 3.0), 3.0) <= 1.5
    assert ratio(_speeds(0.03, 0.0), 0.0) > 1.5
    assert ratio(_speeds(0.0, 3.0), 3.0) == np.inf  # no variation: no blend between two speeds can pass


@pytest.mark.parametrize("blend", [2.0, 3.0, 6.0])
def test_a_blend_across_the_whole_speed_range_arrives_within_it_without_a_catch_up(blend):
    v = _speeds(0.0, blend, seconds=15.0 + blend + 2.0, switch=15.0, speeds=(0.8, 1.5))  # tuna: 0.8 to 1.5 m/s
    at_end = int(round((15.0 + blend) * 30))
    assert abs(v[at_end - 1].mean() - 1.5) < 0.01  # there by the blend's end
    steps = np.abs(np.diff(v, axis=0)).max(axis=1)  # [T - 1], the largest over the fish
    assert steps[at_end:].max() < 1e-6  # and nothing left to catch up after it
    peak = min(1.0, 1.6 * 0.7 / (blend * 1.0))
    assert steps[:at_end].max() <= peak / 30 + 1e-6  # at most the peak share of the species' acceleration
    start = int(15.0 * 30)
    assert steps[start] < 0.2 * steps[start:at_end].max()  # starting gently


def test_a_controller_that_fails_leaves_the_school_with_its_real_speeds():
    from cbil_taichi.behaviour.rules import SpeedVariation

    class Broken(Controller):
        def act(self, school):
            raise RuntimeError("broken")

    school = _SpeedSchool(speed=1.0)
    layer = BehaviourLayer([Segment(0.0, Broken())], [SpeedVariation(0.3, 2.0, seed=1)])
    layer.bind(school)
    with pytest.raises(RuntimeError, match="broken"):
        layer.act(school)
    assert np.all(school.speed.to_numpy() == 1.0)
