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
