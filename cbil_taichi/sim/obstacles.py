"""Obstacles from artist meshes: a signed distance field on a grid, sampled in numpy and in Taichi kernels.

A mesh (OBJ, STL, PLY, GLB / glTF; :func:`load_obstacle_mesh`) becomes a :class:`SignedDistanceGrid`:
float32 samples [nx, ny, nz] of the signed distance at the voxel centres ``origin + voxel_size * (i, j, k)``,
negative inside an obstacle, over the meshes' bounding box plus a margin. It is built without a
point-to-mesh query per voxel (trimesh's ``proximity.signed_distance`` takes minutes for 64^3 here):

* inside / outside: the winding number along x, by scan conversion. Each triangle's crossing with every
  x-column of voxel centres it covers is counted +-1 by its facing; a cumulative sum along x gives every
  voxel's winding number (overlapping obstacles: their union). A column through an edge or a vertex is
  classified by a symbolic perturbation of the column, the same for every triangle, so it is counted once.
* distance: exact (point-triangle) for the voxels within ``BAND`` voxels of the surface; farther voxels take
  the distance to the exact closest surface point of their nearest band voxel (scipy's Euclidean distance
  transform with its indices): sub-voxel almost everywhere, not only at the surface.

Sampling is trilinear in both worlds (:meth:`SignedDistanceGrid.distance`, :meth:`ObstacleField.distance`);
outside the grid the distance is the boundary value plus the distance to the grid box, so far points stay
positive. Conventions as for the cage (cage.py): metres, +Y up; ``distance`` and its normal, pointing out of
the obstacle into the water, are a clearance like the cage's, so the nearest of every wall and obstacle is
``min(cage.clearance(p), obstacles.distance(p))`` (:meth:`ObstacleField.clearance_with`).

Several obstacles (:class:`ObstacleSet`): every mesh that stays put joins one static grid (their union: one
lookup however many there are); each moving obstacle (rigid motion keyed in time, sim/motion.py) keeps a grid
of its own in its own frame, sampled at the inverse-transformed point (:class:`MovingObstacle`), and a floor
plane is exact (:class:`FloorPlane`). The nearest of them is the obstacles' distance.

Grids are cached by content: ``$CBIL_CACHE_DIR/sdf`` (default ``~/.cache/cbil-taichi/sdf``), one pair in
the project's weights format named by the SHA-256 of the meshes' vertices and faces (after their transform),
the resolution, the margin and :data:`SDF_VERSION`; a corrupt entry is rebuilt, never trusted.
"""

import dataclasses
import hashlib
import os
from pathlib import Path
from typing import Sequence

import numpy as np
import taichi as ti

from ..errors import UserError
from ..weights import read_weights, write_weights
from .motion import RigidMotion

MESH_SUFFIXES = (".obj", ".stl", ".ply", ".glb", ".gltf")
SDF_FORMAT = "cbil-sdf"
SDF_VERSION = 1
"""The build's version: part of the cache key, bumped whenever the build's output changes."""
BAND = 1.75
"""Voxels within this many voxels of the surface get the exact distance (every surface point is within
sqrt(3)/2 of a voxel centre, so the band seeds the whole surface)."""
DEFAULT_RESOLUTION = 64
DEFAULT_MARGIN_VOXELS = 3
_CHUNK = 1 << 20  # triangle-voxel pairs per step: bounds the build's memory (~200 MB)


# -- loading ---------------------------------------------------------------------------------------


def load_obstacle_mesh(path: str | os.PathLike, transform=None):
    """A closed ``trimesh.Trimesh`` from an OBJ, STL, PLY, GLB or glTF file (a scene: its meshes concatenated,
    each with its node transform), then ``transform`` (4x4, world from file) applied; bad input is a one-line
    UserError naming the file and the fix."""
    import trimesh

    path = Path(path)
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise UserError(f"obstacle mesh {path}: unsupported format {path.suffix or '(no extension)'!r}; "
                        f"export it as one of {', '.join(MESH_SUFFIXES)}")
    if not path.is_file():
        raise UserError(f"obstacle mesh {path} not found; check the path")
    try:
        loaded = trimesh.load(str(path), process=False)
        if isinstance(loaded, trimesh.Scene):
            loaded = loaded.to_mesh() if loaded.geometry else trimesh.Trimesh()
    except Exception as exc:  # every loader has its own errors (ValueError, KeyError, struct.error, ...)
        reason = (str(exc).splitlines() or [""])[0][:120]
        raise UserError(f"obstacle mesh {path} cannot be read ({type(exc).__name__}: {reason}); "
                        f"re-export it from your DCC as {path.suffix.lower()[1:].upper()}") from None
    if not isinstance(loaded, trimesh.Trimesh) or len(getattr(loaded, "faces", ())) == 0:
        raise UserError(f"obstacle mesh {path} holds no triangles (a point cloud, lines or an empty scene); "
                        f"export the obstacle's surface as a triangle mesh")
    # geometry only: a textured mesh keeps its UV seams as split vertices, which would open it
    mesh = trimesh.Trimesh(np.asarray(loaded.vertices, float), np.asarray(loaded.faces), process=True)
    if transform is not None:
        t = np.asarray(transform, float)
        if t.shape != (4, 4) or not np.all(np.isfinite(t)):
            raise UserError(f"obstacle mesh {path}: the transform must be a finite 4x4 matrix, got shape {t.shape}")
        mesh.apply_transform(t)
    check_closed(mesh, str(path))
    return mesh


def check_closed(mesh, name: str) -> None:
    """UserError unless every edge of ``mesh`` joins exactly two faces (watertight) and its coordinates are finite."""
    import trimesh

    if len(mesh.faces) == 0:
        raise UserError(f"obstacle mesh {name} holds no triangles; give the obstacle's closed surface")
    if not np.all(np.isfinite(mesh.vertices)):
        raise UserError(f"obstacle mesh {name} has non-finite vertex coordinates; fix or re-export it")
    edges = trimesh.grouping.group_rows(mesh.edges_sorted)
    bad = sum(len(g) for g in edges if len(g) != 2)
    if bad:
        raise UserError(f"obstacle mesh {name} is not watertight ({bad} open or non-manifold edges): close its "
                        f"holes, e.g. in Blender 'Mesh > Clean Up > Fill Holes', or give a closed mesh")


# -- the grid --------------------------------------------------------------------------------------


def sdf_cache_dir() -> Path:
    """Where built grids are cached (the project's ``CBIL_CACHE_DIR`` convention, as for the latent cache)."""
    root = os.environ.get("CBIL_CACHE_DIR")
    return (Path(root) if root else Path.home() / ".cache" / "cbil-taichi") / "sdf"


class SignedDistanceGrid:
    """Signed distance samples [nx, ny, nz] (float32, metres, negative inside) at ``origin + voxel_size * ijk``."""

    def __init__(self, values: np.ndarray, origin, voxel_size: float):
        values = np.ascontiguousarray(values, np.float32)
        if values.ndim != 3 or min(values.shape) < 2:
            raise ValueError(f"a distance grid needs at least 2 samples per axis, got shape {values.shape}")
        self.values = values
        self.origin = np.asarray(origin, np.float64).reshape(3)
        self.voxel_size = float(voxel_size)
        self.from_cache = False

    @property
    def shape(self) -> tuple[int, int, int]:
        """Samples per axis (nx, ny, nz)."""
        return tuple(int(n) for n in self.values.shape)

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi): the box of the sample centres."""
        return self.origin, self.origin + self.voxel_size * (np.array(self.shape) - 1)

    # -------------------------------------------------------------------- building
    @classmethod
    def from_meshes(cls, meshes, resolution: int = DEFAULT_RESOLUTION, margin: float | None = None,
                    cache: bool = True, cache_dir: str | os.PathLike | None = None) -> "SignedDistanceGrid":
        """The grid of one or more closed meshes (their union), ``resolution`` samples along the longest axis
        of their bounding box grown by ``margin`` metres (default: ``DEFAULT_MARGIN_VOXELS`` voxels) on every
        side; read from / written to the cache unless ``cache`` is False."""
        import trimesh

        meshes = [meshes] if isinstance(meshes, trimesh.Trimesh) else list(meshes)
        if not meshes:
            raise UserError("no obstacle meshes given; give at least one, or use ObstacleField.empty()")
        resolution = int(resolution)
        if resolution < 8 + 2 * DEFAULT_MARGIN_VOXELS:
            raise UserError(f"obstacle grid resolution {resolution} is too coarse; give at least "
                            f"{8 + 2 * DEFAULT_MARGIN_VOXELS} samples along the longest axis")
        if margin is not None and not (np.isfinite(margin) and margin >= 0):
            raise UserError(f"obstacle grid margin {margin} must be a distance >= 0 in metres")
        vertices = [np.ascontiguousarray(m.vertices, np.float64) for m in meshes]
        faces = [np.ascontiguousarray(m.faces, np.int64) for m in meshes]
        key = grid_key(vertices, faces, resolution, margin)
        path = Path(cache_dir) if cache_dir is not None else sdf_cache_dir()
        path = path / key
        if cache:
            grid = cls._read_cache(path)
            if grid is not None:
                return grid
        tris = np.concatenate([v[f] for v, f in zip(vertices, faces)])
        origin, voxel_size, shape = grid_layout(tris.reshape(-1, 3), resolution, margin)
        values = build_signed_distance(tris, origin, voxel_size, shape)
        grid = cls(values, origin, voxel_size)
        if cache:
            write_weights(path, {"values": grid.values, "origin": grid.origin,
                                 "voxel_size": np.array(grid.voxel_size)},
                          {"resolution": resolution, "margin": margin, "shape": list(grid.shape),
                           "triangles": int(len(tris))}, format=SDF_FORMAT, version=SDF_VERSION)
        return grid

    @classmethod
    def from_files(cls, paths: Sequence[str | os.PathLike], transforms=None, **kwargs) -> "SignedDistanceGrid":
        """:meth:`from_meshes` of mesh files, each with its optional 4x4 transform (``transforms[i]`` or None)."""
        paths = [paths] if isinstance(paths, (str, os.PathLike)) else list(paths)
        transforms = [None] * len(paths) if transforms is None else list(transforms)
        if len(transforms) != len(paths):
            raise UserError(f"{len(paths)} obstacle meshes but {len(transforms)} transforms; give one per mesh")
        return cls.from_meshes([load_obstacle_mesh(p, t) for p, t in zip(paths, transforms)], **kwargs)

    @classmethod
    def _read_cache(cls, path: Path) -> "SignedDistanceGrid | None":
        if not path.with_suffix(".npz").is_file():
            return None
        try:
            arrays, _ = read_weights(path, format=SDF_FORMAT, version=SDF_VERSION, what="obstacle distance grid",
                                     fix="it is rebuilt")
            grid = cls(arrays["values"], arrays["origin"], float(arrays["voxel_size"]))
        except (UserError, KeyError, ValueError, TypeError):
            return None  # a torn, truncated or foreign entry: rebuilt and overwritten
        if not (np.all(np.isfinite(grid.values)) and np.all(np.isfinite(grid.origin)) and grid.voxel_size > 0):
            return None
        grid.from_cache = True
        return grid

    # -------------------------------------------------------------------- sampling
    def sample(self, points) -> tuple[np.ndarray, np.ndarray]:
        """(signed distance [...], gradient [..., 3]) at world points [..., 3], trilinear in the grid; outside
        it, the boundary value plus the distance to the grid box."""
        p = np.asarray(points, np.float64)
        lead = p.shape[:-1]
        p = p.reshape(-1, 3)
        n = np.array(self.shape)
        g = (p - self.origin) / self.voxel_size
        q = np.clip(g, 0.0, n - 1)
        i0 = np.minimum(np.floor(q).astype(np.int64), n - 2)
        f = q - i0
        v = self.values
        c = np.empty((len(p), 2, 2, 2))
        for dx in (0, 1):
            for dy in (0, 1):
                for dz in (0, 1):
                    c[:, dx, dy, dz] = self.values[i0[:, 0] + dx, i0[:, 1] + dy, i0[:, 2] + dz]
        fx, fy, fz = f[:, 0], f[:, 1], f[:, 2]
        cx = c[:, 0] * (1 - fx)[:, None, None] + c[:, 1] * fx[:, None, None]  # [P, 2, 2] over (y, z)
        cxy = cx[:, 0] * (1 - fy)[:, None] + cx[:, 1] * fy[:, None]          # [P, 2] over z
        value = cxy[:, 0] * (1 - fz) + cxy[:, 1] * fz
        d_dx = c[:, 1] - c[:, 0]
        gx = ((d_dx[:, 0, 0] * (1 - fy) + d_dx[:, 1, 0] * fy) * (1 - fz)
              + (d_dx[:, 0, 1] * (1 - fy) + d_dx[:, 1, 1] * fy) * fz)
        gy = (cx[:, 1, 0] - cx[:, 0, 0]) * (1 - fz) + (cx[:, 1, 1] - cx[:, 0, 1]) * fz
        gz = cxy[:, 1] - cxy[:, 0]
        grad = np.stack([gx, gy, gz], axis=-1) / self.voxel_size
        out = g - q
        out_len = np.linalg.norm(out, axis=-1)
        far = out_len > 0
        clamped = out != 0
        with np.errstate(invalid="ignore", divide="ignore"):
            unit = out / out_len[:, None]
        grad = np.where(clamped & far[:, None], unit, grad)
        dist = value + self.voxel_size * out_len
        return dist.reshape(lead), grad.reshape(lead + (3,))

    def distance(self, points) -> np.ndarray:
        """Signed distance [...] in metres at world points [..., 3] (negative inside an obstacle)."""
        return self.sample(points)[0]

    def gradient(self, points) -> np.ndarray:
        """The distance's gradient [..., 3] (trilinear; not unit length)."""
        return self.sample(points)[1]

    def normal(self, points) -> np.ndarray:
        """Outward unit normal [..., 3] (out of the nearest obstacle; +Y where the gradient vanishes)."""
        return unit_or_up(self.gradient(points))

    def contains(self, points) -> np.ndarray:
        """bool [...]: whether each point [..., 3] is inside an obstacle."""
        return self.distance(points) < 0


def unit_or_up(v: np.ndarray) -> np.ndarray:
    """Rows of ``v`` [..., 3] scaled to unit length; +Y for a zero row."""
    length = np.linalg.norm(v, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = v / length
    return np.where(length > 1e-12, u, np.array([0.0, 1.0, 0.0]))


def grid_key(vertices: list[np.ndarray], faces: list[np.ndarray], resolution: int, margin: float | None) -> str:
    """The cache name of a grid: SHA-256 of every mesh's vertices and faces, resolution, margin, version."""
    h = hashlib.sha256()
    h.update(f"{SDF_FORMAT} v{SDF_VERSION} band {BAND} res {resolution} margin {margin!r} meshes {len(vertices)}"
             .encode())
    for v, f in zip(vertices, faces):
        h.update(f"{v.shape} {f.shape}".encode())
        h.update(np.ascontiguousarray(v, "<f8").tobytes())
        h.update(np.ascontiguousarray(f, "<i8").tobytes())
    return h.hexdigest()[:32]


def grid_layout(points: np.ndarray, resolution: int, margin: float | None) -> tuple[np.ndarray, float, tuple]:
    """(origin, voxel size, shape) of a grid over ``points``' bounding box grown by ``margin``."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    longest = float((hi - lo).max())
    if margin is None:
        voxel = max(longest, 1e-6) / (resolution - 1 - 2 * DEFAULT_MARGIN_VOXELS)
        margin = DEFAULT_MARGIN_VOXELS * voxel
    else:
        voxel = max(longest + 2 * margin, 1e-6) / (resolution - 1)
    extent = hi - lo + 2 * margin
    shape = tuple(int(s) for s in np.maximum(np.ceil(extent / voxel - 1e-9).astype(int) + 1, 2))
    centre = (lo + hi) / 2
    origin = centre - voxel * (np.array(shape) - 1) / 2  # centred: the slack of the rounding on both sides
    return origin, voxel, shape


# -- the build -------------------------------------------------------------------------------------


def build_signed_distance(triangles: np.ndarray, origin, voxel_size: float, shape) -> np.ndarray:
    """Signed distance [nx, ny, nz] float32 (metres) of closed triangles [F, 3, 3] at the voxel centres."""
    from scipy import ndimage

    tri = (np.asarray(triangles, np.float64) - np.asarray(origin, np.float64)) / voxel_size  # voxel units
    inside = winding_numbers(tri, shape) != 0
    dist, closest = band_distance(tri, shape, BAND)
    seeds = dist <= BAND
    if seeds.any():
        # every voxel: the exact closest surface point of its nearest seed
        idx = ndimage.distance_transform_edt(~seeds, return_distances=False, return_indices=True)
        near = closest[idx[0], idx[1], idx[2]]
        centres = np.stack(np.meshgrid(*[np.arange(n) for n in shape], indexing="ij"), axis=-1)
        far = np.linalg.norm(centres - near, axis=-1)
        dist = np.where(seeds, dist, np.maximum(far, BAND))
    return (np.where(inside, -dist, dist) * voxel_size).astype(np.float32)


def _column_pairs(lo: np.ndarray, hi: np.ndarray):
    """(item, cell index [K, D]) for every integer cell in each item's box ``ceil(lo) .. floor(hi)`` [F, D]."""
    a = np.ceil(lo).astype(np.int64)
    b = np.floor(hi).astype(np.int64)
    width = np.maximum(b - a + 1, 0)
    counts = np.prod(width, axis=1)
    item = np.repeat(np.arange(len(lo)), counts)
    local = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    cells = np.empty((len(item), lo.shape[1]), np.int64)
    for d in range(lo.shape[1]):
        w = width[item, d]
        cells[:, d] = a[item, d] + local % w
        local //= w
    return item, cells


def _chunks(counts: np.ndarray):
    """Slices of items whose pair counts sum to about ``_CHUNK`` each."""
    ends = np.cumsum(counts)
    start = 0
    while start < len(counts):
        base = ends[start - 1] if start else 0
        stop = max(int(np.searchsorted(ends, base + _CHUNK, side="right")), start + 1)
        yield slice(start, stop)
        start = stop


def _edge_sign(p: np.ndarray, q: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Side (+1 left, -1 right) of 2D points ``s`` to the lines p -> q, never 0: the edge function is evaluated
    with the edge's endpoints in lexicographic order (the same bits for both triangles of an edge) and a
    point on the line is moved off it by the symbolic perturbation s + (eps, eps^2)."""
    swap = (p[:, 0] > q[:, 0]) | ((p[:, 0] == q[:, 0]) & (p[:, 1] > q[:, 1]))
    a = np.where(swap[:, None], q, p)
    b = np.where(swap[:, None], p, q)
    e = (b[:, 0] - a[:, 0]) * (s[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (s[:, 0] - a[:, 0])
    tie = np.where(b[:, 1] != a[:, 1], -(b[:, 1] - a[:, 1]), b[:, 0] - a[:, 0])
    side = np.sign(np.where(e != 0, e, tie))
    return np.where(swap, -side, side)


def winding_numbers(tri: np.ndarray, shape) -> np.ndarray:
    """Winding number [nx, ny, nz] (int) of the voxel centres (integer points) about triangles [F, 3, 3]
    given in voxel units, counted along +x."""
    nx, ny, nz = shape
    yz = tri[:, :, 1:]
    a, b, c = yz[:, 0], yz[:, 1], yz[:, 2]
    area = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    keep = np.flatnonzero(area != 0)  # edge-on triangles: the perturbed column never meets them
    lo = np.maximum(yz[keep].min(axis=1), 0)
    hi = np.minimum(yz[keep].max(axis=1), np.array([ny - 1, nz - 1]))
    delta = np.zeros((nx + 1) * ny * nz, np.int64)
    counts = np.prod(np.maximum(np.floor(hi).astype(np.int64) - np.ceil(lo).astype(np.int64) + 1, 0), axis=1)
    for part in _chunks(counts):
        item, cells = _column_pairs(lo[part], hi[part])
        t = keep[part][item]
        s = cells.astype(np.float64)
        orient = np.sign(area[t])
        ta, tb, tc = a[t], b[t], c[t]
        sab, sbc, sca = _edge_sign(ta, tb, s), _edge_sign(tb, tc, s), _edge_sign(tc, ta, s)
        hit = (sab == orient) & (sbc == orient) & (sca == orient)
        t, s, ta, tb, tc = t[hit], s[hit], ta[hit], tb[hit], tc[hit]
        cells = cells[hit]

        def edge(p, q):
            return (q[:, 0] - p[:, 0]) * (s[:, 1] - p[:, 1]) - (q[:, 1] - p[:, 1]) * (s[:, 0] - p[:, 0])

        wa, wb, wc = edge(tb, tc), edge(tc, ta), edge(ta, tb)  # barycentric weights times the area
        x = (wa * tri[t, 0, 0] + wb * tri[t, 1, 0] + wc * tri[t, 2, 0]) / area[t]
        i = np.clip(np.ceil(x), 0, nx).astype(np.int64)  # the first voxel centre past the crossing
        # entering a solid along +x crosses a face whose outward normal has x < 0, i.e. area < 0
        flat = (i * ny + cells[:, 0]) * nz + cells[:, 1]
        delta += np.bincount(flat, weights=-np.sign(area[t]), minlength=len(delta)).astype(np.int64)
    return np.cumsum(delta.reshape(nx + 1, ny, nz), axis=0)[:nx]


def closest_on_triangles(a: np.ndarray, b: np.ndarray, c: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The closest point [K, 3] of each triangle (a, b, c) [K, 3] to its point ``p`` [K, 3] (Ericson's
    Real-Time Collision Detection, 5.1.5, vectorised)."""
    ab, ac, ap = b - a, c - a, p - a
    d1 = np.einsum("ij,ij->i", ab, ap)
    d2 = np.einsum("ij,ij->i", ac, ap)
    bp = p - b
    d3 = np.einsum("ij,ij->i", ab, bp)
    d4 = np.einsum("ij,ij->i", ac, bp)
    cp = p - c
    d5 = np.einsum("ij,ij->i", ab, cp)
    d6 = np.einsum("ij,ij->i", ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(invalid="ignore", divide="ignore"):
        denom = va + vb + vc
        v = np.where(denom != 0, vb / denom, 0.0)
        w = np.where(denom != 0, vc / denom, 0.0)
        out = a + ab * v[:, None] + ac * w[:, None]  # inside the face
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        out = np.where(((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0))[:, None], b + (c - b) * t_bc[:, None], out)
        t_ac = d2 / (d2 - d6)
        out = np.where(((vb <= 0) & (d2 >= 0) & (d6 <= 0))[:, None], a + ac * t_ac[:, None], out)
        t_ab = d1 / (d1 - d3)
        out = np.where(((vc <= 0) & (d1 >= 0) & (d3 <= 0))[:, None], a + ab * t_ab[:, None], out)
    out = np.where(((d6 >= 0) & (d5 <= d6))[:, None], c, out)
    out = np.where(((d3 >= 0) & (d4 <= d3))[:, None], b, out)
    out = np.where(((d1 <= 0) & (d2 <= 0))[:, None], a, out)
    return out


def band_distance(tri: np.ndarray, shape, band: float) -> tuple[np.ndarray, np.ndarray]:
    """(unsigned distance [nx, ny, nz], closest surface point [nx, ny, nz, 3]) in voxel units, exact for every
    voxel within ``band`` of the triangles [F, 3, 3] (voxel units), inf elsewhere."""
    n = np.array(shape)
    size = int(np.prod(n))
    dist = np.full(size, np.inf)
    closest = np.zeros((size, 3))
    lo = np.maximum(tri.min(axis=1) - band, 0)
    hi = np.minimum(tri.max(axis=1) + band, n - 1)
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(normal, axis=1, keepdims=True)
    normal = np.where(length > 0, normal / np.where(length > 0, length, 1), 0.0)
    counts = np.prod(np.maximum(np.floor(hi).astype(np.int64) - np.ceil(lo).astype(np.int64) + 1, 0), axis=1)
    for part in _chunks(counts):
        item, cells = _column_pairs(lo[part], hi[part])
        t = np.arange(len(tri))[part][item]
        s = cells.astype(np.float64)
        # the plane first: most of a triangle's box is farther than the band from its plane
        near = np.abs(np.einsum("ij,ij->i", s - tri[t, 0], normal[t])) <= band
        near |= length[t, 0] == 0
        t, s, cells = t[near], s[near], cells[near]
        cp = closest_on_triangles(tri[t, 0], tri[t, 1], tri[t, 2], s)
        d = np.linalg.norm(s - cp, axis=1)
        flat = (cells[:, 0] * n[1] + cells[:, 1]) * n[2] + cells[:, 2]
        np.minimum.at(dist, flat, d)
        best = d == dist[flat]  # ties: any of the equally close points
        closest[flat[best]] = cp[best]
    return dist.reshape(shape), closest.reshape(tuple(shape) + (3,))


# -- several obstacles: static, moving and planes ----------------------------------------------------


@dataclasses.dataclass(frozen=True, eq=False)
class MovingObstacle:
    """A rigid obstacle in motion: its grid in its own frame, placed by ``motion`` (``world = R @ local + T``)."""

    grid: SignedDistanceGrid
    motion: RigidMotion

    def sample(self, points, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(signed distance [...], gradient [..., 3] in the world) at world points [..., 3] at time ``t``."""
        rot, trans = self.motion.pose(t)
        dist, grad = self.grid.sample((np.asarray(points, np.float64) - trans) @ rot)  # R^T (p - T), row-wise
        return dist, grad @ rot.T


@dataclasses.dataclass(frozen=True, eq=False)
class FloorPlane:
    """A plane through ``point`` with the water on the side ``normal`` points to (a seabed: normal +Y)."""

    point: tuple = (0.0, 0.0, 0.0)
    normal: tuple = (0.0, 1.0, 0.0)

    def __post_init__(self):
        n = np.asarray(self.normal, np.float64).reshape(3)
        if not (np.all(np.isfinite(n)) and np.linalg.norm(n) > 1e-9 and np.all(np.isfinite(self.point))):
            raise ValueError("a floor plane needs a finite point and a non-zero normal")
        object.__setattr__(self, "normal", tuple(float(v) for v in n / np.linalg.norm(n)))
        object.__setattr__(self, "point", tuple(float(v) for v in np.asarray(self.point, np.float64).reshape(3)))

    @property
    def offset(self) -> float:
        """``normal . point``: the plane is ``normal . p = offset``."""
        return float(np.dot(self.normal, self.point))

    def sample(self, points, t: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        p = np.asarray(points, np.float64)
        n = np.asarray(self.normal)
        return p @ n - self.offset, np.broadcast_to(n, p.shape).copy()


class ObstacleSet:
    """Every obstacle of a shot, sampled in numpy at a time: one static grid (the union of every mesh that does
    not move: one lookup however many meshes), one grid per moving obstacle (each in its own frame, moved
    rigidly: a grid is never rebuilt), and floor planes. The nearest of them wins, as for walls."""

    def __init__(self, static: SignedDistanceGrid | None = None, moving=(), planes=()):
        self.static = static
        self.moving = tuple(moving)
        self.planes = tuple(planes)

    @property
    def empty(self) -> bool:
        return self.static is None and not self.moving and not self.planes

    def sample(self, points, t: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """(signed distance [...], gradient [..., 3]) of the nearest obstacle at world points [..., 3] at time
        ``t`` seconds; ``ObstacleField.FAR`` and +Y with none."""
        p = np.asarray(points, np.float64)
        dist = np.full(p.shape[:-1], ObstacleField.FAR)
        grad = np.broadcast_to(np.array([0.0, 1.0, 0.0]), p.shape).copy()
        parts = ([self.static] if self.static is not None else []) + list(self.moving) + list(self.planes)
        for part in parts:
            d, g = part.sample(p) if isinstance(part, SignedDistanceGrid) else part.sample(p, t)
            nearer = d < dist
            dist = np.where(nearer, d, dist)
            grad = np.where(nearer[..., None], g, grad)
        return dist, grad

    def distance(self, points, t: float = 0.0) -> np.ndarray:
        """Signed distance [...] to the nearest obstacle at time ``t`` (negative inside one)."""
        return self.sample(points, t)[0]

    def contains(self, points, t: float = 0.0) -> np.ndarray:
        """bool [...]: whether each point is inside an obstacle at time ``t``."""
        return self.distance(points, t) < 0


# -- Taichi ----------------------------------------------------------------------------------------


@ti.data_oriented
class _GridSampler:
    """One grid in a Taichi field: ``sample(p)`` is the trilinear distance and unit normal at a point of the
    grid's own frame (:meth:`SignedDistanceGrid.sample`'s twin)."""

    def __init__(self, grid: SignedDistanceGrid):
        self.shape = grid.shape
        self.origin = tuple(float(x) for x in grid.origin)
        self.voxel_size = float(grid.voxel_size)
        self.values = ti.field(ti.f32, shape=grid.shape)
        self.values.from_numpy(grid.values)

    @ti.func
    def sample(self, p):
        h = ti.static(self.voxel_size)
        o = ti.Vector(ti.static(self.origin))
        top = ti.Vector([ti.static(self.shape[0] - 1.0), ti.static(self.shape[1] - 1.0),
                         ti.static(self.shape[2] - 1.0)])
        g = (p - o) / h
        q = ti.min(ti.max(g, 0.0), top)
        i0 = ti.min(ti.cast(ti.floor(q), ti.i32), ti.cast(top, ti.i32) - 1)
        f = q - ti.cast(i0, ti.f32)
        c000 = self.values[i0[0], i0[1], i0[2]]
        c001 = self.values[i0[0], i0[1], i0[2] + 1]
        c010 = self.values[i0[0], i0[1] + 1, i0[2]]
        c011 = self.values[i0[0], i0[1] + 1, i0[2] + 1]
        c100 = self.values[i0[0] + 1, i0[1], i0[2]]
        c101 = self.values[i0[0] + 1, i0[1], i0[2] + 1]
        c110 = self.values[i0[0] + 1, i0[1] + 1, i0[2]]
        c111 = self.values[i0[0] + 1, i0[1] + 1, i0[2] + 1]
        fx, fy, fz = f[0], f[1], f[2]
        x00 = c000 * (1 - fx) + c100 * fx
        x01 = c001 * (1 - fx) + c101 * fx
        x10 = c010 * (1 - fx) + c110 * fx
        x11 = c011 * (1 - fx) + c111 * fx
        xy0 = x00 * (1 - fy) + x10 * fy
        xy1 = x01 * (1 - fy) + x11 * fy
        value = xy0 * (1 - fz) + xy1 * fz
        gx = (((c100 - c000) * (1 - fy) + (c110 - c010) * fy) * (1 - fz)
              + ((c101 - c001) * (1 - fy) + (c111 - c011) * fy) * fz)
        gy = (x10 - x00) * (1 - fz) + (x11 - x01) * fz
        gz = xy1 - xy0
        grad = ti.Vector([gx, gy, gz]) / h
        out = g - q
        out_len = out.norm()
        if out_len > 0:
            for k in ti.static(range(3)):
                if out[k] != 0:
                    grad[k] = out[k] / out_len
        dist = value + h * out_len
        normal = ti.Vector([0.0, 1.0, 0.0])
        length = grad.norm()
        if length > 1e-12:
            normal = grad / length
        return dist, normal


@ti.data_oriented
class ObstacleField:
    """An :class:`ObstacleSet` (or one :class:`SignedDistanceGrid`) in Taichi fields, sampled by ``@ti.func`` s;
    ``ObstacleField.empty()`` (no obstacles) compiles its functions down to constants (nothing sampled, no
    field allocated), and a set without moving obstacles compiles to the one static grid lookup it always was.

    Moving obstacles: each pose (R, T) sits in a small field [moving, 12] that :meth:`set_time` rewrites from
    the keys (``School.step`` calls :meth:`advance` before each step, so the pose is the step's end time); a
    point is sampled in the obstacle's own grid at ``R^T (p - T)`` and the normal turned back by ``R``. The clock
    starts at ``start_time`` (a shot's -preroll: time 0 is the first frame)."""

    FAR = 1e6
    """The distance ``distance`` returns with no obstacles."""

    def __init__(self, obstacles: "ObstacleSet | SignedDistanceGrid | None", start_time: float = 0.0):
        if isinstance(obstacles, SignedDistanceGrid):
            obstacles = ObstacleSet(obstacles)
        self.obstacles = obstacles if obstacles is not None else ObstacleSet()
        self.grid = self.obstacles.static
        self.active = not self.obstacles.empty
        self.has_static = self.grid is not None
        self._static = _GridSampler(self.grid) if self.has_static else None
        self._moving = [_GridSampler(m.grid) for m in self.obstacles.moving]
        self.num_moving = len(self._moving)
        self.moving = self.num_moving > 0
        self.planes = tuple((tuple(p.normal), p.offset) for p in self.obstacles.planes)
        self.poses = ti.field(ti.f32, shape=(self.num_moving, 12)) if self.moving else None
        self.time = float(start_time)
        self.set_time(self.time)

    @classmethod
    def empty(cls) -> "ObstacleField":
        """No obstacles: ``distance`` is ``FAR`` everywhere."""
        return cls(None)

    def set_time(self, t: float) -> None:
        """Place every moving obstacle at its pose at ``t`` seconds."""
        self.time = float(t)
        if self.moving:
            rows = []
            for m in self.obstacles.moving:
                rot, trans = m.motion.pose(self.time)
                rows.append(np.concatenate([rot.reshape(9), trans]))
            self.poses.from_numpy(np.asarray(rows, np.float32))

    def advance(self, dt: float) -> None:
        """The clock moved on by ``dt`` seconds (a simulation step)."""
        self.set_time(self.time + dt)

    def sample(self, points) -> tuple[np.ndarray, np.ndarray]:
        """numpy: (distance, gradient) at world points now (:meth:`ObstacleSet.sample` at this field's time)."""
        return self.obstacles.sample(points, self.time)

    @ti.func
    def distance(self, p):
        """Signed distance to the nearest obstacle (negative inside) and its outward unit normal."""
        dist = ti.cast(self.FAR, ti.f32)
        normal = ti.Vector([0.0, 1.0, 0.0])
        if ti.static(self.has_static):
            d0, n0 = self._static.sample(p)
            dist = d0
            normal = n0
        for k in ti.static(range(self.num_moving)):
            rot = ti.Matrix([[self.poses[k, 0], self.poses[k, 1], self.poses[k, 2]],
                             [self.poses[k, 3], self.poses[k, 4], self.poses[k, 5]],
                             [self.poses[k, 6], self.poses[k, 7], self.poses[k, 8]]])
            trans = ti.Vector([self.poses[k, 9], self.poses[k, 10], self.poses[k, 11]])
            d, n = self._moving[k].sample(rot.transpose() @ (p - trans))
            if d < dist:
                dist = d
                normal = rot @ n
        for k in ti.static(range(len(self.planes))):
            n = ti.Vector(ti.static(self.planes[k][0]))
            d = n.dot(p) - ti.static(self.planes[k][1])
            if d < dist:
                dist = d
                normal = n
        return dist, normal

    @ti.func
    def clearance_with(self, cage: ti.template(), p):
        """The nearest of the cage's walls and every obstacle: (clearance, unit normal towards the water)."""
        dist, normal = cage.clearance(p)
        if ti.static(self.active):
            d_obs, n_obs = self.distance(p)
            if d_obs < dist:
                dist = d_obs
                normal = n_obs
        return dist, normal

    @ti.func
    def push_out(self, p, margin):
        """``p`` moved along the normal to at least ``margin`` outside every obstacle (one step: exact near
        flat surfaces, closer at edges and corners)."""
        q = p
        if ti.static(self.active):
            d, n = self.distance(p)
            if d < margin:
                q = p + (margin - d) * n
        return q

    @ti.func
    def avoidance(self, p, look):
        """Outward push from the nearest obstacle closer than ``look``, growing quadratically as it nears
        (the cage's avoidance rule)."""
        push = ti.Vector([0.0, 0.0, 0.0])
        if ti.static(self.active):
            d, n = self.distance(p)
            if d < look:
                w = 1.0 - ti.max(d, 0.0) / look
                push = n * w * w
        return push
