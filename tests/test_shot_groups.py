"""A shot file's [[group]]: another School stepped with the shot's, written beside it and referenced by its USD, that
the school flees (seen as points, one way); a group that chases the school; every bad group input as one line."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from inprocess import ROOT, assert_refused_in_one_line, run_cbil

SHOT = """
[shot]
species = "tuna"
fish = 30
seconds = 6
fps = 10
seed = 2
preroll = 1

[[schedule]]
start = 0
behaviour = "circling"
controller = "rules"

[[group]]
name = "sharks"
species = "shark"
fish = 1
behaviour = "circling"
controller = "rules"
start_position = [3, -4, 0]
flee = true
flight_distance = 2.5
alert_distance = 5.0
{extra}
"""


def _shot(tmp_path, extra="", text=None):
    path = tmp_path / "s.toml"
    path.write_text(text if text is not None else SHOT.format(extra=extra))
    return path


def _translations(stage, scope: str, frames: int) -> np.ndarray:
    """[T, N, 3] of the SkelRoots under ``scope`` of a composed stage."""
    prims = sorted(stage.GetPrimAtPath(scope).GetChildren(), key=lambda p: p.GetName())
    return np.array([[p.GetAttribute("xformOp:translate").Get(t) for p in prims] for t in range(frames)], np.float64)


def _share_inside(fish: np.ndarray, sharks: np.ndarray, radius: float, flight: float) -> float:
    d = np.linalg.norm(fish[:, :, None, :] - sharks[:, None, :, :], axis=3).min(axis=2) - radius
    return float((d < flight).mean())


@pytest.mark.slow
def test_a_shark_group_is_written_beside_the_shot_referenced_and_fled(tmp_path):
    from pxr import Usd

    from cbil_taichi.shot import simulate_shot
    from cbil_taichi.shotfile import load_shot_file

    out = tmp_path / "shot.usda"
    result = run_cbil("simulate", _shot(tmp_path), "--out", out, "--quiet")
    assert result.returncode == 0, result.stderr
    group_file = tmp_path / "shot.sharks.usda"
    assert group_file.is_file() and (tmp_path / "shot.sharks_shark_rig.usda").is_file()
    stage = Usd.Stage.Open(str(out))  # one file opens both schools
    assert list(stage.GetRootLayer().customLayerData["cbil"]["groups"]) == ["./shot.sharks.usda"]
    fish = _translations(stage, "/World/School", 60)
    sharks = _translations(stage, "/World/groups/sharks/School", 60)
    assert fish.shape == (60, 30, 3) and sharks.shape == (60, 1, 3)
    assert np.linalg.norm(sharks[-1] - sharks[0]) > 1.0  # the shark swims
    # The group does not chase, so its shark swims the same whatever the school does, and the school sees the
    # group only through flee (one way): the shot without the group is the school that does not flee this shark.
    settings = load_shot_file(_shot(tmp_path), tmp_path / "unused.npz")
    alone, _ = simulate_shot(dataclasses.replace(settings, groups=()))
    fleeing = _share_inside(fish, sharks, 0.5, 2.5)
    ignoring = _share_inside(alone.positions, sharks, 0.5, 2.5)
    assert ignoring > 0.03 and fleeing < 0.5 * ignoring, (fleeing, ignoring)


class _Field:
    def __init__(self, values):
        self.values = np.asarray(values, np.float32)

    def to_numpy(self):
        return self.values


def _hunters(positions, yaw):
    n = len(positions)
    return SimpleNamespace(pos=_Field(positions), yaw=_Field(yaw), pitch=_Field(np.zeros(n)), speed=_Field(np.ones(n)),
                           pitch_limit=0.5, max_dv=0.1, max_yaw=0.05, max_pitch=0.05,
                           species=SimpleNamespace(max_speed=1.1))


def test_chase_steers_each_hunter_towards_its_prey():
    from cbil_taichi.behaviour.rules import Chase

    prey = SimpleNamespace(positions=np.array([[0.0, 0.0, -5.0], [20.0, 0.0, 5.0]]))
    school = _hunters([[0.0, 0.0, 0.0], [19.0, 0.0, 0.0]], [0.0, 0.0])  # both heading +X
    actions = Chase(prey, weight=1.0).apply(school, np.zeros((2, 3), np.float32), 0.0)
    # +Y up: yaw turns from +X towards -Z, so the first turns left (to z = -5), the second right (to z = +5)
    assert actions[0, 1] > 0.9 and actions[1, 1] < -0.9
    assert np.all(actions[:, 0] > 0)  # speeding up to the hunter's top speed
    centroid = Chase(prey, target="centroid").goals(np.zeros((2, 3)))
    assert np.allclose(centroid, [[10.0, 0.0, 0.0]] * 2)
    half = Chase(prey, weight=0.5).apply(school, np.zeros((2, 3), np.float32), 0.0)
    assert np.allclose(half, 0.5 * actions)


BAD = {
    "unknown field": (SHOT.format(extra="speeed = 2"), "unknown field 'speeed'"),
    "no species": (SHOT.replace('species = "shark"\n', "").format(extra=""), "has no species"),
    "no fish": (SHOT.replace("fish = 1\n", "").format(extra=""), "fish = None"),
    "unknown species": (SHOT.replace('"shark"', '"kraken"').format(extra=""), "species: unknown species 'kraken'"),
    "duplicate names": (SHOT.format(extra="") + SHOT[SHOT.index("[[group]]"):].format(extra=""),
                        "another group has that name"),
    "no behaviour": (SHOT.replace('behaviour = "circling"\ncontroller = "rules"\nstart_position',
                                  "start_position").format(extra=""), "[[group]] sharks has no behaviour"),
    "bad name": (SHOT.replace('name = "sharks"', 'name = "two sharks"').format(extra=""), "name = 'two sharks'"),
    "flee not a flag": (SHOT.replace("flee = true", "flee = 1").format(extra=""), "flee = 1: give true or false"),
    "bad chase target": (SHOT.format(extra='chase = true\nchase_target = "tail"'), "chase_target = 'tail'"),
    "schedule and behaviour": (SHOT.format(extra="[[group.schedule]]\nstart = 0\nbehaviour = \"alignment\""),
                               "in its [[group.schedule]] tables"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_groups_get_one_line_exit_2_and_write_nothing(tmp_path, case):
    text, message = BAD[case]
    assert_refused_in_one_line(_shot(tmp_path, text=text), tmp_path / "shot.usda", message)


def test_the_shark_group_example_reads():
    from cbil_taichi.shotfile import load_shot_file

    settings = load_shot_file(ROOT / "examples" / "shots" / "shark_group.toml", Path("x.usda"))
    (sharks,) = settings.groups
    assert settings.species == "tuna" and sharks.species == "shark" and sharks.fish == 2
    assert sharks.flee and sharks.chase and [s.task for s in sharks.schedule] == ["circling"]


def test_a_group_swims_in_its_shots_cage_however_many_fish_it_has(tmp_path):
    from cbil_taichi.config import load_species
    from cbil_taichi.shot import shot_cage
    from cbil_taichi.shotfile import load_shot_file

    text = SHOT.format(extra="").replace('species = "shark"\nfish = 1', 'species = "sardine"\nfish = 3000')
    settings = load_shot_file(_shot(tmp_path, text=text), tmp_path / "s.usda")
    cage = shot_cage(settings, load_species("tuna"))  # 30 tuna: the default sea cage
    group = settings.groups[0]
    assert shot_cage(group.settings(settings, cage), load_species("sardine")) == cage  # not widened for 3,000
