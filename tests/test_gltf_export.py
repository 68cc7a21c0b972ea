"""Tests for cbil_taichi.exporters.gltf: the .glb container, accessors, skins, animation, colours, food.

The file is parsed here with struct + json + numpy (no glTF library), and the skinned school is
evaluated from the file alone (node TRS at a frame, joint hierarchy, inverse bind matrices, joints and
weights) and compared with numpy's skinning of the cache. The inputs are tests/test_usd_export.py's.
"""

from __future__ import annotations

import json
import struct
import sys
from pathlib import Path

import numpy as np
import pytest

from cbil_taichi.errors import UserError
from cbil_taichi.exporters import gltf as gltf_export
from cbil_taichi.rigs import shading
from cbil_taichi.rigs.skinning import linear_blend_skin, quat_to_matrix

if str(Path(__file__).parent) not in sys.path:  # the shared inputs live in test_usd_export (any import mode)
    sys.path.insert(0, str(Path(__file__).parent))
from test_usd_export import circle_cache, rig_and_anim  # noqa: E402

NUM_FISH, NUM_FRAMES, FPS = 4, 10, 24.0

COMPONENTS = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}


# ----------------------------------------------------------------------------------------------------------
# a small glb reader


class Glb:
    """The JSON document and BIN chunk of a .glb, with accessor decoding."""

    def __init__(self, path: Path):
        data = Path(path).read_bytes()
        self.raw = data
        self.magic, self.version, self.length = struct.unpack_from("<III", data, 0)
        json_len, json_type = struct.unpack_from("<II", data, 12)
        self.json_chunk = data[20:20 + json_len]
        self.json_type = json_type
        off = 20 + json_len
        bin_len, self.bin_type = struct.unpack_from("<II", data, off)
        self.bin = data[off + 8:off + 8 + bin_len]
        self.chunk_lengths = (json_len, bin_len)
        self.end = off + 8 + bin_len
        self.doc = json.loads(self.json_chunk)

    def array(self, index: int, normalize: bool = True) -> np.ndarray:
        """Accessor ``index`` as [count, width] (float for normalised integers when ``normalize``)."""
        acc = self.doc["accessors"][index]
        view = self.doc["bufferViews"][acc["bufferView"]]
        dtype = np.dtype(COMPONENTS[acc["componentType"]])
        width = WIDTH[acc["type"]]
        elem = dtype.itemsize * width
        stride = view.get("byteStride", elem)
        start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
        raw = np.frombuffer(self.bin, np.uint8, count=stride * (acc["count"] - 1) + elem, offset=start)
        rows = np.lib.stride_tricks.as_strided(raw, (acc["count"], elem), (stride, 1))
        out = np.ascontiguousarray(rows).view(dtype).reshape(acc["count"], width)
        if normalize and acc.get("normalized"):
            out = out.astype(np.float64) / np.iinfo(dtype).max
        return out

    def node_index(self, name: str) -> int:
        return [n.get("name") for n in self.doc["nodes"]].index(name)


def channels_of(doc: dict) -> dict:
    """{(node, path): (input accessor, output accessor, interpolation)} of the only animation."""
    (anim,) = doc["animations"]
    out = {}
    for ch in anim["channels"]:
        s = anim["samplers"][ch["sampler"]]
        key = (ch["target"]["node"], ch["target"]["path"])
        assert key not in out, f"two channels animate {key}"
        out[key] = (s["input"], s["output"], s.get("interpolation", "LINEAR"))
    return out


def trs_matrix(t, r, s) -> np.ndarray:
    """4x4 column-vector matrix of a glTF TRS (rotation x, y, z, w)."""
    x, y, z, w = np.asarray(r, np.float64) / np.linalg.norm(r)
    rot = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                    [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                    [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    m = np.eye(4)
    m[:3, :3] = rot * np.asarray(s, np.float64)[None, :]
    m[:3, 3] = t
    return m


def node_matrices_at(glb: Glb, frame: int) -> np.ndarray:
    """[nodes, 4, 4] global (column-vector) transforms of every node at keyframe ``frame``."""
    doc = glb.doc
    ch = channels_of(doc)
    local = []
    for k, node in enumerate(doc["nodes"]):
        trs = {"translation": node.get("translation", [0, 0, 0]), "rotation": node.get("rotation", [0, 0, 0, 1]),
               "scale": node.get("scale", [1, 1, 1])}
        for path in trs:
            if (k, path) in ch:
                trs[path] = glb.array(ch[(k, path)][1])[frame]
        local.append(trs_matrix(trs["translation"], trs["rotation"], trs["scale"]))
    world = [None] * len(local)

    def visit(k: int, parent: np.ndarray) -> None:
        world[k] = parent @ local[k]
        for c in doc["nodes"][k].get("children", []):
            visit(c, world[k])

    for root in doc["scenes"][doc["scene"]]["nodes"]:
        visit(root, np.eye(4))
    return np.asarray(world)


def skinned_world_points(glb: Glb, mesh_node: int, frame: int) -> np.ndarray:
    """[V, 3] world positions of a skinned mesh node at ``frame``, by glTF's skinning formula."""
    doc = glb.doc
    node = doc["nodes"][mesh_node]
    skin = doc["skins"][node["skin"]]
    prim = doc["meshes"][node["mesh"]]["primitives"][0]
    world = node_matrices_at(glb, frame)
    ibm = glb.array(skin["inverseBindMatrices"]).reshape(-1, 4, 4).transpose(0, 2, 1)  # column-major
    joint_mats = world[skin["joints"]] @ ibm.astype(np.float64)
    pos = glb.array(prim["attributes"]["POSITION"]).astype(np.float64)
    joints = glb.array(prim["attributes"]["JOINTS_0"]).astype(np.int64)
    weights = glb.array(prim["attributes"]["WEIGHTS_0"]).astype(np.float64)
    skin_mat = np.einsum("vk,vkij->vij", weights, joint_mats[joints])
    homo = np.concatenate([pos, np.ones((len(pos), 1))], axis=1)
    return np.einsum("vij,vj->vi", skin_mat, homo)[:, :3]


def numpy_world_points(cache, rig, anim, fish: int, frame: int) -> np.ndarray:
    local = linear_blend_skin(rig, anim.rotations[frame, fish], anim.translations[frame, fish])
    world = (local * float(cache.body_lengths[fish])) @ quat_to_matrix(cache.orientations[frame, fish])
    return world + cache.positions[frame, fish]


def same_rotation(a: np.ndarray, b: np.ndarray, atol: float = 1e-6) -> bool:
    """Quaternions [..., 4] equal up to sign, row by row."""
    d = np.abs(np.sum(np.asarray(a, np.float64) * b, axis=-1))
    return bool(np.all(np.abs(d - 1.0) < atol))


# ----------------------------------------------------------------------------------------------------------
# fixtures


@pytest.fixture(scope="module")
def inputs():
    cache = circle_cache(NUM_FISH, NUM_FRAMES, FPS)
    rig, anim = rig_and_anim(cache)
    return cache, rig, anim


@pytest.fixture(scope="module")
def glb(inputs, tmp_path_factory):
    cache, rig, anim = inputs
    out = tmp_path_factory.mktemp("glb") / "school.glb"
    assert gltf_export.write_school_glb(out, cache, rig, anim) == [out]
    return Glb(out)


def fish_node(glb: Glb, fish_id: int) -> int:
    return glb.node_index(f"fish_{fish_id:04d}")


def body_node(glb: Glb, fish_id: int) -> int:
    return glb.node_index(f"fish_{fish_id:04d}_body")


# ----------------------------------------------------------------------------------------------------------
# container and accessors


def test_container_header_chunks_and_alignment(glb):
    assert glb.magic == 0x46546C67 and glb.version == 2
    assert glb.length == len(glb.raw) == glb.end
    assert glb.json_type == 0x4E4F534A and glb.bin_type == 0x004E4942
    assert all(n % 4 == 0 for n in glb.chunk_lengths)
    assert glb.json_chunk.rstrip(b" ") == glb.json_chunk.rstrip()  # padded with spaces only
    (buffer,) = glb.doc["buffers"]
    assert "uri" not in buffer
    assert len(glb.bin) - 3 <= buffer["byteLength"] <= len(glb.bin)
    assert glb.doc["asset"]["version"] == "2.0"
    assert glb.doc["scenes"][0]["extras"] == {"fps": FPS, "frames": NUM_FRAMES, "species": "tuna"}


def test_every_accessor_matches_its_view_and_data(glb):
    doc = glb.doc
    buffer_length = doc["buffers"][0]["byteLength"]
    for view in doc["bufferViews"]:
        assert view["byteOffset"] % 4 == 0 and view["byteOffset"] + view["byteLength"] <= buffer_length
        if "byteStride" in view:
            assert view["byteStride"] % 4 == 0 and 4 <= view["byteStride"] <= 252
    for k, acc in enumerate(doc["accessors"]):
        view = doc["bufferViews"][acc["bufferView"]]
        dtype = np.dtype(COMPONENTS[acc["componentType"]])
        elem = dtype.itemsize * WIDTH[acc["type"]]
        stride = view.get("byteStride", elem)
        offset = acc.get("byteOffset", 0)
        assert acc["count"] >= 1
        assert (view["byteOffset"] + offset) % dtype.itemsize == 0, k
        assert offset + stride * (acc["count"] - 1) + elem <= view["byteLength"], k
        data = glb.array(k, normalize=False)
        assert data.shape == (acc["count"], WIDTH[acc["type"]])
        assert np.all(np.isfinite(data)), k
        # min / max are the data's, exactly (floats compared as the float32 they are stored as)
        assert np.array_equal(np.asarray(acc["min"], dtype), data.min(axis=0)), k
        assert np.array_equal(np.asarray(acc["max"], dtype), data.max(axis=0)), k


def test_view_targets_and_strides(glb):
    doc = glb.doc
    vertex_views, index_views, other_views = set(), set(), set()
    for mesh in doc["meshes"]:
        for prim in mesh["primitives"]:
            vertex_views |= {doc["accessors"][a]["bufferView"] for a in prim["attributes"].values()}
            index_views.add(doc["accessors"][prim["indices"]]["bufferView"])
    for skin in doc["skins"]:
        other_views.add(doc["accessors"][skin["inverseBindMatrices"]]["bufferView"])
    for sampler in doc["animations"][0]["samplers"]:
        other_views |= {doc["accessors"][sampler[key]]["bufferView"] for key in ("input", "output")}
    assert all(doc["bufferViews"][v].get("target") == 34962 for v in vertex_views)
    assert all(doc["bufferViews"][v].get("target") == 34963 for v in index_views)
    assert all("target" not in doc["bufferViews"][v] and "byteStride" not in doc["bufferViews"][v]
               for v in other_views)
    # vertex attributes that share a view declare its stride
    users: dict[int, set] = {}
    for mesh in doc["meshes"]:
        for a in mesh["primitives"][0]["attributes"].values():
            users.setdefault(doc["accessors"][a]["bufferView"], set()).add(a)
    for view, accs in users.items():
        if len(accs) > 1:
            assert "byteStride" in doc["bufferViews"][view]


# ----------------------------------------------------------------------------------------------------------
# meshes and skins


def test_one_mesh_and_skin_per_fish_over_shared_buffers(glb, inputs):
    cache, rig, _ = inputs
    doc = glb.doc
    bodies = [body_node(glb, int(i)) for i in cache.ids]
    assert set(bodies) <= set(doc["scenes"][0]["nodes"])  # skinned meshes are scene roots
    meshes = [doc["nodes"][b]["mesh"] for b in bodies]
    skins = [doc["nodes"][b]["skin"] for b in bodies]
    assert len(set(meshes)) == len(set(skins)) == NUM_FISH
    prims = [doc["meshes"][m]["primitives"] for m in meshes]
    assert all(len(p) == 1 and p[0].get("mode", 4) == 4 for p in prims)
    for key in ("POSITION", "NORMAL", "JOINTS_0", "WEIGHTS_0"):
        assert len({p[0]["attributes"][key] for p in prims}) == 1, key  # one accessor for every fish
    assert len({p[0]["indices"] for p in prims}) == 1
    assert len({p[0]["attributes"]["COLOR_0"] for p in prims}) == NUM_FISH  # each fish's own colours
    attrs = prims[0][0]["attributes"]
    np.testing.assert_array_equal(glb.array(attrs["POSITION"]), rig.points)
    np.testing.assert_array_equal(glb.array(prims[0][0]["indices"]).reshape(-1, 3), rig.faces)
    normals = glb.array(attrs["NORMAL"]).astype(np.float64)
    assert np.abs(np.linalg.norm(normals, axis=1) - 1).max() < 1e-6
    acc = doc["accessors"][attrs["JOINTS_0"]]
    assert acc["type"] == "VEC4" and acc["componentType"] in (5121, 5123)


def test_joints_and_weights(glb, inputs):
    _, rig, _ = inputs
    attrs = glb.doc["meshes"][0]["primitives"][0]["attributes"]
    joints = glb.array(attrs["JOINTS_0"]).astype(np.int64)
    weights = glb.array(attrs["WEIGHTS_0"]).astype(np.float64)
    assert joints.shape == weights.shape == (rig.num_points, 4)
    assert np.all(weights >= 0) and np.abs(weights.sum(axis=1) - 1).max() < 1e-6
    assert np.all((joints >= 0) & (joints < rig.num_joints))
    assert np.all(joints[weights == 0] == 0)  # unused slots: joint 0, weight 0
    for row_j, row_w in zip(joints, weights):  # no joint twice among a vertex's influences
        used = row_j[row_w > 0]
        assert len(np.unique(used)) == len(used)
    # the same influences as the rig's
    dense_glb = np.zeros((rig.num_points, rig.num_joints))
    np.add.at(dense_glb, (np.repeat(np.arange(rig.num_points), 4), joints.reshape(-1)), weights.reshape(-1))
    dense_rig = np.zeros_like(dense_glb)
    k = rig.skin_indices.shape[1]
    np.add.at(dense_rig, (np.repeat(np.arange(rig.num_points), k), rig.skin_indices.reshape(-1)),
              rig.skin_weights.reshape(-1))
    np.testing.assert_allclose(dense_glb, dense_rig, atol=1e-6)


def test_skins_joints_hierarchy_and_inverse_bind(glb, inputs):
    cache, rig, _ = inputs
    doc = glb.doc
    leaves = [name.rpartition("/")[2] for name in rig.joint_names]
    ibm_accessors = set()
    for fish_id in cache.ids:
        fish = fish_node(glb, int(fish_id))
        skin = doc["skins"][doc["nodes"][body_node(glb, int(fish_id))]["skin"]]
        joints = skin["joints"]
        assert [doc["nodes"][j]["name"] for j in joints] == [f"fish_{int(fish_id):04d}_{leaf}" for leaf in leaves]
        assert skin["skeleton"] == joints[0]
        assert doc["nodes"][fish]["children"] == [joints[0]]  # the root joint hangs under the fish
        for k, parent in enumerate(rig.parent_indices):
            if parent >= 0:
                assert joints[k] in doc["nodes"][joints[parent]]["children"]
        ibm_accessors.add(skin["inverseBindMatrices"])
    (ibm_acc,) = ibm_accessors  # one accessor for every skin
    acc = doc["accessors"][ibm_acc]
    assert acc["type"] == "MAT4" and acc["count"] == rig.num_joints
    ibm = glb.array(ibm_acc).reshape(-1, 4, 4).transpose(0, 2, 1).astype(np.float64)  # column-major
    bind = np.asarray(rig.bind_world).transpose(0, 2, 1)  # row-vector matrices -> column-vector
    np.testing.assert_allclose(ibm @ bind, np.broadcast_to(np.eye(4), ibm.shape), atol=1e-6)
    np.testing.assert_array_equal(ibm[:, 3], np.broadcast_to([0.0, 0.0, 0.0, 1.0], (rig.num_joints, 4)))


# ----------------------------------------------------------------------------------------------------------
# animation


def test_animation_channels_target_nodes_with_shared_increasing_times(glb, inputs):
    cache, rig, _ = inputs
    doc = glb.doc
    (anim,) = doc["animations"]
    inputs_used = {s["input"] for s in anim["samplers"]}
    assert len(inputs_used) == 1
    times = glb.array(inputs_used.pop())[:, 0]
    assert times.shape == (NUM_FRAMES,) and np.all(np.diff(times) > 0)
    np.testing.assert_allclose(times, np.arange(NUM_FRAMES) / FPS, rtol=0, atol=1e-6)
    for ch in anim["channels"]:
        assert 0 <= ch["target"]["node"] < len(doc["nodes"])
        assert ch["target"]["path"] in ("translation", "rotation", "scale")
        sampler = anim["samplers"][ch["sampler"]]
        out = doc["accessors"][sampler["output"]]
        assert out["count"] == NUM_FRAMES
        assert out["type"] == {"translation": "VEC3", "rotation": "VEC4", "scale": "VEC3"}[ch["target"]["path"]]
        assert sampler.get("interpolation", "LINEAR") in ("LINEAR", "STEP")
        if ch["target"]["path"] == "rotation":
            assert sampler.get("interpolation", "LINEAR") == "LINEAR"
            q = glb.array(sampler["output"]).astype(np.float64)
            assert np.abs(np.linalg.norm(q, axis=1) - 1).max() < 1e-6  # unit quaternions
            assert np.all(np.sum(q[1:] * q[:-1], axis=1) > 0)  # one hemisphere frame to frame
    ch = channels_of(doc)
    expected = NUM_FISH * (2 + rig.num_joints) + cache.extra_points["food"].shape[1] + 1  # + food, 1 eaten
    assert len(ch) == expected


def test_root_and_joint_tracks_are_the_cache_and_the_swim(glb, inputs):
    cache, rig, anim = inputs
    doc = glb.doc
    ch = channels_of(doc)
    for i, fish_id in enumerate(cache.ids):
        fish = fish_node(glb, int(fish_id))
        node = doc["nodes"][fish]
        assert node["scale"] == pytest.approx([float(cache.body_lengths[i])] * 3)
        assert node["extras"] == {"fishId": int(fish_id)}
        # root translation at frame t is the cache position, and its rotation the cache orientation
        np.testing.assert_array_equal(glb.array(ch[(fish, "translation")][1]), cache.positions[:, i])
        q = glb.array(ch[(fish, "rotation")][1])
        assert same_rotation(q[:, [3, 0, 1, 2]], cache.orientations[:, i])
        joints = doc["skins"][doc["nodes"][body_node(glb, int(fish_id))]["skin"]]["joints"]
        for k, joint in enumerate(joints):
            assert (joint, "translation") not in ch and (joint, "scale") not in ch  # constant: on the node
            np.testing.assert_allclose(doc["nodes"][joint]["translation"], anim.translations[0, i, k], atol=0)
            qj = glb.array(ch[(joint, "rotation")][1])
            assert same_rotation(qj[:, [3, 0, 1, 2]], anim.rotations[:, i, k])


@pytest.mark.parametrize("frame", [0, NUM_FRAMES // 2, NUM_FRAMES - 1])
def test_skinned_school_from_the_file_matches_numpy_skinning(glb, inputs, frame):
    cache, rig, anim = inputs
    for i, fish_id in enumerate(cache.ids):
        got = skinned_world_points(glb, body_node(glb, int(fish_id)), frame)
        np.testing.assert_allclose(got, numpy_world_points(cache, rig, anim, i, frame), atol=2e-5)


def test_changing_joint_translations_get_channels(tmp_path, inputs):
    cache, rig, anim = inputs
    translations = np.array(anim.translations)
    translations[:, 1, 3, 1] += np.linspace(0.0, 0.01, NUM_FRAMES, dtype=np.float32)  # fish 1, joint 3 rises
    moved = type(anim)(translations=translations, rotations=anim.rotations, scales=anim.scales,
                       joint_names=anim.joint_names)
    out = tmp_path / "moved.glb"
    gltf_export.write_school_glb(out, cache, rig, moved)
    glb = Glb(out)
    ch = channels_of(glb.doc)
    joint = glb.node_index(f"fish_{int(cache.ids[1]):04d}_{rig.joint_names[3].rpartition('/')[2]}")
    np.testing.assert_array_equal(glb.array(ch[(joint, "translation")][1]), translations[:, 1, 3])
    joint_nodes = {j for skin in glb.doc["skins"] for j in skin["joints"]}
    assert [n for n, path in ch if path == "translation" and n in joint_nodes] == [joint]  # only that joint
    for frame in (0, NUM_FRAMES - 1):
        np.testing.assert_allclose(skinned_world_points(glb, body_node(glb, int(cache.ids[1])), frame),
                                   numpy_world_points(cache, rig, moved, 1, frame), atol=2e-5)


# ----------------------------------------------------------------------------------------------------------
# colours and food


def test_material_and_countershaded_colours(glb, inputs):
    cache, rig, _ = inputs
    doc = glb.doc
    (material,) = doc["materials"][:1]
    pbr = material["pbrMetallicRoughness"]
    assert material["name"] == "tuna"
    assert pbr["baseColorFactor"] == [1.0, 1.0, 1.0, 1.0]
    assert pbr["metallicFactor"] == pytest.approx(shading.METALLIC)
    assert pbr["roughnessFactor"] == pytest.approx(shading.ROUGHNESS)
    expected = shading.fish_vertex_colors(shading.countershade_weights(rig), cache.colors)
    back = rig.points[:, 1] > 0.05
    belly = rig.points[:, 1] < -0.05
    for i, fish_id in enumerate(cache.ids):
        prim = doc["meshes"][doc["nodes"][body_node(glb, int(fish_id))]["mesh"]]["primitives"][0]
        assert prim["material"] == 0
        acc = doc["accessors"][prim["attributes"]["COLOR_0"]]
        assert acc["normalized"] and acc["componentType"] == 5123 and acc["type"] == "VEC4"
        rgba = glb.array(prim["attributes"]["COLOR_0"])
        np.testing.assert_allclose(rgba[:, :3], expected[i], atol=0.6 / 65535)
        assert np.all(rgba[:, 3] == 1.0)
        assert rgba[back, :3].mean() < 0.7 * rgba[belly, :3].mean()  # dark back, light belly


def test_colours_and_material_are_the_usd_shots(glb, inputs, tmp_path):
    """Each fish's COLOR_0 is the primvars:displayColor the USD writer gives the same fish, and the material alike."""
    pxr = pytest.importorskip("pxr")
    from cbil_taichi.exporters.usd import write_school_usd

    cache, rig, anim = inputs
    shot = tmp_path / "school.usda"
    write_school_usd(shot, cache, rig, anim)
    stage = pxr.Usd.Stage.Open(str(shot))
    for fish_id in cache.ids:
        body = stage.GetPrimAtPath(f"/World/School/fish_{int(fish_id):04d}/Body")
        primvar = pxr.UsdGeom.PrimvarsAPI(body).GetPrimvar("displayColor")
        assert primvar.GetInterpolation() == "vertex"
        usd_rgb = np.asarray(primvar.Get(), np.float64)
        prim = glb.doc["meshes"][glb.doc["nodes"][body_node(glb, int(fish_id))]["mesh"]]["primitives"][0]
        np.testing.assert_allclose(glb.array(prim["attributes"]["COLOR_0"])[:, :3], usd_rgb, atol=0.6 / 65535)
    surfaces = [p for p in stage.Traverse() if p.GetAttribute("info:id").Get() == "UsdPreviewSurface"]
    assert surfaces
    pbr = glb.doc["materials"][0]["pbrMetallicRoughness"]
    for surface in surfaces:
        assert surface.GetAttribute("inputs:roughness").Get() == pytest.approx(pbr["roughnessFactor"])
        assert surface.GetAttribute("inputs:metallic").Get() == pytest.approx(pbr["metallicFactor"])


def test_food_points_are_spheres_that_hide_when_eaten(glb, inputs):
    cache, _, _ = inputs
    doc = glb.doc
    food = np.asarray(cache.extra_points["food"])
    root = glb.node_index("food")
    assert root in doc["scenes"][0]["nodes"]
    children = doc["nodes"][root]["children"]
    assert [doc["nodes"][c]["name"] for c in children] == [f"food_{m:03d}" for m in range(food.shape[1])]
    ch = channels_of(doc)
    for m, node in enumerate(children):
        present = np.all(np.isfinite(food[:, m]), axis=1)
        tr = glb.array(ch[(node, "translation")][1])
        np.testing.assert_array_equal(tr[present], food[present, m])
        if present.all():
            assert (node, "scale") not in ch
        else:
            _, out, interp = ch[(node, "scale")]
            assert interp == "STEP"
            np.testing.assert_array_equal(glb.array(out)[:, 0], present.astype(np.float32))
            np.testing.assert_array_equal(tr[~present], np.repeat(tr[present][-1:], (~present).sum(), 0))
    mesh = doc["meshes"][doc["nodes"][children[0]]["mesh"]]
    pos = glb.array(mesh["primitives"][0]["attributes"]["POSITION"])
    assert np.linalg.norm(pos, axis=1) == pytest.approx(gltf_export.FOOD_RADIUS, rel=1e-6)


def test_no_food_node_without_extra_points(tmp_path):
    cache = circle_cache(2, 3, FPS, extra=False)
    rig, anim = rig_and_anim(cache)
    out = tmp_path / "plain.glb"
    gltf_export.write_school_glb(out, cache, rig, anim)
    doc = Glb(out).doc
    assert "food" not in [n.get("name") for n in doc["nodes"]]
    assert len(doc["materials"]) == 1


# ----------------------------------------------------------------------------------------------------------
# bytes and errors


def test_same_input_same_bytes(tmp_path, inputs, glb):
    cache, rig, anim = inputs
    again = tmp_path / "again.glb"
    gltf_export.write_school_glb(again, cache, rig, anim)
    assert again.read_bytes() == glb.raw
    other = circle_cache(NUM_FISH, NUM_FRAMES, FPS)
    other = type(other)(**{**other.__dict__, "colors": other.colors[::-1].copy()})
    changed = tmp_path / "changed.glb"
    gltf_export.write_school_glb(changed, other, rig, anim)
    assert changed.read_bytes() != glb.raw


def test_glb_json_reads_the_document(glb, tmp_path, inputs):
    cache, rig, anim = inputs
    out = tmp_path / "school.glb"
    gltf_export.write_school_glb(out, cache, rig, anim)
    assert gltf_export.glb_json(out) == glb.doc
    not_glb = tmp_path / "not.glb"
    not_glb.write_bytes(b"PK\x03\x04" + bytes(40))
    with pytest.raises(UserError, match="not a binary glTF"):
        gltf_export.glb_json(not_glb)


def test_bad_extension_and_folder_are_user_errors(tmp_path, inputs):
    cache, rig, anim = inputs
    with pytest.raises(UserError, match=r"\.glb"):
        gltf_export.write_school_glb(tmp_path / "school.gltf", cache, rig, anim)
    with pytest.raises(UserError, match="does not exist"):
        gltf_export.write_school_glb(tmp_path / "missing" / "school.glb", cache, rig, anim)
    assert list(tmp_path.iterdir()) == []


def test_wrong_animation_leaves_the_previous_file(tmp_path, inputs):
    cache, rig, anim = inputs
    out = tmp_path / "school.glb"
    out.write_bytes(b"previous")
    short = type(anim)(translations=anim.translations[:-1], rotations=anim.rotations[:-1],
                       scales=anim.scales[:-1], joint_names=anim.joint_names)
    with pytest.raises(ValueError, match="swim.translations"):
        gltf_export.write_school_glb(out, cache, rig, short)
    assert out.read_bytes() == b"previous"
    assert [p.name for p in tmp_path.iterdir()] == ["school.glb"]


def test_failed_write_leaves_no_partial_file(tmp_path, inputs, monkeypatch):
    cache, rig, anim = inputs
    out = tmp_path / "school.glb"
    out.write_bytes(b"previous")

    class DiskFull:
        def __init__(self, path, mode):
            self.fh = open(path, mode)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.fh.close()

        def write(self, data):
            self.fh.write(data[:100])
            raise OSError("disk full")

    monkeypatch.setattr(gltf_export, "open", DiskFull, raising=False)
    with pytest.raises(OSError, match="disk full"):
        gltf_export.write_school_glb(out, cache, rig, anim)
    assert out.read_bytes() == b"previous"
    assert [p.name for p in tmp_path.iterdir()] == ["school.glb"]  # no temporary file left


def test_a_school_over_the_glb_limit_is_refused_before_any_work(tmp_path, inputs, monkeypatch):
    cache, rig, anim = inputs
    size = gltf_export.estimated_bytes(cache, rig)
    monkeypatch.setattr(gltf_export, "MAX_BYTES", size - 1)
    monkeypatch.setattr(gltf_export, "school_gltf", lambda *a: pytest.fail("built the document anyway"))
    with pytest.raises(UserError, match="GiB of glTF, over the 4 GiB"):
        gltf_export.write_school_glb(tmp_path / "school.glb", cache, rig, anim)
    assert list(tmp_path.iterdir()) == []


def test_estimated_bytes_is_a_lower_bound(glb, inputs):
    cache, rig, _ = inputs
    estimate = gltf_export.estimated_bytes(cache, rig)
    assert 0.5 * len(glb.bin) < estimate <= len(glb.bin)


def test_single_frame_shot(tmp_path):
    cache = circle_cache(2, 1, FPS, extra=False)
    rig, anim = rig_and_anim(cache)
    out = tmp_path / "still.glb"
    gltf_export.write_school_glb(out, cache, rig, anim)
    glb = Glb(out)
    for inp, output, _ in channels_of(glb.doc).values():
        assert glb.doc["accessors"][inp]["count"] == glb.doc["accessors"][output]["count"] == 1
    np.testing.assert_allclose(skinned_world_points(glb, body_node(glb, 1), 0),
                               numpy_world_points(cache, rig, anim, 1, 0), atol=2e-5)


def test_branching_skeleton_with_two_influences(tmp_path):
    """A rig that is not a chain (a root with two children) and K = 2 influences exports and skins right."""
    from cbil_taichi.rigs.rig import Rig
    from cbil_taichi.rigs.skinning import local_to_world
    from cbil_taichi.rigs.swim import SkeletalAnimation

    rest = np.tile(np.eye(4), (3, 1, 1))
    rest[1, 3, :3] = (0.0, 0.0, -0.3)
    rest[2, 3, :3] = (0.0, 0.0, 0.3)
    bind = local_to_world(rest, [-1, 0, 0])
    points = np.array([[0.2, 0, 0], [0, 0.1, -0.4], [0, 0.1, 0.4], [-0.2, -0.1, 0], [0, -0.1, 0.1]], np.float32)
    rig = Rig(name="bird", points=points, faces=[[0, 1, 3], [0, 3, 2], [0, 4, 1]],
              normals=points / np.linalg.norm(points, axis=1, keepdims=True), joint_names=("root", "root/l", "root/r"),
              rest_local=rest, bind_world=bind, joint_x=bind[:, 3, 0],
              skin_indices=[[0, 1], [1, 0], [2, 0], [0, 0], [2, 1]],
              skin_weights=[[0.5, 0.5], [0.9, 0.1], [0.8, 0.2], [1.0, 0.0], [0.3, 0.7]])
    cache = circle_cache(2, 5, FPS, extra=False)
    rng = np.random.default_rng(1)
    q = rng.normal(size=(5, 2, 3, 4)).astype(np.float32)
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    tr = np.broadcast_to(rest[:, 3, :3], (5, 2, 3, 3)).astype(np.float32)
    anim = SkeletalAnimation(translations=tr, rotations=q, scales=np.ones_like(tr), joint_names=rig.joint_names)
    out = tmp_path / "bird.glb"
    gltf_export.write_school_glb(out, cache, rig, anim)
    glb = Glb(out)
    root = glb.node_index("fish_0000_root")
    assert glb.doc["nodes"][root]["children"] == [glb.node_index("fish_0000_l"), glb.node_index("fish_0000_r")]
    weights = glb.array(glb.doc["meshes"][0]["primitives"][0]["attributes"]["WEIGHTS_0"])
    assert np.abs(weights.sum(axis=1) - 1).max() < 1e-6 and np.all(weights[:, 2:] == 0)
    for frame in range(5):
        for fish in range(2):
            np.testing.assert_allclose(skinned_world_points(glb, body_node(glb, fish), frame),
                                       numpy_world_points(cache, rig, anim, fish, frame), atol=2e-5)


def _turning_matrices(frames: int) -> np.ndarray:
    """Rigid 4x4s [T, 4, 4]: a half turn about +Y while moving 3 m along +X."""
    out = np.tile(np.eye(4), (frames, 1, 1))
    for t, a in enumerate(np.linspace(0.0, np.pi, frames)):
        out[t, :3, :3] = [[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]]
        out[t, :3, 3] = [3.0 * t / (frames - 1), -4.0, 1.0]
    return out


def test_obstacles_are_meshes_in_the_world_or_animated_rigidly(inputs, tmp_path):
    import trimesh

    from cbil_taichi.exporters.obstacles import ObstacleMesh, rigid_pose

    cache, rig, anim = inputs
    box = trimesh.creation.box(extents=(1.0, 2.0, 0.5))
    keyed = _turning_matrices(NUM_FRAMES)
    obstacles = [ObstacleMesh("rock", box.vertices + [0, -6, 0], box.faces),
                 ObstacleMesh("rock", box.vertices, box.faces, matrices=keyed)]
    out = tmp_path / "school.glb"
    gltf_export.write_school_glb(out, cache, rig, anim, obstacles=obstacles)
    g = Glb(out)
    group = g.node_index("obstacles")
    assert group in g.doc["scenes"][0]["nodes"]
    static, moving = g.node_index("rock"), g.node_index("rock_1")
    assert g.doc["nodes"][group]["children"] == [static, moving]
    for frame in (0, NUM_FRAMES // 2, NUM_FRAMES - 1):
        world = node_matrices_at(g, frame)
        np.testing.assert_allclose(world[static], np.eye(4), atol=1e-6)
        np.testing.assert_allclose(world[moving], keyed[frame], atol=1e-5)
    mesh = g.doc["meshes"][g.doc["nodes"][moving]["mesh"]]["primitives"][0]
    np.testing.assert_allclose(g.array(mesh["attributes"]["POSITION"]), box.vertices, atol=1e-6)
    assert len(g.array(mesh["indices"]).reshape(-1)) == 3 * len(box.faces)
    # rotations round-trip, and a matrix that scales is refused
    _, q = rigid_pose(keyed)
    np.testing.assert_allclose(quat_to_matrix(q, row_vectors=False), keyed[:, :3, :3], atol=1e-9)
    with pytest.raises(ValueError, match="rigid"):
        rigid_pose(np.diag([2.0, 1.0, 1.0, 1.0])[None])
