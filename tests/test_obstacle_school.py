"""Obstacles inside the cage: fish swimming at a rock at top speed keep their head, middle and tail out of it,
with a do-nothing controller and with Boids; without the obstacle the same fish swim through it."""

from __future__ import annotations

import numpy as np
import pytest

CENTRE = np.array([0.0, -4.5, 0.0])
RADIUS = 2.0


def _rock_field(tmp_path):
    import trimesh

    from cbil_taichi.sim.obstacles import ObstacleField, SignedDistanceGrid

    rock = trimesh.creation.icosphere(subdivisions=3, radius=RADIUS)
    rock.apply_translation(CENTRE)
    return ObstacleField(SignedDistanceGrid.from_meshes([rock], resolution=40, cache_dir=tmp_path))


def _deepest(tmp_path, controller_name: str, with_rock: bool) -> float:
    """The deepest any fish's head, middle or tail point gets inside the rock over 8 s (m; < 0: never in)."""
    from cbil_taichi.animate import record
    from cbil_taichi.config import CageConfig, SimConfig, load_species
    from cbil_taichi.controllers.base import ZeroController
    from cbil_taichi.controllers.registry import rule_controller
    from cbil_taichi.sim.school import School

    n = 16
    tuna = load_species("tuna")
    school = School(tuna, CageConfig(), SimConfig(num_agents=n, seed=3),
                    obstacles=_rock_field(tmp_path) if with_rock else None)
    angle = np.linspace(0, 2 * np.pi, n, endpoint=False)
    positions = np.column_stack([4.5 * np.cos(angle), np.full(n, CENTRE[1]), 4.5 * np.sin(angle)])
    yaw = np.arctan2(np.sin(angle), -np.cos(angle))  # each heading at the rock's centre
    school.set_state(positions, yaw=yaw, pitch=np.zeros(n), speeds=np.full(n, tuna.max_speed))
    controller = ZeroController() if controller_name == "zeros" else rule_controller(controller_name)
    cache = record(school, controller, 8.0, fps=30)
    from cbil_taichi.sim.orientation import rotate_np

    forward = rotate_np(cache.orientations, np.array([1.0, 0.0, 0.0]))
    half = 0.5 * cache.body_lengths[None, :, None]
    points = np.concatenate([cache.positions + half * forward, cache.positions, cache.positions - half * forward])
    return float(np.max(RADIUS - np.linalg.norm(points - CENTRE, axis=-1)))


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["zeros", "boids"])
def test_no_fish_body_enters_the_rock(tmp_path, controller):
    assert _deepest(tmp_path, controller, with_rock=True) < 0.02  # the sphere's facets lie within 1 cm of it
    if controller == "zeros":
        assert _deepest(tmp_path, controller, with_rock=False) > 1.0  # the check can fail


def _pressed_share(tmp_path, avoid: bool) -> float:
    """Fish-frames with the clamp holding a body point at the rock, 16 tuna that do nothing but head at its centre
    at top speed, through a behaviour layer with or without its obstacle avoidance (6 s)."""
    from cbil_taichi.animate import record
    from cbil_taichi.behaviour.layer import BehaviourLayer, Segment
    from cbil_taichi.behaviour.rules import ObstacleAvoidance
    from cbil_taichi.config import CageConfig, SimConfig, load_species
    from cbil_taichi.controllers.base import ZeroController
    from cbil_taichi.sim.school import WALL_MARGIN_BL, School

    n = 16
    tuna = load_species("tuna")
    field = _rock_field(tmp_path)
    school = School(tuna, CageConfig(), SimConfig(num_agents=n, seed=3), obstacles=field)
    angle = np.linspace(0, 2 * np.pi, n, endpoint=False)
    positions = np.column_stack([4.5 * np.cos(angle), np.full(n, CENTRE[1]), 4.5 * np.sin(angle)])
    school.set_state(positions, yaw=np.arctan2(np.sin(angle), -np.cos(angle)), pitch=np.zeros(n),
                     speeds=np.full(n, tuna.max_speed))
    layer = BehaviourLayer([Segment(0.0, ZeroController())], [ObstacleAvoidance()] if avoid else [])
    cache = record(school, layer, 6.0, fps=30)
    from cbil_taichi.behaviour.checks import body_points

    points = body_points(cache.positions, cache.orientations, cache.body_lengths)  # [T, N, 3 points, 3]
    d = field.sample(points.reshape(-1, 3))[0].reshape(points.shape[:3]).min(axis=2)
    return float(np.mean(d < WALL_MARGIN_BL * cache.body_lengths[None, :] + 0.01))


def test_obstacle_avoidance_turns_fish_that_do_nothing_off_a_rock(tmp_path):
    without, with_it = _pressed_share(tmp_path, False), _pressed_share(tmp_path, True)
    assert without > 0.3  # heading straight at it, they end up held against it
    assert with_it < 0.2 * without


def test_over_a_floor_avoidance_only_pitches_up_and_leaves_the_controllers_turn():
    from cbil_taichi.behaviour.layer import BehaviourLayer, Segment
    from cbil_taichi.behaviour.rules import ObstacleAvoidance
    from cbil_taichi.config import CageConfig, SimConfig, load_species
    from cbil_taichi.controllers.base import Controller
    from cbil_taichi.sim.obstacles import FloorPlane, ObstacleField, ObstacleSet
    from cbil_taichi.sim.school import School

    class TurnLeft(Controller):
        def act(self, school):
            return np.tile(np.float32([0.0, 1.0, 0.0]), (school.num_agents, 1))

    n = 4
    tuna = load_species("tuna")
    field = ObstacleField(ObstacleSet(planes=[FloorPlane((0.0, -8.0, 0.0))]))
    school = School(tuna, CageConfig(), SimConfig(num_agents=n, seed=3), obstacles=field)
    school.set_state(np.column_stack([np.linspace(-2, 2, n), np.full(n, -7.5), np.zeros(n)]), yaw=np.zeros(n),
                     pitch=np.zeros(n), speeds=np.full(n, tuna.min_speed))
    layer = BehaviourLayer([Segment(0.0, TurnLeft())], [ObstacleAvoidance()])
    layer.bind(school)
    actions = layer.act(school)
    assert np.allclose(actions[:, 1], 1.0)  # its turn, untouched by a push that is straight up
    assert np.all(actions[:, 2] > 0.1)  # and it pitches up off the floor
