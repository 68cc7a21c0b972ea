"""Obstacles from meshes: the signed distance grid against analytic distances, numpy against Taichi, the
cache, and every bad input's one-line error."""

import numpy as np
import pytest
import taichi as ti
import trimesh

from cbil_taichi.config import CageConfig
from cbil_taichi.errors import UserError
from cbil_taichi.sim import obstacles
from cbil_taichi.sim.cage import CageGeometry
from cbil_taichi.sim.obstacles import ObstacleField, SignedDistanceGrid, load_obstacle_mesh


def _cube_sdf(p, half=0.5):
    q = np.abs(p) - half
    return np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(axis=-1), 0)


@pytest.fixture(scope="module")
def sphere_grid():
    return SignedDistanceGrid.from_meshes(trimesh.creation.icosphere(subdivisions=4), resolution=48, cache=False)


@pytest.fixture(scope="module")
def cube_grid():
    return SignedDistanceGrid.from_meshes(trimesh.creation.box((1.0, 1.0, 1.0)), resolution=48, cache=False)


def _points(grid, n=20000, seed=0):
    lo, hi = grid.bounds
    return np.random.default_rng(seed).uniform(lo, hi, (n, 3))


def test_sphere_distance_within_half_a_voxel_and_the_sign_right(sphere_grid):
    p = _points(sphere_grid)
    d = sphere_grid.distance(p)
    exact = np.linalg.norm(p, axis=1) - 1.0
    err = np.abs(d - exact) / sphere_grid.voxel_size
    near = np.abs(exact) < sphere_grid.voxel_size
    # the icosphere's flat facets lie up to 0.0012 m inside the unit sphere: 0.03 voxel here
    assert err[near].max() < 0.25, err[near].max()
    assert err.max() < 0.5, err.max()
    far = ~near
    assert np.all(np.sign(d[far]) == np.sign(exact[far]))
    assert sphere_grid.values.dtype == np.float32 and sphere_grid.shape == (48, 48, 48)


def test_cube_distance_within_half_a_voxel_and_the_sign_right(cube_grid):
    p = _points(cube_grid, seed=1)
    d = cube_grid.distance(p)
    exact = _cube_sdf(p)
    err = np.abs(d - exact) / cube_grid.voxel_size
    near = np.abs(exact) < cube_grid.voxel_size
    assert err[near].max() < 0.3, err[near].max()
    assert err.max() < 0.5, err.max()
    assert np.all(np.sign(d[~near]) == np.sign(exact[~near]))
    assert np.array_equal(cube_grid.contains(p[~near]), exact[~near] < 0)


def test_cube_on_voxel_centres_exact_at_the_surface():
    # faces through voxel centres exactly: the symbolic perturbation counts each column once
    grid = SignedDistanceGrid.from_meshes(trimesh.creation.box((1.0, 1.0, 1.0)), resolution=21, margin=0.5,
                                          cache=False)
    assert grid.voxel_size == pytest.approx(0.1)
    lo, _ = grid.bounds
    centres = lo + grid.voxel_size * np.stack(np.meshgrid(*[np.arange(n) for n in grid.shape], indexing="ij"), -1)
    exact = _cube_sdf(centres)
    assert np.abs(grid.values - exact).max() < 1e-5
    assert np.all((grid.values < 0) == (exact < -1e-9))


def test_normals_point_outward(sphere_grid, cube_grid):
    p = _points(sphere_grid, seed=2)
    r = np.linalg.norm(p, axis=1)
    keep = (r > 0.3) & (np.abs(r - 1) < 0.6)
    cos = np.sum(sphere_grid.normal(p[keep]) * (p[keep] / r[keep, None]), axis=1)
    assert cos.min() > 0.9 and np.median(cos) > 0.995, (cos.min(), np.median(cos))
    # the cube: the analytic outward normal, away from its edges and its interior's diagonal planes
    p = _points(cube_grid, seed=3)
    q = np.abs(p) - 0.5
    top2 = np.sort(q, axis=1)
    axis = np.argmax(q, axis=1)
    away = (top2[:, 2] - top2[:, 1] > 0.15) & (np.abs(_cube_sdf(p)) < 0.5)
    n = cube_grid.normal(p[away])
    want = np.zeros_like(n)
    want[np.arange(len(n)), axis[away]] = np.sign(p[away, axis[away]])
    assert np.sum(n * want, axis=1).min() > 0.9


def test_far_points_are_positive_and_grow(sphere_grid):
    _, hi = sphere_grid.bounds
    p = np.array([[hi[0] + 1.0, 0.0, 0.0], [hi[0] + 3.0, 0.0, 0.0], [0.0, 50.0, 0.0]])
    d = sphere_grid.distance(p)
    assert np.allclose(d, np.linalg.norm(p, axis=1) - 1.0, atol=0.02)
    assert np.allclose(sphere_grid.normal(p[:2]), [1, 0, 0], atol=1e-6)


def test_taichi_sampling_matches_numpy_and_joins_the_cage(sphere_grid):
    field = ObstacleField(sphere_grid)
    empty = ObstacleField.empty()
    cage = CageGeometry(CageConfig(shape="box", width=3.0, length=3.0, depth=3.0))
    n = 4096
    pos = ti.Vector.field(3, ti.f32, n)
    dist = ti.field(ti.f32, n)
    normal = ti.Vector.field(3, ti.f32, n)
    clear = ti.field(ti.f32, n)

    @ti.kernel
    def sample(f: ti.template()):
        for i in pos:
            d, nrm = f.distance(pos[i])
            dist[i] = d
            normal[i] = nrm
            c, _ = f.clearance_with(cage, pos[i])
            clear[i] = c

    lo, hi = sphere_grid.bounds
    p = np.random.default_rng(4).uniform(lo - 1.0, hi + 1.0, (n, 3)).astype(np.float32)
    pos.from_numpy(p)
    sample(field)
    d_np = sphere_grid.distance(p)
    assert np.abs(dist.to_numpy() - d_np).max() < 1e-5
    assert np.abs(normal.to_numpy() - sphere_grid.normal(p)).max() < 1e-3
    wall = np.minimum(cage.config.side_clearance(p), np.minimum(-p[:, 1], p[:, 1] + 3.0))
    assert np.allclose(clear.to_numpy(), np.minimum(wall, d_np), atol=1e-5)
    sample(empty)
    assert np.all(dist.to_numpy() == ObstacleField.FAR)
    assert np.allclose(clear.to_numpy(), wall, atol=1e-5)


def test_cache_hit_returns_the_same_grid_without_building(tmp_path, monkeypatch):
    mesh = trimesh.creation.icosphere(subdivisions=2)
    first = SignedDistanceGrid.from_meshes(mesh, resolution=24, cache_dir=tmp_path)
    assert not first.from_cache and len(list(tmp_path.glob("*.npz"))) == 1

    def no_build(*args, **kwargs):
        raise AssertionError("rebuilt on a cache hit")

    with monkeypatch.context() as m:
        m.setattr(obstacles, "build_signed_distance", no_build)
        again = SignedDistanceGrid.from_meshes(mesh, resolution=24, cache_dir=tmp_path)
        assert again.from_cache
        assert np.array_equal(again.values, first.values) and np.array_equal(again.origin, first.origin)
        with pytest.raises(AssertionError):  # another resolution is another entry
            SignedDistanceGrid.from_meshes(mesh, resolution=25, cache_dir=tmp_path)
    # a corrupt entry is rebuilt, not trusted
    npz = next(tmp_path.glob("*.npz"))
    npz.write_bytes(npz.read_bytes()[:100])
    rebuilt = SignedDistanceGrid.from_meshes(mesh, resolution=24, cache_dir=tmp_path)
    assert not rebuilt.from_cache and np.array_equal(rebuilt.values, first.values)
    assert SignedDistanceGrid.from_meshes(mesh, resolution=24, cache_dir=tmp_path).from_cache


def test_cache_dir_follows_cbil_cache_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("CBIL_CACHE_DIR", str(tmp_path))
    assert obstacles.sdf_cache_dir() == tmp_path / "sdf"


def test_a_transform_moves_the_field(tmp_path):
    path = tmp_path / "ball.stl"
    trimesh.creation.icosphere(subdivisions=2, radius=0.5).export(path)
    move = np.eye(4)
    move[:3, 3] = [2.0, -3.0, 1.0]
    grid = SignedDistanceGrid.from_files([path], transforms=[move], resolution=24, cache=False)
    assert grid.contains(np.array([2.0, -3.0, 1.0]))
    assert not grid.contains(np.zeros(3))
    assert grid.distance(np.array([2.0, -2.0, 1.0])) == pytest.approx(0.5, abs=grid.voxel_size / 2)


def test_a_scene_is_concatenated_with_its_node_transforms(tmp_path):
    scene = trimesh.Scene()
    shift = np.eye(4)
    shift[:3, 3] = [0.0, -2.0, 0.0]
    scene.add_geometry(trimesh.creation.box((1.0, 1.0, 1.0)), transform=shift)
    scene.add_geometry(trimesh.creation.icosphere(subdivisions=1, radius=0.3))
    path = tmp_path / "rocks.glb"
    scene.export(path)
    mesh = load_obstacle_mesh(path)
    assert mesh.is_watertight
    assert mesh.bounds[0, 1] == pytest.approx(-2.5)
    assert mesh.bounds[1, 1] == pytest.approx(0.3, abs=1e-3)


def _one_line_error(call, *words):
    with pytest.raises(UserError) as info:
        call()
    text = str(info.value)
    assert "\n" not in text
    for w in words:
        assert w in text, text
    return text


def test_bad_inputs_are_one_line_errors(tmp_path):
    _one_line_error(lambda: load_obstacle_mesh(tmp_path / "missing.obj"), "missing.obj", "not found")
    (tmp_path / "rock.fbx").write_text("x")
    _one_line_error(lambda: load_obstacle_mesh(tmp_path / "rock.fbx"), "rock.fbx", "unsupported", ".obj")
    (tmp_path / "garbage.glb").write_bytes(b"\x00\x01 not a glb at all")
    _one_line_error(lambda: load_obstacle_mesh(tmp_path / "garbage.glb"), "garbage.glb", "cannot be read")
    (tmp_path / "empty.obj").write_text("# nothing\n")
    _one_line_error(lambda: load_obstacle_mesh(tmp_path / "empty.obj"), "empty.obj", "no triangles")
    ball = trimesh.creation.icosphere(subdivisions=2)
    holed = trimesh.Trimesh(ball.vertices, ball.faces[3:], process=False)
    holed.export(tmp_path / "holed.ply")
    _one_line_error(lambda: load_obstacle_mesh(tmp_path / "holed.ply"), "holed.ply", "not watertight",
                    "Fill Holes")
    _one_line_error(lambda: load_obstacle_mesh(tmp_path / "holed.ply", transform=np.eye(3)), "4x4")
    _one_line_error(lambda: SignedDistanceGrid.from_meshes([]), "no obstacle meshes")
    _one_line_error(lambda: SignedDistanceGrid.from_meshes(ball, resolution=4, cache=False), "too coarse")
