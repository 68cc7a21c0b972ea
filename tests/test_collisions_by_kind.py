"""env.evaluation.collision_kinds names what a collided fish hit from where it is."""

import numpy as np

from cbil_taichi.config import CageConfig, SimConfig, load_species
from cbil_taichi.env.evaluation import collision_kinds
from cbil_taichi.sim.school import School


def test_side_wall_surface_bottom_and_fish_are_told_apart():
    cage = CageConfig()  # cylinder of radius 6 m, 9 m deep
    school = School(load_species("tuna"), cage, SimConfig(num_agents=4, mode="training"))
    school.reset(0)
    pos = np.array([[5.9, -4.0, 0.0], [0.0, -0.1, 2.0], [0.0, -8.95, -2.0], [1.0, -4.0, 1.0]])
    school.set_state(pos, yaw=np.zeros(4), pitch=np.zeros(4), speeds=np.ones(4), body_lengths=np.ones(4))
    assert collision_kinds(school, np.arange(4)) == ["side wall", "surface", "bottom", "fish"]


def test_a_ring_corridors_inner_wall_is_a_side_wall():
    cage = CageConfig(shape="ring", width=0.58, inner_width=0.38, depth=0.06)
    school = School(load_species("zebrafish"), cage, SimConfig(num_agents=2, mode="training"))
    school.reset(0)
    y = 0.5 * (school.cage.top + school.cage.bottom)
    pos = np.array([[0.195, y, 0.0], [0.0, y, 0.24]])  # 5 mm off the inner wall; mid-corridor
    school.set_state(pos, yaw=np.zeros(2), pitch=np.zeros(2), speeds=np.full(2, 0.05), body_lengths=np.full(2, 0.037))
    assert collision_kinds(school, np.arange(2)) == ["side wall", "fish"]
