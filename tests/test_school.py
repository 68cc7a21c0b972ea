"""School dynamics: action limits, containment, collisions, determinism."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from cbil_taichi.config import CageConfig, SimConfig, load_species
from cbil_taichi.controllers.boids import BoidsController
from cbil_taichi.sim.orientation import forward_from_angles_np, rotate_np
from cbil_taichi.sim.school import WALL_MARGIN_BL, School

TUNA = load_species("tuna")


def make(n=50, mode="animation", shape="cylinder", envs=1, seed=0):
    school = School(TUNA, CageConfig(shape=shape), SimConfig(num_agents=n, num_envs=envs, mode=mode, seed=seed))
    school.reset()
    return school


def test_actions_are_scaled_by_species_limits_and_clamped():
    school = make(n=4)
    school.set_state(np.array([[0, -4.5, 0], [2, -4.5, 0], [0, -4.5, 2], [-2, -4.5, -2]]),
                     yaw=np.zeros(4), pitch=np.zeros(4), speeds=np.full(4, 1.0))
    actions = np.array([[1, 1, 1], [-1, -1, -1], [5, -7, 3], [0.5, 0, 0]], np.float32)
    school.step(actions)
    yaw, pitch, speed = school.yaw.to_numpy(), school.pitch.to_numpy(), school.speed.to_numpy()
    dv = TUNA.max_acceleration * school.dt
    np.testing.assert_allclose(speed, [1 + dv, 1 - dv, 1 + dv, 1 + 0.5 * dv], rtol=1e-5)
    np.testing.assert_allclose(yaw, [TUNA.max_yaw_rad, -TUNA.max_yaw_rad, -TUNA.max_yaw_rad, 0], atol=1e-6)
    np.testing.assert_allclose(pitch, [TUNA.max_pitch_rad, -TUNA.max_pitch_rad, TUNA.max_pitch_rad, 0], atol=1e-6)
    np.testing.assert_allclose(school.turn_rate.to_numpy()[:2], [TUNA.max_yaw_rad * 30, -TUNA.max_yaw_rad * 30],
                               rtol=1e-4)


def test_speed_stays_in_species_range_and_pitch_within_limit():
    school = make(n=8)
    for a in (1.0, -1.0):
        for _ in range(200):
            school.step(np.full((8, 3), a, np.float32))
        speed, pitch = school.speed.to_numpy(), school.pitch.to_numpy()
        assert np.all(speed >= TUNA.min_speed - 1e-6) and np.all(speed <= TUNA.max_speed + 1e-6)
        np.testing.assert_allclose(np.abs(pitch), TUNA.pitch_limit_rad, rtol=1e-5)


def test_orientation_quaternion_matches_forward_direction():
    school = make(n=30)
    rng = np.random.default_rng(0)
    for _ in range(20):
        school.step(rng.uniform(-1, 1, (30, 3)).astype(np.float32))
    q, fwd = school.quat.to_numpy(), school.fwd.to_numpy()
    np.testing.assert_allclose(rotate_np(q, np.tile([1.0, 0, 0], (30, 1))), fwd, atol=1e-5)
    np.testing.assert_allclose(fwd, forward_from_angles_np(school.yaw.to_numpy(), school.pitch.to_numpy()),
                               atol=1e-5)
    # no roll: the body's +Z (right side) stays horizontal
    assert np.abs(rotate_np(q, np.tile([0, 0, 1.0], (30, 1)))[:, 1]).max() < 1e-5


@pytest.mark.parametrize("shape", ["box", "cylinder"])
def test_animation_mode_keeps_everyone_inside_and_apart(shape):
    """Random flailing for 20 s: no agent leaves the cage, no two centres closer than allowed."""
    n = 120
    school = make(n=n, shape=shape)
    cage = school.cage
    rng = np.random.default_rng(3)
    lengths = school.variation.body_lengths
    worst_gap = np.inf
    for step in range(600):
        # persistent random turning so that agents pile into walls and each other
        if step % 30 == 0:
            a = rng.uniform(-1, 1, (n, 3)).astype(np.float32)
            a[:, 0] = 1.0
        school.step(a)
        p = school.pos.to_numpy()
        margin = WALL_MARGIN_BL * lengths - 1e-4
        assert np.all(p[:, 1] <= -margin) and np.all(p[:, 1] >= cage.bottom + margin)
        if shape == "cylinder":
            assert np.all(np.hypot(p[:, 0], p[:, 2]) <= cage.radius - margin)
        else:
            assert np.all(np.abs(p[:, 0]) <= cage.half_x - margin) and np.all(np.abs(p[:, 2]) <= cage.half_z - margin)
        d, j = cKDTree(p).query(p, k=2)
        worst_gap = min(worst_gap, np.min(d[:, 1] / lengths))
    assert worst_gap > 0.25, f"two agents came within {worst_gap:.3f} body lengths"


def test_training_mode_flags_collisions_and_does_not_resolve():
    school = School(TUNA, CageConfig(), SimConfig(num_agents=3, mode="training"))
    school.reset()
    school.set_state(np.array([[0, -4.5, 0], [0.1, -4.5, 0], [0, -0.1, 3]]), yaw=np.zeros(3),
                     pitch=np.zeros(3), speeds=np.full(3, 0.8))
    school.step(np.zeros((3, 3), np.float32))
    assert school.collided.to_numpy().tolist() == [1, 1, 1]  # two touch each other, one the surface
    p = school.pos.to_numpy()
    assert np.linalg.norm(p[0] - p[1]) < 0.2  # not pushed apart
    school.set_state(np.array([[0, -4.5, 0], [2, -4.5, 0], [0, -4.5, 3]]), yaw=np.zeros(3),
                     pitch=np.zeros(3), speeds=np.full(3, 0.8))
    school.step(np.zeros((3, 3), np.float32))
    assert school.collided.to_numpy().tolist() == [0, 0, 0]


def test_same_seed_same_motion_other_seed_other_motion():
    def run(seed):
        school = make(n=60, seed=seed)
        ctrl = BoidsController()
        ctrl.bind(school)
        for _ in range(60):
            school.step(ctrl.act(school))
        return school.pos.to_numpy()

    a, b, c = run(5), run(5), run(6)
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)


def test_environments_are_independent():
    school = make(n=20, envs=3)
    p = school.pos.to_numpy().reshape(3, 20, 3)
    assert not np.allclose(p[0], p[1])
    ids = school.grid.nbr_ids.to_numpy()
    cnt = school.grid.nbr_count.to_numpy()
    for i in range(60):
        assert np.all(ids[i, :cnt[i]] // 20 == i // 20)


def test_too_many_agents_for_the_cage_is_a_user_error():
    from cbil_taichi.errors import UserError

    school = School(TUNA, CageConfig(width=2, length=2, depth=2, shape="box"), SimConfig(num_agents=500))
    with pytest.raises(UserError, match="fit"):
        school.reset()


def test_spread_headings_lie_within_the_range_of_one_direction_per_environment():
    """The paper's initial rotations "within a limited range": one direction per environment."""
    school = School(TUNA, CageConfig(), SimConfig(num_agents=40, num_envs=3, mode="training"))
    school.reset(3, heading="spread", spread_deg=30.0)
    yaw = school.yaw.to_numpy().reshape(3, 40)
    bases = []
    for env in yaw:
        centre = np.angle(np.exp(1j * env).mean())
        deviation = np.degrees(np.abs(np.angle(np.exp(1j * (env - centre)))))
        assert deviation.max() <= 60.0 + 1e-3  # within +-30 of a base: at most 60 from the mean
        bases.append(centre)
    assert np.ptp(bases) > 0.1  # each environment draws its own direction
