"""Tests for cbil_taichi.rigs.rig / fish / skinning: the procedural tuna rig and the species' rigs."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import numpy as np
import pytest
import trimesh

from cbil_taichi.rigs.fish import FishRigParams, build_fish_rig
from cbil_taichi.rigs.rig import Rig
from cbil_taichi.rigs.skinning import linear_blend_skin, local_to_world, quat_to_matrix


@pytest.fixture(scope="module")
def rig() -> Rig:
    return build_fish_rig(FishRigParams(), name="tuna")


def _part_mesh(rig: Rig, name: str) -> trimesh.Trimesh:
    s = rig.part(name)
    keep = np.all((rig.faces >= s.start) & (rig.faces < s.stop), axis=1)
    return trimesh.Trimesh(rig.points[s], rig.faces[keep] - s.start, process=False)


def _identity_quats(*shape: int) -> np.ndarray:
    q = np.zeros(shape + (4,), np.float32)
    q[..., 0] = 1.0
    return q


def test_joint_chain(rig):
    assert rig.num_joints == 12 and rig.num_joints >= 10
    assert rig.joint_names[0] == "root"
    for i in range(1, rig.num_joints):
        assert rig.joint_names[i].startswith(rig.joint_names[i - 1] + "/")
    np.testing.assert_array_equal(rig.parent_indices, np.arange(-1, rig.num_joints - 1))
    assert np.all(np.diff(rig.joint_x) < 0), "joints run head -> tail"
    assert rig.joint_x[0] == pytest.approx(0.35) and rig.joint_x[-1] == pytest.approx(-0.42)
    spacing = -np.diff(rig.joint_x)
    assert spacing[-1] < spacing[0], "denser toward the tail"
    np.testing.assert_allclose(local_to_world(rig.rest_local, rig.parent_indices), rig.bind_world)
    np.testing.assert_allclose(rig.bind_world[:, 3, :3], np.stack([rig.joint_x, 0 * rig.joint_x, 0 * rig.joint_x], 1),
                               atol=1e-6)
    assert rig.rest_local.dtype == np.float64 and rig.bind_world.dtype == np.float64


def test_dtypes_and_size(rig):
    assert rig.points.dtype == np.float32 and rig.normals.dtype == np.float32
    assert rig.faces.dtype == np.int32 and rig.skin_indices.dtype == np.int32
    assert rig.skin_weights.dtype == np.float32 and rig.joint_x.dtype == np.float32
    assert 500 <= rig.num_points <= 3000


def test_skin_weights(rig):
    assert rig.skin_indices.shape == rig.skin_weights.shape == (rig.num_points, 4)
    assert np.all(rig.skin_weights >= 0)
    np.testing.assert_allclose(rig.skin_weights.sum(axis=1), 1.0, atol=1e-6)
    assert np.all(rig.skin_weights.max(axis=1) > 0.25), "every vertex has a real influence"
    assert np.all((rig.skin_indices >= 0) & (rig.skin_indices < rig.num_joints))
    used = np.unique(rig.skin_indices[rig.skin_weights > 0.05])
    np.testing.assert_array_equal(used, np.arange(rig.num_joints))


def test_skin_weights_are_smooth_along_the_body(rig):
    body = rig.part("body")
    x = rig.points[body, 0]
    mean_joint = (rig.skin_weights[body] * rig.skin_indices[body]).sum(axis=1)
    order = np.argsort(-x, kind="stable")
    assert np.all(np.diff(mean_joint[order]) >= -1e-5), "influence moves monotonically head -> tail"
    # no jumps between neighbouring rings: bounded by a little more than one joint
    assert np.max(np.diff(mean_joint[order])) < 1.0


def test_fins_follow_their_root(rig):
    for name in ("dorsal_fin", "pectoral_fin_right", "pectoral_fin_left"):
        idx = rig.skin_indices[rig.part(name)]
        assert idx.max() <= 6, f"{name} is weighted to joints near its root"


def test_mesh_closed_and_outward(rig):
    mesh = trimesh.Trimesh(rig.points, rig.faces, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent
    for name, _, _ in rig.parts:
        part = _part_mesh(rig, name)
        assert part.is_watertight, name
        assert part.volume > 0, f"{name} faces point inward"
    np.testing.assert_allclose(np.linalg.norm(rig.normals, axis=1), 1.0, atol=1e-4)
    body = rig.points[rig.part("body")]
    radial = body.copy()
    radial[:, 0] = 0.0
    ok = np.linalg.norm(radial, axis=1) > 0.01
    dots = np.einsum("ij,ij->i", rig.normals[rig.part("body")][ok], radial[ok])
    assert np.all(dots > 0), "body normals point outward"


def test_bounds_and_proportions(rig):
    lo, hi = rig.points.min(axis=0), rig.points.max(axis=0)
    assert lo[0] == pytest.approx(-0.5, abs=1e-6) and hi[0] == pytest.approx(0.5, abs=1e-6)
    body = rig.points[rig.part("body")]
    p = FishRigParams()
    height = body[:, 1].max() - body[:, 1].min()
    width = body[:, 2].max() - body[:, 2].min()
    assert height == pytest.approx(p.height_ratio, rel=0.05)
    assert width == pytest.approx(p.width_ratio, rel=0.05)
    # maximum girth about a third from the head
    x_max = body[np.argmax(body[:, 1]), 0]
    assert 0.5 - x_max == pytest.approx(p.girth_position, abs=0.05)


def test_peduncle_is_narrow(rig):
    body = rig.points[rig.part("body")]
    near = np.abs(body[:, 0] - (-0.42)) < 0.02
    ped_height = 2 * np.abs(body[near, 1]).max()
    max_height = body[:, 1].max() - body[:, 1].min()
    assert ped_height < 0.25 * max_height
    assert ped_height == pytest.approx(FishRigParams().peduncle_ratio, rel=0.2)


def test_caudal_fin_is_forked(rig):
    fin = rig.points[rig.part("caudal_fin")]
    p = FishRigParams()
    midline = np.abs(fin[:, 1]) < 0.01
    lobes = np.abs(fin[:, 1]) > 0.4 * p.caudal_span
    assert fin[:, 1].max() - fin[:, 1].min() == pytest.approx(p.caudal_span, rel=0.02)
    trailing_mid, trailing_lobes = fin[midline, 0].min(), fin[lobes, 0].min()
    assert trailing_mid > trailing_lobes + 0.5 * p.caudal_fork_depth, "the notch sits ahead of the lobe tips"
    assert trailing_lobes == pytest.approx(-0.5, abs=0.01)


def test_params_change_the_shape():
    slim = build_fish_rig(FishRigParams(height_ratio=0.18, width_ratio=0.1, num_joints=10), name="slim")
    body = slim.points[slim.part("body")]
    assert body[:, 1].max() - body[:, 1].min() == pytest.approx(0.18, rel=0.05)
    assert slim.num_joints == 10 and slim.name == "slim"
    with pytest.raises(ValueError):
        FishRigParams(peduncle_ratio=0.3)


def test_validate_rejects_bad_rigs(rig):
    bad_weights = rig.skin_weights.copy()
    bad_weights[0] = [0.5, 0.2, 0.0, 0.0]
    with pytest.raises(ValueError, match="sum to 1"):
        dataclasses.replace(rig, skin_weights=bad_weights)
    neg = rig.skin_weights.copy()
    neg[0] = [1.5, -0.5, 0.0, 0.0]
    with pytest.raises(ValueError, match="non-negative"):
        dataclasses.replace(rig, skin_weights=neg)
    with pytest.raises(ValueError, match="bind_world"):
        dataclasses.replace(rig, bind_world=rig.bind_world * 2)
    with pytest.raises(ValueError, match="faces"):
        dataclasses.replace(rig, faces=rig.faces + rig.num_points)
    with pytest.raises(ValueError, match="parent"):
        dataclasses.replace(rig, joint_names=("root",) + tuple(f"x/j{i}" for i in range(1, rig.num_joints)))
    with pytest.raises(ValueError, match="skin_indices"):
        dataclasses.replace(rig, skin_indices=np.pad(rig.skin_indices, ((0, 0), (0, 1))),
                            skin_weights=np.pad(rig.skin_weights, ((0, 0), (0, 1))))


def test_quaternion_convention():
    half = np.sqrt(0.5)
    about_y = np.array([half, 0.0, half, 0.0])  # +90 deg about +Y
    np.testing.assert_allclose(np.array([1.0, 0.0, 0.0]) @ quat_to_matrix(about_y), [0, 0, -1], atol=1e-12)
    about_z = np.array([half, 0.0, 0.0, half])
    np.testing.assert_allclose(np.array([1.0, 0.0, 0.0]) @ quat_to_matrix(about_z), [0, 1, 0], atol=1e-12)


def test_lbs_rest_pose_and_rigid_rotation(rig):
    rest = linear_blend_skin(rig, _identity_quats(rig.num_joints))
    np.testing.assert_allclose(rest, rig.points, atol=1e-6)
    # rotating only the root rotates the whole fish rigidly about the root joint
    q = _identity_quats(rig.num_joints)
    angle = 0.3
    q[0] = [np.cos(angle / 2), 0.0, np.sin(angle / 2), 0.0]
    posed = linear_blend_skin(rig, q)
    pivot = np.array([rig.joint_x[0], 0.0, 0.0])
    expected = (rig.points - pivot) @ quat_to_matrix(q[0]) + pivot
    np.testing.assert_allclose(posed, expected, atol=1e-5)


def test_lbs_batches(rig):
    q = _identity_quats(3, 2, rig.num_joints)
    assert linear_blend_skin(rig, q).shape == (3, 2, rig.num_points, 3)


def test_rigs_import_only_numpy_and_trimesh():
    code = ("import sys, cbil_taichi.rigs, cbil_taichi.rigs.swim; "
            "print(','.join(m for m in ('taichi', 'torch', 'pxr') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


# --- species rigs (the [rig] tables of cbil_taichi/species/*.toml) ---------------------------------


def _species_rig(name: str) -> tuple[FishRigParams, Rig]:
    from cbil_taichi.config import load_species

    params = FishRigParams(**load_species(name).rig)
    return params, build_fish_rig(params, name=name)


def _side_area(rig: Rig, part: str) -> float:
    """Area of a thin part seen from the side (projected on the body XY plane): half its faces' projected area."""
    s = rig.part(part)
    keep = np.all((rig.faces >= s.start) & (rig.faces < s.stop), axis=1)
    tri = rig.points[rig.faces[keep]].astype(np.float64)
    tri[..., 2] = 0.0
    return float(0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum() / 2)


def _body_extent(rig: Rig, axis: int) -> float:
    body = rig.points[rig.part("body")]
    return float(body[:, axis].max() - body[:, axis].min())


def test_tuna_caudal_fin_has_area_from_the_side():
    """The lunate caudal fin is a crescent with a visible chord, not a line: area and lobe chord in side view."""
    p, rig = _species_rig("tuna")
    area = _side_area(rig, "caudal_fin")
    assert area > 0.011, area  # the default rig's fin: 0.0104 BL^2
    assert p.caudal_span ** 2 / area < 7.0, "aspect ratio of a tuna's lunate fin, not a sliver"
    fin = rig.points[rig.part("caudal_fin")]
    half = 0.5 * p.caudal_span
    mid_lobe = np.abs(np.abs(fin[:, 1]) - 0.5 * half) < 0.02
    assert np.ptp(fin[mid_lobe, 0]) > 0.05, "each lobe is over 5 % of the body length wide half way out"
    assert np.ptp(fin[:, 2]) < 2 * p.fin_thickness, "still a thin fin seen from above"


def test_shark_and_angelfish_depths_follow_their_files():
    shark_p, shark = _species_rig("shark")
    angel_p, angel = _species_rig("angelfish")
    for p, rig in ((shark_p, shark), (angel_p, angel)):
        assert _body_extent(rig, 1) == pytest.approx(p.height_ratio, rel=0.05)
        assert _body_extent(rig, 2) == pytest.approx(p.width_ratio, rel=0.05)
    assert _body_extent(angel, 1) / _body_extent(shark, 1) > 2.5, "the angelfish is deep, the shark slender"
    # the angelfish is laterally compressed (width a quarter of its depth), the shark nearly round
    assert _body_extent(angel, 2) / _body_extent(angel, 1) < 0.3
    assert _body_extent(shark, 2) / _body_extent(shark, 1) > 0.8


def test_shark_has_a_heterocercal_tail_and_a_tall_dorsal():
    p, rig = _species_rig("shark")
    fin = rig.points[rig.part("caudal_fin")]
    upper, lower = fin[:, 1].max(), -fin[:, 1].min()
    assert upper / lower == pytest.approx(1.0 / p.caudal_lower_ratio, rel=0.05)
    assert fin[np.argmax(fin[:, 1]), 0] < fin[np.argmin(fin[:, 1]), 0] - 0.1, "the upper lobe reaches further back"
    dorsal = rig.points[rig.part("dorsal_fin")]
    body = rig.points[rig.part("body")]
    assert dorsal[:, 1].max() - body[:, 1].max() == pytest.approx(p.dorsal_fin_height, abs=0.015)


def test_angelfish_tail_is_rounded_and_its_median_fins_are_long():
    p, rig = _species_rig("angelfish")
    fin = rig.points[rig.part("caudal_fin")]
    assert abs(fin[np.argmin(fin[:, 0]), 1]) < 0.02, "a rounded tail reaches furthest back at its middle"
    for part in ("dorsal_fin", "anal_fin"):
        assert np.ptp(rig.points[rig.part(part), 0]) > 0.25, f"the {part} runs along the body"


def _fish_species() -> list[str]:
    from cbil_taichi.config import builtin_species, load_species

    return [n for n in builtin_species() if load_species(n).kind == "fish"]


@pytest.mark.parametrize("name", _fish_species())
def test_species_rigs_are_closed_and_normalised(name):
    p, rig = _species_rig(name)
    assert rig.points[:, 0].min() == pytest.approx(-0.5, abs=1e-6) and rig.points[:, 0].max() == pytest.approx(0.5, abs=1e-6)
    np.testing.assert_allclose(rig.skin_weights.sum(axis=1), 1.0, atol=1e-6)
    assert np.all(rig.skin_weights >= 0)
    for part_name, _, _ in rig.parts:
        part = _part_mesh(rig, part_name)
        assert part.is_watertight and part.volume > 0, (name, part_name)
    assert ("anal_fin" in [n for n, _, _ in rig.parts]) == (p.anal_fin_height > 0)
    for part_name in ("dorsal_fin", "anal_fin", "pectoral_fin_left"):
        if part_name in [n for n, _, _ in rig.parts]:
            front, chord = p.fin_root(part_name.split("_")[0])
            x = rig.points[rig.part(part_name), 0]
            assert x.max() <= front + 0.03, f"{name} {part_name} starts at its root"


@pytest.mark.parametrize("field,value", [("height_ratio", 1.5), ("caudal_lower_ratio", 0.0), ("dorsal_fin_start", 0.95),
                                         ("caudal_fork_depth", 0.0), ("num_joints", 3.5), ("pectoral_droop_deg", 95.0),
                                         ("tail_joint_x", -0.49), ("anal_fin_height", -0.1),
                                         ("back_color", [0.1, 0.2]), ("stripe_color", [0.1, 0.2, 1.5]),
                                         ("caudal_color", "yellow"), ("spots", -1), ("spots", 2.5),
                                         ("fin_tips", 1.0), ("interstripe_lift", 2.0), ("spot_height", 1.0)])
def test_bad_params_name_their_field(field, value):
    with pytest.raises(ValueError, match=rf"^{field} = "):
        FishRigParams(**{field: value})
