"""Abnormal fish in the behaviour layer, on a hand-built school under Boids: the chosen count and seed, isolated
fish held apart from the group, lethargic fish slow and turning little, erratic fish bursting into full turns."""

from __future__ import annotations

import numpy as np
import pytest

from cbil_taichi.behaviour.abnormal import AbnormalFish, choose_fish


def test_choose_fish_takes_the_fraction_by_seed_and_skips_taken_fish():
    a = choose_fish(50, 0.1, seed=3)
    assert len(a) == 5 and np.array_equal(a, choose_fish(50, 0.1, seed=3))
    assert not np.array_equal(a, choose_fish(50, 0.1, seed=4))
    b = choose_fish(50, 0.2, seed=3, taken=a)
    assert len(b) == 10 and not set(a) & set(b)
    assert len(choose_fish(50, 0.0, seed=1)) == 0
    for bad in (-0.1, 1.5, float("nan")):
        with pytest.raises(ValueError, match=r"in \[0, 1\]"):
            choose_fish(50, bad, seed=0)
    with pytest.raises(ValueError, match="unknown abnormal behaviour"):
        AbnormalFish("sleepy", [0])


@pytest.mark.slow
def test_isolated_lethargic_and_erratic_fish_under_boids():
    from cbil_taichi.animate import record
    from cbil_taichi.behaviour.layer import BehaviourLayer, Segment
    from cbil_taichi.config import CageConfig, SimConfig, load_species
    from cbil_taichi.controllers.registry import rule_controller
    from cbil_taichi.sim.school import School

    n = 24
    school = School(load_species("tuna"), CageConfig(), SimConfig(num_agents=n, seed=5))
    rng = np.random.default_rng(0)
    positions = np.column_stack([rng.uniform(-1.5, 1.5, n), rng.uniform(-5.5, -3.5, n), rng.uniform(-1.5, 1.5, n)])
    school.set_state(positions, yaw=np.full(n, 0.3), pitch=np.zeros(n), speeds=np.full(n, 1.1))
    isolated, lethargic, erratic = [0, 1], [2, 3, 4], [5, 6, 7]
    rules = [AbnormalFish("isolated", isolated, distance_bl=4.0), AbnormalFish("lethargic", lethargic),
             AbnormalFish("erratic", erratic, seed=2, bursts_per_s=1.0)]
    layer = BehaviourLayer([Segment(0.0, rule_controller("boids"))], rules)
    cache = record(school, layer, 10.0, fps=30)
    normal = np.arange(8, n)
    late = slice(150, None)  # the last 5 s
    centre = cache.positions[late][:, normal].mean(axis=1)
    apart = np.linalg.norm((cache.positions[late][:, isolated] - centre[:, None])[..., [0, 2]], axis=2)
    spread = np.linalg.norm((cache.positions[late][:, normal] - centre[:, None])[..., [0, 2]], axis=2)
    # held apart (a fish the school corners against the wall comes closer, never into it)
    assert np.median(apart) >= 0.75 * 4.0 and apart.min() > np.percentile(spread, 90)
    assert np.median(spread) < 2.0
    speeds = cache.speeds[late]
    assert speeds[:, lethargic].mean() < 0.6 * speeds[:, normal].mean()
    turns = np.abs(cache.turn_rates[late])
    assert turns[:, lethargic].mean() < turns[:, normal].mean()
    # bursts: sudden sprints to the top speed with a full turn, where the school cruises at one speed
    assert speeds[:, erratic].std(axis=0).mean() > 5 * speeds[:, normal].std(axis=0).mean() + 0.02
    assert speeds[:, erratic].max() > 0.95 * school.species.max_speed
    assert turns[:, erratic].mean() > turns[:, normal].mean()
