"""An artist's set read from USD (laid out in Blender, Houdini, ...): obstacle meshes (UsdGeom.Mesh), a path
(UsdGeom.BasisCurves) and animated Xforms, in simulation metres and seconds.

Set to simulation (:func:`set_to_simulation`): the set's origin is the simulation's origin (the cage's centre
at the water surface), its ``metersPerUnit`` scales it to metres and its ``upAxis`` turns it to +Y up: a Y-up
set maps ``(x, y, z) * m -> (x, y, z)``, a Z-up set ``(x, y, z) * m -> (x, z, -y)`` (a Z-up set in centimetres:
``(x, y, z) * 0.01 -> (x, z, -y)``). That is the inverse of the turn a USD importer applies to the exported
shot (Y up, metres; exporters/usd.py) when it brings it into a Z-up scene, so the shot lines up with the set;
the shot also references the set under ``/World/set`` with this transform (``exporters.usd.reference_sets``).
Time: seconds = (time code - the set's startTimeCode) / its timeCodesPerSecond, so the set's first frame is the
shot's first frame.

A prim is named as ``"set.usda:/World/rock"`` (the file relative to the shot file). Every bad input (a file
that does not exist or does not open, a prim path that does not exist, a prim of the wrong type, a mesh that is
not watertight, a curve basis not evaluated here) is a one-line UserError that starts with the field it came
from. numpy, pxr and trimesh; no Taichi.
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np

from .errors import UserError

SET_SUFFIXES = (".usda", ".usdc", ".usd", ".usdz")
CURVE_SAMPLES_PER_SEGMENT = 16
"""Polyline points per cubic segment of a path."""
MAX_MOTION_SAMPLES = 100_000
_SPEC = re.compile(r"^(?P<file>.+?\.usd[acz]?)(?::(?P<prim>/.*))?$", re.IGNORECASE)


def set_to_simulation(up_axis: str, meters_per_unit: float) -> np.ndarray:
    """The 4x4 matrix (column vectors) from a set's coordinates to simulation metres, Y up."""
    m = np.eye(4)
    if up_axis == "Z":
        m[:3, :3] = [[1, 0, 0], [0, 0, 1], [0, -1, 0]]  # (x, y, z) -> (x, z, -y)
    elif up_axis != "Y":
        raise ValueError(f"up axis {up_axis!r}: USD stages are Y or Z up")
    m[:3, :3] *= float(meters_per_unit)
    return m


@dataclasses.dataclass(frozen=True)
class SetInfo:
    """A set file's stage metadata, as the exporter needs it to reference the set."""

    path: Path
    up_axis: str = "Y"
    meters_per_unit: float = 0.01
    time_codes_per_second: float = 24.0
    start_time_code: float = 0.0
    """The set's first frame (its startTimeCode; 0 when it has none): 0 s of the shot."""
    has_start: bool = False
    default_prim: str = ""
    root_prims: tuple = ()

    @property
    def to_simulation(self) -> np.ndarray:
        """4x4 set -> simulation matrix (column vectors), :func:`set_to_simulation`."""
        return set_to_simulation(self.up_axis, self.meters_per_unit)

    def seconds(self, time_code) -> np.ndarray:
        """Seconds from the set's first frame of time codes."""
        return (np.asarray(time_code, np.float64) - self.start_time_code) / self.time_codes_per_second


def split_spec(spec, base: Path | None, field: str) -> tuple[Path, str | None]:
    """(set file, prim path or None) of ``"set.usda:/World/rock"`` or ``"set.usda"``, the file against ``base``."""
    match = _SPEC.match(spec) if isinstance(spec, str) else None
    if match is None:
        raise UserError(f"{field} = {spec!r}: give a USD file and a prim, e.g. \"set.usda:/World/rock\" "
                        f"(a {', '.join(SET_SUFFIXES)} file)")
    path = Path(match["file"])
    if base is not None and not path.is_absolute():
        path = base / path
    return path.resolve(), match["prim"]


_STAGES: dict = {}


def open_set(path: Path, field: str):
    """(Usd.Stage, SetInfo) of the set file at ``path`` (opened once per file and modification time)."""
    from pxr import Usd, UsdGeom

    if not path.is_file():
        raise UserError(f"{field}: set {path} does not exist; check the path (relative to the shot file)")
    key = (str(path), path.stat().st_mtime_ns)
    if key not in _STAGES:
        try:
            stage = Usd.Stage.Open(str(path), Usd.Stage.LoadAll)
        except Exception as exc:  # pxr raises Tf.ErrorException with a multi-line report
            reason = (str(exc).strip().splitlines() or [""])[-1].strip()[:120]
            raise UserError(f"{field}: set {path} does not open as USD ({reason}); re-export it") from None
        if stage is None:
            raise UserError(f"{field}: set {path} does not open as USD; re-export it")
        root = stage.GetRootLayer()
        info = SetInfo(path=path, up_axis=str(UsdGeom.GetStageUpAxis(stage)),
                       meters_per_unit=float(UsdGeom.GetStageMetersPerUnit(stage)),
                       time_codes_per_second=float(stage.GetTimeCodesPerSecond()),
                       start_time_code=float(stage.GetStartTimeCode()) if root.HasStartTimeCode() else 0.0,
                       has_start=bool(root.HasStartTimeCode()),
                       default_prim=str(root.defaultPrim),
                       root_prims=tuple(str(p.GetName()) for p in stage.GetPseudoRoot().GetChildren()))
        if info.meters_per_unit <= 0 or not np.isfinite(info.meters_per_unit):
            raise UserError(f"{field}: set {path} has metersPerUnit = {info.meters_per_unit}; give a positive unit")
        _STAGES.clear()  # one set at a time is the common case; no stage lingers
        _STAGES[key] = (stage, info)
    return _STAGES[key]


def set_info(path: Path) -> SetInfo:
    """The SetInfo of a set file (for the exporter)."""
    return open_set(Path(path), f"set {path}")[1]


def _prim(stage, path: Path, prim_path: str, field: str):
    from pxr import Sdf

    if not Sdf.Path.IsValidPathString(prim_path) or not Sdf.Path(prim_path).IsAbsolutePath():
        raise UserError(f"{field}: {prim_path!r} is not a prim path; give one such as /World/rock")
    prim = stage.GetPrimAtPath(prim_path)
    if not prim or not prim.IsValid():
        roots = ", ".join(f"/{p.GetName()}" for p in stage.GetPseudoRoot().GetChildren()) or "none"
        raise UserError(f"{field}: set {path.name} has no prim {prim_path} (its root prims: {roots}); check the path")
    return prim


def _kind(prim) -> str:
    return f"type {prim.GetTypeName()}" if prim.GetTypeName() else "no type"


def _world(prim, time, info: SetInfo) -> np.ndarray:
    """4x4 local -> simulation matrix of ``prim`` at USD time ``time`` (column vectors)."""
    from pxr import UsdGeom

    m = np.array(UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(time), np.float64).T if \
        prim.IsA(UsdGeom.Xformable) else np.eye(4)
    return info.to_simulation @ m


def _first_time(info: SetInfo):
    """The USD time the set is read at: its first frame, or (none authored) its earliest time sample."""
    from pxr import Usd

    return Usd.TimeCode(info.start_time_code) if info.has_start else Usd.TimeCode.EarliestTime()


def _motion_time_codes(prim) -> list[float]:
    """Time codes at which ``prim``'s local-to-world transform is authored (its and its ancestors' xformOps),
    with every whole frame between the first and the last."""
    from pxr import UsdGeom

    times = set()
    p = prim
    while p and not p.IsPseudoRoot():
        if p.IsA(UsdGeom.Xformable):
            xf = UsdGeom.Xformable(p)
            times.update(xf.GetTimeSamples())
            times.update(xf.GetXformOpOrderAttr().GetTimeSamples())
        p = p.GetParent()
    if len(times) < 2:
        return sorted(times)
    lo, hi = min(times), max(times)
    frames = np.arange(np.ceil(lo), np.floor(hi) + 1)
    if len(frames) > MAX_MOTION_SAMPLES:
        frames = np.linspace(lo, hi, MAX_MOTION_SAMPLES)
    return sorted(times | set(float(f) for f in frames))


def _rigid_motion(prim, info: SetInfo, field: str, base: np.ndarray | None = None):
    """The prim's motion in the simulation as a RigidMotion of ``world(t) @ inverse(base)`` (``base``: the
    frame the obstacle's grid is built in; None: the identity, the prim's own frame), or None when static."""
    from .sim.motion import RigidMotion

    codes = _motion_time_codes(prim)
    if len(codes) < 2:
        return None
    matrices = np.array([_world(prim, t, info) for t in codes])
    if base is not None:
        matrices = matrices @ np.linalg.inv(base)
    try:
        return RigidMotion.from_matrices(info.seconds(codes), matrices)
    except ValueError as exc:
        raise UserError(f"{field}: {prim.GetPath()} in {info.path.name}: {exc}; animate only its translation and "
                        "rotation") from None


# -- meshes ----------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True, eq=False)
class SetMesh:
    """One obstacle of a set: a closed trimesh in simulation metres (posed at the set's first frame) and, for an
    animated one, its rigid motion from there (``world(t) = motion.matrix(t) @ mesh``)."""

    prim: str
    mesh: object
    motion: object = None


def _triangles(mesh_prim, time, field: str, name: str):
    """(points [V, 3], triangles [F, 3]) of a UsdGeom.Mesh at ``time``, its polygons split into fans."""
    from pxr import UsdGeom

    mesh = UsdGeom.Mesh(mesh_prim)
    points = mesh.GetPointsAttr().Get(time)
    counts = mesh.GetFaceVertexCountsAttr().Get(time)
    indices = mesh.GetFaceVertexIndicesAttr().Get(time)
    if points is None or counts is None or indices is None or len(counts) == 0:
        raise UserError(f"{field}: mesh {name} has no faces; give the obstacle's closed surface")
    if mesh.GetPointsAttr().GetNumTimeSamples() > 1:
        raise UserError(f"{field}: mesh {name} deforms over time (animated points); an obstacle moves rigidly: "
                        "animate its Xform instead, or bake one pose")
    holes = mesh.GetHoleIndicesAttr().Get(time)
    if holes is not None and len(holes):
        raise UserError(f"{field}: mesh {name} has hole faces (holeIndices); remove them so the surface is closed")
    points = np.asarray(points, np.float64).reshape(-1, 3)
    counts = np.asarray(counts, np.int64)
    indices = np.asarray(indices, np.int64)
    if counts.min() < 3 or counts.sum() != len(indices) or indices.min() < 0 or indices.max() >= len(points):
        raise UserError(f"{field}: mesh {name} has malformed faces (faceVertexCounts / faceVertexIndices); "
                        "re-export it")
    starts = np.cumsum(counts) - counts
    fan = np.repeat(starts, counts - 2)  # face k: triangles (v0, vi, vi+1), i = 1 .. n-2
    local = np.arange(len(fan)) - np.repeat(np.cumsum(counts - 2) - (counts - 2), counts - 2)
    tris = np.stack([indices[fan], indices[fan + local + 1], indices[fan + local + 2]], axis=1)
    if mesh.GetOrientationAttr().Get(time) == UsdGeom.Tokens.leftHanded:
        tris = tris[:, ::-1]
    return points, tris


def _posed(mesh_prim, time, info: SetInfo, field: str, name: str):
    """(vertices [V, 3] in simulation metres, triangles [F, 3]) of a Mesh prim posed at ``time``."""
    points, tris = _triangles(mesh_prim, time, field, name)
    world = _world(mesh_prim, time, info)
    if np.linalg.det(world[:3, :3]) < 0:  # a mirrored transform turns the faces inside out
        tris = tris[:, ::-1]
    return points @ world[:3, :3].T + world[:3, 3], tris


def _closed_mesh(parts, field: str, name: str):
    """One closed trimesh of (vertices, triangles) parts; a one-line UserError naming ``field`` if it is open."""
    import trimesh

    from .sim.obstacles import check_closed

    offsets = np.cumsum([0] + [len(v) for v, _ in parts[:-1]])
    mesh = trimesh.Trimesh(np.concatenate([v for v, _ in parts]),
                           np.concatenate([f + o for (_, f), o in zip(parts, offsets)]), process=True)
    try:
        check_closed(mesh, name)
    except UserError as exc:
        raise UserError(f"{field}: {exc}") from None
    return mesh


def _moves_below(prim, root) -> bool:
    """Whether a transform between ``prim`` and ``root`` (``root`` excluded) is time-sampled."""
    from pxr import UsdGeom

    p = prim
    while p and p != root and not p.IsPseudoRoot():
        if p.IsA(UsdGeom.Xformable) and UsdGeom.Xformable(p).GetTimeSamples():
            return True
        p = p.GetParent()
    return False


def read_set_meshes(spec, base: Path | None = None, field: str = "[obstacles] usd", prims=None) -> list[SetMesh]:
    """The obstacles of a set. ``spec`` ``"set.usda"``: one per visible Mesh in it (``prims``: only those under
    the given prim paths); ``"set.usda:/World/rock"``: one prim, a Mesh or an Xform whose meshes make one
    obstacle moving with it. An obstacle whose transform is time-sampled gets its RigidMotion."""
    from pxr import Usd, UsdGeom

    path, prim_path = split_spec(spec, base, field)
    stage, info = open_set(path, field)
    one = prim_path is not None
    if one or prims:
        roots = [_prim(stage, path, p, field) for p in ([prim_path] if one else prims)]
    else:
        roots = [stage.GetPseudoRoot()]
    time = _first_time(info)
    out = []
    for root in roots:
        meshes = [p for p in Usd.PrimRange(root) if p.IsA(UsdGeom.Mesh)
                  and UsdGeom.Imageable(p).ComputeVisibility(time) != UsdGeom.Tokens.invisible]
        if not meshes:
            what = (f"set {path.name} holds no Mesh" if root.IsPseudoRoot() else
                    f"{root.GetPath()} in {path.name} ({_kind(root)}) has no Mesh under it")
            raise UserError(f"{field}: {what}; name a Mesh prim (or an Xform holding meshes) of the set")
        if one:
            for m in meshes:
                if _moves_below(m, root):
                    raise UserError(f"{field}: {m.GetPath()} moves on its own under {root.GetPath()} in {path.name}; "
                                    "name each moving mesh as an obstacle of its own")
            name = f"{root.GetPath()} in {path.name}"
            parts = [_posed(m, time, info, field, f"{m.GetPath()} in {path.name}") for m in meshes]
            motion = _rigid_motion(root, info, field, _world(root, time, info))
            out.append(SetMesh(str(root.GetPath()), _closed_mesh(parts, field, name), motion))
            continue
        for m in meshes:
            name = f"{m.GetPath()} in {path.name}"
            mesh = _closed_mesh([_posed(m, time, info, field, name)], field, name)
            out.append(SetMesh(str(m.GetPath()), mesh, _rigid_motion(m, info, field, _world(m, time, info))))
    return out


# -- curves ----------------------------------------------------------------------------------------

_BASES = {
    "bezier": (3, np.array([[-1, 3, -3, 1], [3, -6, 3, 0], [-3, 3, 0, 0], [1, 0, 0, 0]], np.float64)),
    "bspline": (1, np.array([[-1, 3, -3, 1], [3, -6, 3, 0], [-3, 0, 3, 0], [1, 4, 1, 0]], np.float64) / 6),
    "catmullRom": (1, np.array([[-1, 3, -3, 1], [2, -5, 4, -1], [-1, 0, 1, 0], [0, 2, 0, 0]], np.float64) / 2),
}
"""Cubic bases as (vstep, M): a segment's point at u in [0, 1] is [u^3, u^2, u, 1] @ M @ its 4 control points."""


def cubic_polyline(points: np.ndarray, basis: str, wrap: str, samples: int = CURVE_SAMPLES_PER_SEGMENT):
    """A cubic USD curve's control points [n, 3] sampled to a polyline (``samples`` points per segment), by
    the BasisCurves rules: bezier steps 3 control points per segment, bspline and catmullRom 1; ``periodic``
    wraps round, ``pinned`` pads the ends so that the curve starts and ends on its end points. ValueError for a
    vertex count the basis and wrap do not allow."""
    step, m = _BASES[basis]
    p = np.asarray(points, np.float64)
    n = len(p)
    if wrap == "pinned" and basis != "bezier":
        p = np.concatenate([2 * p[:1] - p[1:2], p, 2 * p[-1:] - p[-2:-1]])
        wrap, n = "nonperiodic", n + 2
    if wrap == "periodic":
        if n < 4 or (step == 3 and n % 3):
            need = " (a multiple of 3)" if step == 3 else " (4 or more)"
            raise ValueError(f"{n} vertices do not make a periodic {basis} curve{need}")
        segments = n // step
        idx = (np.arange(segments)[:, None] * step + np.arange(4)[None, :]) % n
    else:
        if n < 4 or (n - 4) % step:
            need = " (3k + 1 of them)" if step == 3 else " (4 or more)"
            raise ValueError(f"{n} vertices do not make a {basis} curve{need}")
        segments = (n - 4) // step + 1
        idx = np.arange(segments)[:, None] * step + np.arange(4)[None, :]
    u = np.linspace(0.0, 1.0, samples, endpoint=False)
    powers = np.stack([u ** 3, u ** 2, u, np.ones_like(u)], axis=1)  # [S, 4]
    weights = powers @ m  # [S, 4]
    out = np.einsum("sk,gkd->gsd", weights, p[idx]).reshape(-1, 3)
    if wrap != "periodic":  # the last segment's end point
        out = np.concatenate([out, (np.array([1.0, 1.0, 1.0, 1.0]) @ m @ p[idx[-1]])[None]])
    return out


def read_set_curve(spec, base: Path | None = None, field: str = "[path] usd") -> tuple[np.ndarray, bool]:
    """A set's path curve (``"set.usda:/World/path"``, a UsdGeom.BasisCurves of one curve) as a polyline in
    simulation metres [n, 3] float64 at the set's first frame, and whether it is closed (``wrap =
    "periodic"``: the last point joins the first, which is not repeated). Linear curves keep their vertices;
    cubic bezier, bspline and catmullRom curves are sampled, ``CURVE_SAMPLES_PER_SEGMENT`` points a segment. The
    prim may also be an Xform holding the one curve (a curve object as Blender writes it)."""
    from pxr import Usd, UsdGeom

    path, prim_path = split_spec(spec, base, field)
    if prim_path is None:
        raise UserError(f"{field} = {spec!r}: name the curve prim, e.g. \"{Path(spec).name}:/World/path\"")
    stage, info = open_set(path, field)
    prim = _prim(stage, path, prim_path, field)
    if not prim.IsA(UsdGeom.BasisCurves):  # a curve object: an Xform holding one curve (Blender's layout)
        held = [p for p in Usd.PrimRange(prim) if p.IsA(UsdGeom.BasisCurves)]
        if len(held) != 1 or prim.IsA(UsdGeom.NurbsCurves):
            hint = " (convert it to a Bezier or poly curve)" if prim.IsA(UsdGeom.NurbsCurves) else ""
            raise UserError(f"{field}: {prim_path} in {path.name} ({_kind(prim)}) is not a BasisCurves"
                            f"{hint} and holds {len(held)} of them; name the path's curve")
        prim, prim_path = held[0], str(held[0].GetPath())
    curves = UsdGeom.BasisCurves(prim)
    time = _first_time(info)
    points = curves.GetPointsAttr().Get(time)
    counts = curves.GetCurveVertexCountsAttr().Get(time)
    if points is None or counts is None or len(counts) != 1 or counts[0] != len(points) or len(points) < 2:
        n = 0 if counts is None else len(counts)
        count = 0 if points is None else len(points)
        raise UserError(f"{field}: {prim_path} in {path.name} holds {n} curves of {count} points; a path is one "
                        "curve of at least 2 points")
    kind = curves.GetTypeAttr().Get(time) or "cubic"
    basis = curves.GetBasisAttr().Get(time) or "bezier"
    wrap = curves.GetWrapAttr().Get(time) or "nonperiodic"
    world = _world(prim, time, info)
    p = np.asarray(points, np.float64).reshape(-1, 3) @ world[:3, :3].T + world[:3, 3]  # splines are affine
    if kind == "linear":
        line = p
    elif basis not in _BASES:
        raise UserError(f"{field}: {prim_path} in {path.name} has basis {basis!r}, which is not evaluated here; "
                        f"export the path as a linear curve or with one of {', '.join(_BASES)}")
    else:
        try:
            line = cubic_polyline(p, basis, wrap)
        except ValueError as exc:
            raise UserError(f"{field}: {prim_path} in {path.name}: {exc}; re-export the curve") from None
    keep = np.concatenate([[True], np.linalg.norm(np.diff(line, axis=0), axis=1) > 1e-9])
    line = line[keep]
    closed = wrap == "periodic"
    if closed and len(line) > 1 and np.linalg.norm(line[-1] - line[0]) < 1e-9:
        line = line[:-1]
    return line, closed


# -- animated Xforms -------------------------------------------------------------------------------


def read_set_motion(spec, base: Path | None = None, field: str = "[[predator]] usd") -> tuple[np.ndarray, np.ndarray]:
    """The keyframes of a set's animated prim (``"set.usda:/World/shark"``, any Xformable): (seconds [K] from
    the set's first frame, local-to-simulation matrices [K, 4, 4], column vectors), at its authored time samples
    and every whole frame between. A prim whose transform has no time samples is refused."""
    from pxr import UsdGeom

    path, prim_path = split_spec(spec, base, field)
    if prim_path is None:
        raise UserError(f"{field} = {spec!r}: name the animated prim, e.g. \"{Path(spec).name}:/World/shark\"")
    stage, info = open_set(path, field)
    prim = _prim(stage, path, prim_path, field)
    if not prim.IsA(UsdGeom.Xformable):
        raise UserError(f"{field}: {prim_path} in {path.name} ({_kind(prim)}) is not an Xform; name the animated "
                        "object's Xform")
    codes = _motion_time_codes(prim)
    if len(codes) < 2:
        raise UserError(f"{field}: {prim_path} in {path.name} is not animated (its transform has no time samples); "
                        "key its motion, or give keys = [[t, x, y, z], ...]")
    return info.seconds(codes), np.array([_world(prim, t, info) for t in codes])
