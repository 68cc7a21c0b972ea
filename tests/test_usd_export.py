"""Tests for cbil_taichi.exporters.usd (UsdSkel shot + rig asset) and exporters.points.

The inputs (a small circling school, a rig and its swim animation) come from the helpers at the top;
tests/test_blender_import.py reuses them; the rig and swim cycle are the shipped ``cbil_taichi.rigs``.
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import pytest
from pxr import Gf, Sdf, Usd, UsdGeom, UsdShade, UsdSkel, UsdValidation, Vt

from cbil_taichi.cache import AnimationCache
from cbil_taichi.errors import UserError
from cbil_taichi.exporters import points as points_export
from cbil_taichi.exporters import usd as usd_export
from cbil_taichi.exporters import usd_material


def circle_cache(num_fish: int = 5, num_frames: int = 12, fps: float = 30.0, extra: bool = True) -> AnimationCache:
    """``num_fish`` fish swimming counter-clockwise (seen from +Y) on circles of radius 2-3 m."""
    t = np.arange(num_frames, dtype=np.float64)[:, None] / fps
    i = np.arange(num_fish, dtype=np.float64)[None, :]
    radius = 2.0 + 0.25 * i
    omega = 0.5  # rad/s
    ang = omega * t + 2 * np.pi * i / num_fish
    pos = np.stack([radius * np.cos(ang), 0.2 * i + 0 * t, -radius * np.sin(ang)], axis=-1)
    # Heading is the tangent (-sin, 0, -cos); yaw about +Y that maps +X to it: yaw = ang + pi/2.
    yaw = ang + np.pi / 2
    quat = np.stack([np.cos(yaw / 2), 0 * yaw, np.sin(yaw / 2), 0 * yaw], axis=-1)
    speeds = np.broadcast_to(radius * omega, (num_frames, num_fish))
    extra_points = {}
    if extra:
        food = np.zeros((num_frames, 3, 3), np.float32)
        food[:, :, 1] = np.linspace(1.0, 0.0, num_frames)[:, None]
        food[:, :, 0] = [0.0, 0.5, 1.0]
        food[num_frames // 2:, 2] = np.nan  # the third pellet is eaten half-way
        extra_points["food"] = food
    rng = np.random.default_rng(0)
    return AnimationCache(
        positions=pos.astype(np.float32),
        orientations=quat.astype(np.float32),
        speeds=np.ascontiguousarray(speeds, np.float32),
        turn_rates=np.full((num_frames, num_fish), omega, np.float32),
        ids=np.arange(num_fish, dtype=np.int32),
        body_lengths=(0.8 + 0.4 * rng.random(num_fish)).astype(np.float32),
        colors=rng.random((num_fish, 3)).astype(np.float32),
        phase_offsets=(2 * np.pi * rng.random(num_fish)).astype(np.float32),
        fps=fps,
        species="tuna",
        extra_points=extra_points,
    )


def rig_and_anim(cache: AnimationCache):
    """(rig, skeletal animation) for ``cache`` from the shipped rigs package."""
    from cbil_taichi.rigs.fish import FishRigParams, build_fish_rig
    from cbil_taichi.rigs.swim import SwimParams, animate_swim

    rig = build_fish_rig(FishRigParams(), name="tuna")
    return rig, animate_swim(rig, cache, SwimParams())


# ----------------------------------------------------------------------------------------------------------
# fixtures and readers

NUM_FISH, NUM_FRAMES, FPS = 5, 12, 24.0


@pytest.fixture(scope="module")
def shot_inputs():
    cache = circle_cache(NUM_FISH, NUM_FRAMES, FPS)
    rig, anim = rig_and_anim(cache)
    return cache, rig, anim


@pytest.fixture(scope="module", params=[".usda", ".usdc"])
def exported(request, tmp_path_factory, shot_inputs):
    cache, rig, anim = shot_inputs
    out = tmp_path_factory.mktemp("shot") / f"school{request.param}"
    files = usd_export.write_school_usd(out, cache, rig, anim)
    return out, files, Usd.Stage.Open(str(out))


def skel_roots(stage):
    return [UsdSkel.Root(p) for p in stage.Traverse() if p.IsA(UsdSkel.Root)]


def validation_errors(stage):
    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    errors = UsdValidation.ValidationContext(validators).Validate(stage)
    return [f"{e.GetName()}: {e.GetMessage()}" for e in errors
            if e.GetType() == UsdValidation.ValidationErrorType.Error]


def skinned_points(stage, fish_path, times):
    """{time: [V, 3]} skinned mesh points (SkelRoot-local space) of one fish, through UsdSkel.Cache."""
    root = UsdSkel.Root(stage.GetPrimAtPath(fish_path))
    cache = UsdSkel.Cache()
    assert cache.Populate(root, Usd.TraverseInstanceProxies())
    (binding,) = cache.ComputeSkelBindings(root, Usd.TraverseInstanceProxies())
    skel_query = cache.GetSkelQuery(binding.GetSkeleton())
    assert skel_query.GetAnimQuery(), "the skeleton has no animation source"
    (target,) = binding.GetSkinningTargets()
    rest = target.GetPrim().GetAttribute("points").Get()
    out = {}
    for t in times:
        pts = Vt.Vec3fArray(rest)
        assert target.ComputeSkinnedPoints(skel_query.ComputeSkinningTransforms(t), pts, t)
        out[t] = np.asarray(pts, np.float64)
    return np.asarray(rest, np.float64), out


# ----------------------------------------------------------------------------------------------------------
# the shot


def test_files_and_relative_reference(exported, shot_inputs):
    out, files, stage = exported
    rig = shot_inputs[1]
    rig_file = out.with_name(usd_export.rig_asset_name(out, rig.name))
    assert files == [out, rig_file]
    assert all(f.is_file() for f in files)
    assert sorted(p.name for p in out.parent.iterdir()) == sorted(f.name for f in files), "temp files left"
    crate = out.suffix == ".usdc"
    for f in files:
        assert f.read_bytes().startswith(b"PXR-USDC" if crate else b"#usda 1.0")
    layer = stage.GetRootLayer()
    for root in skel_roots(stage):
        refs = layer.GetPrimAtPath(root.GetPath()).referenceList.prependedItems
        assert [r.assetPath for r in refs] == [f"./{rig_file.name}"]
        assert not os.path.isabs(refs[0].assetPath)
    assert stage.GetCompositionErrors() == []


def test_stage_metadata(exported):
    stage = exported[2]
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y
    assert stage.GetTimeCodesPerSecond() == FPS
    assert stage.GetFramesPerSecond() == FPS
    assert stage.GetStartTimeCode() == 0
    assert stage.GetEndTimeCode() == NUM_FRAMES - 1
    assert stage.GetDefaultPrim().GetPath() == Sdf.Path("/World")


def test_no_validation_errors(exported):
    out, files, stage = exported
    assert validation_errors(stage) == []
    assert validation_errors(Usd.Stage.Open(str(files[1]))) == []  # the rig asset on its own too


def test_one_skelroot_per_fish_with_animated_transform(exported, shot_inputs):
    cache = shot_inputs[0]
    stage = exported[2]
    roots = skel_roots(stage)
    assert [r.GetPath().pathString for r in roots] == [f"/World/School/fish_{i:04d}" for i in cache.ids]
    frames = list(range(NUM_FRAMES))
    for i, root in enumerate(roots):
        xf = UsdGeom.Xformable(root)
        ops = xf.GetOrderedXformOps()
        assert [op.GetOpType() for op in ops] == [UsdGeom.XformOp.TypeTranslate, UsdGeom.XformOp.TypeOrient,
                                                  UsdGeom.XformOp.TypeScale]
        assert ops[1].GetPrecision() == UsdGeom.XformOp.PrecisionFloat  # quatf
        assert ops[0].GetTimeSamples() == frames and ops[1].GetTimeSamples() == frames
        assert xf.TransformMightBeTimeVarying()
        assert ops[2].Get() == pytest.approx(Gf.Vec3f(*[float(cache.body_lengths[i])] * 3))
        for t in (0, NUM_FRAMES - 1):
            m = xf.ComputeLocalToWorldTransform(t)
            # the body centre lands on the cache position, the head (+X, half a unit body) ahead of it
            np.testing.assert_allclose(m.Transform(Gf.Vec3d(0, 0, 0)), cache.positions[t, i], atol=1e-5)
            q = cache.orientations[t, i].astype(np.float64)
            heading = Gf.Rotation(Gf.Quatd(q[0], *q[1:])).TransformDir(Gf.Vec3d(1, 0, 0))
            expected = cache.positions[t, i] + 0.5 * cache.body_lengths[i] * np.asarray(heading)
            np.testing.assert_allclose(m.Transform(Gf.Vec3d(0.5, 0, 0)), expected, atol=1e-5)


def test_skel_animation_samples_every_frame_of_the_rotations(exported, shot_inputs):
    _, rig, anim = shot_inputs
    stage = exported[2]
    frames = list(range(NUM_FRAMES))
    for i, root in enumerate(skel_roots(stage)):
        skel = UsdSkel.Skeleton(stage.GetPrimAtPath(root.GetPath().AppendChild(usd_export.SKELETON_NAME)))
        assert skel, "the Skeleton comes from the referenced rig asset"
        assert list(skel.GetJointsAttr().Get()) == list(rig.joint_names)
        binding = UsdSkel.BindingAPI(skel.GetPrim())
        (source,) = binding.GetAnimationSourceRel().GetTargets()
        skel_anim = UsdSkel.Animation(stage.GetPrimAtPath(source))
        assert skel_anim and source.GetParentPath() == root.GetPath()
        assert list(skel_anim.GetJointsAttr().Get()) == list(rig.joint_names)
        attrs = [skel_anim.GetTranslationsAttr(), skel_anim.GetRotationsAttr(), skel_anim.GetScalesAttr()]
        assert [a.GetTypeName() for a in attrs] == [Sdf.ValueTypeNames.Float3Array, Sdf.ValueTypeNames.QuatfArray,
                                                    Sdf.ValueTypeNames.Half3Array]
        assert attrs[1].GetTimeSamples() == frames  # translations and scales do not change: one value each
        t = NUM_FRAMES // 2
        rot = np.asarray(skel_anim.GetRotationsAttr().Get(t))  # Gf layout (x, y, z, w)
        np.testing.assert_allclose(rot[:, [3, 0, 1, 2]], anim.rotations[t, i], atol=1e-6)
        np.testing.assert_allclose(np.asarray(skel_anim.GetTranslationsAttr().Get(t)), anim.translations[t, i],
                                   atol=1e-6)


def test_per_fish_primvars_and_extents(exported, shot_inputs):
    cache, rig = shot_inputs[:2]
    stage = exported[2]
    rest_lo, rest_hi = np.asarray(rig.points).min(axis=0), np.asarray(rig.points).max(axis=0)
    for i, root in enumerate(skel_roots(stage)):
        mesh = UsdGeom.Mesh(stage.GetPrimAtPath(root.GetPath().AppendChild(usd_export.MESH_NAME)))
        assert mesh and mesh.GetPrim().HasAPI(UsdSkel.BindingAPI)
        api = UsdGeom.PrimvarsAPI(mesh)
        fish_id = api.GetPrimvar("fishId")
        assert fish_id.GetInterpolation() == UsdGeom.Tokens.constant and fish_id.Get() == int(cache.ids[i])
        color = api.GetPrimvar("displayColor")
        assert color.GetInterpolation() == UsdGeom.Tokens.vertex
        expected = usd_material.fish_vertex_colors(usd_material.countershade_weights(rig), cache.colors[i:i + 1])[0]
        np.testing.assert_allclose(np.asarray(color.Get()), expected, atol=1e-6)
        exact = api.GetPrimvar("fishColor")
        assert exact.GetInterpolation() == UsdGeom.Tokens.constant
        np.testing.assert_allclose(np.asarray(exact.Get()), cache.colors[i], atol=1e-6)
        np.testing.assert_allclose(np.asarray(mesh.GetExtentAttr().Get()), [rest_lo, rest_hi], atol=1e-6)
        # one box for the whole shot (it holds the skinned fish at every frame: the next test), not a sample a frame
        assert root.GetPrim().GetAttribute("extent").GetTimeSamples() == []
        assert root.GetPrim().GetAttribute("userProperties:fishId").Get() == int(cache.ids[i])


def test_material_per_species_reads_the_colour_primvar(exported, shot_inputs):
    cache = shot_inputs[0]
    stage = exported[2]
    looks = [p for p in stage.Traverse() if p.IsA(UsdShade.Material)]
    assert [p.GetPath() for p in looks] == [Sdf.Path("/World/Looks/tuna")]  # one material, not one per fish
    for root in skel_roots(stage):
        body = stage.GetPrimAtPath(root.GetPath().AppendChild(usd_export.MESH_NAME))
        assert body.HasAPI(UsdShade.MaterialBindingAPI) and body.HasAPI(UsdSkel.BindingAPI)
        material, _ = UsdShade.MaterialBindingAPI(body).ComputeBoundMaterial()
        assert material.GetPath() == looks[0].GetPath()
    surface = UsdShade.Material(looks[0]).ComputeSurfaceSource()[0]
    assert surface.GetIdAttr().Get() == "UsdPreviewSurface"
    (source,) = surface.GetInput("diffuseColor").GetConnectedSources()[0]
    reader = UsdShade.Shader(source.source.GetPrim())
    assert reader.GetIdAttr().Get() == "UsdPrimvarReader_float3"
    assert reader.GetInput("varname").Get() == "displayColor"
    np.testing.assert_allclose(np.asarray(reader.GetInput("fallback").Get()), cache.colors.mean(axis=0), atol=1e-6)


def test_per_fish_velocity_primvar_and_food_velocities(exported, shot_inputs):
    cache = shot_inputs[0]
    stage = exported[2]
    p = cache.positions.astype(np.float64)
    for i, root in enumerate(skel_roots(stage)):
        velocity = UsdGeom.PrimvarsAPI(root.GetPrim()).GetPrimvar("velocity")
        assert velocity.GetInterpolation() == UsdGeom.Tokens.constant
        assert velocity.GetAttr().GetTimeSamples() == list(range(NUM_FRAMES))
        for t in (0, 4, NUM_FRAMES - 1):
            lo, hi = max(t - 1, 0), min(t + 1, NUM_FRAMES - 1)
            np.testing.assert_allclose(np.asarray(velocity.Get(t)), (p[hi, i] - p[lo, i]) * FPS / (hi - lo),
                                       rtol=1e-5, atol=1e-5)
            assert np.linalg.norm(velocity.Get(t)) == pytest.approx(float(cache.speeds[t, i]), rel=0.02)  # m/s
    food = UsdGeom.Points(stage.GetPrimAtPath("/World/food"))
    assert food.GetVelocitiesAttr().GetTimeSamples() == list(range(NUM_FRAMES))
    v = np.asarray(food.GetVelocitiesAttr().Get(NUM_FRAMES - 1))
    assert v.shape == (3, 3)
    np.testing.assert_allclose(v[:2, 1], -FPS / (NUM_FRAMES - 1), rtol=1e-3)
    assert not v[2].any()  # the eaten pellet stands still


def test_finite_difference_velocities_skip_absent_points():
    pos = np.zeros((4, 2, 3), np.float32)
    pos[:, :, 0] = np.arange(4)[:, None]  # 1 unit per frame along x
    pos[2, 1] = np.nan  # the second point is absent at frame 2
    v = usd_export.finite_difference_velocities(pos, 10.0)
    np.testing.assert_allclose(v[:, 0, 0], 10.0)
    np.testing.assert_allclose(v[[0, 1], 1, 0], 10.0)  # one-sided before the gap
    assert np.all(v[2:, 1] == 0.0) and np.isfinite(v).all()  # absent, then alone: no neighbour to difference
    assert np.array_equal(usd_export.finite_difference_velocities(pos[:1], 10.0), np.zeros((1, 2, 3)))


def test_skinning_bends_the_tail_and_stays_in_extent(exported, shot_inputs):
    stage = exported[2]
    roots = skel_roots(stage)
    frames = [0, 3, NUM_FRAMES // 2, NUM_FRAMES - 1]
    for root in roots[:2]:
        rest, skinned = skinned_points(stage, root.GetPath(), frames)
        # body frame: head +X, so the tail is the minimum x of the rest mesh
        head = rest[:, 0] >= rest[:, 0].max() - 1e-4
        tail = rest[:, 0] <= rest[:, 0].min() + 1e-4
        move = np.linalg.norm(skinned[frames[2]] - skinned[frames[0]], axis=1)
        assert move[tail].mean() > 3 * move[head].mean() + 1e-3, (move[tail].mean(), move[head].mean())
        assert not np.allclose(skinned[frames[0]], rest, atol=1e-3)
        extent = root.GetPrim().GetAttribute("extent")
        for t in frames:
            lo, hi = np.asarray(extent.Get(t), np.float64)
            assert np.all(skinned[t] >= lo - 1e-5) and np.all(skinned[t] <= hi + 1e-5)
            # conservative, not absurd: within a body-length-scale margin of the true bounds
            assert np.all(lo >= skinned[t].min(axis=0) - 0.5) and np.all(hi <= skinned[t].max(axis=0) + 0.5)


def test_only_what_changes_is_sampled(exported, shot_inputs):
    """The swim cycle turns joints: their rotations are sampled per frame, their translations and scales are
    one value each; the fish's transform and velocity are sampled."""
    stage = exported[2]
    root = skel_roots(stage)[0]
    anim = stage.GetPrimAtPath(root.GetPath().AppendChild(usd_export.ANIMATION_NAME))
    assert len(anim.GetAttribute("rotations").GetTimeSamples()) == NUM_FRAMES
    for name in ("translations", "scales"):
        attr = anim.GetAttribute(name)
        assert attr.GetTimeSamples() == [] and len(attr.Get()) == len(attr.Get(NUM_FRAMES - 1)) > 0
    for name in ("xformOp:translate", "xformOp:orient", "primvars:velocity"):
        assert len(root.GetPrim().GetAttribute(name).GetTimeSamples()) == NUM_FRAMES


def test_extra_points_keep_their_count_and_hide_eaten_pellets(exported, shot_inputs):
    cache = shot_inputs[0]
    stage = exported[2]
    food = UsdGeom.Points(stage.GetPrimAtPath("/World/food"))
    assert food
    assert food.GetPointsAttr().GetTimeSamples() == list(range(NUM_FRAMES))
    src = cache.extra_points["food"]
    eaten = NUM_FRAMES // 2  # the third pellet's first hidden frame
    assert food.GetWidthsInterpolation() == UsdGeom.Tokens.vertex
    assert list(food.GetIdsAttr().Get()) == [0, 1, 2]
    for t in range(NUM_FRAMES):
        points, widths = np.asarray(food.GetPointsAttr().Get(t)), np.asarray(food.GetWidthsAttr().Get(t))
        assert len(points) == len(widths) == 3  # a fixed point count, as caches need
        present = np.all(np.isfinite(src[t]), axis=1)
        np.testing.assert_allclose(points[present], src[t][present])
        np.testing.assert_array_equal(widths, np.where(np.arange(3) == 2, 0.02 * (t < eaten), 0.02).astype(np.float32))
        lo, hi = np.asarray(food.GetExtentAttr().Get(t))
        assert np.all(lo <= src[t][present].min(axis=0)) and np.all(hi >= src[t][present].max(axis=0))
    np.testing.assert_allclose(food.GetPointsAttr().Get(NUM_FRAMES - 1)[2], src[eaten - 1, 2])  # held where eaten


@pytest.mark.parametrize("ext", [".usda", ".usdc", ".usd"])
def test_same_inputs_same_bytes(tmp_path, shot_inputs, ext):
    cache, rig, anim = shot_inputs
    out = tmp_path / f"shot{ext}"
    first = [f.read_bytes() for f in usd_export.write_school_usd(out, cache, rig, anim)]
    second = [f.read_bytes() for f in usd_export.write_school_usd(out, cache, rig, anim)]
    assert first == second
    if ext == ".usd":
        assert all(b.startswith(b"PXR-USDC") for b in first), ".usd is written as crate"


def test_fish_scope_and_no_extra_points(tmp_path):
    cache = circle_cache(3, 4, extra=False)
    rig, anim = rig_and_anim(cache)
    out = tmp_path / "s.usda"
    usd_export.write_school_usd(out, cache, rig, anim, fish_scope="/Shot/Fish")
    stage = Usd.Stage.Open(str(out))
    assert stage.GetDefaultPrim().GetPath() == Sdf.Path("/Shot")
    assert len(skel_roots(stage)) == 3 and stage.GetPrimAtPath("/Shot/Fish/fish_0002")
    assert not any(p.IsA(UsdGeom.Points) for p in stage.Traverse())
    assert validation_errors(stage) == []
    with pytest.raises(UserError, match="fish_scope"):
        usd_export.write_school_usd(tmp_path / "t.usda", cache, rig, anim, fish_scope="School")


# ----------------------------------------------------------------------------------------------------------
# errors and atomicity


def test_bad_extension_is_a_user_error(tmp_path, shot_inputs):
    cache, rig, anim = shot_inputs
    with pytest.raises(UserError, match=r"\.usda, \.usdc, \.usd") as info:
        usd_export.write_school_usd(tmp_path / "shot.abc", cache, rig, anim)
    assert "\n" not in str(info.value)
    with pytest.raises(UserError):
        usd_export.write_rig_asset(tmp_path / "rig.txt", rig)
    assert list(tmp_path.iterdir()) == []


def test_missing_folder_is_a_user_error(tmp_path, shot_inputs):
    cache, rig, anim = shot_inputs
    with pytest.raises(UserError, match="does not exist"):
        usd_export.write_school_usd(tmp_path / "nope" / "shot.usda", cache, rig, anim)


def test_mismatched_animation_is_rejected(tmp_path, shot_inputs):
    cache, rig, anim = shot_inputs
    short = dataclasses.replace(anim, rotations=anim.rotations[:-1])
    with pytest.raises(ValueError, match="rotations"):
        usd_export.write_school_usd(tmp_path / "shot.usda", cache, rig, short)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("fail_on", ["rig", "shot"])
def test_failure_mid_write_leaves_no_file(tmp_path, shot_inputs, monkeypatch, fail_on):
    cache, rig, anim = shot_inputs
    out = tmp_path / "shot.usdc"
    real_export = usd_export._export

    def flaky_export(layer, tmp, fmt):
        real_export(layer, tmp, fmt)  # the temp file is really there when the failure hits
        if (fail_on == "rig") == (rig.name in tmp.name and "_rig" in tmp.name):
            raise RuntimeError("disk full")

    monkeypatch.setattr(usd_export, "_export", flaky_export)
    with pytest.raises(RuntimeError, match="disk full"):
        usd_export.write_school_usd(out, cache, rig, anim)
    assert list(tmp_path.iterdir()) == []


def test_failure_keeps_the_previous_good_files(tmp_path, shot_inputs, monkeypatch):
    cache, rig, anim = shot_inputs
    out = tmp_path / "shot.usda"
    files = usd_export.write_school_usd(out, cache, rig, anim)
    before = {f: f.read_bytes() for f in files}

    moved = dataclasses.replace(cache, positions=cache.positions + 1.0)
    real_export = usd_export._export
    calls = []

    def export_then_fail(layer, tmp, fmt):
        calls.append(tmp)
        real_export(layer, tmp, fmt)
        if len(calls) == 2:
            raise RuntimeError("boom")

    monkeypatch.setattr(usd_export, "_export", export_then_fail)
    with pytest.raises(RuntimeError):
        usd_export.write_school_usd(out, moved, rig, anim)
    assert {f: f.read_bytes() for f in files} == before
    assert sorted(tmp_path.iterdir()) == sorted(files)


def test_written_files_are_not_private(tmp_path, shot_inputs):
    cache, rig, anim = shot_inputs
    for f in usd_export.write_school_usd(tmp_path / "shot.usda", cache, rig, anim):
        assert f.stat().st_mode & 0o044, "mkstemp's 0600 must not leak into the exported files"


# ----------------------------------------------------------------------------------------------------------
# the rig asset on its own


def test_write_rig_asset(tmp_path, shot_inputs):
    rig = shot_inputs[1]
    path = usd_export.write_rig_asset(tmp_path / "tuna.usdc", rig, display_color=(0.2, 0.4, 0.6))
    assert path == tmp_path / "tuna.usdc" and list(tmp_path.iterdir()) == [path]
    stage = Usd.Stage.Open(str(path))
    assert validation_errors(stage) == []
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0 and UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y
    root = stage.GetDefaultPrim()
    assert root.IsA(UsdSkel.Root)
    skel = UsdSkel.Skeleton(root.GetChild(usd_export.SKELETON_NAME))
    mesh = UsdGeom.Mesh(root.GetChild(usd_export.MESH_NAME))
    np.testing.assert_allclose(np.asarray(skel.GetBindTransformsAttr().Get()), rig.bind_world)
    np.testing.assert_allclose(np.asarray(skel.GetRestTransformsAttr().Get()), rig.rest_local)
    np.testing.assert_allclose(np.asarray(mesh.GetPointsAttr().Get()), rig.points)
    assert len(mesh.GetFaceVertexCountsAttr().Get()) == len(rig.faces)
    binding = UsdSkel.BindingAPI(mesh)
    assert binding.GetSkeletonRel().GetTargets() == [skel.GetPath()]
    assert binding.GetJointIndicesPrimvar().GetElementSize() == 4
    assert binding.GetJointWeightsPrimvar().GetElementSize() == 4
    assert binding.GetJointIndicesPrimvar().GetInterpolation() == UsdGeom.Tokens.vertex
    assert binding.GetGeomBindTransformAttr().Get() == Gf.Matrix4d(1.0)
    np.testing.assert_allclose(np.asarray(UsdGeom.PrimvarsAPI(mesh).GetPrimvar("displayColor").Get()),
                               [[0.2, 0.4, 0.6]], atol=1e-6)
    # the rest pose skins to the rest mesh (bind = rest in world): joints, weights and bind agree
    cache = UsdSkel.Cache()
    cache.Populate(UsdSkel.Root(root), Usd.TraverseInstanceProxies())
    (b,) = cache.ComputeSkelBindings(UsdSkel.Root(root), Usd.TraverseInstanceProxies())
    query = cache.GetSkelQuery(b.GetSkeleton())
    pts = mesh.GetPointsAttr().Get()
    assert b.GetSkinningTargets()[0].ComputeSkinnedPoints(query.ComputeSkinningTransforms(0), pts, 0)
    np.testing.assert_allclose(np.asarray(pts), rig.points, atol=1e-5)


# ----------------------------------------------------------------------------------------------------------
# point cache


def test_point_cache_round_trip(tmp_path):
    cache = circle_cache(3, 5)
    path = points_export.write_point_cache(tmp_path / "school.npz", cache)
    back = AnimationCache.load_npz(path)
    np.testing.assert_array_equal(back.positions, cache.positions)
    np.testing.assert_array_equal(back.extra_points["food"], cache.extra_points["food"])
    with pytest.raises(UserError, match=r"\.npz"):
        points_export.write_point_cache(tmp_path / "school.abc", cache)


def test_exporters_and_cache_import_neither_taichi_nor_torch():
    """A DCC's own Python can export a saved AnimationCache without the simulator's stack."""
    import subprocess
    import sys

    code = ("import sys, cbil_taichi.cache, cbil_taichi.exporters.usd, cbil_taichi.exporters.points, "
            "cbil_taichi.exporters.preview; print(','.join(m for m in ('taichi', 'torch') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
