"""glTF 2.0 binary (.glb) export of a skinned, animated school: one skin and one skinned mesh per fish.

Layout of a file written by :func:`write_school_glb` (node names; ``####`` is the fish id)::

    scene 0 (extras: fps, frames, species)
      School                      identity transform
        fish_####                 translation / rotation animated (the cache's transform), scale = body length,
                                  extras.fishId
          fish_####_root          the rig's joints, one node each, nested as the rig's joint paths;
            fish_####_spine1 ...  translation = rest pose, rotation animated (the swim cycle)
      fish_####_body              mesh ``fish_####`` + skin ``fish_####``, a scene root with no transform
                                  (glTF ignores a skinned mesh node's transform, three.js does not, and the
                                  Khronos validator warns about skinned meshes below other nodes)
      food                        one group per entry of the cache's extra points, named after it
        food_000 ...              a small sphere per point row, translation animated, scale 1 or 0 (STEP)
                                  while the point is present or absent (NaN rows)
      obstacles                   with ``obstacles`` (exporters/obstacles.py): a node per obstacle mesh, in the
        rock ...                  world, or (a moving one) in its own frame with translation / rotation animated

Every fish's mesh is a primitive over the same accessors (POSITION, NORMAL, COLOR_0, JOINTS_0,
WEIGHTS_0, indices) and every skin shares one inverseBindMatrices accessor; only ``COLOR_0`` is the
fish's own: its colour (``cache.colors``, linear RGB) countershaded, dark back and light belly, by the
same rule as the USD materials (rigs/shading.py), as normalised unsigned-short RGBA. All fish share
one metallicRoughness material named after the species, baseColorFactor white (so the base colour
is ``COLOR_0``), roughness and metalness as the USD material's. One animation ``school`` holds every
channel, LINEAR (the food's scale: STEP), its times ``t / fps`` seconds for frames t = 0 .. T-1,
shared by every sampler.

Units and axes: metres, +Y up, right-handed, quaternions (x, y, z, w): the AnimationCache's world
(see cbil_taichi/cache.py) is glTF's, so nothing is converted; only quaternions are reordered from
(w, x, y, z). Matrices: the rigs' row-vector matrices flattened row by row are glTF's column-major
layout of the same transform. Bytes are deterministic for the same input, and the file is written
atomically. No taichi, torch or pxr: numpy, struct and json only.
"""

from __future__ import annotations

import json
import os
import re
import struct
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from cbil_taichi.atomic import atomic_path
from cbil_taichi.errors import UserError

from .obstacles import ObstacleMesh, obstacle_names, rigid_pose
from .points import held_points

if TYPE_CHECKING:
    from cbil_taichi.cache import AnimationCache
    from cbil_taichi.rigs.rig import Rig

__all__ = ["EXTENSION", "FOOD_RADIUS", "MAX_BYTES", "estimated_bytes", "glb_json", "school_gltf",
           "write_school_glb"]

EXTENSION = ".glb"
"""The only file extension :func:`write_school_glb` writes."""
FOOD_RADIUS = 0.01
"""Radius in metres of the sphere that stands for each food point (the USD points' width is 0.02 m)."""

MAX_BYTES = 2 ** 32 - 1
"""A .glb's length field is 32 bits: the largest file it can describe."""

GLB_MAGIC = 0x46546C67  # "glTF"
GLB_VERSION = 2
CHUNK_JSON = 0x4E4F534A  # "JSON"
CHUNK_BIN = 0x004E4942  # "BIN\0"

# accessor component types and buffer-view targets (glTF 2.0, section 3.6)
_UBYTE, _USHORT, _UINT, _FLOAT = 5121, 5123, 5125, 5126
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_TYPES = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4", 16: "MAT4"}
_COMPONENT = {np.dtype(np.uint8): _UBYTE, np.dtype(np.uint16): _USHORT, np.dtype(np.uint32): _UINT,
              np.dtype(np.float32): _FLOAT}

_FOOD_COLOR = [0.45, 0.3, 0.15, 1.0]


# ----------------------------------------------------------------------------------------------------------
# public API


def write_school_glb(path: str | os.PathLike, cache: "AnimationCache", rig: "Rig", swim: Any,
                     obstacles: "Sequence[ObstacleMesh]" = ()) -> list[Path]:
    """Write the school as one binary glTF 2.0 file ``path`` (.glb) and return ``[path]``.

    Takes what :func:`cbil_taichi.exporters.usd.write_school_usd` takes: the ``cache`` (per-fish
    transforms, ids, body lengths, colours, extra points), the ``rig`` (mesh, joints, skin weights at
    unit body length) and ``swim``, the rigs' SkeletalAnimation (local joint translations, rotations
    (w, x, y, z) and scales, [T, N, J, ...]). Joint translations and scales that stay constant over
    the shot are written once on the joint nodes; only those that change get channels. Each
    ``cache.extra_points`` entry ([T, M, 3], NaN rows absent) becomes a group of small spheres, one per
    row, shown (scale 1) while the row is finite and hidden (scale 0) otherwise; ``obstacles`` are meshes
    under the node ``obstacles``, a moving one animated. The layout is in the module docstring. The write is atomic: an error leaves no file and any previous one untouched.
    """
    path = Path(path)
    if path.suffix.lower() != EXTENSION:
        raise UserError(f"{path}: glTF export writes binary glTF, so the name must end in {EXTENSION} "
                        f"(got {path.suffix or 'none'!r})")
    if not path.parent.is_dir():
        raise UserError(f"{path}: folder {path.parent} does not exist; create it first")
    estimate = estimated_bytes(cache, rig)
    if estimate > MAX_BYTES:
        raise UserError(_too_big(estimate))
    gltf, binary = school_gltf(cache, rig, swim, obstacles)
    data = _glb(gltf, binary)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(data)
    return [path]


def estimated_bytes(cache: "AnimationCache", rig: "Rig") -> int:
    """A lower bound on the .glb's size for ``cache`` and ``rig``: its binary data, the JSON left out."""
    t, n, j, v = cache.num_frames, cache.num_agents, rig.num_joints, rig.num_points
    animation = t * n * (j * 16 + 12 + 16) + 4 * t  # joint and root rotations, root translations, times
    colours = n * v * 8
    mesh = v * (12 + 12 + 4 + 16) + int(np.asarray(rig.faces).size) * 2 + j * 64  # shared by every fish
    return animation + colours + mesh


def _too_big(size: int) -> str:
    return (f"the school needs {size / 2 ** 30:.1f} GiB of glTF, over the 4 GiB a .glb can hold; "
            "export fewer fish or a shorter shot, or write USD")


def school_gltf(cache: "AnimationCache", rig: "Rig", swim: Any,
                obstacles: "Sequence[ObstacleMesh]" = ()) -> tuple[dict, bytes]:
    """The glTF JSON document (a dict) and its binary buffer for a school, as :func:`write_school_glb` writes them."""
    _check_inputs(cache, rig, swim)
    b = _Builder()
    t_count, n = cache.num_frames, cache.num_agents
    j_count = rig.num_joints
    parents = rig.parent_indices
    ids = np.asarray(cache.ids)
    names = [f"{rig.agent}_{int(i):04d}" for i in ids]
    leaves = [_identifier(name.rpartition("/")[2]) for name in rig.joint_names]

    # --- shared mesh data, and each fish's countershaded colours --------------------------------------
    from cbil_taichi.rigs import shading

    attributes = _mesh_attributes(b, rig)
    vertex_colors = shading.rig_vertex_colors(rig, cache.colors)  # [N, V, 3]: countershading and stripes
    color_acc = b.add_series(_rgba16(vertex_colors), "VEC4", _ARRAY_BUFFER, normalized=True)
    indices = _indices(b, rig.faces)
    ibm = b.add(_inverse_bind(rig), "MAT4")
    times = b.add((np.arange(t_count, dtype=np.float64) / float(cache.fps)).astype(np.float32), "SCALAR")

    # --- animation data, one buffer view per kind ---------------------------------------------------
    root_tr = b.add_series(np.asarray(cache.positions, np.float32).transpose(1, 0, 2), "VEC3")  # [N] of [T, 3]
    orients = _continuous(_xyzw(cache.orientations))  # [T, N, 4]
    root_rot = b.add_series(orients.transpose(1, 0, 2), "VEC4")
    # [T, N, J, 4] -> [N, J, T, 4]: every (fish, joint) track is contiguous
    joint_rot = _continuous(_xyzw(swim.rotations))
    joint_rot_acc = b.add_series(joint_rot.transpose(1, 2, 0, 3).reshape(n * j_count, t_count, 4), "VEC4")
    joint_tr, tr_moving = _static_or_series(b, np.asarray(swim.translations, np.float32), "VEC3")
    joint_sc, sc_moving = _static_or_series(b, np.asarray(swim.scales, np.float32), "VEC3")

    positions = np.asarray(cache.positions, np.float32)
    lengths = np.asarray(cache.body_lengths, np.float32)

    nodes: list[dict] = [{"name": "School", "children": []}]
    meshes, skins = [], []
    materials = [{"name": _identifier(cache.species), "pbrMetallicRoughness": {
        "baseColorFactor": [1.0, 1.0, 1.0, 1.0], "metallicFactor": shading.METALLIC,
        "roughnessFactor": shading.ROUGHNESS}}]
    samplers, channels = [], []
    bodies = []  # skinned mesh nodes, scene roots

    def animate(node: int, path_name: str, output: int, interpolation: str = "LINEAR") -> None:
        samplers.append({"input": times, "interpolation": interpolation, "output": output})
        channels.append({"sampler": len(samplers) - 1, "target": {"node": node, "path": path_name}})

    for i in range(n):
        fish = len(nodes)
        nodes.append({
            "name": names[i],
            "translation": _floats(positions[0, i]),
            "rotation": _floats(orients[0, i]),
            "scale": _floats(np.repeat(lengths[i], 3)),
            "extras": {"fishId": int(ids[i])},
        })
        nodes[0]["children"].append(fish)
        first_joint = len(nodes)
        joint_nodes = []
        for k in range(j_count):
            node = {"name": f"{names[i]}_{leaves[k]}",
                    "translation": _floats(joint_tr[i, k]),
                    "rotation": _floats(joint_rot[0, i, k])}
            scale = joint_sc[i, k]
            if not np.array_equal(scale, np.ones(3, np.float32)):
                node["scale"] = _floats(scale)
            nodes.append(node)
            joint_nodes.append(first_joint + k)
        for k, p in enumerate(parents):
            parent = nodes[fish] if p < 0 else nodes[first_joint + p]
            parent.setdefault("children", []).append(first_joint + k)

        meshes.append({"name": names[i], "primitives": [
            {"attributes": {**attributes, "COLOR_0": color_acc[i]}, "indices": indices, "material": 0,
             "mode": 4}]})
        roots = [joint_nodes[k] for k in np.flatnonzero(parents < 0)]
        skins.append({"name": names[i], "inverseBindMatrices": ibm, "joints": joint_nodes,
                      "skeleton": roots[0] if len(roots) == 1 else fish})
        body = len(nodes)
        nodes.append({"name": f"{names[i]}_body", "mesh": len(meshes) - 1, "skin": len(skins) - 1})
        bodies.append(body)

        animate(fish, "translation", root_tr[i])
        animate(fish, "rotation", root_rot[i])
        for k in range(j_count):
            animate(joint_nodes[k], "rotation", joint_rot_acc[i * j_count + k])
            if (i, k) in tr_moving:
                animate(joint_nodes[k], "translation", tr_moving[(i, k)])
            if (i, k) in sc_moving:
                animate(joint_nodes[k], "scale", sc_moving[(i, k)])

    scene_nodes = [0] + bodies
    if cache.extra_points:
        scene_nodes += _food(b, cache, nodes, meshes, materials, animate)
    if obstacles:
        scene_nodes.append(_obstacles(b, obstacles, t_count, nodes, meshes, materials, animate))

    gltf: dict[str, Any] = {
        "asset": {"version": "2.0", "generator": "cbil-taichi exporters.gltf"},
        "scene": 0,
        "scenes": [{"name": "school", "nodes": scene_nodes,
                    "extras": {"fps": float(cache.fps), "frames": t_count, "species": str(cache.species)}}],
        "nodes": nodes,
        "meshes": meshes,
        "materials": materials,
        "skins": skins,
        "animations": [{"name": "school", "samplers": samplers, "channels": channels}],
        "accessors": b.accessors,
        "bufferViews": b.views,
        "buffers": [{"byteLength": b.length}],
    }
    return gltf, b.data()


def glb_json(path: str | os.PathLike) -> dict:
    """The JSON chunk of a .glb file as a dict (a quick look at what a file holds; no validation)."""
    with open(path, "rb") as fh:
        head = fh.read(20)
        if len(head) < 20 or struct.unpack_from("<I", head)[0] != GLB_MAGIC:
            raise UserError(f"{path}: not a binary glTF file (no 'glTF' magic); export it again")
        length, kind = struct.unpack_from("<II", head, 12)
        if kind != CHUNK_JSON:
            raise UserError(f"{path}: the first chunk of a .glb must be JSON; export it again")
        return json.loads(fh.read(length))


# ----------------------------------------------------------------------------------------------------------
# checks


def _check_inputs(cache: "AnimationCache", rig: "Rig", swim: Any) -> None:
    t, n, j = cache.num_frames, cache.num_agents, rig.num_joints
    for name, width in (("translations", 3), ("rotations", 4), ("scales", 3)):
        got = np.asarray(getattr(swim, name)).shape
        if got != (t, n, j, width):
            raise ValueError(f"swim.{name} has shape {got}, expected {(t, n, j, width)} "
                             f"(frames, fish, joints of rig {rig.name!r}, {width})")
        if not np.all(np.isfinite(getattr(swim, name))):
            raise ValueError(f"swim.{name} holds NaN or infinite values")
    names = tuple(getattr(swim, "joint_names", ()) or ())
    if names and names != tuple(rig.joint_names):
        raise ValueError(f"swim was made for joints {names[:3]}..., not those of rig {rig.name!r}")
    ids = np.asarray(cache.ids)
    if ids.min() < 0 or len(np.unique(ids)) != n:
        raise ValueError("AnimationCache.ids must be unique and non-negative (they name the fish nodes)")
    for key, pts in cache.extra_points.items():
        shape = np.asarray(pts).shape
        if len(shape) != 3 or shape[0] != t or shape[2] != 3:
            raise ValueError(f"extra_points[{key!r}] has shape {shape}, expected ({t}, M, 3)")


# ----------------------------------------------------------------------------------------------------------
# the binary buffer


class _Builder:
    """Buffer views and accessors over one binary buffer, each view 4-byte aligned."""

    def __init__(self) -> None:
        self.views: list[dict] = []
        self.accessors: list[dict] = []
        self._parts: list[bytes] = []
        self.length = 0

    def view(self, raw: bytes, target: int | None = None, stride: int | None = None) -> int:
        pad = (-self.length) % 4
        if pad:
            self._parts.append(b"\0" * pad)
            self.length += pad
        view = {"buffer": 0, "byteOffset": self.length, "byteLength": len(raw)}
        if stride is not None:
            view["byteStride"] = stride
        if target is not None:
            view["target"] = target
        self.views.append(view)
        self._parts.append(raw)
        self.length += len(raw)
        return len(self.views) - 1

    def accessor(self, view: int, offset: int, arr: np.ndarray, kind: str, normalized: bool = False) -> int:
        """An accessor over ``arr`` [count, width] (already stored at ``offset`` of ``view``), with its min / max."""
        acc = {"bufferView": view, "componentType": _COMPONENT[arr.dtype], "count": int(arr.shape[0]),
               "type": kind}
        if offset:
            acc["byteOffset"] = int(offset)
        if normalized:
            acc["normalized"] = True
        flat = arr.reshape(arr.shape[0], -1)
        acc["min"] = _numbers(flat.min(axis=0))
        acc["max"] = _numbers(flat.max(axis=0))
        self.accessors.append(acc)
        return len(self.accessors) - 1

    def add(self, arr: np.ndarray, kind: str, target: int | None = None, normalized: bool = False) -> int:
        """One buffer view holding ``arr`` and one accessor over all of it."""
        arr = np.ascontiguousarray(arr)
        arr = arr.reshape(arr.shape[0], -1) if arr.ndim > 1 else arr.reshape(-1, 1)
        return self.accessor(self.view(arr.tobytes(), target), 0, arr, kind, normalized)

    def add_series(self, tracks: np.ndarray, kind: str, target: int | None = None,
                   normalized: bool = False) -> list[int]:
        """One buffer view for ``tracks`` [S, T, width] and one accessor per track (float32 unless integer).

        Animation outputs (tracks of T frames) and per-fish vertex colours (tracks of V vertices) use it.
        """
        tracks = np.asarray(tracks)
        tracks = np.ascontiguousarray(tracks, tracks.dtype if tracks.dtype.kind in "ui" else np.float32)
        s, t = tracks.shape[:2]
        flat = tracks.reshape(s, t, -1)
        # vertex attributes that share a view must declare its stride; animation data must not
        stride = flat[0, 0].nbytes if target == _ARRAY_BUFFER else None
        view = self.view(tracks.tobytes(), target, stride)
        lo, hi = flat.min(axis=1), flat.max(axis=1)
        step = flat[0].nbytes
        out = []
        for k in range(s):
            acc = {"bufferView": view, "componentType": _COMPONENT[tracks.dtype], "count": int(t), "type": kind,
                   "min": _numbers(lo[k]), "max": _numbers(hi[k])}
            if k:
                acc["byteOffset"] = k * step
            if normalized:
                acc["normalized"] = True
            self.accessors.append(acc)
            out.append(len(self.accessors) - 1)
        return out

    def data(self) -> bytes:
        return b"".join(self._parts)


def _glb(gltf: dict, binary: bytes) -> bytes:
    """The GLB container: 12-byte header, JSON chunk padded with spaces, BIN chunk padded with zeros."""
    text = json.dumps(gltf, separators=(",", ":"), ensure_ascii=True, allow_nan=False).encode("ascii")
    text += b" " * ((-len(text)) % 4)
    binary += b"\0" * ((-len(binary)) % 4)
    total = 12 + 8 + len(text) + 8 + len(binary)
    if total > MAX_BYTES:
        raise UserError(_too_big(total))
    return b"".join([struct.pack("<III", GLB_MAGIC, GLB_VERSION, total),
                     struct.pack("<II", len(text), CHUNK_JSON), text,
                     struct.pack("<II", len(binary), CHUNK_BIN), binary])


# ----------------------------------------------------------------------------------------------------------
# mesh, skin and tracks


def _mesh_attributes(b: _Builder, rig: "Rig") -> dict:
    joints, weights = _four_influences(rig)
    return {
        "POSITION": b.add(np.asarray(rig.points, np.float32), "VEC3", _ARRAY_BUFFER),
        "NORMAL": b.add(_unit(rig.normals), "VEC3", _ARRAY_BUFFER),
        "JOINTS_0": b.add(joints, "VEC4", _ARRAY_BUFFER),
        "WEIGHTS_0": b.add(weights, "VEC4", _ARRAY_BUFFER),
    }


def _four_influences(rig: "Rig") -> tuple[np.ndarray, np.ndarray]:
    """JOINTS_0 / WEIGHTS_0 [V, 4]: the (at most) four largest weights of each vertex, summing to 1.

    Repeated joints of a vertex are merged; unused slots get joint 0 with weight 0, as the spec asks.
    """
    idx = np.asarray(rig.skin_indices, np.int64)
    wts = np.asarray(rig.skin_weights, np.float64)
    v, j = idx.shape[0], rig.num_joints
    dense = np.zeros((v, j), np.float64)
    np.add.at(dense, (np.repeat(np.arange(v), idx.shape[1]), idx.reshape(-1)), wts.reshape(-1))
    order = np.argsort(-dense, axis=1, kind="stable")[:, :4]
    top = np.take_along_axis(dense, order, axis=1)
    if top.shape[1] < 4:
        order = np.pad(order, ((0, 0), (0, 4 - top.shape[1])))
        top = np.pad(top, ((0, 0), (0, 4 - top.shape[1])))
    total = top.sum(axis=1, keepdims=True)
    if np.any(total <= 0):
        raise ValueError(f"rig {rig.name!r} has vertices with no skin weight")
    top = top / total
    order = np.where(top > 0, order, 0)
    dtype = np.uint8 if j <= 256 else np.uint16
    return order.astype(dtype), top.astype(np.float32)


def _rgba16(rgb: np.ndarray) -> np.ndarray:
    """Linear RGB [..., 3] in [0, 1] -> normalised unsigned-short RGBA [..., 4], alpha 1 (4-byte aligned)."""
    q = np.rint(np.clip(rgb, 0.0, 1.0) * 65535.0).astype(np.uint16)
    return np.concatenate([q, np.full(q.shape[:-1] + (1,), 65535, np.uint16)], axis=-1)


def _unit(v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, np.float64)
    return (v / np.linalg.norm(v, axis=-1, keepdims=True)).astype(np.float32)


def _indices(b: _Builder, faces: np.ndarray) -> int:
    flat = np.asarray(faces).reshape(-1)
    dtype = np.uint16 if flat.max() < 65535 else np.uint32  # 65535 is the primitive-restart value
    return b.add(flat.astype(dtype), "SCALAR", _ELEMENT_ARRAY_BUFFER)


def _inverse_bind(rig: "Rig") -> np.ndarray:
    inv = np.linalg.inv(np.asarray(rig.bind_world, np.float64))
    inv[:, :, 3] = (0.0, 0.0, 0.0, 1.0)  # exactly affine, as glTF requires
    return inv.astype(np.float32).reshape(-1, 16)


def _xyzw(q: np.ndarray) -> np.ndarray:
    """(w, x, y, z) [..., 4] -> unit (x, y, z, w) float32."""
    q = np.asarray(q, np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.concatenate([q[..., 1:4], q[..., :1]], axis=-1).astype(np.float32)


def _continuous(q: np.ndarray) -> np.ndarray:
    """Flip quaternions [T, ...,  4] so that consecutive frames lie in one hemisphere.

    glTF's LINEAR rotation is a slerp along the shorter arc either way, but importers that key quaternion
    components (Blender) interpolate them one by one, where a sign flip would spin the joint.
    """
    if q.shape[0] < 2:
        return q
    dots = np.sum(q[1:].astype(np.float64) * q[:-1], axis=-1)
    signs = np.cumprod(np.where(dots < 0, -1.0, 1.0), axis=0)
    out = q.copy()
    out[1:] *= signs[..., None].astype(np.float32)
    return out


def _static_or_series(b: _Builder, values: np.ndarray, kind: str) -> tuple[np.ndarray, dict]:
    """Frame-0 values [N, J, w] for the joint nodes, and {(fish, joint): accessor} for the tracks that change."""
    first = values[0]
    moving = np.argwhere(np.any(values != first[None], axis=(0, 3)))  # [(fish, joint)] in order
    tracks = {}
    if len(moving):
        series = values[:, moving[:, 0], moving[:, 1]].transpose(1, 0, 2)  # [S, T, w]
        accs = b.add_series(series, kind)
        tracks = {(int(i), int(k)): acc for (i, k), acc in zip(moving, accs)}
    return first, tracks


def _food(b: _Builder, cache: "AnimationCache", nodes: list, meshes: list, materials: list, animate) -> list[int]:
    """One group node per extra-point entry (scene roots, returned), one child per row with a small sphere,
    its translation animated and its scale 1 or 0 as the row is present or not."""
    verts, faces = _sphere(FOOD_RADIUS)
    materials.append({"name": "food", "pbrMetallicRoughness": {
        "baseColorFactor": _FOOD_COLOR, "metallicFactor": 0.0, "roughnessFactor": 0.8}})
    mesh_attrs = {"POSITION": b.add(verts, "VEC3", _ARRAY_BUFFER),
                  "NORMAL": b.add(_unit(verts), "VEC3", _ARRAY_BUFFER)}
    meshes.append({"name": "food", "primitives": [
        {"attributes": mesh_attrs, "indices": _indices(b, faces), "material": len(materials) - 1, "mode": 4}]})
    food_mesh = len(meshes) - 1

    roots = []
    taken = {"School"}
    for key in sorted(cache.extra_points):
        pts = np.asarray(cache.extra_points[key], np.float32)  # [T, M, 3]
        filled, present = held_points(pts)
        name = _identifier(key)
        while name in taken:
            name += "_points"
        taken.add(name)
        group = len(nodes)
        nodes.append({"name": name, "children": []})
        roots.append(group)
        tr = b.add_series(filled.transpose(1, 0, 2), "VEC3")
        scale = np.repeat(present.T[:, :, None].astype(np.float32), 3, axis=2)  # [M, T, 3]
        hidden = ~present.all(axis=0)
        sc = b.add_series(scale[hidden], "VEC3") if hidden.any() else []
        sc_of = dict(zip(np.flatnonzero(hidden).tolist(), sc))
        for m in range(pts.shape[1]):
            node = len(nodes)
            nodes.append({"name": f"{name}_{m:03d}", "mesh": food_mesh, "translation": _floats(filled[0, m]),
                          "scale": _floats(scale[m, 0])})
            nodes[group]["children"].append(node)
            animate(node, "translation", tr[m])
            if m in sc_of:
                animate(node, "scale", sc_of[m], "STEP")
    return roots


def _obstacles(b: _Builder, obstacles, frames: int, nodes: list, meshes: list, materials: list, animate) -> int:
    """The node ``obstacles`` (a scene root, returned) with a child per obstacle: its mesh (smooth normals), in the
    world or, keyed, in its own frame with its translation and rotation animated at every frame."""
    group = len(nodes)
    nodes.append({"name": "obstacles", "children": []})
    for obstacle, name in zip(obstacles, obstacle_names(obstacles, _identifier)):
        verts = np.asarray(obstacle.vertices, np.float32).reshape(-1, 3)
        faces = np.asarray(obstacle.faces, np.int64).reshape(-1, 3)
        normals = np.zeros_like(verts)
        tri = verts[faces]
        face_normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # area-weighted
        for k in range(3):
            np.add.at(normals, faces[:, k], face_normals)
        flat = np.linalg.norm(normals, axis=1) < 1e-12  # faces that cancel (a two-sided sheet): any unit normal
        normals[flat] = (0.0, 1.0, 0.0)
        materials.append({"name": "obstacle", "pbrMetallicRoughness": {
            "baseColorFactor": [*map(float, obstacle.color), 1.0], "metallicFactor": 0.0, "roughnessFactor": 0.9}})
        meshes.append({"name": name, "primitives": [
            {"attributes": {"POSITION": b.add(verts, "VEC3", _ARRAY_BUFFER),
                            "NORMAL": b.add(_unit(normals), "VEC3", _ARRAY_BUFFER)},
             "indices": _indices(b, faces), "material": len(materials) - 1, "mode": 4}]})
        node = len(nodes)
        nodes.append({"name": name, "mesh": len(meshes) - 1})
        nodes[group]["children"].append(node)
        matrices = obstacle.frame_matrices(frames)
        if matrices is not None:
            translations, rotations = rigid_pose(matrices)
            xyzw = _xyzw(rotations).astype(np.float32)
            nodes[node].update(translation=_floats(translations[0]), rotation=_floats(xyzw[0]))
            animate(node, "translation", b.add(translations.astype(np.float32), "VEC3"))
            animate(node, "rotation", b.add(xyzw, "VEC4"))
    return group


def _sphere(radius: float) -> tuple[np.ndarray, np.ndarray]:
    """An icosphere (one subdivision: 42 vertices, 80 faces) of ``radius``, counter-clockwise outward faces."""
    p = (1.0 + 5.0 ** 0.5) / 2.0
    verts = [(-1, p, 0), (1, p, 0), (-1, -p, 0), (1, -p, 0), (0, -1, p), (0, 1, p), (0, -1, -p), (0, 1, -p),
             (p, 0, -1), (p, 0, 1), (-p, 0, -1), (-p, 0, 1)]
    faces = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4), (11, 10, 2),
             (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8), (3, 8, 9), (4, 9, 5),
             (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    verts = [np.asarray(v, np.float64) / np.linalg.norm(v) for v in verts]
    mids: dict[tuple[int, int], int] = {}

    def mid(a: int, c: int) -> int:
        key = (min(a, c), max(a, c))
        if key not in mids:
            m = verts[a] + verts[c]
            verts.append(m / np.linalg.norm(m))
            mids[key] = len(verts) - 1
        return mids[key]

    out = []
    for a, c, d in faces:
        ab, bc, ca = mid(a, c), mid(c, d), mid(d, a)
        out += [(a, ab, ca), (c, bc, ab), (d, ca, bc), (ab, bc, ca)]
    return (np.asarray(verts) * radius).astype(np.float32), np.asarray(out, np.int64)


# ----------------------------------------------------------------------------------------------------------
# JSON helpers


def _identifier(name: str) -> str:
    """A node-name-safe identifier (three.js's PropertyBinding reserves '[]./:' and spaces)."""
    return re.sub(r"[^A-Za-z0-9_]", "_", str(name)) or "_"


def _floats(values) -> list[float]:
    return [float(v) for v in np.asarray(values, np.float32).reshape(-1)]


def _numbers(values: np.ndarray) -> list:
    if values.dtype.kind == "f":
        return [float(v) for v in values]
    return [int(v) for v in values]
