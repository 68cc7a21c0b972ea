"""LearnedController: exact per-step actions by default, staggered decisions with held outputs; reset() of every
stateful controller."""

from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from cbil_taichi.config import CageConfig, SimConfig, TaskConfig, load_species
from cbil_taichi.controllers.learned import LearnedController
from cbil_taichi.errors import UserError
from cbil_taichi.learn.prior import load_prior
from cbil_taichi.runtime import init_taichi
from cbil_taichi.sim.school import School

CIRCLING = Path(str(resources.files("cbil_taichi.priors").joinpath("circling.npz")))


@pytest.fixture(scope="module")
def prior():
    init_taichi()
    return load_prior(CIRCLING)


def school(n=40):
    s = School(load_species("tuna"), CageConfig(), SimConfig(num_agents=n, seed=2))
    s.reset(2, heading="clockwise")
    return s


def test_default_acts_as_the_prior_on_the_observations(prior):
    s = school()
    ctrl = LearnedController(prior, TaskConfig(name="circling"), seed=1, precision="float32")
    ctrl.bind(s)
    for _ in range(3):
        actions = ctrl.act(s)
        ctrl.observer.observe(ctrl._obs)
        expected = prior.act(ctrl._obs.numpy().copy(), "float32", ctrl.base.act(s).copy())
        np.testing.assert_array_equal(actions, expected)
        s.step(actions)


def test_decision_period_decides_for_one_block_in_turn(prior):
    """With k = 3 the first call decides for every fish; then each step one third of the fish get
    the prior's fresh output and the rest keep theirs, added to this step's base actions."""
    s = school()
    task = TaskConfig(name="circling")
    held = LearnedController(prior, task, seed=1, precision="float32", decision_period=3)
    every = LearnedController(prior, task, seed=1, precision="float32")
    held.bind(s)
    every.bind(s)
    blocks = [(0, 13), (13, 27), (27, 40)]
    np.testing.assert_array_equal(held.act(s), every.act(s))
    correction = held._held.copy()
    s.step(held._actions.copy())
    stale = 0.0
    for t in range(1, 7):
        a = held.act(s).copy()
        fresh = every.act(s).copy()
        base = every.base.act(s).copy()
        lo, hi = blocks[t % 3]
        np.testing.assert_allclose(a[lo:hi], fresh[lo:hi], rtol=0, atol=1e-6)
        correction[lo:hi] = held._held[lo:hi]
        np.testing.assert_array_equal(held._held, correction)  # the other blocks kept theirs
        np.testing.assert_array_equal(a, np.clip(base + correction, -1, 1))
        stale = max(stale, float(np.abs(np.delete(a - fresh, np.s_[lo:hi], axis=0)).max()))
        s.step(a)
    assert stale > 1e-6  # held outputs are not the fresh ones


def test_decision_schedule_covers_every_row_once_per_period():
    from cbil_taichi.controllers.learned import decision_blocks, decision_rows

    blocks = decision_blocks(40, 3)
    assert blocks.tolist() == [0, 13, 27, 40]
    assert decision_rows(blocks, 0) == (0, 40)  # the first decision is for everyone
    assert [decision_rows(blocks, d) for d in (1, 2, 3, 4)] == [(13, 27), (27, 40), (0, 13), (13, 27)]
    assert decision_blocks(2, 8).tolist() == [0, 1, 2]  # never more blocks than agents


@pytest.mark.parametrize("period", [0, -2, 1.5, True, "3"])
def test_bad_decision_period_is_one_line_user_error(prior, period):
    with pytest.raises(UserError, match="decision_period") as exc:
        LearnedController(prior, TaskConfig(name="circling"), decision_period=period)
    assert "\n" not in str(exc.value)


def _state(s):
    return [f.to_numpy() for f in (s.pos, s.yaw, s.pitch, s.speed, s.body_length)]


@pytest.mark.parametrize("kind", ["learned", "rules", "random"])
def test_reset_starts_over_as_a_newly_bound_controller(prior, kind):
    """reset() on the bound school acts as a new controller bound there would: goals drawn again from
    the seed, the decision schedule and the random walk's noise from their start."""
    from cbil_taichi.controllers.random_walk import RandomWalkController
    from cbil_taichi.controllers.registry import WithTaskState

    task = TaskConfig(name="circling", direction="both")
    make = {"learned": lambda: LearnedController(prior, task, seed=5, precision="float32", decision_period=3),
            "rules": lambda: WithTaskState(task, "rules", seed=5),
            "random": lambda: RandomWalkController(seed=5)}[kind]
    s = School(load_species("tuna"), CageConfig(), SimConfig(num_agents=20, num_envs=4, seed=2))
    s.reset(2)
    start = _state(s)
    used = make()
    used.bind(s)
    for _ in range(4):
        s.step(used.act(s).copy())
    if hasattr(used, "tasks"):  # a goal changed since the start
        used.tasks.direction_sign.from_numpy(-used.tasks.direction_sign.to_numpy())
    s.set_state(*start)
    used.reset()
    fresh = make()
    fresh.bind(s)
    if hasattr(used, "tasks"):
        np.testing.assert_array_equal(used.tasks.direction_sign.to_numpy(), fresh.tasks.direction_sign.to_numpy())
    for _ in range(3):
        a = used.act(s).copy()
        np.testing.assert_array_equal(a, fresh.act(s))
        s.step(a)
