"""Obstacle distance grids: the build of a 10k-triangle mesh at 32^3, 64^3 and 96^3, against trimesh's exact
``proximity.signed_distance`` on a sample of the same grid's voxel centres extrapolated to the whole grid (the
peer, same run; it needs rtree), and the sampling rate of the grid in numpy and in a Taichi kernel.

    python benchmarks/bench_obstacles.py [--sample 2000] [--points 1000000] [--seconds 2]
"""

import argparse
import time

import numpy as np
import trimesh

from cbil_taichi.runtime import init_taichi
from cbil_taichi.sim.obstacles import ObstacleField, SignedDistanceGrid
from machine import cpu_description
from timing import calls_per_second


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sample", type=int, default=2000, help="voxel centres given to trimesh's exact query")
    ap.add_argument("--points", type=int, default=1_000_000, help="points per sampling call")
    ap.add_argument("--seconds", type=float, default=2.0)
    args = ap.parse_args()
    print(cpu_description())
    # a rock: a UV sphere of 10,000 triangles with bumps (concave between them), about as tall as wide
    mesh = trimesh.creation.uv_sphere(radius=1.0, count=[51, 50])
    v = mesh.vertices
    bumps = 1.0 + 0.15 * np.sin(5 * v[:, 0]) * np.sin(4 * v[:, 1] + 1) * np.sin(3 * v[:, 2] + 2)
    mesh = trimesh.Trimesh(v * bumps[:, None] * [1.0, 0.8, 1.2], mesh.faces)
    print(f"mesh: a bumpy rock, {len(mesh.faces)} triangles, watertight {mesh.is_watertight}")
    try:
        import rtree  # noqa: F401  (trimesh's proximity queries need it)
        peer = True
    except ImportError:
        peer = False
        print("rtree not installed: no trimesh peer (pip install rtree)")
    rng = np.random.default_rng(0)
    rows = []
    grids = {}
    for res in (32, 64, 96):
        SignedDistanceGrid.from_meshes(mesh, resolution=res, cache=False)  # warm-up (allocations, imports)
        t0 = time.perf_counter()
        grid = SignedDistanceGrid.from_meshes(mesh, resolution=res, cache=False)
        build = time.perf_counter() - t0
        grids[res] = grid
        voxels = int(np.prod(grid.shape))
        row = [f"{res}", "x".join(map(str, grid.shape)), f"{build:.2f}"]
        if peer:
            idx = rng.integers(0, voxels, args.sample)
            ijk = np.stack(np.unravel_index(idx, grid.shape), axis=-1)
            centres = grid.origin + grid.voxel_size * ijk
            t0 = time.perf_counter()
            exact = -trimesh.proximity.signed_distance(mesh, centres)  # trimesh: positive inside
            t_peer = (time.perf_counter() - t0) / args.sample * voxels
            ours = grid.values.reshape(-1)[idx]
            err = np.abs(ours - exact) / grid.voxel_size
            sign_ok = np.mean((ours < 0) == (exact < 0))
            row += [f"{t_peer:.0f}", f"{t_peer / build:.0f}", f"{err.max():.3f}", f"{100 * sign_ok:.2f}"]
        rows.append(row)
    head = ["res", "grid", "build s"] + (["trimesh exact s (extrap.)", "ratio", "max |err| vox", "sign %"]
                                         if peer else [])
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for row in rows:
        print("| " + " | ".join(row) + " |")

    grid = grids[64]
    lo, hi = grid.bounds
    pts = rng.uniform(lo, hi, (args.points, 3)).astype(np.float32)
    numpy_rate = calls_per_second(lambda: grid.sample(pts), args.seconds) * args.points
    init_taichi()
    import taichi as ti

    field = ObstacleField(grid)
    pos = ti.Vector.field(3, ti.f32, args.points)
    dist = ti.field(ti.f32, args.points)
    normal = ti.Vector.field(3, ti.f32, args.points)
    pos.from_numpy(pts)

    @ti.kernel
    def sample():
        for i in pos:
            d, n = field.distance(pos[i])
            dist[i] = d
            normal[i] = n

    def taichi_call():
        sample()
        ti.sync()

    taichi_rate = calls_per_second(taichi_call, args.seconds) * args.points
    print(f"sampling distance + normal at 64^3, {args.points} points a call: numpy {numpy_rate / 1e6:.2f} M points/s, "
          f"Taichi ({ti.lang.impl.current_cfg().arch.name}) {taichi_rate / 1e6:.1f} M points/s "
          f"({taichi_rate / numpy_rate:.0f}x)")


if __name__ == "__main__":
    main()
