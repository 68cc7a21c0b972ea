"""An artist's set from USD (cbil_taichi/usd_set.py): a mesh, a path curve and an animated Xform of a Z-up
stage in centimetres at 24 time codes a second come out in simulation metres (Y up) and seconds; the exported
shot references the set lined up; moving obstacles keep every fish's body out in Taichi as in numpy; every bad
input of the set's fields is one line naming the field, exit code 2, nothing written."""

from __future__ import annotations

import types

import numpy as np
import pytest

from inprocess import ROOT, run_cbil

CUBE = np.array([[x, y, z] for x in (-50, 50) for y in (-50, 50) for z in (-50, 50)], np.float64)
QUADS = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]  # outward


def write_set(path, open_mesh: bool = False, curve: dict | None = None):
    """A Z-up set in centimetres, as Blender writes one: /World/rock (an Xform at (100, 200, -300) cm holding a
    1 m cube of quads), /World/path (a linear curve), /World/shark (keyed from frame 1 to 49 at 24 fps, turning
    90 degrees about the set's up axis), /World/lift (a cube keyed 2 m up the set's z over 2 s)."""
    from pxr import Gf, Usd, UsdGeom, Vt

    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 0.01)
    stage.SetTimeCodesPerSecond(24)
    stage.SetStartTimeCode(1)
    stage.SetEndTimeCode(49)
    world = UsdGeom.Xform.Define(stage, "/World")
    stage.SetDefaultPrim(world.GetPrim())

    def cube(prim_path, faces):
        mesh = UsdGeom.Mesh.Define(stage, prim_path)
        mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(CUBE.astype(np.float32)))
        mesh.CreateFaceVertexCountsAttr([len(f) for f in faces])
        mesh.CreateFaceVertexIndicesAttr([i for f in faces for i in f])
        return mesh

    rock = UsdGeom.Xform.Define(stage, "/World/rock")
    rock.AddTranslateOp().Set(Gf.Vec3d(100, 200, -300))
    cube("/World/rock/rock_geo", QUADS[:-1] if open_mesh else QUADS)
    line = UsdGeom.BasisCurves.Define(stage, "/World/path")
    curve = curve or {"type": "linear", "points": [(0, 0, -300), (500, 0, -300), (500, 500, -300)]}
    line.CreatePointsAttr([Gf.Vec3f(*p) for p in curve["points"]])
    line.CreateCurveVertexCountsAttr([len(curve["points"])])
    line.CreateTypeAttr(curve["type"])
    line.CreateBasisAttr(curve.get("basis", "bezier"))
    line.CreateWrapAttr(curve.get("wrap", "nonperiodic"))
    shark = UsdGeom.Xform.Define(stage, "/World/shark")
    move, turn = shark.AddTranslateOp(), shark.AddRotateZOp()
    move.Set(Gf.Vec3d(-1000, 0, -400), 1)
    move.Set(Gf.Vec3d(1000, 0, -400), 49)
    turn.Set(0.0, 1)
    turn.Set(90.0, 49)
    lift = UsdGeom.Xform.Define(stage, "/World/lift")
    up = lift.AddTranslateOp()
    up.Set(Gf.Vec3d(-600, 0, -800), 1)
    up.Set(Gf.Vec3d(-600, 0, -600), 49)
    cube("/World/lift/geo", QUADS)
    stage.GetRootLayer().Save()
    return path


@pytest.fixture
def reef(tmp_path):
    return write_set(tmp_path / "set.usda")


def test_set_to_simulation_honours_up_axis_and_units():
    from cbil_taichi.usd_set import set_to_simulation

    z_cm = set_to_simulation("Z", 0.01)
    assert np.allclose(z_cm @ [100, 200, -300, 1], [1, -3, -2, 1])  # (x, y, z) * 0.01 -> (x, z, -y)
    assert np.allclose(set_to_simulation("Y", 1.0), np.eye(4))
    assert np.allclose(set_to_simulation("Y", 0.01)[:3, :3], 0.01 * np.eye(3))


def test_a_mesh_a_curve_and_an_animated_xform_in_simulation_metres(reef):
    from cbil_taichi.usd_set import read_set_curve, read_set_meshes, read_set_motion

    (rock,) = read_set_meshes(f"{reef}:/World/rock")
    assert rock.motion is None and rock.mesh.is_watertight and len(rock.mesh.faces) == 12  # quads split in two
    lo, hi = rock.mesh.bounds
    assert np.allclose(lo, [0.5, -3.5, -2.5]) and np.allclose(hi, [1.5, -2.5, -1.5])  # centre (1, -3, -2)
    assert rock.mesh.volume == pytest.approx(1.0)  # outward faces, metres
    line, closed = read_set_curve(f"{reef}:/World/path")
    assert not closed and np.allclose(line, [[0, -3, 0], [5, -3, 0], [5, -3, -5]])
    times, matrices = read_set_motion(f"{reef}:/World/shark")
    assert times[0] == 0 and times[-1] == pytest.approx(2.0) and len(times) == 49  # frames 1..49 at 24 fps
    assert np.allclose(matrices[0, :3, 3], [-10, -4, 0]) and np.allclose(matrices[-1, :3, 3], [10, -4, 0])
    assert np.allclose(matrices[24, :3, 3], [0, -4, 0])  # 1 s: half way
    # 90 degrees about the set's +Z (up) is 90 degrees about the simulation's +Y: the set's x axis turns to -z
    turned = matrices[-1, :3, :3] @ [1, 0, 0]  # the matrices carry the set's unit (cm) too
    assert np.allclose(turned / np.linalg.norm(turned), [0, 0, -1], atol=1e-9)
    every = read_set_meshes(str(reef))
    assert [m.prim for m in every] == ["/World/rock/rock_geo", "/World/lift/geo"]
    lift = every[1]
    assert lift.motion is not None and np.allclose(lift.mesh.centroid, [-6, -8, 0])
    assert np.allclose(lift.motion.pose(1.0)[1], [0, 1, 0]) and np.allclose(lift.motion.pose(5.0)[1], [0, 2, 0])


@pytest.mark.parametrize("basis,wrap,points", [
    ("bezier", "nonperiodic", [(0, 0, 0), (100, 0, 0), (200, 0, 0), (300, 0, 0)]),
    ("catmullRom", "pinned", [(0, 0, 0), (100, 0, 0), (200, 0, 0), (300, 0, 0)]),
    ("bspline", "periodic", [(100, 0, 0), (0, 100, 0), (-100, 0, 0), (0, -100, 0)]),
])
def test_cubic_curves_are_evaluated(tmp_path, basis, wrap, points):
    from cbil_taichi.usd_set import read_set_curve

    path = write_set(tmp_path / "c.usda", curve={"type": "cubic", "basis": basis, "wrap": wrap, "points": points})
    line, closed = read_set_curve(f"{path}:/World/path")
    assert closed == (wrap == "periodic")
    if wrap == "periodic":  # a uniform B-spline round a square of radius 1 m: a rounded loop in the y = 0 plane
        r = np.hypot(line[:, 0], line[:, 2])
        assert np.allclose(line[:, 1], 0) and 0.6 < r.min() and r.max() < 0.75 and len(line) == 4 * 16
    else:  # collinear controls: the curve runs 0 -> 3 m along x, monotonically, ends on the end points
        assert np.allclose(line[[0, -1], 0], [0, 3]) and np.all(np.diff(line[:, 0]) > 0)
        assert np.allclose(line[:, 1:], 0)


def test_the_exported_shot_references_the_set_lined_up(reef, tmp_path):
    """A point of the set's rock, through the shot's /World/set reference, lands where the simulation put it;
    the shark's composed motion is at the shot's frames where the keys put the predator."""
    from pxr import Usd, UsdGeom

    from cbil_taichi.exporters.usd_instanced import write_school_instanced_usd
    from cbil_taichi.rigs.fish import build_fish_rig
    from cbil_taichi.usd_set import read_set_meshes, read_set_motion, set_info

    cache = _still_cache(31, 2, 30.0)
    out = tmp_path / "shots" / "shot.usda"
    out.parent.mkdir()
    write_school_instanced_usd(out, cache, build_fish_rig(), sets=[set_info(reef)])
    stage = Usd.Stage.Open(str(out))
    assert UsdGeom.GetStageUpAxis(stage) == "Y" and UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert list(stage.GetRootLayer().customLayerData["cbil"]["sets"]) == ["../set.usda"]
    geo = stage.GetPrimAtPath("/World/set/rock/rock_geo")
    corner = np.array(UsdGeom.Mesh(geo).GetPointsAttr().Get()[7], np.float64)  # (50, 50, 50) cm in the rock
    m = np.array(UsdGeom.Xformable(geo).ComputeLocalToWorldTransform(Usd.TimeCode.Default()), np.float64)
    in_shot = np.append(corner, 1.0) @ m  # Gf: row vectors
    (rock,) = read_set_meshes(f"{reef}:/World/rock")
    assert np.allclose(in_shot[:3], [1.5, -2.5, -2.5])  # (100 + 50, 200 + 50, -300 + 50) cm -> (x, z, -y) m
    assert np.linalg.norm(rock.mesh.vertices - in_shot[:3], axis=1).min() < 1e-9  # where the fish saw it
    shark = UsdGeom.Xformable(stage.GetPrimAtPath("/World/set/shark"))
    times, matrices = read_set_motion(f"{reef}:/World/shark")
    for frame in (0, 15, 30):  # shot frames at 30 fps: 0, 0.5 and 1 s
        at = np.array(shark.ComputeLocalToWorldTransform(frame), np.float64).T
        k = int(np.argmin(np.abs(times - frame / 30.0)))
        assert np.allclose(at, matrices[k], atol=1e-6), frame


def test_a_moving_obstacle_in_taichi_matches_numpy():
    import taichi as ti
    import trimesh

    from cbil_taichi.sim.motion import RigidMotion
    from cbil_taichi.sim.obstacles import (FloorPlane, MovingObstacle, ObstacleField, ObstacleSet,
                                           SignedDistanceGrid)

    box = SignedDistanceGrid.from_meshes(trimesh.creation.box((2.0, 1.0, 1.0)), resolution=24, cache=False)
    motion = RigidMotion.from_yaw_keys([[0, -3, -2, 0, 0], [2, 3, -2, 0, 360]])
    obstacles = ObstacleSet(None, [MovingObstacle(box, motion)], [FloorPlane((0, -6, 0))])
    field = ObstacleField(obstacles, start_time=0.5)
    n = 2048
    pos = ti.Vector.field(3, ti.f32, n)
    dist = ti.field(ti.f32, n)
    normal = ti.Vector.field(3, ti.f32, n)

    @ti.kernel
    def sample():
        for i in pos:
            d, nrm = field.distance(pos[i])
            dist[i] = d
            normal[i] = nrm

    rng = np.random.default_rng(0)
    for t in (0.5, 1.0, 1.7):
        field.set_time(t)
        centre = motion.pose(t)[1]
        p = (centre + rng.uniform(-2, 2, (n, 3))).astype(np.float32)
        p[: n // 8, 1] = rng.uniform(-7, -5, n // 8)  # some near the floor
        pos.from_numpy(p)
        sample()
        want, grad = obstacles.sample(p, t)
        assert np.abs(dist.to_numpy() - want).max() < 1e-4
        unit = grad / np.maximum(np.linalg.norm(grad, axis=1, keepdims=True), 1e-12)
        agree = np.sum(normal.to_numpy() * unit, axis=1) > 0.999  # but at ties of the box and the floor
        assert agree.mean() > 0.995, agree.mean()
    # at 1 s the box is half way (x = 0) and turned 180 degrees: its long axis still along x
    d = obstacles.distance(np.array([[0.95, -2, 0], [0, -2, 0.6], [0, -6.5, 0]]), 1.0)
    assert d[0] < 0 and d[1] > 0 and d[2] < 0


def _body_points(cache):
    from cbil_taichi.sim.orientation import rotate_np

    forward = rotate_np(cache.orientations, np.array([1.0, 0.0, 0.0]))
    half = 0.5 * cache.body_lengths[None, :, None]
    return np.stack([cache.positions + half * forward, cache.positions, cache.positions - half * forward], axis=2)


def test_an_obstacle_sweeping_through_the_school_leaves_no_body_inside(tmp_path):
    """Tuna that do nothing but dive onto a sloping floor plane, and a boulder keyed along that floor at the tuna's
    top speed, through them: no head, middle or tail point is inside the boulder or under the floor in any frame
    (the grid, the plane) or inside the boulder on a sample of frames (trimesh's contains)."""
    import trimesh

    from cbil_taichi.config import CageConfig, load_species
    from cbil_taichi.controllers.base import Controller
    from cbil_taichi.shot import FloorSpec, ObstacleSpec, ScheduleSegment, ShotSettings, obstacle_grid, simulate_shot

    class Dive(Controller):  # full speed, nose down as far as the species allows: nothing steers round anything
        name = "dive"

        def act(self, school):
            a = np.zeros((school.num_agents, 3), np.float32)
            a[:, 0], a[:, 2] = 1.0, -1.0
            return a

    species = load_species("tuna")
    rock = trimesh.creation.icosphere(subdivisions=3, radius=1.2)
    rock.export(tmp_path / "boulder.obj")
    speed = species.max_speed
    start = 1.5  # the school is on the floor by then
    keys = ((start, -3.5, -4.2, 0.0, 0.0), (start + 7.0 / speed, 3.5, -4.2, 0.0, 180.0))
    floor = FloorSpec(-5.0, (0.0, 1.0, 0.1))  # a seabed sloping down towards +z
    settings = ShotSettings(out=tmp_path / "x.npz", fish=60, seconds=keys[1][0], fps=15, preroll=0.2,
                            cage=CageConfig(shape="box", width=12, length=5, depth=8), controller="rules",
                            task="alignment", schedule=(ScheduleSegment(0.0, "alignment", "rules"),),
                            obstacles=(ObstacleSpec(tmp_path / "boulder.obj", keys=keys), floor))
    cache, _ = simulate_shot(settings, controller=Dive())
    obstacles, _ = obstacle_grid(settings, settings.cage, species)
    boulder, plane = obstacles.moving[0], obstacles.planes[0]
    points = _body_points(cache)  # [T, N, 3, 3]
    times = np.arange(len(points)) / cache.fps
    centre = np.array([boulder.motion.pose(t)[1] for t in times])
    near = np.linalg.norm(cache.positions - centre[:, None], axis=-1) < 2.0
    assert near[times > start].sum() > 50  # the boulder does go through the school
    assert np.median(plane.sample(cache.positions[-1])[0]) < 1.0  # which lies on the floor
    assert plane.sample(points.reshape(-1, 3))[0].min() > 0.0
    worst = min(boulder.sample(points[k].reshape(-1, 3), t)[0].min() for k, t in enumerate(times))
    assert worst > 0.0, worst
    for k in np.random.default_rng(0).choice(np.flatnonzero(times > start), 6, replace=False):
        moved = rock.copy()
        moved.apply_transform(boulder.motion.matrix(times[k]))
        assert not moved.contains(points[k].reshape(-1, 3)).any(), k


# -- shot files --------------------------------------------------------------------------------------

SHOT = """
[shot]
fish = 12
seconds = 2
fps = 10
preroll = 0

[[schedule]]
start = 0
behaviour = "circling"
controller = "rules"
"""


def test_a_shot_made_with_a_set_reads_it_and_references_it(reef, tmp_path, monkeypatch):
    """A shot file whose path, obstacles (a static rock, a moving cube) and predator come from the set, with a floor
    plane and a keyed mesh, reads; `cbil simulate`'s USD references the set, whose shark is where the predator's
    keys say at the shot's frames."""
    import trimesh
    from pxr import Usd, UsdGeom

    from cbil_taichi.shot import FloorSpec, ObstacleSpec, SetObstacleSpec
    from cbil_taichi.shotfile import load_shot_file

    trimesh.creation.box((1, 1, 1)).export(tmp_path / "crate.obj")
    rock_and_shark = ('\n[obstacles]\nusd = "set.usda"\nprims = ["/World/rock"]\n'
                      '\n[[predator]]\nusd = "set.usda:/World/shark"\nradius = 0.8\n')
    more = ('\n[path]\nusd = "set.usda:/World/path"\nwidth = 2.0\nspeed = 1.2\n'
            '\n[[obstacle]]\nusd = "set.usda:/World/lift"\n'
            '\n[[obstacle]]\nfloor = -8.5\n'
            '\n[[obstacle]]\nmesh = "crate.obj"\nkeys = [[0, 3, -2, 3, 0], [2, 3, -2, -3, 90]]\n')
    (tmp_path / "s.toml").write_text(SHOT + rock_and_shark + more)
    settings = load_shot_file(tmp_path / "s.toml", tmp_path / "x.usda")
    kinds = [SetObstacleSpec, SetObstacleSpec, FloorSpec, ObstacleSpec]
    assert [type(o) for o in settings.obstacles] == kinds and settings.sets == (reef.resolve(),)
    assert settings.obstacles[3].keys[1] == (2.0, 3.0, -2.0, -3.0, 90.0)
    keys = np.array(settings.predators[0].keys)
    assert np.allclose(keys[0], [0, -10, -4, 0]) and np.allclose(keys[-1], [2, 10, -4, 0])
    (path,) = settings.paths
    assert path.width == 2.0 and path.speed == 1.2 and not path.closed and path.source == reef.resolve()
    assert np.allclose(path.points, [[0, -3, 0], [5, -3, 0], [5, -3, -5]])

    # the export of `cbil simulate` (its simulation stubbed: obstacles and predators are simulated above)
    (tmp_path / "s.toml").write_text(SHOT + rock_and_shark)
    frames = 20
    cache = _still_cache(frames, 12, 10.0)
    stub = types.SimpleNamespace(name="stub")
    monkeypatch.setattr("cbil_taichi.shot._simulate", lambda *args, **kwargs: (cache, stub))
    out = tmp_path / "shot" / "reef.usda"
    result = run_cbil("simulate", tmp_path / "s.toml", "--out", out, "--quiet")
    assert result.returncode == 0, result.stderr
    stage = Usd.Stage.Open(str(out))
    assert list(stage.GetRootLayer().customLayerData["cbil"]["sets"]) == ["../set.usda"]
    shark = UsdGeom.Xformable(stage.GetPrimAtPath("/World/set/shark"))
    predator = settings.predators[0].path()
    for frame in (0, 10, 19):  # 10 fps: the set's shark in the shot is where the predator's keys put it
        at = np.array(shark.ComputeLocalToWorldTransform(frame), np.float64)[3, :3]
        assert np.allclose(predator(frame / 10.0)[:3], at, atol=1e-6), frame


def _still_cache(frames: int, fish: int, fps: float):
    """An AnimationCache of ``fish`` fish standing at the origin for ``frames`` frames."""
    from cbil_taichi.cache import AnimationCache

    return AnimationCache(positions=np.zeros((frames, fish, 3), np.float32),
                          orientations=np.tile([1.0, 0, 0, 0], (frames, fish, 1)).astype(np.float32),
                          speeds=np.ones((frames, fish), np.float32), turn_rates=np.zeros((frames, fish), np.float32),
                          ids=np.arange(fish, dtype=np.int32), body_lengths=np.ones(fish, np.float32),
                          colors=np.full((fish, 3), 0.5, np.float32), phase_offsets=np.zeros(fish, np.float32),
                          fps=fps, species="tuna")


def _bad_set_cases(tmp_path):
    write_set(tmp_path / "open.usda", open_mesh=True)
    (tmp_path / "junk.usda").write_text("#usda 1.0\n(\n  this is not usd\n")
    obstacle = '\n[[obstacle]]\nusd = "{}"\n'
    return {
        "missing set": (obstacle.format("nope.usda:/World/rock"), "[[obstacle]] #1 usd: set", "does not exist"),
        "missing prim": (obstacle.format("set.usda:/World/reef"), "[[obstacle]] #1 usd:", "has no prim /World/reef"),
        "wrong type": (obstacle.format("set.usda:/World/path"), "[[obstacle]] #1 usd:",
                       "(type BasisCurves) has no Mesh under it"),
        "not watertight": ('\n[obstacles]\nusd = "open.usda"\n', "[obstacles] usd:", "not watertight"),
        "not usd": (obstacle.format("junk.usda:/World/rock"), "[[obstacle]] #1 usd:", "does not open as USD"),
        "predator not animated": ('\n[[predator]]\nusd = "set.usda:/World/rock"\n', "[[predator]] #1 usd:",
                                  "is not animated"),
        "keys and usd": ('\n[[predator]]\nusd = "set.usda:/World/shark"\nkeys = [[0, 1, 2, 3]]\n', "[[predator]] #1",
                         "keys or usd, not both"),
        "position with usd": (obstacle.format("set.usda:/World/rock") + "position = [0, 0, 0]\n", "[[obstacle]] #1",
                              "position does not apply"),
        "bad obstacle keys": ('\n[[obstacle]]\nmesh = "rock.obj"\nkeys = [[0, 1, 2, 3]]\n', "[[obstacle]] #1 keys",
                              "give rows [time s, x, y, z m, yaw degrees]"),
        "path not a curve": ('\n[path]\nusd = "set.usda:/World/rock"\n', "[[path]] #1 usd:",
                             "is not a BasisCurves"),
        "path points and usd": ('\n[path]\nusd = "set.usda:/World/path"\npoints = [[0, 0, 0], [1, 0, 0]]\n',
                                "[[path]] #1", "points or usd, not both"),
        "floor normal down": ('\n[[obstacle]]\nfloor = -3\nnormal = [0, -1, 0]\n', "[[obstacle]] #1 normal",
                              "pointing up"),
    }


def test_bad_set_fields_get_one_line_exit_2_and_write_nothing(reef, tmp_path):
    import trimesh

    trimesh.creation.box((1, 1, 1)).export(tmp_path / "rock.obj")
    for case, (extra, field, message) in _bad_set_cases(tmp_path).items():
        (tmp_path / "s.toml").write_text(SHOT + extra)
        out = tmp_path / "shot.usda"
        result = run_cbil("simulate", tmp_path / "s.toml", "--out", out)
        assert result.returncode == 2, (case, result.stdout + result.stderr)
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and field in lines[0] and message in lines[0], (case, result.stderr)
        assert not out.exists() and not list(tmp_path.glob("shot*")), case


def test_the_example_set_reads():
    from cbil_taichi.usd_set import read_set_curve, read_set_meshes, read_set_motion

    reef = ROOT / "examples" / "shots" / "reef_set.usda"
    assert reef.stat().st_size < 200_000
    (rock,) = read_set_meshes(f"{reef}:/World/rock")
    line, closed = read_set_curve(f"{reef}:/World/path")
    times, matrices = read_set_motion(f"{reef}:/World/shark")
    assert rock.mesh.is_watertight and rock.motion is None and len(line) > 10 and times[-1] > times[0]
    lo, hi = rock.mesh.bounds  # under the water surface, inside the sea cage
    assert hi[1] < 0 and lo[1] > -9 and np.abs(np.concatenate([lo, hi])[[0, 2, 3, 5]]).max() < 6
