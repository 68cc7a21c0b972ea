"""benchmarks/collisions_by_kind.py names what a collided fish hit from where it is."""

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from collisions_by_kind import what_was_hit  # noqa: E402

from cbil_taichi.config import CageConfig, SimConfig, load_species  # noqa: E402
from cbil_taichi.sim.school import School  # noqa: E402


def test_side_wall_surface_bottom_and_fish_are_told_apart():
    cage = CageConfig()  # cylinder of radius 6 m, 9 m deep
    school = School(load_species("tuna"), cage, SimConfig(num_agents=4, mode="training"))
    school.reset(0)
    pos = np.array([[5.9, -4.0, 0.0], [0.0, -0.1, 2.0], [0.0, -8.95, -2.0], [1.0, -4.0, 1.0]])
    school.set_state(pos, yaw=np.zeros(4), pitch=np.zeros(4), speeds=np.ones(4), body_lengths=np.ones(4))
    assert what_was_hit(school, np.arange(4)) == ["side wall", "surface", "bottom", "fish"]
