"""Paths a school streams along (behaviour/paths.py): the polyline's geometry, the layout at its start, and a
short stream that follows a bent path where the same school with the path ignored does not."""

from __future__ import annotations

import dataclasses
from pathlib import Path as FilePath

import numpy as np
import pytest

from cbil_taichi.behaviour.paths import Path, path_layout


def test_nearest_points_arc_lengths_and_tangents_of_a_polyline():
    path = Path([[0, 0, 0], [4, 0, 0], [4, 0, 3]])
    foot, s = path.nearest(np.array([[2.0, 1.0, -1.0], [5.0, 0.0, 1.0], [-2.0, 0.0, 0.0]]))
    assert np.allclose(foot, [[2, 0, 0], [4, 0, 1], [0, 0, 0]]) and np.allclose(s, [2, 5, 0])
    assert path.length == pytest.approx(7.0)
    points, tangents = path.at(np.array([1.0, 5.5, 9.0]))  # past the end of an open path: held at its end
    assert np.allclose(points, [[1, 0, 0], [4, 0, 1.5], [4, 0, 3]]) and np.allclose(tangents[1:], [0, 0, 1])
    assert np.allclose(path.distance(np.array([[2.0, 1.0, -1.0]])), np.sqrt(2))
    loop = Path([[0, 0, 0], [4, 0, 0], [4, 0, 3]], closed=True)  # back to the start: 4 + 3 + 5 m
    assert loop.length == pytest.approx(12.0)
    assert np.allclose(loop.at(np.array([12.5]))[0], [0.5, 0, 0])  # wraps
    assert np.allclose(Path([[0, 0, 0], [4, 0, 0]], reverse=True).at(np.array([1.0]))[1], [-1, 0, 0])


def test_bad_paths_are_refused():
    with pytest.raises(ValueError, match="at least two"):
        Path([[0, 0, 0]])
    with pytest.raises(ValueError, match="all be the same"):
        Path([[1, 2, 3], [1, 2, 3]])


def test_a_school_is_laid_out_at_the_start_of_its_path_headed_along_it():
    path = Path([[-10, -5, 0], [10, -5, 0]])
    lengths = np.full(40, 1.0)
    positions, yaw, pitch = path_layout(path, lengths, width=8.0, rng=np.random.default_rng(0))
    gaps = np.linalg.norm(positions[:, None] - positions[None], axis=2) + 10 * np.eye(40)
    assert gaps.min() >= 0.8  # no two fish closer than 0.8 body lengths
    assert np.all(path.distance(positions) <= 0.35 * 8.0 + 1e-9)  # in the middle of the stream
    assert positions[:, 0].max() < 0.0  # in its first half
    assert np.all(np.abs(yaw) < 0.5) and np.allclose(pitch, 0.0)  # along +X


STREAM = """
[shot]
species = "tuna"
fish = 20
seconds = 12
fps = 10
seed = 1
preroll = 0.5

[volume]
shape = "cylinder"
width = 30.0
depth = 10.0

[path]
name = "bend"
points = [[-12, -5, 4], [-2, -5, 4], [6, -5, -4], [12, -5, -4]]
speed = 1.2
width = 6.0

[[schedule]]
start = 0
behaviour = "alignment"
controller = "rules"
path = "bend"
"""


@pytest.mark.slow
def test_a_school_streams_along_a_bent_path_and_fails_the_check_when_it_ignores_it(tmp_path):
    from cbil_taichi.behaviour.checks import stream_statistics
    from cbil_taichi.shot import simulate_shot
    from cbil_taichi.shotfile import load_shot_file

    shot = tmp_path / "stream.toml"
    shot.write_text(STREAM)
    settings = load_shot_file(shot, FilePath(tmp_path / "x.npz"))
    spec = settings.paths[0]
    path = Path(spec.points)
    results = {}
    for follow in (spec.follow, 0.0):
        one = dataclasses.replace(settings, paths=(dataclasses.replace(spec, follow=follow),))
        cache, _ = simulate_shot(one)
        results[follow] = stream_statistics(cache.positions, cache.fps, cache.body_lengths, path)
    followed, ignored = results[spec.follow], results[0.0]
    assert followed["polarisation"] >= 0.8 and followed["path_distance"] < 0.5 * spec.width, followed
    assert ignored["path_distance"] >= 0.5 * spec.width, ignored  # swimming straight on leaves the bent path


def test_a_keyframed_target_turns_the_fish_far_from_it_and_leaves_the_near_ones_alone():
    from cbil_taichi.behaviour.keyframes import Keyframes
    from cbil_taichi.behaviour.paths import TargetSeek
    from cbil_taichi.config import CageConfig, SimConfig, load_species
    from cbil_taichi.runtime import init_taichi
    from cbil_taichi.sim.school import School

    init_taichi()
    school = School(load_species("tuna"), CageConfig(), SimConfig(num_agents=3, seed=0))
    school.reset(0)
    # heading +X, the target moving from (0, -4, 0) at 0 s to (0, -4, 4) at 10 s: at 5 s it is at z = 2
    school.set_state(np.array([[0.0, -4.0, 1.5], [-4.0, -4.0, 2.0], [0.0, -4.0, -4.0]]), yaw=np.zeros(3),
                     pitch=np.zeros(3), speeds=np.full(3, 1.0))
    rule = TargetSeek(Keyframes([0.0, 10.0], [[0.0, -4.0, 0.0], [0.0, -4.0, 4.0]]), radius=2.0)
    rule.bind(school)
    out = rule.apply(school, np.zeros((3, 3), np.float32), 5.0)
    assert np.all(out[0] == 0)  # 0.5 m from the target: left to the controller
    assert out[1, 1] == pytest.approx(0.0, abs=1e-6)  # straight behind it, heading at it: no turn
    assert out[2, 1] < 0  # the target is 6 m to its left (+Z): a clockwise turn seen from above (yaw down)
