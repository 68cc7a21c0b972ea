"""The goal-following rule controller's parameters act as documented."""

import math

import numpy as np
import pytest

from cbil_taichi.config import CageConfig, TaskConfig, load_species
from cbil_taichi.controllers.task_rules import GoalRuleController, GoalRuleParams
from cbil_taichi.learn.vec_env import SchoolEnv


@pytest.fixture(scope="module")
def env():
    env = SchoolEnv(load_species("tuna"), CageConfig(), TaskConfig(name="alignment"), num_envs=1, agents_per_env=1)
    env.reset(0)
    return env


def yaw_action_towards_the_wall(env, wall_turn):
    """One fish 0.8 m from the +x side wall, swimming straight at it; returns its yaw action."""
    r = CageConfig().width / 2 - 0.8
    env.school.set_state(np.array([[r, -4.5, 0.0]]), yaw=np.zeros(1), pitch=np.zeros(1), speeds=np.ones(1))
    ctrl = GoalRuleController(env.tasks, GoalRuleParams(wall_turn=wall_turn))
    ctrl.bind(env.school)
    return float(np.array(ctrl.act(env.school))[0, 1])


def test_wall_turn_turns_every_fish_the_same_way_at_a_wall(env):
    straight = yaw_action_towards_the_wall(env, 0.0)
    clockwise = yaw_action_towards_the_wall(env, 2.0)
    counter = yaw_action_towards_the_wall(env, -2.0)
    # head-on, the plain push gives no preferred side; the tangent term picks one
    assert abs(straight) < 0.05
    assert clockwise == pytest.approx(-counter, abs=1e-5) and abs(clockwise) > 0.5
    # clockwise at +x is towards +z (the circling task's d* = up x (c - p)), i.e. yaw decreasing
    assert math.copysign(1.0, clockwise) == -1.0


@pytest.mark.parametrize("direction,sign", [("clockwise", -1.0), ("counterclockwise", 1.0)])
def test_wall_turn_on_circling_follows_the_commanded_direction(direction, sign):
    """On circling, a positive wall_turn turns with each environment's d*, whichever way it runs."""
    env = SchoolEnv(load_species("tuna"), CageConfig(), TaskConfig(name="circling", direction=direction),
                    num_envs=1, agents_per_env=1)
    env.reset(0)
    assert math.copysign(1.0, yaw_action_towards_the_wall(env, 2.0)) == sign


def speed_action(env, wall_brake, yaw):
    """Speed action of one fish 0.8 m from the +x side wall, heading at ``yaw`` (0: at the wall)."""
    r = CageConfig().width / 2 - 0.8
    env.school.set_state(np.array([[r, -4.5, 0.0]]), yaw=np.array([yaw]), pitch=np.zeros(1),
                         speeds=np.full(1, 0.95))
    ctrl = GoalRuleController(env.tasks, GoalRuleParams(wall_brake=wall_brake))
    ctrl.bind(env.school)
    return float(np.array(ctrl.act(env.school))[0, 0])


def test_wall_brake_slows_a_fish_headed_into_a_wall_only(env):
    # cruise speed is 1.08 m/s: without the brake the fish at 0.95 m/s speeds up, with it it slows
    assert speed_action(env, 3.0, 0.0) < 0.0 < speed_action(env, 0.0, 0.0)
    assert speed_action(env, 3.0, math.pi) == pytest.approx(speed_action(env, 0.0, math.pi), abs=1e-6)
