"""USD export: one UsdSkel ``SkelRoot`` per fish, referencing a shared rig asset written beside the shot.

Layout of a shot written by :func:`write_school_usd` (``shot.usda``)::

    /World                              Xform, the layer's defaultPrim
      /School                           Xform (``fish_scope``)
        /fish_0000                      SkelRoot, references @./shot_tuna_rig.usda@
                                        xformOps translate (float3) / orient (quatf) timed, scale = body length;
                                        extent time-sampled (conservative bound of the skinned mesh)
          /Skel                         over: SkelBindingAPI, skel:animationSource = </World/School/fish_0000/Anim>
          /Anim                         SkelAnimation: translations / rotations / scales at every frame
          /Body                         over: primvars:fishId, primvars:fishColor (constant: the cache's colour),
                                        primvars:displayColor (vertex: that colour countershaded),
                                        material:binding = </World/Looks/tuna>
                                        (the SkelRoot also carries ``custom uniform int userProperties:fishId``,
                                        which Blender imports as the object's custom property ``fishId``, and
                                        ``primvars:velocity``, see Velocities)
      /Looks/tuna                       Material: UsdPreviewSurface reading displayColor (exporters/usd_material.py)
      /food                             Points, one per ``cache.extra_points`` entry: every row on every frame
                                        (a fixed point count), a NaN row hidden by width 0; ``ids`` the rows,
                                        ``velocities`` per frame
      /set                              with ``sets``: Xform (the set-to-simulation transform) referencing the
                                        artist's USD set the shot was made with (:func:`reference_sets`)
      /groups/<name>                    with ``groups``: Xform referencing each group's own shot file (another
                                        school stepped with this one, written beside it: :func:`reference_groups`)
      /obstacles/<name>                 with ``obstacles``: a Mesh each, ``xformOp:transform`` time-sampled at every
                                        frame for a moving one: the shot file's obstacle meshes where the fish saw
                                        them (:func:`write_obstacles`)

and of the rig asset (:func:`write_rig_asset`, ``shot_tuna_rig.usda``)::

    /tuna                               SkelRoot, defaultPrim, extent = rest extent
      /Skel                             Skeleton: joints, bindTransforms, restTransforms
      /Body                             Mesh, SkelBindingAPI, skinned to </tuna/Skel>

Velocities (motion blur): a SkelRoot's mesh is skinned at render time, so ``velocities`` on its points
(UsdGeomPointBased) would have to be written per vertex per frame in the skinned pose: impractical and
redundant. Hydra (usdview, Karma, RenderMan) blurs a transform by sampling the time-sampled xformOps
inside the shutter and a skinned mesh by skinning at those sample times; Blender blurs the imported
object and armature animation itself (Cycles motion blur); both need only the per-frame samples
written here. Each SkelRoot also carries ``vector3f primvars:velocity`` (constant interpolation,
time-sampled; world space, metres per second: central differences of the positions times fps) for
pipelines that build velocity blur or effects per fish; no renderer treats it as motion data, so it
cannot double the blur. The food ``Points`` get the schema's ``velocities`` (point-based, where USD
defines them). The instanced export (exporters/usd_instanced.py) writes the PointInstancer's
``velocities`` and ``angularVelocities``.

Everything is authored at the Sdf level into in-memory layers (no stage composition), prims defined first
and time samples set inside one ``Sdf.ChangeBlock``; both files go to temporary names in the target folder
and are renamed at the end, so a failure leaves no file behind.

Conventions: the rig is at unit body length in the body frame (+X head, +Y dorsal); quaternions in the
AnimationCache and the SkeletalAnimation are (w, x, y, z) and are converted here once to Gf's layout.
No taichi or torch: numpy and pxr only.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np
from pxr import Gf, Sdf, Vt

from cbil_taichi.atomic import atomic_path
from cbil_taichi.errors import UserError
from cbil_taichi.rigs.skinning import quat_to_matrix

from .obstacles import ObstacleMesh, obstacle_names
from .points import held_points
from .usd_material import LOOKS_NAME, bind_material, define_fish_material, rig_vertex_colors

if TYPE_CHECKING:  # the rig modules are only needed for type hints; the exporter reads plain attributes
    from cbil_taichi.cache import AnimationCache
    from cbil_taichi.rigs.rig import Rig

__all__ = [
    "ALLOWED_EXTENSIONS",
    "SKELETON_NAME",
    "MESH_NAME",
    "ANIMATION_NAME",
    "rig_asset_name",
    "write_rig_asset",
    "write_school_usd",
    "finite_difference_velocities",
    "shot_layer",
    "reference_sets",
    "reference_groups",
    "write_obstacles",
]

ALLOWED_EXTENSIONS = (".usda", ".usdc", ".usd")
"""File extensions the exporter writes: ``.usda`` is text, ``.usdc`` and ``.usd`` are crate (binary)."""

SKELETON_NAME = "Skel"
"""Name of the Skeleton prim under the rig asset's root (and so under every fish)."""
MESH_NAME = "Body"
"""Name of the skinned Mesh prim under the rig asset's root."""
ANIMATION_NAME = "Anim"
"""Name of each fish's SkelAnimation prim, a child of its SkelRoot."""

_XFORM_OP_ORDER = ["xformOp:translate", "xformOp:orient", "xformOp:scale"]
_FK_CHUNK = 64  # fish per chunk in the extent computation (bounds memory to ~T * 64 * J * 16 doubles)


# ----------------------------------------------------------------------------------------------------------
# public API


def rig_asset_name(out_path: str | os.PathLike, rig_name: str) -> str:
    """File name of the rig asset :func:`write_school_usd` writes beside ``out_path`` (same extension).

    The name carries the shot's stem, so two shots in one folder built with different rig parameters never
    overwrite each other's rig: ``shots/tuna_circle.usda`` + rig ``tuna`` -> ``tuna_circle_tuna_rig.usda``.
    """
    out_path = Path(out_path)
    return f"{out_path.stem}_{_identifier(rig_name)}_rig{out_path.suffix.lower()}"


def write_rig_asset(path: str | os.PathLike, rig: "Rig", display_color: Sequence[float] | None = None) -> Path:
    """Write ``rig`` as a standalone USD layer (Skeleton + skinned Mesh under a SkelRoot) and return its path.

    The layer's defaultPrim is a ``SkelRoot`` named after the rig, so it can be referenced without a prim
    path and also opens on its own (in rest pose). ``display_color`` (linear RGB) becomes the mesh's
    constant ``primvars:displayColor``. Format by extension (``.usda``, ``.usdc``, ``.usd`` = crate);
    the write is atomic.
    """
    path = Path(path)
    fmt = _format_for(path)
    _check_folder(path)
    layer = _build_rig_layer(rig, display_color)
    with atomic_path(path) as tmp:
        _export(layer, tmp, fmt)
    return path


def write_school_usd(
    out_path: str | os.PathLike,
    cache: "AnimationCache",
    rig: "Rig",
    skel_anim: Any,
    *,
    fish_scope: str = "/World/School",
    point_width: float = 0.02,
    rig_file_name: str | None = None,
    sets: Sequence[Any] = (),
    groups: Sequence[tuple[str, Any]] = (),
    obstacles: Sequence["ObstacleMesh"] = (),
) -> list[Path]:
    """Write the shot ``out_path`` and its rig asset beside it; return ``[shot, rig asset]``.

    ``cache`` gives each fish's transform (``positions``, ``orientations`` (w, x, y, z) body -> world,
    ``body_lengths`` as uniform scale), ``ids`` (prim names ``<rig.agent>_<id>``: fish_0007, bird_0007; and
    ``primvars:fishId``) and
    ``colors`` (``primvars:displayColor``). ``skel_anim`` is the rigs' SkeletalAnimation: ``translations``
    [T, N, J, 3], ``rotations`` [T, N, J, 4] (w, x, y, z, local joint rotations), ``scales`` [T, N, J, 3].
    Frame ``t`` is time code ``t``; the stage's timeCodesPerSecond and framesPerSecond are ``cache.fps``.
    Each ``cache.extra_points`` entry ([T, M, 3], NaN rows hidden) becomes a ``UsdGeom.Points`` under the
    scope's root prim with all M points on every frame (``ids`` the row indices) and width ``point_width``
    (metres): constant when no row is ever hidden, else per point and frame, 0 while a row is hidden (held where
    it was last shown, with zero velocity).
    The rig asset is ``rig_file_name`` or :func:`rig_asset_name`; the shot references it as ``./<name>``.
    ``sets`` (usd_set.SetInfo) are the artist's sets the shot was made with, referenced lined up
    (:func:`reference_sets`); ``groups`` ((name, file) of each group's shot) are referenced under
    /World/groups (:func:`reference_groups`); ``obstacles`` are written under /World/obstacles
    (:func:`write_obstacles`).
    Both files are written to temporary names and renamed at the end (rig first, then shot): an error
    before the renames leaves no file behind and any previous shot and rig untouched.
    """
    out_path = Path(out_path)
    fmt = _format_for(out_path)
    _check_folder(out_path)
    rig_name = rig_file_name or rig_asset_name(out_path, rig.name)
    if Path(rig_name).name != rig_name or Path(rig_name).suffix.lower() != out_path.suffix.lower():
        raise UserError(f"rig_file_name {rig_name!r} must be a plain file name ending in {out_path.suffix}")
    rig_path = out_path.with_name(rig_name)
    if rig_path == out_path:
        raise UserError(f"rig_file_name {rig_name!r} would overwrite the shot {out_path.name}; choose another")

    rig_layer = _build_rig_layer(rig, None)
    shot_layer = _build_shot_layer(cache, rig, skel_anim, fish_scope, point_width, f"./{rig_name}")
    reference_sets(shot_layer, sets, out_path)
    reference_groups(shot_layer, groups, out_path)
    write_obstacles(shot_layer, obstacles)
    # Shot outermost: the inner (rig) rename happens first, and a failure anywhere removes both temp files.
    with atomic_path(out_path) as shot_tmp, atomic_path(rig_path) as rig_tmp:
        _export(rig_layer, rig_tmp, fmt)
        _export(shot_layer, shot_tmp, fmt)
    return [out_path, rig_path]


# ----------------------------------------------------------------------------------------------------------
# files


def _format_for(path: Path) -> str:
    ext = path.suffix.lower()
    if ext not in ALLOWED_EXTENSIONS:
        allowed = ", ".join(ALLOWED_EXTENSIONS)
        raise UserError(f"{path}: USD export needs one of the extensions {allowed} (got {ext or 'none'!r})")
    return "usda" if ext == ".usda" else "usdc"


def _check_folder(path: Path) -> None:
    if not path.parent.is_dir():
        raise UserError(f"{path}: folder {path.parent} does not exist; create it first")


def _export(layer: Sdf.Layer, tmp: Path, fmt: str) -> None:
    # ``format`` is honoured by the .usd file format (crate unless told otherwise) and harmless for the others.
    args = {"format": fmt} if tmp.suffix.lower() == ".usd" else {}
    if not layer.Export(str(tmp), "", args):
        raise OSError(f"USD could not write {tmp}")


# ----------------------------------------------------------------------------------------------------------
# Sdf helpers


def _identifier(name: str) -> str:
    """A valid USD prim name from ``name`` (invalid characters become '_')."""
    ident = re.sub(r"[^A-Za-z0-9_]", "_", str(name)) or "_"
    if ident[0].isdigit():
        ident = "_" + ident
    return ident


def _prim(parent, name: str, type_name: str = "", specifier=Sdf.SpecifierDef) -> Sdf.PrimSpec:
    return Sdf.PrimSpec(parent, name, specifier, type_name)


def _attr(prim: Sdf.PrimSpec, name: str, type_name, default=None, *, uniform: bool = False, **info) -> Sdf.AttributeSpec:
    variability = Sdf.VariabilityUniform if uniform else Sdf.VariabilityVarying
    spec = Sdf.AttributeSpec(prim, name, type_name, variability)
    if default is not None:
        spec.default = default
    for key, value in info.items():
        spec.SetInfo(key, value)
    return spec


def _rel(prim: Sdf.PrimSpec, name: str, target: Sdf.Path) -> None:
    rel = Sdf.RelationshipSpec(prim, name, False)
    rel.targetPathList.explicitItems = [target]


def _apply_api(prim: Sdf.PrimSpec, *schemas: str) -> None:
    prim.SetInfo("apiSchemas", Sdf.TokenListOp.Create(prependedItems=list(schemas)))


def _set_stage_metadata(layer: Sdf.Layer, default_prim: str) -> None:
    layer.defaultPrim = default_prim
    layer.pseudoRoot.SetInfo("metersPerUnit", 1.0)
    layer.pseudoRoot.SetInfo("upAxis", "Y")


def _matrices(m: np.ndarray) -> Vt.Matrix4dArray:
    return Vt.Matrix4dArray.FromNumpy(np.ascontiguousarray(m, dtype=np.float64))


def _extent(points: np.ndarray) -> Vt.Vec3fArray:
    pts = np.asarray(points, np.float32).reshape(-1, 3)
    return Vt.Vec3fArray.FromNumpy(np.stack([pts.min(axis=0), pts.max(axis=0)]))


def _wxyz_to_gf(q: np.ndarray) -> np.ndarray:
    """(w, x, y, z) -> Gf's memory layout (x, y, z, w), float32 and contiguous (for Vt.QuatfArray.FromNumpy)."""
    q = np.asarray(q, np.float32)
    return np.ascontiguousarray(np.concatenate([q[..., 1:4], q[..., :1]], axis=-1))


# ----------------------------------------------------------------------------------------------------------
# rig asset


def _check_rig(rig: "Rig") -> None:
    v = np.asarray(rig.points).shape[0]
    j = len(rig.joint_names)
    k = np.asarray(rig.skin_indices).shape[-1]
    expected = {
        "points": (v, 3), "normals": (v, 3), "skin_indices": (v, k), "skin_weights": (v, k),
        "rest_local": (j, 4, 4), "bind_world": (j, 4, 4),
    }
    if not 1 <= k <= 4:
        raise ValueError(f"Rig.skin_indices has {k} influences per vertex, expected 1 to 4")
    for name, shape in expected.items():
        got = np.asarray(getattr(rig, name)).shape
        if got != shape:
            raise ValueError(f"Rig.{name} has shape {got}, expected {shape}")
    faces = np.asarray(rig.faces)
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise ValueError(f"Rig.faces has shape {faces.shape}, expected (F, 3)")
    idx = np.asarray(rig.skin_indices)
    if idx.min() < 0 or idx.max() >= j:
        raise ValueError(f"Rig.skin_indices must lie in [0, {j}); got [{idx.min()}, {idx.max()}]")


def _build_rig_layer(rig: "Rig", display_color: Sequence[float] | None) -> Sdf.Layer:
    _check_rig(rig)
    root_name = _identifier(rig.name)
    layer = Sdf.Layer.CreateAnonymous(f"{root_name}_rig.usda")
    _set_stage_metadata(layer, root_name)
    points = np.ascontiguousarray(rig.points, np.float32)

    root = _prim(layer.pseudoRoot, root_name, "SkelRoot")
    _attr(root, "extent", Sdf.ValueTypeNames.Float3Array, _extent(points))

    skel = _prim(root, SKELETON_NAME, "Skeleton")
    _attr(skel, "joints", Sdf.ValueTypeNames.TokenArray, Vt.TokenArray(list(rig.joint_names)), uniform=True)
    _attr(skel, "bindTransforms", Sdf.ValueTypeNames.Matrix4dArray, _matrices(rig.bind_world), uniform=True)
    _attr(skel, "restTransforms", Sdf.ValueTypeNames.Matrix4dArray, _matrices(rig.rest_local), uniform=True)

    mesh = _prim(root, MESH_NAME, "Mesh")
    _apply_api(mesh, "SkelBindingAPI")
    faces = np.ascontiguousarray(rig.faces, np.int32)
    _attr(mesh, "points", Sdf.ValueTypeNames.Point3fArray, Vt.Vec3fArray.FromNumpy(points))
    _attr(mesh, "normals", Sdf.ValueTypeNames.Normal3fArray,
          Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(rig.normals, np.float32)), interpolation="vertex")
    _attr(mesh, "faceVertexCounts", Sdf.ValueTypeNames.IntArray,
          Vt.IntArray.FromNumpy(np.full(faces.shape[0], 3, np.int32)))
    _attr(mesh, "faceVertexIndices", Sdf.ValueTypeNames.IntArray, Vt.IntArray.FromNumpy(faces.reshape(-1)))
    _attr(mesh, "subdivisionScheme", Sdf.ValueTypeNames.Token, "none", uniform=True)
    _attr(mesh, "extent", Sdf.ValueTypeNames.Float3Array, _extent(points))
    influences = int(np.asarray(rig.skin_indices).shape[1])  # elementSize: joints per vertex (4 for our rigs)
    _attr(mesh, "primvars:skel:jointIndices", Sdf.ValueTypeNames.IntArray,
          Vt.IntArray.FromNumpy(np.ascontiguousarray(rig.skin_indices, np.int32).reshape(-1)),
          interpolation="vertex", elementSize=influences)
    _attr(mesh, "primvars:skel:jointWeights", Sdf.ValueTypeNames.FloatArray,
          Vt.FloatArray.FromNumpy(np.ascontiguousarray(rig.skin_weights, np.float32).reshape(-1)),
          interpolation="vertex", elementSize=influences)
    _attr(mesh, "primvars:skel:geomBindTransform", Sdf.ValueTypeNames.Matrix4d, Gf.Matrix4d(1.0))
    if display_color is not None:
        _attr(mesh, "primvars:displayColor", Sdf.ValueTypeNames.Color3fArray,
              Vt.Vec3fArray([Gf.Vec3f(*map(float, display_color))]), interpolation="constant")
    _rel(mesh, "skel:skeleton", root.path.AppendChild(SKELETON_NAME))
    return layer


# ----------------------------------------------------------------------------------------------------------
# shot


def _check_anim(cache: "AnimationCache", rig: "Rig", anim: Any) -> None:
    t, n = cache.num_frames, cache.num_agents
    j = len(rig.joint_names)
    for name, width in (("translations", 3), ("rotations", 4), ("scales", 3)):
        got = np.asarray(getattr(anim, name)).shape
        if got != (t, n, j, width):
            raise ValueError(f"skel_anim.{name} has shape {got}, expected {(t, n, j, width)} "
                             f"(frames, fish, joints of rig {rig.name!r}, {width})")
    names = tuple(getattr(anim, "joint_names", ()) or ())
    if names and names != tuple(rig.joint_names):
        raise ValueError(f"skel_anim was made for joints {names[:3]}..., not those of rig {rig.name!r}")
    ids = np.asarray(cache.ids)
    if ids.min() < 0 or len(np.unique(ids)) != len(ids):
        raise ValueError("AnimationCache.ids must be unique and non-negative (they name the fish prims)")


def _local_transforms(tr: np.ndarray, rot_wxyz: np.ndarray, sc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """UsdSkel local joint transforms (scale, then rotate, then translate) as row-vector (A [..., 3, 3], t [..., 3])."""
    r = quat_to_matrix(rot_wxyz) * sc.astype(np.float64)[..., :, None]
    return r, tr.astype(np.float64)


def _skinned_extents(rig: "Rig", anim: Any) -> np.ndarray:
    """[T, N, 2, 3] float32 boxes, in each SkelRoot's local (rig) space, containing the skinned mesh.

    Linear blend skinning puts a vertex at a convex combination of its joints' skinning transforms
    applied to it; each joint maps the box of the vertices it influences to a box we get exactly
    (centre @ A + t, half @ |A|), so the union of those boxes bounds the skinned mesh at every frame.
    """
    points = np.asarray(rig.points, np.float64)
    idx = np.asarray(rig.skin_indices)
    wts = np.asarray(rig.skin_weights)
    parents = rig.parent_indices
    inv_bind = np.linalg.inv(np.asarray(rig.bind_world, np.float64))
    boxes = {}
    for k in range(len(parents)):
        mask = np.any((idx == k) & (wts > 0), axis=1)
        if mask.any():
            lo, hi = points[mask].min(axis=0), points[mask].max(axis=0)
            boxes[k] = ((lo + hi) / 2, (hi - lo) / 2)
    order = np.argsort([name.count("/") for name in rig.joint_names], kind="stable")  # parents first

    t, n = np.asarray(anim.translations).shape[:2]
    out = np.empty((t, n, 2, 3), np.float32)
    for start in range(0, n, _FK_CHUNK):
        sl = slice(start, min(n, start + _FK_CHUNK))
        # joints first, so each joint's [T, C, ...] block is contiguous
        tr = np.moveaxis(np.asarray(anim.translations[:, sl]), 2, 0)
        rot = np.moveaxis(np.asarray(anim.rotations[:, sl]), 2, 0)
        sc = np.moveaxis(np.asarray(anim.scales[:, sl]), 2, 0)
        loc_a, loc_t = _local_transforms(tr, rot, sc)  # [J, T, C, 3, 3], [J, T, C, 3]
        world_a, world_t = np.empty_like(loc_a), np.empty_like(loc_t)
        lo = np.full(loc_t.shape[1:], np.inf)
        hi = np.full(loc_t.shape[1:], -np.inf)
        for k in order:
            p = parents[k]
            if p < 0:
                world_a[k], world_t[k] = loc_a[k], loc_t[k]
            else:
                world_a[k] = loc_a[k] @ world_a[p]
                world_t[k] = (loc_t[k][..., None, :] @ world_a[p])[..., 0, :] + world_t[p]
            if k in boxes:
                centre, half = boxes[k]
                ib = inv_bind[k]
                # skinning transform = inverse(bind) * world; applied to the box centre and half-size
                a = ib[:3, :3] @ world_a[k]
                c = centre @ ib[:3, :3] + ib[3, :3]
                c = (c[None, None, None, :] @ world_a[k])[..., 0, :] + world_t[k]
                h = (half[None, None, None, :] @ np.abs(a))[..., 0, :]
                np.minimum(lo, c - h, out=lo)
                np.maximum(hi, c + h, out=hi)
        out[:, sl, 0] = lo
        out[:, sl, 1] = hi
    return out


def shot_layer(cache: "AnimationCache", fish_scope: str, point_width: float,
               leaf_type: str = "Xform") -> tuple[Sdf.Layer, Sdf.Path, Sdf.PrimSpec]:
    """An anonymous shot layer (Y up, metres, the cache's fps and frame range) with ``fish_scope`` defined:
    Xforms down to its last element, which is a ``leaf_type`` prim; returns (layer, scope path, leaf spec)."""
    scope = Sdf.Path(fish_scope) if Sdf.Path.IsValidPathString(fish_scope) else Sdf.Path()
    if not (scope.IsAbsolutePath() and scope.IsPrimPath() and scope.pathElementCount >= 1):
        raise UserError(f"fish_scope {fish_scope!r} must be an absolute prim path such as /World/School")
    if leaf_type != "Xform" and scope.pathElementCount < 2:
        raise UserError(f"fish_scope {fish_scope!r} needs a parent prim, such as /World/School")
    if not (point_width > 0):
        raise ValueError(f"point_width must be positive, got {point_width}")
    fps = float(cache.fps)
    layer = Sdf.Layer.CreateAnonymous("shot.usda")
    _set_stage_metadata(layer, scope.GetPrefixes()[0].name)
    layer.timeCodesPerSecond = fps
    layer.framesPerSecond = fps
    layer.startTimeCode = 0.0
    layer.endTimeCode = float(cache.num_frames - 1)
    # what an importer (the Blender add-on, through `cbil info`) reads back about the shot
    layer.customLayerData = {"cbil": {"species": str(cache.species), "fish": int(cache.num_agents)}}
    parent = layer.pseudoRoot
    prefixes = scope.GetPrefixes()
    for k, prefix in enumerate(prefixes):
        parent = _prim(parent, prefix.name, leaf_type if k == len(prefixes) - 1 else "Xform")
    return layer, scope, parent


def reference_sets(layer: Sdf.Layer, sets: Sequence[Any], out_path: Path) -> None:
    """Reference each set the shot was made with (usd_set.SetInfo: path, to_simulation, timing) under the shot's
    root prim as ``set`` (``set_1``, ... for more), so that the set shows where the fish saw it: an Xform whose
    ``xformOp:transform`` is the set-to-simulation map (its metersPerUnit and upAxis; the shot is Y up, metres),
    a reference by a path relative to the shot, and a layer offset that puts the set's first frame
    (startTimeCode) at the shot's frame 0 (USD scales the set's timeCodesPerSecond itself). The shot's
    customLayerData ``cbil.sets`` lists the same paths."""
    if not sets:
        return
    root = layer.GetPrimAtPath(Sdf.Path("/" + layer.defaultPrim))
    fps = float(layer.timeCodesPerSecond)
    listed = []
    for k, info in enumerate(sets):
        asset = _relative_asset(info.path, out_path)
        prim = _prim(root, "set" if k == 0 else f"set_{k}", "Xform")
        matrix = Gf.Matrix4d(*np.asarray(info.to_simulation, np.float64).T.reshape(-1).tolist())  # Gf: row vectors
        _attr(prim, "xformOp:transform", Sdf.ValueTypeNames.Matrix4d, matrix)
        _attr(prim, "xformOpOrder", Sdf.ValueTypeNames.TokenArray, Vt.TokenArray(["xformOp:transform"]),
              uniform=True)
        offset = Sdf.LayerOffset(-info.start_time_code * fps / info.time_codes_per_second, 1.0)
        if info.default_prim:
            prim.referenceList.Prepend(Sdf.Reference(asset, Sdf.Path(), offset))
        else:  # no defaultPrim to reference: each root prim of the set under its own name
            for name in info.root_prims:
                child = _prim(prim, _identifier(name), "Xform")
                child.referenceList.Prepend(Sdf.Reference(asset, Sdf.Path("/" + name), offset))
        listed.append(asset)
    data = dict(layer.customLayerData)
    data["cbil"] = {**dict(data.get("cbil", {})), "sets": Vt.StringArray(listed)}
    layer.customLayerData = data


def reference_groups(layer: Sdf.Layer, groups: Sequence[tuple[str, Any]], out_path: Path) -> None:
    """Reference each group's shot file ((name, path): another school of the same shot, in the same simulation
    frame and on the same frames) under the shot's root prim as ``groups/<name>``, by a path relative to the
    shot, so that opening the shot opens every school; customLayerData ``cbil.groups`` lists the same paths."""
    if not groups:
        return
    root = layer.GetPrimAtPath(Sdf.Path("/" + layer.defaultPrim))
    scope = _prim(root, "groups", "Xform")
    listed = []
    for name, path in groups:
        asset = _relative_asset(path, out_path)
        _prim(scope, _identifier(name), "Xform").referenceList.Prepend(Sdf.Reference(asset))
        listed.append(asset)
    data = dict(layer.customLayerData)
    data["cbil"] = {**dict(data.get("cbil", {})), "groups": Vt.StringArray(listed)}
    layer.customLayerData = data


def write_obstacles(layer: Sdf.Layer, obstacles: Sequence[ObstacleMesh]) -> None:
    """Write each obstacle under the shot's root prim as the Mesh ``obstacles/<name>`` (points, triangles, extent, a
    grey ``primvars:displayColor``, no subdivision) with an ``xformOp:transform`` (identity for a static one, a time
    sample at every frame for a moving one), so that the shot shows what the fish swam around. Names are made valid
    and unique (rock, rock_1, ...)."""
    if not obstacles:
        return
    root = layer.GetPrimAtPath(Sdf.Path("/" + layer.defaultPrim))
    scope = _prim(root, "obstacles", "Xform")
    frames = int(round(layer.endTimeCode - layer.startTimeCode)) + 1
    for obstacle, name in zip(obstacles, obstacle_names(obstacles, _identifier)):
        vertices = np.asarray(obstacle.vertices, np.float32).reshape(-1, 3)
        faces = np.asarray(obstacle.faces, np.int32).reshape(-1, 3)
        mesh = _prim(scope, name, "Mesh")  # one prim: an importer names the object after it (Blender does)
        op = _attr(mesh, "xformOp:transform", Sdf.ValueTypeNames.Matrix4d, Gf.Matrix4d(1.0))
        _attr(mesh, "xformOpOrder", Sdf.ValueTypeNames.TokenArray, Vt.TokenArray(["xformOp:transform"]),
              uniform=True)
        matrices = obstacle.frame_matrices(frames)
        if matrices is not None:
            for t, m in enumerate(matrices):
                layer.SetTimeSample(op.path, float(t), Gf.Matrix4d(*m.T.reshape(-1).tolist()))  # Gf: row vectors
        _attr(mesh, "points", Sdf.ValueTypeNames.Point3fArray, Vt.Vec3fArray.FromNumpy(vertices))
        _attr(mesh, "faceVertexCounts", Sdf.ValueTypeNames.IntArray, Vt.IntArray([3] * len(faces)))
        _attr(mesh, "faceVertexIndices", Sdf.ValueTypeNames.IntArray, Vt.IntArray.FromNumpy(faces.reshape(-1)))
        _attr(mesh, "extent", Sdf.ValueTypeNames.Float3Array, _extent(vertices))
        _attr(mesh, "subdivisionScheme", Sdf.ValueTypeNames.Token, "none", uniform=True)
        _attr(mesh, "primvars:displayColor", Sdf.ValueTypeNames.Color3fArray,
              Vt.Vec3fArray([Gf.Vec3f(*map(float, obstacle.color))]), interpolation="constant")


def _relative_asset(path: Any, out_path: Path) -> str:
    """``path`` as an asset path relative to the shot ``out_path`` (``./x.usda``, ``../set/x.usda``)."""
    asset = Path(os.path.relpath(Path(path).resolve(), Path(out_path).parent.resolve())).as_posix()
    return asset if asset.startswith("../") else f"./{asset}"


def _build_shot_layer(cache: "AnimationCache", rig: "Rig", anim: Any, fish_scope: str,
                      point_width: float, rig_asset: str) -> Sdf.Layer:
    _check_rig(rig)
    _check_anim(cache, rig, anim)
    layer, scope, scope_prim = shot_layer(cache, fish_scope, point_width)
    root_path = scope.GetPrefixes()[0]
    t_count, n = cache.num_frames, cache.num_agents
    fps = float(cache.fps)
    material = _species_material(layer, root_path, scope, rig.name, cache.colors)

    # --- numpy, all fish at once ------------------------------------------------------------------------
    positions = np.asarray(cache.positions, np.float32)
    orients = _wxyz_to_gf(cache.orientations)
    lengths = np.asarray(cache.body_lengths, np.float32)
    colors = np.asarray(cache.colors, np.float32)
    ids = np.asarray(cache.ids)
    translations = np.asarray(anim.translations, np.float32)
    rotations = _wxyz_to_gf(anim.rotations)
    scales = np.asarray(anim.scales, np.float16)
    extents = _skinned_extents(rig, anim)
    vertex_colors = rig_vertex_colors(rig, colors)  # [N, V, 3]: countershading and stripes
    velocities = finite_difference_velocities(positions, fps)
    joints = Vt.TokenArray(list(rig.joint_names))
    rig_root = _identifier(rig.name)
    times = [float(t) for t in range(t_count)]

    # --- prims and attribute specs (outside the change block) ------------------------------------------
    fish_attrs = []
    for i in range(n):
        fish = _prim(scope_prim, f"{rig.agent}_{int(ids[i]):04d}", "SkelRoot")
        fish.referenceList.Prepend(Sdf.Reference(rig_asset))
        translate = _attr(fish, "xformOp:translate", Sdf.ValueTypeNames.Float3)
        orient = _attr(fish, "xformOp:orient", Sdf.ValueTypeNames.Quatf)
        length = float(lengths[i])
        _attr(fish, "xformOp:scale", Sdf.ValueTypeNames.Float3, Gf.Vec3f(length, length, length))
        _attr(fish, "xformOpOrder", Sdf.ValueTypeNames.TokenArray, Vt.TokenArray(_XFORM_OP_ORDER), uniform=True)
        extent = _attr(fish, "extent", Sdf.ValueTypeNames.Float3Array)
        # Blender turns ``userProperties:*`` into custom properties of the imported object (primvars it drops)
        fish_id = Sdf.AttributeSpec(fish, "userProperties:fishId", Sdf.ValueTypeNames.Int,
                                    Sdf.VariabilityUniform, declaresCustom=True)
        fish_id.default = int(ids[i])
        velocity = _attr(fish, "primvars:velocity", Sdf.ValueTypeNames.Vector3f, interpolation="constant")

        anim_prim = _prim(fish, ANIMATION_NAME, "SkelAnimation")
        _attr(anim_prim, "joints", Sdf.ValueTypeNames.TokenArray, joints, uniform=True)
        a_tr = _attr(anim_prim, "translations", Sdf.ValueTypeNames.Float3Array)
        a_rot = _attr(anim_prim, "rotations", Sdf.ValueTypeNames.QuatfArray)
        a_sc = _attr(anim_prim, "scales", Sdf.ValueTypeNames.Half3Array)

        skel = _prim(fish, SKELETON_NAME, specifier=Sdf.SpecifierOver)
        _apply_api(skel, "SkelBindingAPI")
        _rel(skel, "skel:animationSource", anim_prim.path)

        body = _prim(fish, MESH_NAME, specifier=Sdf.SpecifierOver)
        _attr(body, "primvars:fishId", Sdf.ValueTypeNames.Int, int(ids[i]), interpolation="constant")
        _attr(body, "primvars:displayColor", Sdf.ValueTypeNames.Color3fArray,
              Vt.Vec3fArray.FromNumpy(vertex_colors[i]), interpolation="vertex")
        _attr(body, "primvars:fishColor", Sdf.ValueTypeNames.Color3f, Gf.Vec3f(*map(float, colors[i])),
              interpolation="constant")
        bind_material(body, material)
        fish_attrs.append((translate.path, orient.path, extent.path, a_tr.path, a_rot.path, a_sc.path,
                           velocity.path))

    points_specs = _define_extra_points(layer, root_path, scope, cache.extra_points, point_width)

    # --- time samples (inside one change block) ---------------------------------------------------------
    # What does not change over the shot is written once, as the attribute's value, not 300 samples: the joints'
    # translations and scales (the swim cycle only turns joints) and the extent, one box holding the fish at
    # every frame (in its own rig space, so it stays small). About half of a skinned shot's samples.
    set_sample = layer.SetTimeSample
    with Sdf.ChangeBlock():
        for i, (p_tr, p_or, p_ext, p_atr, p_arot, p_asc, p_vel) in enumerate(fish_attrs):
            v_tr = Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(positions[:, i]))
            v_vel = Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(velocities[:, i]))
            v_or = Vt.QuatfArray.FromNumpy(np.ascontiguousarray(orients[:, i]))
            arot_i = np.ascontiguousarray(rotations[:, i])
            box = np.stack([extents[:, i, 0].min(axis=0), extents[:, i, 1].max(axis=0)])
            layer.GetAttributeAtPath(p_ext).default = Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(box))
            sampled = [(p_arot, arot_i, Vt.QuatfArray)]
            for path, values, kind in ((p_atr, translations[:, i], Vt.Vec3fArray), (p_asc, scales[:, i], Vt.Vec3hArray)):
                if np.all(values == values[:1]):
                    layer.GetAttributeAtPath(path).default = kind.FromNumpy(np.ascontiguousarray(values[0]))
                else:
                    sampled.append((path, np.ascontiguousarray(values), kind))
            for t, time in enumerate(times):
                set_sample(p_tr, time, v_tr[t])
                set_sample(p_or, time, v_or[t])
                set_sample(p_vel, time, v_vel[t])
                for path, values, kind in sampled:
                    set_sample(path, time, kind.FromNumpy(values[t]))
        _author_extra_points(set_sample, points_specs, times, point_width, fps)
    return layer


def _define_extra_points(layer: Sdf.Layer, root_path: Sdf.Path, scope: Sdf.Path, extra_points: dict,
                         point_width: float) -> list:
    """One ``Points`` prim per extra point set under the root prim (attribute specs only, no samples)."""
    specs = []
    taken = {LOOKS_NAME} | ({scope.GetPrefixes()[1].name} if scope.pathElementCount > 1 else set())
    for key in sorted(extra_points):
        name = _identifier(key)
        while name in taken:
            name += "_points"
        taken.add(name)
        prim = _prim(layer.GetPrimAtPath(root_path), name, "Points")
        pts_attr = _attr(prim, "points", Sdf.ValueTypeNames.Point3fArray)
        pts = np.asarray(extra_points[key], np.float32)
        ids = Vt.Int64Array.FromNumpy(np.arange(pts.shape[1] if pts.ndim == 3 else 0, dtype=np.int64))
        ids_attr = _attr(prim, "ids", Sdf.ValueTypeNames.Int64Array, ids)
        ext_attr = _attr(prim, "extent", Sdf.ValueTypeNames.Float3Array)
        vel_attr = _attr(prim, "velocities", Sdf.ValueTypeNames.Vector3fArray)
        if np.isfinite(pts).all():
            widths_attr = _attr(prim, "widths", Sdf.ValueTypeNames.FloatArray, Vt.FloatArray([float(point_width)]),
                                interpolation="constant")
        else:  # hidden rows: a width per point and frame
            widths_attr = _attr(prim, "widths", Sdf.ValueTypeNames.FloatArray, interpolation="vertex")
        specs.append((pts, pts_attr.path, ids_attr.path, ext_attr.path, vel_attr.path, widths_attr.path))
    return specs


def _author_extra_points(set_sample, specs: list, times: list[float], point_width: float, fps: float) -> None:
    for pts, p_pts, _, p_ext, p_vel, p_widths in specs:
        _author_points(set_sample, pts, times, point_width, p_pts, p_ext, p_vel, p_widths, fps)


def finite_difference_velocities(positions: np.ndarray, fps: float) -> np.ndarray:
    """[T, N, 3] float32 velocities in units per second from positions [T, N, 3] sampled at ``fps``.

    Central differences inside, one-sided at the first and last frame, zero for a single frame; a
    NaN position (an absent point) makes its neighbours fall back to the one-sided difference and
    its own velocity zero.
    """
    p = np.asarray(positions, np.float64)
    v = np.zeros_like(p)
    if len(p) > 1:
        fwd = (p[1:] - p[:-1]) * fps  # [T-1]: velocity between frames t and t+1
        ahead = np.concatenate([fwd, np.full_like(fwd[:1], np.nan)])  # frame t -> t+1
        behind = np.concatenate([np.full_like(fwd[:1], np.nan), fwd])  # frame t-1 -> t
        both = 0.5 * (ahead + behind)
        v = np.where(np.isfinite(both), both, np.where(np.isfinite(ahead), ahead, behind))
        v = np.where(np.isfinite(v), v, 0.0)
    return v.astype(np.float32)


def _author_points(set_sample, pts: np.ndarray, times: list[float], width: float,
                   p_pts: Sdf.Path, p_ext: Sdf.Path, p_vel: Sdf.Path, p_widths: Sdf.Path, fps: float) -> None:
    """Time-sample one extra point set [T, M, 3]: every row on every frame; rows with any NaN are hidden (width 0,
    held in place, zero velocity)."""
    if pts.ndim != 3 or pts.shape[0] != len(times) or pts.shape[2] != 3:
        raise ValueError(f"extra_points entry has shape {pts.shape}, expected ({len(times)}, M, 3)")
    held, shown = held_points(pts)
    vel = finite_difference_velocities(np.where(shown[..., None], pts, np.nan), fps)  # rows: the same pellet
    half = np.float32(width / 2)
    union = np.zeros((2, 3), np.float32)  # the extent of a frame with every row hidden: all rows shown ever
    if shown.any():
        union = np.stack([pts[shown].min(axis=0) - half, pts[shown].max(axis=0) + half])
    hidden = not shown.all()
    for t, time in enumerate(times):
        set_sample(p_pts, time, Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(held[t]).reshape(-1, 3)))
        set_sample(p_vel, time, Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(vel[t]).reshape(-1, 3)))
        frame = pts[t, shown[t]]
        ext = np.stack([frame.min(axis=0) - half, frame.max(axis=0) + half]) if len(frame) else union
        set_sample(p_ext, time, Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(ext, np.float32)))
        if hidden:
            set_sample(p_widths, time, Vt.FloatArray.FromNumpy(np.where(shown[t], np.float32(width), np.float32(0))))


def _species_material(layer: Sdf.Layer, root_path: Sdf.Path, scope: Sdf.Path, species: str,
                      colors: np.ndarray) -> Sdf.Path:
    """Define ``<root>/Looks/<species>`` (a UsdPreviewSurface reading displayColor) and return its path."""
    if scope.pathElementCount > 1 and scope.GetPrefixes()[1].name == LOOKS_NAME:
        raise UserError(f"fish_scope {scope} collides with the materials scope {root_path}/{LOOKS_NAME}; "
                        "choose another")
    looks = _prim(layer.GetPrimAtPath(root_path), LOOKS_NAME, "Scope")
    base = np.mean(np.asarray(colors, np.float64), axis=0)
    return define_fish_material(layer, looks.path, _identifier(species), base)
