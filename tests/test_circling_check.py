"""A circling check that a do-nothing controller fails (issue 11, item 9).

Shots normally start with the fish already swimming round the cage, and the cage projects them
back inside, so a controller that outputs zeros "circles" there too. From the training start
(``ShotSettings.start = "training"``: random positions, headings within +-45 degrees of one random
direction) the fish must be turned in by the controller: the shipped circling prior mills within
about 3 s, zero actions leave about half the fish going each way.
"""

from pathlib import Path

import numpy as np
import pytest

from cbil_taichi.controllers.base import ZeroController
from cbil_taichi.errors import UserError
from cbil_taichi.behaviour.checks import circling_fraction
from cbil_taichi.shot import ShotSettings, simulate_shot

CHECK_FISH = 300
CHECK_SECONDS = 8.0
"""Shot length after the 1 s preroll: the last 5 s (4 s to 9 s of simulation) follow the prior's
turn-in from the training start (at least 95 % of fish turning the commanded way after about 3 s)."""


def training_start_fraction(direction: str, controller=None, seed: int = 0,
                            fish: int = CHECK_FISH, seconds: float = CHECK_SECONDS) -> float:
    """Circling fraction of a shot from the training start, run by the shot's own path."""
    settings = ShotSettings(out=Path("unused.usda"), fish=fish, seconds=seconds, seed=seed,
                            direction=direction, start="training")
    cache, _ = simulate_shot(settings, controller)
    return circling_fraction(cache.positions, cache.fps, direction), cache.positions


@pytest.mark.parametrize("direction", ["clockwise", "counterclockwise"])
def test_prior_circles_from_the_training_start_where_zero_actions_do_not(direction):
    """The issue's acceptance: 300 fish, 8 s from the training start, >= 90 % circling the commanded way
    in the last 5 s under the prior, none leaving the sea cage (12 m across, 9 m deep); zero actions fail."""
    prior, p = training_start_fraction(direction, seed=1)
    zeros, _ = training_start_fraction(direction, ZeroController(), seed=1)
    assert np.all(np.hypot(p[..., 0], p[..., 2]) < 6.0) and np.all((p[..., 1] < 0) & (p[..., 1] > -9.0))
    assert prior >= 0.9, f"only {prior:.1%} of {CHECK_FISH} fish circle {direction} under the prior " \
                         f"(zero actions: {zeros:.1%})"
    assert zeros < 0.9, f"zero actions pass the check: {zeros:.1%} circle {direction} (prior: {prior:.1%})"


def test_fraction_on_hand_built_tracks():
    t = np.linspace(0.0, 6.0, 61)[:, None]  # 10 fps, 6 s
    phase = np.linspace(0.0, 2 * np.pi, 4, endpoint=False)[None, :]
    ccw = np.stack([np.cos(t + phase), np.full((61, 4), -1.0), -np.sin(t + phase)], axis=-1)  # +Y up
    assert circling_fraction(ccw, 10.0, "counterclockwise") == 1.0
    assert circling_fraction(ccw, 10.0, "clockwise") == 0.0
    mixed = np.concatenate([ccw[:, :2], ccw[::-1, 2:]], axis=1)  # two fish each way
    assert circling_fraction(mixed, 10.0, "clockwise") == 0.5
    with pytest.raises(ValueError, match="5 s window"):
        circling_fraction(ccw[:40], 10.0, "clockwise")


def test_unknown_start_is_one_line_user_error():
    with pytest.raises(UserError, match=r"unknown start 'circle'; choose one of shot, training"):
        simulate_shot(ShotSettings(out=Path("unused.usda"), fish=3, seconds=0.2, start="circle"))


def test_zebrafish_prior_swims_like_the_real_fish_where_zero_actions_do_not():
    """The prior learned from test_B.avi, from the training start: speed and spacing near the real
    fish's (median 2.75 body lengths/s and 1.58 body lengths in the held-out block); zero actions keep
    the slow start speed and drift apart (measured, seeds 0-2: prior 2.65-2.67 BL/s, 1.5-2.2 BL;
    zeros 0.8-1.0 BL/s, 4.1-5.6 BL)."""
    from cbil_taichi.metrics import nearest_neighbour_distance, speed

    def medians(controller):
        settings = ShotSettings(out=Path("unused.usda"), fish=8, seconds=8, seed=1, task="none",
                                scene="zebrafish_tank", start="training")
        cache, _ = simulate_shot(settings, controller)
        bl = 0.037
        return (float(np.nanmedian(speed(cache.positions, cache.fps, bl))),
                float(np.nanmedian(nearest_neighbour_distance(cache.positions, bl))))

    prior, zeros = medians(None), medians(ZeroController())
    def ok(m):
        return 1.5 <= m[0] <= 4.0 and m[1] <= 3.0
    assert ok(prior), f"prior: speed {prior[0]:.2f} BL/s, spacing {prior[1]:.2f} BL"
    assert not ok(zeros), f"zero actions pass too: speed {zeros[0]:.2f} BL/s, spacing {zeros[1]:.2f} BL"
