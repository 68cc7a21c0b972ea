"""Instanced USD export for large schools: one ``UsdGeom.PointInstancer`` and a few baked swim poses.

Layout of a shot written by :func:`write_school_instanced_usd` (``big.usdc``, one file, no rig asset)::

    /World                              Xform, the layer's defaultPrim
      /School                           PointInstancer (``fish_scope``)
                                        protoIndices, positions (body centres), orientations (quath, body ->
                                        world), velocities (m/s), angularVelocities (deg/s), extent: every frame;
                                        scales (body length, uniform), ids (fish ids), primvars:fishColor
                                        (vertex = one per instance: each fish's exact colour): constant
        /Prototypes                     Scope
          /tuna_p0_b1_c0 ...            Mesh: the rig skinned at swim phase p, body bend b, in palette colour c
                                        (primvars:displayColor per vertex, countershaded); material:binding
      /Looks/tuna                       Material: UsdPreviewSurface reading displayColor (exporters/usd_material.py)
      /food                             Points, as in the skeletal export

Why baked poses, not a skinned prototype with its own looping swim cycle offset per fish: a
PointInstancer cannot offset time per instance, so a looping prototype would need one prototype per
offset anyway, each skinned at render time; and a fish's tail-beat frequency follows its speed
(Bainbridge), so a fixed loop drifts out of step with the motion. Baked poses are plain static
meshes: usd-core opens the shot without UsdSkel, Hydra draws them without skinning, and Blender 5.0
imports the instancer as a point cloud with a Geometry Nodes "Instance on Points" modifier over the
prototype meshes (tests/test_blender_import.py checks one instance per fish), with the protoIndices
animated through its Mesh Sequence Cache. Each frame every fish shows the pose nearest its own swim
phase (integrated from its speed and body length exactly as the skeletal export's ``animate_swim``)
and its body bend into turns (``turn_bend_gain`` x turn rate, to the nearest of ``bends`` levels set
from the shot's own turning); the amplitude is the cruising one (slow fish scull with a smaller beat
in the skeletal export). A 1 m tuna at 1.1 m/s beats its tail 2.8 times a second (Bainbridge), about
11 frames a beat at 30 fps: with the default 12 phases every frame moves it on by one or two poses.

Colour: a prototype's own primvars are stronger than the instancer's (USD's precedence for inherited
primvars), so each fish's tint cannot come from an instancer primvar under a shared countershaded
prototype. The fish colours are clustered into a palette of at most ``colors`` entries (exact when the
shot has that few distinct colours, as the chasing shot's red and yellow), and every pose exists in
every palette colour; the exact colours are kept as ``primvars:fishColor`` for pipelines that
re-shade. Velocities and angular velocities are central differences of the positions and
orientations (one-sided at the first and last frame), in the units per second USD specifies, so
renderers blur the motion even where protoIndices change between frames (the schema asks for
velocities when protoIndices and positions both animate).

No taichi or torch: numpy and pxr only.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np
from pxr import Sdf, Vt

from cbil_taichi.atomic import atomic_path
from cbil_taichi.errors import UserError
from cbil_taichi.rigs.skinning import joint_world_transforms
from cbil_taichi.rigs.swim import SwimParams, segment_angles, swim_phase, yaw_quaternions

from .usd import (_attr, _author_extra_points, _check_folder, _check_rig, _define_extra_points, _export,
                  _extent, _format_for, _identifier, _prim, _species_material, _wxyz_to_gf,
                  finite_difference_velocities, reference_groups, reference_sets, shot_layer,
                  write_obstacles)
from .usd_material import bind_material, rig_vertex_colors

if TYPE_CHECKING:
    from cbil_taichi.cache import AnimationCache
    from cbil_taichi.rigs.rig import Rig

__all__ = ["InstancingParams", "PROTOTYPES_NAME", "write_school_instanced_usd", "angular_velocities_deg",
           "prototype_indices", "color_palette"]

PROTOTYPES_NAME = "Prototypes"
"""Name of the Scope under the PointInstancer that holds the prototype meshes."""


@dataclasses.dataclass(frozen=True)
class InstancingParams:
    """How many prototypes the instanced export bakes: ``phases x bends x colors`` meshes at most."""

    phases: int = 12
    """Swim poses per tail-beat cycle."""
    bends: int = 3
    """Body-bend levels (odd keeps a straight one): 0 and +-the 75th percentile of the shot's |bend|."""
    colors: int = 8
    """Largest colour palette (fewer when the shot has fewer distinct colours)."""

    def __post_init__(self) -> None:
        for name in ("phases", "bends", "colors"):
            value = getattr(self, name)
            if not (isinstance(value, int) and 1 <= value <= 64):
                raise ValueError(f"InstancingParams.{name} must be a whole number in [1, 64], got {value!r}")


def write_school_instanced_usd(
    out_path: str | os.PathLike,
    cache: "AnimationCache",
    rig: "Rig",
    *,
    swim: SwimParams = SwimParams(),
    params: InstancingParams = InstancingParams(),
    fish_scope: str = "/World/School",
    point_width: float = 0.02,
    sets: Sequence[Any] = (),
    groups: Sequence[tuple[str, Any]] = (),
    obstacles: Sequence[Any] = (),
) -> list[Path]:
    """Write ``cache`` as one PointInstancer over baked swim poses of ``rig`` (module docstring); return ``[shot]``.

    ``swim`` is the swim cycle the poses and phases come from (the skeletal export's default). Frame
    ``t`` is time code ``t`` at ``cache.fps``; ``cache.extra_points`` become ``UsdGeom.Points`` with
    width ``point_width``. Format by extension (``.usda``, ``.usdc``, ``.usd`` = crate); the file is
    written to a temporary name and renamed at the end. ``sets``, ``groups`` and ``obstacles`` as for
    exporters/usd.write_school_usd.
    """
    out_path = Path(out_path)
    fmt = _format_for(out_path)
    _check_folder(out_path)
    _check_rig(rig)
    layer = _build_layer(cache, rig, swim, params, fish_scope, point_width)
    reference_sets(layer, sets, out_path)
    reference_groups(layer, groups, out_path)
    write_obstacles(layer, obstacles)
    with atomic_path(out_path) as tmp:
        _export(layer, tmp, fmt)
    return [out_path]


# ----------------------------------------------------------------------------------------------------------
# what each fish shows


def color_palette(colors: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """(palette [C, 3] float32, index [N] int) with C <= ``size``: the distinct colours when there are few
    enough, else k-means (deterministic: centres start at luminance quantiles, 25 Lloyd iterations)."""
    colors = np.asarray(colors, np.float64)
    unique, inverse = np.unique(colors, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    if len(unique) <= size:
        return unique.astype(np.float32), inverse
    luminance = unique @ np.array([0.2126, 0.7152, 0.0722])
    order = np.argsort(luminance, kind="stable")
    centres = unique[order[np.round(np.linspace(0, len(unique) - 1, size)).astype(int)]].copy()
    for _ in range(25):
        label = np.argmin(((colors[:, None, :] - centres[None]) ** 2).sum(-1), axis=1)
        for c in range(size):
            members = colors[label == c]
            if len(members):
                centres[c] = members.mean(axis=0)
    label = np.argmin(((colors[:, None, :] - centres[None]) ** 2).sum(-1), axis=1)
    used = np.unique(label)  # drop empty clusters, keep the order
    remap = np.full(size, -1)
    remap[used] = np.arange(len(used))
    return centres[used].astype(np.float32), remap[label]


def _bend_levels(bend: np.ndarray, count: int) -> np.ndarray:
    if count == 1:
        return np.zeros(1)
    q = float(np.percentile(np.abs(bend), 75))
    if q < 1e-3:  # a school that hardly turns: one straight pose set
        return np.zeros(1)
    return np.linspace(-q, q, count)


def prototype_indices(cache: "AnimationCache", swim: SwimParams, params: InstancingParams):
    """Which baked pose each fish shows at each frame.

    Returns (protoIndices [T, N] int32, phases [K] rad, bend levels [B] rad, palette [C, 3]); the
    prototype of (phase k, bend b, colour c) has index (c * B + b) * K + k.
    """
    speeds = np.asarray(cache.speeds, np.float64)
    lengths = np.asarray(cache.body_lengths, np.float64)
    phase = swim_phase(speeds, lengths, cache.fps, cache.phase_offsets, swim)
    bend = np.clip(swim.turn_bend_gain * np.asarray(cache.turn_rates, np.float64), -swim.max_bend, swim.max_bend)
    k_count = params.phases
    phases = 2.0 * np.pi * np.arange(k_count) / k_count
    k = np.round(np.mod(phase, 2.0 * np.pi) / (2.0 * np.pi / k_count)).astype(np.int64) % k_count
    levels = _bend_levels(bend, params.bends)
    b = np.argmin(np.abs(bend[..., None] - levels), axis=-1)
    palette, c = color_palette(cache.colors, params.colors)
    index = (c[None, :] * len(levels) + b) * k_count + k
    return index.astype(np.int32), phases, levels, palette


# ----------------------------------------------------------------------------------------------------------
# the poses


def _posed(rig: "Rig", phase: float, bend: float, swim: SwimParams) -> tuple[np.ndarray, np.ndarray]:
    """(points [V, 3], unit normals [V, 3]) of ``rig`` skinned at one swim phase and body bend, cruising amplitude."""
    theta = segment_angles(rig, np.array(phase), np.array(1.0), np.array(bend), swim)  # [J]
    local = np.diff(theta, axis=-1, prepend=np.float32(0.0))
    world = joint_world_transforms(rig, yaw_quaternions(local))
    skin = np.linalg.inv(rig.bind_world) @ world  # [J, 4, 4], row vectors
    pts = np.concatenate([rig.points.astype(np.float64), np.ones((rig.num_points, 1))], axis=1)
    out_p = np.zeros((rig.num_points, 3))
    out_n = np.zeros((rig.num_points, 3))
    normals = rig.normals.astype(np.float64)
    for j in range(rig.skin_indices.shape[1]):
        mats = skin[rig.skin_indices[:, j]]  # [V, 4, 4]
        w = rig.skin_weights[:, j, None].astype(np.float64)
        out_p += w * np.einsum("vi,vij->vj", pts, mats)[:, :3]
        out_n += w * np.einsum("vi,vij->vj", normals, mats[:, :3, :3])
    out_n /= np.maximum(np.linalg.norm(out_n, axis=1, keepdims=True), 1e-12)
    return out_p.astype(np.float32), out_n.astype(np.float32)


# ----------------------------------------------------------------------------------------------------------
# rotations


def angular_velocities_deg(orientations: np.ndarray, fps: float) -> np.ndarray:
    """[T, N, 3] float32 world-space angular velocities, degrees per second, from unit quaternions
    (w, x, y, z) [T, N, 4] sampled at ``fps``: the rotation carrying frame t-1 to t+1 over 2 / fps
    (one-sided at the ends), as the axis times the angle rate (what PointInstancer.angularVelocities holds)."""
    q = np.asarray(orientations, np.float64)
    t = len(q)
    out = np.zeros(q.shape[:-1] + (3,))
    if t < 2:
        return out.astype(np.float32)
    lo = np.concatenate([[0], np.arange(t - 2), [t - 2]])
    hi = np.concatenate([[1], np.arange(2, t), [t - 1]])
    dt = (hi - lo) / float(fps)
    a, b = q[lo], q[hi]
    # d = b * conj(a): the world-frame rotation from a to b
    aw, av = a[..., :1], -a[..., 1:]
    bw, bv = b[..., :1], b[..., 1:]
    dw = bw * aw - np.sum(bv * av, axis=-1, keepdims=True)
    dv = bw * av + aw * bv + np.cross(bv, av)
    sign = np.where(dw < 0, -1.0, 1.0)  # shortest arc
    dw, dv = dw * sign, dv * sign
    s = np.linalg.norm(dv, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, dw)
    axis = np.divide(dv, s, out=np.zeros_like(dv), where=s > 1e-12)
    out = axis * angle / dt[:, None, None]
    return np.degrees(out).astype(np.float32)


# ----------------------------------------------------------------------------------------------------------
# the layer


def _build_layer(cache: "AnimationCache", rig: "Rig", swim: SwimParams, params: InstancingParams,
                 fish_scope: str, point_width: float) -> Sdf.Layer:
    layer, scope, inst = shot_layer(cache, fish_scope, point_width, leaf_type="PointInstancer")
    root_path = scope.GetPrefixes()[0]
    material = _species_material(layer, root_path, scope, rig.name, cache.colors)
    t_count, fps = cache.num_frames, float(cache.fps)
    ids = np.asarray(cache.ids)
    if ids.min() < 0 or len(np.unique(ids)) != len(ids):
        raise ValueError("AnimationCache.ids must be unique and non-negative")

    index, phases, levels, palette = prototype_indices(cache, swim, params)
    palette_colors = rig_vertex_colors(rig, palette)  # [C, V, 3]
    faces = np.ascontiguousarray(rig.faces, np.int32)
    counts = Vt.IntArray.FromNumpy(np.full(faces.shape[0], 3, np.int32))
    indices = Vt.IntArray.FromNumpy(faces.reshape(-1))

    protos_scope = _prim(inst, PROTOTYPES_NAME, "Scope")
    base = _identifier(rig.name)
    targets = []
    radius = 0.0
    poses = {}
    for b, bend in enumerate(levels):
        for k, phase in enumerate(phases):
            poses[b, k] = _posed(rig, float(phase), float(bend), swim)
            radius = max(radius, float(np.linalg.norm(poses[b, k][0], axis=1).max()))
    for c in range(len(palette)):
        for b in range(len(levels)):
            for k in range(len(phases)):
                pts, nrm = poses[b, k]
                mesh = _prim(protos_scope, f"{base}_p{k}_b{b}_c{c}", "Mesh")
                _attr(mesh, "points", Sdf.ValueTypeNames.Point3fArray, Vt.Vec3fArray.FromNumpy(pts))
                _attr(mesh, "normals", Sdf.ValueTypeNames.Normal3fArray, Vt.Vec3fArray.FromNumpy(nrm),
                      interpolation="vertex")
                _attr(mesh, "faceVertexCounts", Sdf.ValueTypeNames.IntArray, counts)
                _attr(mesh, "faceVertexIndices", Sdf.ValueTypeNames.IntArray, indices)
                _attr(mesh, "subdivisionScheme", Sdf.ValueTypeNames.Token, "none", uniform=True)
                _attr(mesh, "extent", Sdf.ValueTypeNames.Float3Array, _extent(pts))
                _attr(mesh, "primvars:displayColor", Sdf.ValueTypeNames.Color3fArray,
                      Vt.Vec3fArray.FromNumpy(palette_colors[c]), interpolation="vertex")
                bind_material(mesh, material)
                targets.append(mesh.path)
    rel = Sdf.RelationshipSpec(inst, "prototypes", False)
    rel.targetPathList.explicitItems = targets

    lengths = np.asarray(cache.body_lengths, np.float32)
    _attr(inst, "ids", Sdf.ValueTypeNames.Int64Array, Vt.Int64Array.FromNumpy(ids.astype(np.int64)))
    _attr(inst, "scales", Sdf.ValueTypeNames.Float3Array,
          Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(np.repeat(lengths[:, None], 3, axis=1))))
    _attr(inst, "primvars:fishColor", Sdf.ValueTypeNames.Color3fArray,
          Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(cache.colors, np.float32)), interpolation="vertex")
    p_idx = _attr(inst, "protoIndices", Sdf.ValueTypeNames.IntArray).path
    p_pos = _attr(inst, "positions", Sdf.ValueTypeNames.Point3fArray).path
    p_ori = _attr(inst, "orientations", Sdf.ValueTypeNames.QuathArray).path
    p_vel = _attr(inst, "velocities", Sdf.ValueTypeNames.Vector3fArray).path
    p_ang = _attr(inst, "angularVelocities", Sdf.ValueTypeNames.Vector3fArray).path
    p_ext = _attr(inst, "extent", Sdf.ValueTypeNames.Float3Array).path
    points_specs = _define_extra_points(layer, root_path, scope, cache.extra_points, point_width)

    positions = np.asarray(cache.positions, np.float32)
    orients = _wxyz_to_gf(cache.orientations).astype(np.float16)
    velocities = finite_difference_velocities(positions, fps)
    angular = angular_velocities_deg(cache.orientations, fps)
    reach = radius * float(lengths.max())  # no fish reaches further from its centre, in any pose or rotation
    times = [float(t) for t in range(t_count)]
    set_sample = layer.SetTimeSample
    with Sdf.ChangeBlock():
        for t, time in enumerate(times):
            set_sample(p_idx, time, Vt.IntArray.FromNumpy(index[t]))
            set_sample(p_pos, time, Vt.Vec3fArray.FromNumpy(positions[t]))
            set_sample(p_ori, time, Vt.QuathArray.FromNumpy(orients[t]))
            set_sample(p_vel, time, Vt.Vec3fArray.FromNumpy(velocities[t]))
            set_sample(p_ang, time, Vt.Vec3fArray.FromNumpy(angular[t]))
            box = np.stack([positions[t].min(axis=0) - reach, positions[t].max(axis=0) + reach])
            set_sample(p_ext, time, Vt.Vec3fArray.FromNumpy(box.astype(np.float32)))
        _author_extra_points(set_sample, points_specs, times, point_width, fps)
    return layer
