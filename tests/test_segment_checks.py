"""The segment checks of behaviour/checks.py on hand-built schools: a predator pass that opens the school and
closes it again, one that never opens it, one after which it stays open."""

import numpy as np

from cbil_taichi.behaviour.checks import circling_fraction, predator_statistics


def _pass(spacing_during: float, spacing_after: float):
    fps, frames = 10.0, 120
    spacing = np.ones(frames)
    spacing[30:50] = spacing_during
    spacing[50:] = spacing_after
    spacing[60:] = np.where(spacing_after == spacing_during, spacing_after, 1.0)  # back 1 s after the pass, or not
    x = np.arange(4)[None, :] * spacing[:, None]
    positions = np.stack([x, np.zeros_like(x), np.zeros_like(x)], axis=2)
    centres = np.full((frames, 3), 50.0)
    centres[30:50] = [1.5, 0.0, 3.0]  # within the alert distance (4 m) of the school, outside the flight distance
    return predator_statistics(positions, fps, np.ones(4), centres, radius=0.5, flight_distance=1.0,
                               alert_distance=4.0)


def test_a_school_that_opens_and_closes_again_recovers():
    stats = _pass(2.0, 1.0)
    assert stats["opened"] and stats["recovered"] and 0.0 < stats["recovery_s"] <= 1.5
    assert stats["nn_before"] == 1.0 and stats["inside_share"] == 0.0
    assert stats["pass_start_s"] == 3.0 and stats["pass_end_s"] == 4.9


def test_a_school_that_stays_open_does_not_and_one_that_never_opened_has_nothing_to_recover():
    assert _pass(2.0, 2.0)["recovered"] is False
    never = _pass(1.0, 1.0)
    assert never["opened"] is False and never["recovered"] is None


def test_circling_fraction_counts_the_fish_going_the_commanded_way():
    t = np.linspace(0.0, 2 * np.pi, 61)
    ccw = np.stack([np.cos(t), np.zeros_like(t), -np.sin(t)], axis=1)[:, None, :]  # counterclockwise from above
    both = np.concatenate([ccw, ccw * np.array([1.0, 1.0, -1.0])], axis=1)
    assert circling_fraction(both, 10.0, "counterclockwise") == 0.5
