"""Dropped food pellets (sim/food.py): a drop appears at its time, pellets sink at their speed and rest on the
bottom, eaten pellets stay eaten; a shot exports every pellet on every frame, hidden from the frame it is eaten."""

import numpy as np
import pytest
from pxr import Usd, UsdGeom

from cbil_taichi.config import CageConfig, SimConfig, load_species
from cbil_taichi.sim.food import EATEN, GONE, LIVE, WAITING, Food, PelletPlan, scatter_drop
from cbil_taichi.sim.school import School
from inprocess import run_cbil

TUNA = load_species("tuna")
FAR = [[4.0, -1.0, 0.0], [-4.0, -1.0, 0.0]]  # two fish well away from every pellet


@pytest.fixture(scope="module")
def pond():
    """A 2-fish school and three pellets: one dropped at 0.5 s from 8.5 m deep (sinking 0.2 m/s, 1 s on the bottom),
    one at 0 s that does not sink, one at 1 s."""
    school = School(TUNA, CageConfig(), SimConfig(num_agents=2, seed=0))
    school.reset(0)
    plan = PelletPlan(times=np.array([0.5, 0.0, 1.0]),
                      positions=np.array([[0.0, -8.5, 0.0], [1.0, -5.0, 0.0], [-1.0, -5.0, 2.0]], np.float32),
                      sink_speeds=np.array([0.2, 0.0, 0.1]), bottom_seconds=np.array([1.0, 600.0, 600.0]))
    return school, Food(school, reach_bl=0.3, plan=plan)


def _fish_at(school, positions, yaw=0.0):
    n = len(positions)
    school.set_state(np.asarray(positions, float), yaw=np.full(n, yaw), pitch=np.zeros(n), speeds=np.full(n, 1.0),
                     body_lengths=np.ones(n))


def test_a_drop_appears_at_its_time_and_sinks_at_its_speed_to_the_bottom(pond):
    school, food = pond
    food.reset()
    _fish_at(school, FAR)
    dt = school.dt
    depth, states, shown = [], [], []
    for n in range(round(5.0 / dt)):  # 5 s: lands at 0.5 + 0.5 / 0.2 = 3 s, dissolves 1 s later
        food.advance()
        depth.append(food.pos.to_numpy()[0, 1])
        states.append(food.state.to_numpy()[0])
        shown.append(np.isfinite(food.visible()).all(axis=1))
    t = np.arange(len(depth)) * dt
    states, shown, depth = np.array(states), np.array(shown), np.array(depth)
    drop = round(0.5 / dt)
    assert (states[:drop] == WAITING).all() and states[drop] == LIVE  # enters the water at its step
    assert not shown[:drop, 0].any() and shown[drop, 0]
    assert shown[:, 1].all() and not shown[: round(1.0 / dt), 2].any() and shown[round(1.0 / dt):, 2].all()
    water = (t >= 0.5) & (t < 3.0)
    np.testing.assert_allclose(depth[water], -8.5 - 0.2 * (t[water] - 0.5), atol=1e-4)  # 0.2 m/s
    rest = (t >= 3.0) & (t < 4.0 - 1e-6)
    assert (depth[rest] == -9.0).all() and (states[rest] == LIVE).all()  # on the bottom, still edible
    assert (states[t >= 4.0 + 1e-6] == GONE).all() and not shown[t >= 4.0 + 1e-6, 0].any()  # dissolved
    assert (food.pos.to_numpy()[1] == [1.0, -5.0, 0.0]).all()  # the pellet with no sinking speed stays put


def test_eaten_pellets_stay_eaten(pond):
    school, food = pond
    food.reset()
    _fish_at(school, [[0.5, -5.0, 0.0], FAR[1]])  # heading +x: the mouth at x = 1.0, on the second pellet
    food.advance()
    assert food.state.to_numpy()[1] == EATEN and food.fed.to_numpy().tolist() == [1, 0]
    assert food.total_eaten[None] == 1 and food.eaten_times()[1] == 0.0
    _fish_at(school, FAR)
    for _ in range(40):
        food.advance()
    assert food.state.to_numpy()[1] == EATEN and not np.isfinite(food.visible()[1]).any()  # no respawn
    assert food.total_eaten[None] == 1 and np.isnan(food.eaten_times()[[0, 2]]).all()


def test_a_drop_scatters_inside_the_walls():
    cage = CageConfig(shape="box", width=4.0, length=4.0)
    p = scatter_drop(np.random.default_rng(0), cage, [1.5, 0.0, 0.0], 200, 2.0)
    assert p.shape == (200, 3) and (cage.side_clearance(p) >= 0).all() and (p[:, 1] == 0).all()
    assert np.hypot(p[:, 0] - 1.5, p[:, 2]).max() <= 2.0


SHOT = """
[shot]
fish = 12
seconds = 2
fps = 10
seed = 1
preroll = 0

[[schedule]]
start = 0
behaviour = "feeding"
controller = "rules"

[[food]]          # a dense layer of pellets at the school's depth: some are eaten at once
time = 0
position = [0.0, -4.5, 0.0]
count = 400
spread = 4.5
sink_speed = 0

[[food]]
time = 1
position = [0.0, 0.0, 0.0]
count = 5
"""


@pytest.mark.slow
def test_a_shot_exports_every_pellet_on_every_frame_hidden_from_when_it_is_eaten(tmp_path):
    shot = tmp_path / "feed.toml"
    shot.write_text(SHOT)
    out = tmp_path / "feed.usda"
    result = run_cbil("simulate", shot, "--out", out, "--quiet")
    assert result.returncode == 0, result.stderr
    stage = Usd.Stage.Open(str(out))
    food = UsdGeom.Points(stage.GetPrimAtPath("/World/food"))
    points = [np.asarray(food.GetPointsAttr().Get(t)) for t in range(20)]
    widths = np.array([np.asarray(food.GetWidthsAttr().Get(t)) for t in range(20)])
    assert {len(p) for p in points} == {405} and widths.shape == (20, 405)  # the count never changes
    assert (widths[:10, 400:] == 0).all() and (widths[10:, 400:] > 0).all()  # the second drop appears at 1 s
    eaten = (widths[0, :400] > 0) & (widths[-1, :400] == 0)
    assert eaten.any()
    for k in np.flatnonzero(eaten):
        first = np.flatnonzero(widths[:, k] == 0)[0]
        assert (widths[first:, k] == 0).all()  # hidden from the frame it is eaten on, for good
        np.testing.assert_array_equal(points[-1][k], points[first - 1][k])  # held where it was eaten
