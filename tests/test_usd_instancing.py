"""Tests for exporters/usd_instanced.py (PointInstancer over baked swim poses) and exporters/usd_material.py.

The inputs are tests/test_usd_export.py's circling school (fish on circles of radius 2-3 m at 0.5 rad/s).
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest
from pxr import Sdf, Usd, UsdGeom, UsdShade

from cbil_taichi.errors import UserError
from cbil_taichi.exporters import usd_instanced, usd_material
from cbil_taichi.rigs.swim import SwimParams, swim_phase

if str(Path(__file__).parent) not in sys.path:
    sys.path.insert(0, str(Path(__file__).parent))
from test_usd_export import circle_cache, rig_and_anim, validation_errors  # noqa: E402

NUM_FISH, NUM_FRAMES, FPS = 6, 16, 24.0


@pytest.fixture(scope="module")
def inputs():
    cache = circle_cache(NUM_FISH, NUM_FRAMES, FPS)
    rig, _ = rig_and_anim(cache)
    return cache, rig


@pytest.fixture(scope="module", params=[".usdc", ".usda"])
def shot(request, tmp_path_factory, inputs):
    cache, rig = inputs
    out = tmp_path_factory.mktemp("inst") / f"big{request.param}"
    files = usd_instanced.write_school_instanced_usd(out, cache, rig)
    stage = Usd.Stage.Open(str(out))
    return out, files, stage, UsdGeom.PointInstancer(stage.GetPrimAtPath("/World/School"))


def test_one_file_that_usd_core_opens_without_errors(shot):
    out, files, stage, inst = shot
    assert files == [out] and sorted(p.name for p in out.parent.iterdir()) == [out.name]
    assert out.read_bytes().startswith(b"PXR-USDC" if out.suffix == ".usdc" else b"#usda 1.0")
    assert inst and stage.GetDefaultPrim().GetPath() == Sdf.Path("/World")
    assert stage.GetTimeCodesPerSecond() == FPS and stage.GetEndTimeCode() == NUM_FRAMES - 1
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y and UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert stage.GetCompositionErrors() == [] and validation_errors(stage) == []


def test_instancer_structure(shot, inputs):
    cache, rig = inputs
    inst = shot[3]
    frames = list(range(NUM_FRAMES))
    index, phases, levels, palette = usd_instanced.prototype_indices(cache, SwimParams(),
                                                                     usd_instanced.InstancingParams())
    protos = inst.GetPrototypesRel().GetTargets()
    assert len(protos) == len(phases) * len(levels) * len(palette)
    assert len(phases) == 12 and len(levels) == 3 and len(palette) == NUM_FISH  # 6 distinct colours <= 8
    assert all(p.GetParentPath() == inst.GetPath().AppendChild(usd_instanced.PROTOTYPES_NAME) for p in protos)
    for attr in (inst.GetProtoIndicesAttr(), inst.GetPositionsAttr(), inst.GetOrientationsAttr(),
                 inst.GetVelocitiesAttr(), inst.GetAngularVelocitiesAttr(), inst.GetExtentAttr()):
        assert attr.GetTimeSamples() == frames, attr.GetName()
    assert inst.GetOrientationsAttr().GetTypeName() == Sdf.ValueTypeNames.QuathArray
    assert list(inst.GetIdsAttr().Get()) == list(cache.ids)
    np.testing.assert_allclose(np.asarray(inst.GetScalesAttr().Get()),
                               np.repeat(cache.body_lengths[:, None], 3, axis=1))
    color = UsdGeom.PrimvarsAPI(inst).GetPrimvar("fishColor")
    assert color.GetInterpolation() == UsdGeom.Tokens.vertex
    np.testing.assert_allclose(np.asarray(color.Get()), cache.colors)
    for t in (0, NUM_FRAMES - 1):
        np.testing.assert_array_equal(np.asarray(inst.GetProtoIndicesAttr().Get(t)), index[t])
        np.testing.assert_allclose(np.asarray(inst.GetPositionsAttr().Get(t)), cache.positions[t])
        assert inst.GetProtoIndicesAttr().Get(t).__len__() == NUM_FISH


def test_orientations_are_unit_and_match_the_cache(shot, inputs):
    cache = inputs[0]
    inst = shot[3]
    for t in range(NUM_FRAMES):
        q = np.array([[o.GetReal(), *o.GetImaginary()] for o in inst.GetOrientationsAttr().Get(t)], np.float64)
        np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=2e-3)  # half precision
        np.testing.assert_allclose(np.abs(np.sum(q * cache.orientations[t], axis=1)), 1.0, atol=2e-3)


def test_velocities_are_finite_differences_times_fps(shot, inputs):
    cache = inputs[0]
    inst = shot[3]
    p = cache.positions.astype(np.float64)
    for t in (0, 5, NUM_FRAMES - 1):
        v = np.asarray(inst.GetVelocitiesAttr().Get(t), np.float64)
        lo, hi = max(t - 1, 0), min(t + 1, NUM_FRAMES - 1)
        np.testing.assert_allclose(v, (p[hi] - p[lo]) * FPS / (hi - lo), rtol=1e-5, atol=1e-5)
        # the circle's speed, radius * 0.5 rad/s, in metres per second (not per frame)
        np.testing.assert_allclose(np.linalg.norm(v, axis=1), cache.speeds[t], rtol=0.02)
        w = np.asarray(inst.GetAngularVelocitiesAttr().Get(t), np.float64)
        np.testing.assert_allclose(w, [[0.0, np.degrees(0.5), 0.0]] * NUM_FISH, atol=0.05)  # deg/s about +Y


def test_velocities_extrapolate_to_the_next_frame(shot):
    """USD's own instance transforms from frame t's sample and its (angular) velocities land on frame t+1."""
    inst = shot[3]
    for t in (3, 9):
        exact = inst.ComputeInstanceTransformsAtTime(Usd.TimeCode(t + 1), Usd.TimeCode(t + 1))
        moved = inst.ComputeInstanceTransformsAtTime(Usd.TimeCode(t + 1), Usd.TimeCode(t))
        still = inst.ComputeInstanceTransformsAtTime(Usd.TimeCode(t), Usd.TimeCode(t))
        err = max(np.abs(np.asarray(a) - np.asarray(b)).max() for a, b in zip(exact, moved))
        gap = min(np.abs(np.asarray(a) - np.asarray(b)).max() for a, b in zip(exact, still))
        assert err < 0.05 * gap, (err, gap)


def test_prototypes_follow_each_fish_swim_phase_and_colour(shot, inputs):
    cache, rig = inputs
    stage, inst = shot[2], shot[3]
    protos = inst.GetPrototypesRel().GetTargets()
    phase = np.mod(swim_phase(cache.speeds, cache.body_lengths, cache.fps, cache.phase_offsets), 2 * np.pi)
    for t in (0, 7):
        for i, k in enumerate(inst.GetProtoIndicesAttr().Get(t)):
            name = protos[k].name  # tuna_p<phase>_b<bend>_c<colour>
            p, b, c = (int(part[1:]) for part in name.split("_")[1:])
            diff = np.angle(np.exp(1j * (phase[t, i] - 2 * np.pi * p / 12)))
            assert abs(diff) <= np.pi / 12 + 1e-6, (name, phase[t, i])
            mesh = UsdGeom.Mesh(stage.GetPrimAtPath(protos[k]))
            colors = np.asarray(UsdGeom.PrimvarsAPI(mesh).GetPrimvar("displayColor").Get())
            expected = usd_material.fish_vertex_colors(usd_material.countershade_weights(rig), cache.colors[i:i + 1])
            np.testing.assert_allclose(colors, expected[0], atol=1e-6)  # distinct colours: the palette is exact
    # the baked poses differ where a fish bends: at the tail, hardly at the head
    a = np.asarray(UsdGeom.Mesh(stage.GetPrimAtPath(protos[0])).GetPointsAttr().Get())
    b = np.asarray(UsdGeom.Mesh(stage.GetPrimAtPath(protos[6])).GetPointsAttr().Get())  # half a beat later
    tail, head = rig.points[:, 0] < -0.45, rig.points[:, 0] > 0.45
    assert np.abs(a - b)[tail].max() > 0.05 and np.abs(a - b)[head].max() < 0.01


def test_extent_contains_every_instance(shot):
    inst = shot[3]
    for t in (0, NUM_FRAMES // 2):
        computed = np.asarray(inst.ComputeExtentAtTime(Usd.TimeCode(t), Usd.TimeCode(t)))
        authored = np.asarray(inst.GetExtentAttr().Get(t))
        assert np.all(authored[0] <= computed[0] + 1e-4) and np.all(authored[1] >= computed[1] - 1e-4)
        assert np.all(authored[1] - authored[0] < computed[1] - computed[0] + 2.0)  # not absurdly loose


def test_material_binding_and_primvar_reader(shot, inputs):
    cache = inputs[0]
    stage, inst = shot[2], shot[3]
    for path in inst.GetPrototypesRel().GetTargets()[:5]:
        prim = stage.GetPrimAtPath(path)
        assert prim.HasAPI(UsdShade.MaterialBindingAPI)
        material, _ = UsdShade.MaterialBindingAPI(prim).ComputeBoundMaterial()
        assert material.GetPath() == Sdf.Path("/World/Looks/tuna")
        assert UsdGeom.PrimvarsAPI(prim).GetPrimvar("displayColor").GetInterpolation() == UsdGeom.Tokens.vertex
    material = UsdShade.Material(stage.GetPrimAtPath("/World/Looks/tuna"))
    surface = material.ComputeSurfaceSource()[0]
    assert surface.GetIdAttr().Get() == "UsdPreviewSurface"
    diffuse = surface.GetInput("diffuseColor")
    (source,) = diffuse.GetConnectedSources()[0]
    reader = UsdShade.Shader(source.source.GetPrim())
    assert reader.GetIdAttr().Get() == "UsdPrimvarReader_float3" and source.sourceName == "result"
    assert reader.GetInput("varname").Get() == "displayColor"
    np.testing.assert_allclose(np.asarray(reader.GetInput("fallback").Get()), cache.colors.mean(axis=0), atol=1e-6)
    np.testing.assert_allclose(np.asarray(diffuse.Get()), cache.colors.mean(axis=0), atol=1e-6)


def test_food_points_have_velocities(shot, inputs):
    cache = inputs[0]
    stage = shot[2]
    food = UsdGeom.Points(stage.GetPrimAtPath("/World/food"))
    src = cache.extra_points["food"]
    for t in (0, NUM_FRAMES - 1):
        v = np.asarray(food.GetVelocitiesAttr().Get(t))
        shown = np.all(np.isfinite(src[t]), axis=1)
        assert v.shape == (src.shape[1], 3)  # every pellet on every frame
        np.testing.assert_allclose(v[shown, 1], -FPS / (NUM_FRAMES - 1), rtol=1e-3)  # sinking 1 m over the shot
        assert not v[~shown].any()


@pytest.mark.parametrize("ext", [".usda", ".usdc"])
def test_same_inputs_same_bytes(tmp_path, inputs, ext):
    cache, rig = inputs
    out = tmp_path / f"s{ext}"
    first = usd_instanced.write_school_instanced_usd(out, cache, rig)[0].read_bytes()
    assert usd_instanced.write_school_instanced_usd(out, cache, rig)[0].read_bytes() == first


def test_few_distinct_colours_keep_their_palette_and_many_are_clustered(tmp_path):
    cache = circle_cache(40, 4, extra=False)
    two = np.where(np.arange(40)[:, None] % 3 == 0, [[0.85, 0.12, 0.1]], [[0.95, 0.8, 0.15]]).astype(np.float32)
    palette, index = usd_instanced.color_palette(two, 8)
    assert len(palette) == 2 and np.allclose(palette[index], two)
    palette, index = usd_instanced.color_palette(cache.colors, 8)  # 40 random colours -> 8 clusters
    assert len(palette) == 8 and index.shape == (40,)
    assert np.abs(palette[index] - cache.colors).max() < np.abs(cache.colors - cache.colors.mean(0)).max()
    again = usd_instanced.color_palette(cache.colors, 8)
    assert np.array_equal(again[0], palette) and np.array_equal(again[1], index)


def test_a_school_that_does_not_turn_gets_one_bend_level(tmp_path):
    cache = circle_cache(3, 5, extra=False)
    straight = dataclasses.replace(cache, turn_rates=np.zeros_like(cache.turn_rates))
    rig, _ = rig_and_anim(straight)
    out = usd_instanced.write_school_instanced_usd(tmp_path / "s.usdc", straight, rig,
                                                    params=usd_instanced.InstancingParams(phases=4, colors=1))[0]
    stage = Usd.Stage.Open(str(out))
    inst = UsdGeom.PointInstancer(stage.GetPrimAtPath("/World/School"))
    assert len(inst.GetPrototypesRel().GetTargets()) == 4  # 4 phases x 1 bend x 1 colour


# ----------------------------------------------------------------------------------------------------------
# bad input


def test_bad_extension_or_folder_is_a_user_error_and_writes_nothing(tmp_path, inputs):
    cache, rig = inputs
    with pytest.raises(UserError, match=r"\.usda, \.usdc, \.usd") as info:
        usd_instanced.write_school_instanced_usd(tmp_path / "shot.npz", cache, rig)
    assert "\n" not in str(info.value)
    with pytest.raises(UserError, match="does not exist"):
        usd_instanced.write_school_instanced_usd(tmp_path / "nope" / "shot.usdc", cache, rig)
    with pytest.raises(UserError, match="needs a parent prim"):
        usd_instanced.write_school_instanced_usd(tmp_path / "shot.usdc", cache, rig, fish_scope="/School")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("field,value", [("phases", 0), ("bends", 1.5), ("colors", 65)])
def test_bad_params_are_rejected(field, value):
    with pytest.raises(ValueError, match=field):
        usd_instanced.InstancingParams(**{field: value})


def test_failure_mid_write_leaves_no_file(tmp_path, inputs, monkeypatch):
    cache, rig = inputs
    real_export = usd_instanced._export

    def flaky(layer, tmp, fmt):
        real_export(layer, tmp, fmt)
        raise RuntimeError("disk full")

    monkeypatch.setattr(usd_instanced, "_export", flaky)
    with pytest.raises(RuntimeError, match="disk full"):
        usd_instanced.write_school_instanced_usd(tmp_path / "s.usdc", cache, rig)
    assert list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------------------------------------------------
# the material helpers


def test_countershading_is_dark_on_the_back_and_light_on_the_belly(inputs):
    rig = inputs[1]
    w = usd_material.countershade_weights(rig)
    assert w.shape == (rig.num_points,) and w.min() >= 0 and w.max() <= 1
    body = rig.part("body")
    pts = rig.points[body]
    top = pts[:, 1] > 0.8 * pts[:, 1].max()
    bottom = pts[:, 1] < 0.8 * pts[:, 1].min()
    assert w[body][top].min() > 0.9 and w[body][bottom].max() < 0.1
    colors = usd_material.fish_vertex_colors(w, np.array([[0.32, 0.38, 0.48], [0.85, 0.12, 0.1]]))
    luma = colors @ np.array([0.2126, 0.7152, 0.0722])
    assert np.all(luma[:, body][:, top].max(axis=1) < luma[:, body][:, bottom].min(axis=1) - 0.3)
    assert np.abs(colors[0] - colors[1]).max(axis=1).min() > 0.05  # another fish colour changes every vertex
