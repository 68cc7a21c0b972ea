"""`cbil simulate shot.toml`: a schedule whose later segments leave earlier frames alone, the predator's points
in the cache, and every bad input of the shot file as one line, exit code 2, nothing written."""

from __future__ import annotations

import numpy as np
import pytest

from inprocess import ROOT, assert_refused_in_one_line, run_cbil

SHOT = """
[shot]
species = "tuna"
fish = 12
seconds = 4
fps = 10
seed = 2
preroll = 0.5

[[schedule]]
start = 0
behaviour = "circling"
controller = "rules"

[[schedule]]
start = 2
behaviour = "{second}"
controller = "rules"
blend = 0.5
{extra}
"""


def _shot(tmp_path, name="s.toml", second="alignment", extra="", text=None):
    path = tmp_path / name
    path.write_text(text if text is not None else SHOT.format(second=second, extra=extra))
    return path


@pytest.mark.slow
def test_editing_a_later_segment_leaves_the_earlier_frames_unchanged(tmp_path):
    from cbil_taichi.cache import AnimationCache

    caches = []
    for second in ("alignment", "aggregation"):
        out = tmp_path / f"{second}.npz"
        extra = "[[predator]]\nkeys = [[0, -6, -4, 0], [4, 6, -4, 0]]\nflight_distance = 1.0"
        result = run_cbil("simulate", _shot(tmp_path, f"{second}.toml", second, extra), "--out", out, "--quiet")
        assert result.returncode == 0, result.stderr
        assert "circling" in result.stdout and second in result.stdout
        caches.append(AnimationCache.load_npz(out))
    a, b = caches
    first = int(2 * 10)  # frames before the second segment starts
    assert np.array_equal(a.positions[:first + 1], b.positions[:first + 1])
    assert not np.allclose(a.positions[-1], b.positions[-1])
    predator = a.extra_points["predator_0"]
    assert predator.shape == (len(a.positions), 1, 3)
    assert np.allclose(predator[0, 0], [-6, -4, 0]) and np.allclose(predator[-1, 0], [-6 + 12 * 3.9 / 4, -4, 0],
                                                                      atol=0.05)  # frame 39 at 3.9 s


BAD = {
    "unknown field": (SHOT.format(second="alignment", extra="blnd = 2"), "unknown field 'blnd'"),
    "no behaviour": (SHOT.replace('behaviour = "{second}"\n', "").format(extra=""), "has no behaviour"),
    "unknown behaviour": (SHOT.format(second="dancing", extra=""), "behaviour = 'dancing'"),
    "out of order": (SHOT.replace("start = 2", "start = 0").format(second="alignment", extra=""),
                     "times must increase"),
    "first not at 0": (SHOT.replace("start = 0\n", "start = 1\n", 1).format(second="alignment", extra=""),
                       "the first segment starts at 0"),
    "unknown section": (SHOT.format(second="alignment", extra="") + "\n[camera]\nx = 1\n", "unknown section 'camera'"),
    "no schedule": ("[shot]\nfish = 3\n", "no [[schedule]]"),
    "bad predator": (SHOT.format(second="alignment", extra="[[predator]]\nkeys = [[0, 1, 2]]"), "keys: give rows"),
    "alert inside flight": (SHOT.format(second="alignment", extra="[[predator]]\nkeys = [[0, 1, 2, 3]]\n"
                                        "flight_distance = 2\nalert_distance = 1"), "must exceed flight_distance"),
    "bad volume": (SHOT.format(second="alignment", extra="") + "\n[volume]\nshape = \"sphere\"\n", "[volume]"),
    "missing prior": (SHOT.format(second="alignment", extra="prior = \"nope.npz\""), "nope.npz does not exist"),
    "unknown path": (SHOT.format(second="alignment", extra="path = \"reef\""), "no [path] of that name"),
    "path without points": (SHOT.format(second="alignment", extra="") + "\n[path]\nspeed = 1\n", "points: give at least two"),
    "moving circling centre": (SHOT.format(second="circling", extra="target = [[0, 0, -4, 0], [4, 2, -4, 0]]"),
                               "circling goes round the cage's centre"),
    "seed on the first segment": (SHOT.replace('start = 0\n', 'start = 0\nseed = 4\n', 1).format(second="alignment", extra=""),
                                  "the first segment runs on the shot's"),
    "nan obstacle position": (SHOT.format(second="alignment", extra="") + '\n[[obstacle]]\nmesh = "s.toml"\n'
                              'position = [nan, 0, 0]\n', "position = [nan"),
    "bad target": (SHOT.format(second="aggregation", extra="target = [[0, 0, -4]]"), "target: give rows"),
    "speed variation too large": (SHOT.replace("seed = 2\n", "seed = 2\nspeed_variation = 0.9\n").format(
        second="alignment", extra=""), "speed_variation = 0.9: give a fraction in [0, 0.5]"),
    "speed variation a string": (SHOT.replace("seed = 2\n", 'seed = 2\nspeed_variation = "some"\n').format(
        second="alignment", extra=""), "speed_variation = 'some': give a number"),
    "speed variation time 0": (SHOT.replace("seed = 2\n", "seed = 2\nspeed_variation_s = 0\n").format(
        second="alignment", extra=""), "speed_variation_s (speed_variation_seconds) = 0: give a time > 0 seconds"),
    "avoid obstacles not a bool": (SHOT.replace("seed = 2\n", "seed = 2\navoid_obstacles = 1\n").format(
        second="alignment", extra=""), "avoid_obstacles = 1: give a true or false"),
}
DROP = "\n[[food]]\ntime = 1\nposition = [0, 0, 0]\ncount = 10\n"
BAD.update({  # [[food]] drops (the shot lasts 4 s in a 12 m x 9 m cylinder)
    "food unknown field": (SHOT.format(second="alignment", extra="") + DROP + "colour = 1\n",
                           "[[food]] #1: unknown field 'colour'"),
    "food after the shot": (SHOT.format(second="alignment", extra="") + DROP.replace("time = 1", "time = 9"),
                            "[[food]] #1 time = 9: give seconds from 0 to the shot's 4"),
    "food before the shot": (SHOT.format(second="alignment", extra="") + DROP.replace("time = 1", "time = -1"),
                             "[[food]] #1 time = -1: give a number >= 0"),
    "no pellets": (SHOT.format(second="alignment", extra="") + DROP + DROP.replace("count = 10", "count = 0"),
                   "[[food]] #2 count = 0: give a whole number of pellets >= 1"),
    "food above the water": (SHOT.format(second="alignment", extra="") + DROP.replace("[0, 0, 0]", "[0, 2, 0]"),
                             "[[food]] #1 position = [0.0, 2.0, 0.0]: outside the volume"),
    "food outside the walls": (SHOT.format(second="alignment", extra="") + DROP.replace("[0, 0, 0]", "[7, -1, 0]"),
                               "[[food]] #1 position = [7.0, -1.0, 0.0]: outside the volume"),
    "food with no count": (SHOT.format(second="alignment", extra="") + DROP.replace("count = 10\n", ""),
                           "[[food]] #1 has no count"),
    "too many pellets": (SHOT.format(second="alignment", extra="") + DROP.replace("count = 10", "count = 20001"),
                         "more than 20,000"),
    "food for birds": (SHOT.format(second="alignment", extra="").replace('"tuna"', '"starling"') + DROP,
                       "starling is a bird"),
})


@pytest.mark.parametrize("case", list(BAD))
def test_bad_shot_files_get_one_line_exit_2_and_write_nothing(tmp_path, case):
    text, message = BAD[case]
    assert_refused_in_one_line(_shot(tmp_path, text=text), tmp_path / "shot.usda", message)


def test_shot_options_beside_a_shot_file_are_refused(tmp_path):
    result = run_cbil("simulate", _shot(tmp_path), "--out", tmp_path / "x.usda", "--fish", "3")
    assert result.returncode == 2
    assert "--fish does not apply with a shot file" in result.stderr


def test_the_example_shot_file_reads():
    from pathlib import Path

    from cbil_taichi.shotfile import load_shot_file

    settings = load_shot_file(ROOT / "examples" / "shots" / "predator_pass.toml", Path("x.usda"))
    assert [s.task for s in settings.schedule] == ["circling", "alignment"]
    assert settings.predators[0].flight_distance == 1.5 and settings.fish == 50


def _body_points(cache):
    from cbil_taichi.behaviour.checks import body_points

    return body_points(cache.positions, cache.orientations, cache.body_lengths)


@pytest.mark.slow
def test_the_rock_example_keeps_every_fish_body_out_of_the_rock(tmp_path):
    from pathlib import Path

    import trimesh

    from cbil_taichi.config import load_species
    from cbil_taichi.shot import obstacle_grid, shot_cage, simulate_shot
    from cbil_taichi.shotfile import load_shot_file

    settings = load_shot_file(ROOT / "examples" / "shots" / "rock_mill.toml", Path(tmp_path / "x.usda"))
    cache, _ = simulate_shot(settings)
    species = load_species(settings.species)
    grid, _ = obstacle_grid(settings, shot_cage(settings, species), species)
    points = _body_points(cache)  # [T, N, 3 points, 3]
    assert grid.distance(points.reshape(-1, 3)).min() > 0.0  # head, middle and tail, every frame, on the grid
    spec = settings.obstacles[0]
    rock = trimesh.load(spec.path, force="mesh")
    rock.apply_transform(spec.transform())
    frames = np.random.default_rng(0).choice(len(points), 12, replace=False)
    assert not rock.contains(points[frames].reshape(-1, 3)).any()  # and against the mesh itself
    near = np.linalg.norm(cache.positions - np.array(spec.position), axis=-1) < 4.0
    assert near.any()  # the school does pass the rock


def _obstacle_shot(tmp_path, mesh_name: str, extra: str = ""):
    return _shot(tmp_path, text=SHOT.format(second="alignment", extra="")
                 + f'\n[[obstacle]]\nmesh = "{mesh_name}"\n{extra}\n')


def test_bad_obstacles_get_one_line_exit_2_and_write_nothing(tmp_path):
    import trimesh

    broken = trimesh.creation.icosphere(subdivisions=2)
    broken.update_faces(np.arange(len(broken.faces)) > 3)  # holes
    broken.export(tmp_path / "open.obj")
    trimesh.creation.box(extents=(40, 40, 40)).export(tmp_path / "huge.obj")
    cases = {"missing.obj": "does not exist", "open.obj": "not watertight", "huge.obj": "no water is left"}
    for name, message in cases.items():
        out = tmp_path / "shot.usda"
        result = run_cbil("simulate", _obstacle_shot(tmp_path, name), "--out", out)
        assert result.returncode == 2, (name, result.stderr)
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and message in lines[0], (name, result.stderr)
        assert not out.exists()


def test_obstacle_meshes_are_exported_where_the_fish_saw_them(tmp_path):
    import trimesh
    from pxr import Usd, UsdGeom

    from cbil_taichi.config import load_species
    from cbil_taichi.shot import obstacle_set, shot_cage
    from cbil_taichi.shotfile import load_shot_file

    trimesh.creation.box(extents=(1.0, 1.0, 1.0)).export(tmp_path / "crate.obj")
    moving = ('\nkeys = [[0, -3, -4, 0, 0], [4, 3, -4, 0, 90]]\n[[obstacle]]\nmesh = "crate.obj"\nposition = [0, -7, 3]'
              '\n[[obstacle]]\nfloor = -8.5')
    shot = _obstacle_shot(tmp_path, "crate.obj", moving)
    out = tmp_path / "shot.usda"
    result = run_cbil("simulate", shot, "--out", out)
    assert result.returncode == 0, result.stderr
    stage = Usd.Stage.Open(str(out))
    settings = load_shot_file(shot, out)
    species = load_species(settings.species)
    obstacles = obstacle_set(settings, shot_cage(settings, species), species)
    fps = stage.GetTimeCodesPerSecond()
    for name in ("crate", "crate_1"):
        mesh = UsdGeom.Mesh(stage.GetPrimAtPath(f"/World/obstacles/{name}"))
        local = np.asarray(mesh.GetPointsAttr().Get(), np.float64)
        assert len(mesh.GetFaceVertexCountsAttr().Get()) == 12
        for frame in (0, 20, 39):
            m = np.asarray(mesh.ComputeLocalToWorldTransform(frame), np.float64).T  # Gf: row vectors
            world = local @ m[:3, :3].T + m[:3, 3]
            # every exported corner lies on the surface the simulation kept the fish out of, at that frame
            assert np.abs(obstacles.distance(world, frame / fps)).max() < 0.1, (name, frame)
    floor = UsdGeom.Mesh(stage.GetPrimAtPath("/World/obstacles/floor"))
    corners = np.asarray(floor.GetPointsAttr().Get(), np.float64)
    assert np.allclose(corners[:, 1], -8.5) and np.ptp(corners[:, 0]) > 12  # the seabed, under the whole cage
    a, b, c = corners[np.asarray(floor.GetFaceVertexIndicesAttr().Get())[:3]]
    assert np.cross(b - a, c - a)[1] > 0  # facing the water
    crate = UsdGeom.Xformable(stage.GetPrimAtPath("/World/obstacles/crate"))
    assert crate.GetLocalTransformation(0).ExtractTranslation()[0] == pytest.approx(-3.0)
    assert crate.GetLocalTransformation(39).ExtractTranslation()[0] > 2.0  # it moves


@pytest.mark.parametrize("variation", [0.0, 0.03])
def test_a_chasing_shot_colours_dominant_and_subordinate_fish_through_the_behaviour_layer(tmp_path, variation):
    from cbil_taichi.shot import DOMINANT_COLOR, SUBORDINATE_COLOR, ShotSettings, simulate_shot

    settings = ShotSettings(out=tmp_path / "c.npz", task="chasing", controller="rules", fish=8, seconds=0.5, fps=10,
                            speed_variation=variation)
    cache, _ = simulate_shot(settings)
    dominant = np.all(np.isclose(cache.colors, DOMINANT_COLOR, atol=1e-6), axis=1)
    subordinate = np.all(np.isclose(cache.colors, SUBORDINATE_COLOR, atol=1e-6), axis=1)
    assert np.all(dominant | subordinate) and dominant.any() and subordinate.any()
