"""The ring cage: an annular corridor whose inner wall the clamp, the collisions, the observation, the
bio reward and the spawning all see."""

import numpy as np
import pytest

from cbil_taichi.config import CageConfig, SimConfig, TaskConfig, load_species
from cbil_taichi.errors import UserError
from cbil_taichi.sim.observe import OBS_LAYOUT_VERSION, Observer, wall_scale
from cbil_taichi.sim.school import WALL_MARGIN_BL, School
from cbil_taichi.sim.tasks import TaskState

ZEBRAFISH = load_species("zebrafish")
RING = CageConfig(shape="ring", width=0.6, inner_width=0.4, depth=0.05)   # a corridor of 0.1 m = 2.7 BL


def ring_school(n=6, mode="animation", seed=0):
    school = School(ZEBRAFISH, RING, SimConfig(num_agents=n, mode=mode, seed=seed))
    school.reset(seed)
    return school


def radii(school):
    p = school.pos.to_numpy()
    return np.hypot(p[:, 0], p[:, 2])


def test_ring_config_is_validated():
    assert RING.inner_radius == 0.2 and RING.radius == 0.3 and RING.is_round
    assert RING.floor_area == pytest.approx(np.pi * (0.09 - 0.04))
    for bad in (dict(inner_width=0.0), dict(inner_width=0.6), dict(inner_width=0.595)):
        with pytest.raises(UserError, match="inner_width"):
            CageConfig(shape="ring", width=0.6, depth=0.05, **bad)
    with pytest.raises(UserError, match="for shape = 'ring' only"):
        CageConfig(shape="cylinder", inner_width=0.2)
    with pytest.raises(UserError, match="shape"):
        CageConfig(shape="donut")


def test_spawned_fish_are_in_the_corridor():
    school = ring_school(n=12)
    r = radii(school)
    assert r.min() > RING.inner_radius and r.max() < RING.radius


def test_respawned_fish_land_clear_of_both_walls():
    # a respawn clamped onto one radius sat inside the inner wall's margin and collided on its next step
    school = ring_school(n=6, mode="training")
    rng = np.random.default_rng(1)
    margin = WALL_MARGIN_BL * ZEBRAFISH.body_length * (1 + ZEBRAFISH.body_length_jitter)
    found = []
    for _ in range(40):
        school.respawn(np.arange(6), rng)
        found.append(radii(school))
    r = np.concatenate(found)
    assert r.min() > RING.inner_radius + margin and r.max() < RING.radius - margin
    # spread over the corridor's width, not bunched on one radius
    assert r.max() - r.min() > 0.3 * (RING.radius - RING.inner_radius - 2 * margin)
    school.refresh_neighbours()
    school.step(np.zeros((6, 3), np.float32))
    assert school.collided.to_numpy().sum() == 0


def test_no_fish_crosses_either_wall_whatever_it_does():
    school = ring_school(n=6)
    rng = np.random.default_rng(3)
    margin = WALL_MARGIN_BL * ZEBRAFISH.body_length * (1 - ZEBRAFISH.body_length_jitter) - 1e-6
    low, high = [], []
    for step in range(300):
        actions = np.zeros((6, 3), np.float32)
        actions[:, 0] = 1.0                              # full speed
        actions[:, 1] = 1.0 if (step // 60) % 2 else -1.0  # hard turns both ways: into both walls
        actions[:, 1] += rng.normal(0, 0.2, 6)
        school.step(actions)
        r = radii(school)
        low.append(r.min())
        high.append(r.max())
    assert min(low) >= RING.inner_radius + margin and max(high) <= RING.radius - margin
    # the inner wall was reached: the clamp, not luck, kept the fish out of the island
    assert min(low) < RING.inner_radius + 2 * WALL_MARGIN_BL * ZEBRAFISH.body_length


def test_training_mode_flags_a_fish_at_the_inner_wall():
    school = ring_school(n=2, mode="training")
    y = -0.025
    school.set_state(np.array([[0.201, y, 0.0], [-0.25, y, 0.0]]), yaw=np.array([np.pi / 2, np.pi / 2]),
                     pitch=np.zeros(2), speeds=np.full(2, 0.05))
    school.step(np.zeros((2, 3), np.float32))
    assert school.collided.to_numpy().tolist() == [1, 0]


def test_a_glancing_touch_glides_along_the_wall_and_a_head_on_one_collides():
    import dataclasses

    cage = dataclasses.replace(RING, glancing_deg=30.0)
    school = School(ZEBRAFISH, cage, SimConfig(num_agents=3, mode="training", seed=0))
    school.reset(0)
    y = -0.025
    # three fish at the outer wall (x = 0.3 m): heading along it, 20 degrees into it, 60 degrees into it
    into = np.radians([0.0, 20.0, 60.0])
    yaw = np.pi / 2 - into              # yaw 0 points +x (into the outer wall at x = 0.3), pi/2 along it
    school.set_state(np.array([[0.2995, y, z] for z in (-0.1, 0.0, 0.1)]), yaw=yaw, pitch=np.zeros(3),
                     speeds=np.full(3, 0.1))
    school.step(np.zeros((3, 3), np.float32))
    assert school.collided.to_numpy().tolist() == [0, 0, 1]
    r = radii(school)[:2]
    assert np.all(r <= cage.radius - WALL_MARGIN_BL * ZEBRAFISH.body_length * (1 - ZEBRAFISH.body_length_jitter))
    with pytest.raises(UserError, match="glancing_deg"):
        CageConfig(shape="ring", width=0.6, inner_width=0.4, depth=0.05, glancing_deg=95.0)


def test_observation_sees_the_inner_wall():
    school = ring_school(n=2)
    tasks = TaskState(school, TaskConfig(name="none"))
    obs_v2 = Observer(school, tasks)
    y = -0.025
    # fish 0 beside the inner wall on +x, heading along +z (clockwise about +Y is -z there: either way,
    # tangential); fish 1 in the middle of the corridor on -x
    school.set_state(np.array([[0.21, y, 0.0], [-0.25, y, 0.0]]), yaw=np.array([np.pi / 2, np.pi / 2]),
                     pitch=np.zeros(2), speeds=np.full(2, 0.05))
    school.refresh_neighbours()
    out = np.zeros((2, obs_v2.size), np.float32)
    obs_v2.observe(out)
    scale = wall_scale(school)
    assert scale == pytest.approx(5 * ZEBRAFISH.body_length)
    assert out[0, 3] == pytest.approx(0.01 / scale, abs=1e-4)
    assert out[1, 3] == pytest.approx(0.025 / scale, abs=1e-4)   # the surface, 2.5 cm up, is nearer than either wall
    # fish 0's nearest wall is the island: its inward normal points away from the axis (+x in the world),
    # which for a fish heading +z (yaw pi/2 maps world +x to local -z... see to_heading_frame) is sideways
    normal = out[0, 4:7]
    assert abs(normal[0]) < 1e-5 and abs(normal[1]) < 1e-5 and abs(abs(normal[2]) - 1) < 1e-5
    # version 1 only sees the outer side wall, 5 m away at most: the island is invisible to it
    obs_v1 = Observer(school, tasks, version=1)
    old = np.zeros((2, obs_v1.size), np.float32)
    obs_v1.observe(old)
    assert obs_v1.size == obs_v2.size - 1 and OBS_LAYOUT_VERSION == 2
    assert old[0, 3] == pytest.approx(0.01 / 5.0, abs=1e-4)


def test_bio_reward_wall_term_falls_at_the_inner_wall():
    from cbil_taichi.env.vec_env import SchoolEnv
    import torch

    env = SchoolEnv(ZEBRAFISH, RING, TaskConfig(name="none"), num_envs=1, agents_per_env=2, stagger=False)
    env.reset(0)
    y = -0.025
    env.school.set_state(np.array([[0.0, y, 0.212], [0.0, y, -0.25]]), yaw=np.zeros(2), pitch=np.zeros(2),
                         speeds=np.full(2, 0.05))
    env.step(torch.zeros(2, 3))
    walls = env.bio_terms.numpy()[:, 2]
    assert walls[0] < 0.5 * walls[1]


def test_cage_options_on_the_command_line(tmp_path):
    from inprocess import run_cbil

    out = tmp_path / "ring.npz"
    args = ["simulate", "--species", "zebrafish", "--task", "none", "--controller", "rules", "--fish", "6",
            "--seconds", "2", "--cage", "ring", "--cage-width", "0.58", "--cage-inner", "0.38", "--cage-depth",
            "0.06", "--out", out]
    r = run_cbil(*args)
    assert r.returncode == 0, r.stderr
    p = np.load(out)["positions"]
    r_xz = np.hypot(p[..., 0], p[..., 2])
    assert r_xz.min() > 0.19 and r_xz.max() < 0.29 and p[..., 1].min() > -0.06
    bad = run_cbil(*args[:-6], "--cage-inner", "0.7", "--out", tmp_path / "bad.npz")
    assert bad.returncode == 2 and "inner_width" in bad.stderr and not (tmp_path / "bad.npz").exists()
