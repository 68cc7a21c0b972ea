"""The gallery examples as smoke tests with tiny settings, each through its own ``main`` in this process
(tests/inprocess.py; test_tuna_circle_example runs the first one as a subprocess); their outputs are checked."""

from pathlib import Path

import numpy as np
import pytest
from inprocess import run_example
from pxr import Usd, UsdGeom, UsdSkel


def run(example: str, out: Path, *args: str):
    proc = run_example(example, "--out", out, *args)
    assert proc.returncode == 0, proc.stderr
    assert str(out.resolve()) in proc.stdout
    return proc


def fish_colors(stage) -> np.ndarray:
    colors = []
    for prim in stage.Traverse():
        if prim.IsA(UsdGeom.Mesh) and prim.GetParent().IsA(UsdSkel.Root):
            colors.append(np.array(UsdGeom.PrimvarsAPI(prim).GetPrimvar("fishColor").Get()))  # displayColor: shaded
    return np.array(colors)


def test_sardine_aggregation(tmp_path):
    out = tmp_path / "sardines.usdc"
    proc = run("sardine_aggregation.py", out, "--fish", "24", "--seconds", "1")
    assert "learned controller" in proc.stdout and "sardine aggregation" in proc.stdout
    stage = Usd.Stage.Open(str(out))
    assert sum(p.IsA(UsdSkel.Root) for p in stage.Traverse()) == 24


def test_feeding_exports_food_points(tmp_path):
    out = tmp_path / "feeding.usda"
    run("feeding.py", out, "--fish", "12", "--seconds", "1")
    stage = Usd.Stage.Open(str(out))
    food = [p for p in stage.Traverse() if p.IsA(UsdGeom.Points)]
    assert len(food) == 1
    points = UsdGeom.Points(food[0]).GetPointsAttr()
    # one drop of 12 pellets at the surface at 0 s (a feeding shot's default drops, every 2 s)
    assert points.GetNumTimeSamples() == 30 and {len(points.Get(t)) for t in range(30)} == {12}
    assert all(np.asarray(points.Get(0))[:, 1] == 0.0)


def test_chasing_colours_dominant_red_and_subordinates_yellow(tmp_path):
    out = tmp_path / "chasing.usda"
    run("chasing.py", out, "--fish", "20", "--seconds", "1")
    colors = fish_colors(Usd.Stage.Open(str(out)))
    red = np.all(np.isclose(colors, [0.85, 0.12, 0.1], atol=1e-3), axis=1)
    yellow = np.all(np.isclose(colors, [0.95, 0.8, 0.15], atol=1e-3), axis=1)
    assert red.sum() == 4 and yellow.sum() == 16  # 20 % dominant


@pytest.mark.parametrize("controller", ["rules", "boids"])
def test_rule_controllers_drive_the_examples_too(tmp_path, controller):
    out = tmp_path / "shot.usda"
    proc = run("tuna_circle.py", out, "--fish", "6", "--seconds", "0.5", "--controller", controller)
    assert f"{'circling' if controller == 'rules' else 'boids'} controller" in proc.stdout


# 300 learned fish from the training start, both directions, inside the cage: tests/test_circling_check.py
# (the shot's own path); the example's --start training: tests/test_tuna_circle_example.py (37 fish).


@pytest.mark.parametrize("controller", ["learned", "rules", "boids"])
def test_zebrafish_tank_exports_8_fish_with_each_controller(tmp_path, controller):
    """A smoke run of the zebrafish example with each controller (a shot clamps every fish into the tank, so
    where they swim says nothing here: the next test checks that where nothing clamps)."""
    out = tmp_path / "zebrafish.usda"
    proc = run("zebrafish_tank.py", out, "--controller", controller, "--seconds", "1")
    assert "8 zebrafish" in proc.stdout and f"{controller} controller" in proc.stdout
    stage = Usd.Stage.Open(str(out))
    assert sum(p.IsA(UsdSkel.Root) for p in stage.Traverse()) == 8


def test_zebrafish_tank_prior_keeps_off_the_walls_where_nothing_clamps():
    """The example's prior in its tank in training mode (no clamp; a fish that meets a wall swims through it),
    from the training start: its fish stay inside, a school that does nothing leaves the tank."""
    from cbil_taichi.config import SimConfig, TaskConfig
    from cbil_taichi.controllers.base import ZeroController
    from cbil_taichi.controllers.learned import LearnedController
    from cbil_taichi.learn.prior import load_prior
    from cbil_taichi.shot import shipped_prior
    from cbil_taichi.sim.school import School
    from cbil_taichi.video.scene import load_scene

    scene = load_scene("zebrafish_tank")
    school = School(scene.species_config, scene.cage, SimConfig(num_agents=8, num_envs=4, seed=0, mode="training"))
    outside = {}
    for name, ctrl in (("learned", LearnedController(load_prior(shipped_prior("none", "zebrafish", "zebrafish_tank")),
                                                     TaskConfig(name="none"), precision="float32")),
                       ("zeros", ZeroController())):
        school.reset(0, heading="spread", spread_deg=45.0)
        ctrl.bind(school)
        left = np.zeros(school.num_agents, bool)
        for _ in range(300):  # 10 s
            school.step(ctrl.act(school))
            left |= scene.cage.side_clearance(school.pos.to_numpy()) < 0.0
        outside[name] = left.mean()
    assert outside["zeros"] > 0.5, outside  # the check can fail: still fish cross the walls
    assert outside["learned"] <= 0.1, outside
def test_zebrafish_ring_example_exports_its_scenes_prior_in_the_corridor(tmp_path, controller="learned"):
    """The ring example runs its scene's own prior (not the tank's) and exports 6 fish in the corridor (the
    shot's clamp keeps them there); how close that prior swims to real fish, against a do-nothing school:
    tests/test_compare.py."""
    from cbil_taichi.shot import shipped_prior
    from test_tuna_circle_example import fish_tracks

    assert shipped_prior("none", "zebrafish", "zebrafish_ring").name == "zebrafish_ring.npz"
    assert shipped_prior("none", "zebrafish", "zebrafish_tank").name == "zebrafish_none.npz"
    out = tmp_path / "ring.usda"
    proc = run("zebrafish_ring.py", out, "--controller", controller, "--seconds", "1")
    assert "6 zebrafish free swimming" in proc.stdout and f"{controller} controller" in proc.stdout
    r = np.hypot(*fish_tracks(Usd.Stage.Open(str(out)))[..., [0, 2]].transpose(2, 0, 1))
    assert r.min() > 0.19 and r.max() < 0.29     # the corridor of the scene: radii 0.19-0.29 m


def per_fish_variation(stage) -> dict[str, np.ndarray]:
    """Each fish's uniform scale (its body length), display colour and tail-joint rotation at frame 0."""
    roots = [p for p in stage.Traverse() if p.IsA(UsdSkel.Root)]
    t0 = stage.GetStartTimeCode()
    scale = [np.array(r.GetAttribute("xformOp:scale").Get(t0))[0] for r in roots]
    tail = []
    for r in roots:
        anim = next(p for p in Usd.PrimRange(r) if p.IsA(UsdSkel.Animation))
        tail.append(np.array(UsdSkel.Animation(anim).GetRotationsAttr().Get(t0))[-1])
    return {"scale": np.array(scale), "color": fish_colors(stage), "tail": np.array(tail)}


def assert_fish_vary(stage, count: int) -> None:
    v = per_fish_variation(stage)
    assert len(v["scale"]) == len(v["color"]) == count
    for key, values in v.items():
        assert len(np.unique(np.round(values, 5), axis=0)) == count, f"every fish has its own {key}"


def test_shark_circle_is_counterclockwise_with_varied_sharks(tmp_path):
    from test_tuna_circle_example import fish_tracks

    out = tmp_path / "sharks.usda"
    proc = run("shark_circle.py", out, "--fish", "6", "--seconds", "1")
    assert "6 shark circling" in proc.stdout and "circling controller" in proc.stdout
    stage = Usd.Stage.Open(str(out))
    assert_fish_vary(stage, 6)
    p = fish_tracks(stage)
    v = np.diff(p, axis=0)
    lz = p[1:, :, 2] * v[:, :, 0] - p[1:, :, 0] * v[:, :, 2]  # angular momentum about +Y: > 0 counterclockwise
    assert np.all(lz.sum(axis=0) > 0), "every shark circles counterclockwise seen from above"
    assert np.all(np.hypot(p[..., 0], p[..., 2]) < 6.0) and np.all((p[..., 1] < 0) & (p[..., 1] > -9.0))


def test_angelfish_alignment_writes_varied_angelfish(tmp_path):
    out = tmp_path / "angelfish.usdc"
    proc = run("angelfish_alignment.py", out, "--fish", "8", "--seconds", "1")
    assert "8 angelfish alignment" in proc.stdout and "rules controller" in proc.stdout
    stage = Usd.Stage.Open(str(out))
    assert_fish_vary(stage, 8)
    assert (tmp_path / "angelfish_angelfish_rig.usdc").is_file()


def test_sardine_aggregation_defaults_to_500_fish():
    proc = run_example("sardine_aggregation.py", "--help")
    assert proc.returncode == 0 and "(default 500)" in proc.stdout


@pytest.mark.parametrize("example, joint", [("birds_flock.py", "shoulder_r"), ("birds_walk.py", "hip_r")])
def test_bird_examples_vary_per_bird(tmp_path, example, joint):
    """Each bird has its own size, colour and wing-beat (flight) or stride (walking) phase."""
    out = tmp_path / "birds.usda"
    proc = run(example, out, "--birds", "8", "--seconds", "1")
    assert "8 jackdaw" in proc.stdout
    stage = Usd.Stage.Open(str(out))
    roots = [p for p in stage.Traverse() if p.IsA(UsdSkel.Root)]
    assert len(roots) == 8
    t0 = stage.GetStartTimeCode()
    scale = [np.array(r.GetAttribute("xformOp:scale").Get(t0))[0] for r in roots]
    phase = []
    for r in roots:
        anim = UsdSkel.Animation(next(p for p in Usd.PrimRange(r) if p.IsA(UsdSkel.Animation)))
        names = [n.rpartition("/")[2] for n in anim.GetJointsAttr().Get()]
        phase.append(np.array(anim.GetRotationsAttr().Get(t0))[names.index(joint)])
    for values in (np.array(scale), fish_colors(stage), np.array(phase)):
        assert len(np.unique(np.round(values, 5), axis=0)) == 8


def test_the_python_api_example_writes_the_school_it_built(tmp_path):
    out = tmp_path / "api.usda"
    proc = run("python_api.py", out, "--fish", "12", "--seconds", "3")
    assert "12 fish, 72 frames" in proc.stdout
    stage = Usd.Stage.Open(str(out))
    assert sum(1 for p in stage.Traverse() if p.IsA(UsdSkel.Root)) == 12


@pytest.mark.parametrize("example", ["birds_flock.py", "birds_walk.py"])
def test_the_birds_examples_help_speaks_of_birds(example):
    import re
    import subprocess
    import sys

    root = Path(__file__).resolve().parents[1]
    text = subprocess.run([sys.executable, str(root / "examples" / example), "--help"], capture_output=True,
                          text=True, check=True).stdout
    words = re.sub(r"--fish", "", text.replace("\n", " "))
    assert "birds" in words and not re.search(r"\bfish\b|\bschools?\b", words), text
