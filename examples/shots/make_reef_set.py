"""Writes examples/shots/reef_set.usda: a small artist's set laid out as Blender exports one (Z up, centimetres,
24 frames a second from frame 1): a rock (an Xform holding a Mesh), a path (an Xform holding a cubic Bezier
BasisCurves) and a shark (an Xform keyed at every frame, no mesh). The set-to-simulation transform of
docs/shots.md maps it onto the reef-pass layout: the rock beside the path at 5 m depth, the shark crossing it.

    python examples/shots/make_reef_set.py      # the .usda is committed; rerun after changing this file
"""

from pathlib import Path

import numpy as np
import trimesh
from pxr import Gf, Usd, UsdGeom, Vt

HERE = Path(__file__).resolve().parent
FPS = 24
SECONDS = 40


def to_set(p):
    """Simulation metres (Y up) -> set centimetres (Z up): the inverse of (x, y, z) * 0.01 -> (x, z, -y)."""
    p = np.asarray(p, np.float64)
    return np.stack([p[..., 0], -p[..., 2], p[..., 1]], axis=-1) * 100.0


def bezier_through(points: np.ndarray) -> np.ndarray:
    """Cubic Bezier control points (3k + 1) through ``points`` with Catmull-Rom tangents (Blender's auto handles)."""
    padded = np.concatenate([2 * points[:1] - points[1:2], points, 2 * points[-1:] - points[-2:-1]])
    out = [points[0]]
    for i in range(len(points) - 1):
        a, b, c, d = padded[i: i + 4]
        out += [b + (c - a) / 6, c - (d - b) / 6, c]
    return np.array(out)


def main(out: Path = HERE / "reef_set.usda") -> None:
    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 0.01)
    stage.SetTimeCodesPerSecond(FPS)
    stage.SetFramesPerSecond(FPS)
    stage.SetStartTimeCode(1)
    stage.SetEndTimeCode(1 + SECONDS * FPS)
    world = UsdGeom.Xform.Define(stage, "/World")
    stage.SetDefaultPrim(world.GetPrim())

    rock = UsdGeom.Xform.Define(stage, "/World/rock")  # 1.2 x rock.obj, its centre 6.5 m down
    rock.AddTranslateOp().Set(Gf.Vec3d(*to_set([-1.0, -6.5, -1.5])))
    rock.AddRotateXYZOp().Set(Gf.Vec3f(0, 0, 0))
    rock.AddScaleOp().Set(Gf.Vec3f(1.2, 1.2, 1.2))
    obj = trimesh.load(HERE / "rock.obj", force="mesh", process=False)
    geo = UsdGeom.Mesh.Define(stage, "/World/rock/rock_geo")
    points = to_set(obj.vertices).astype(np.float32)
    geo.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(points))
    geo.CreateFaceVertexCountsAttr(Vt.IntArray([3] * len(obj.faces)))
    geo.CreateFaceVertexIndicesAttr(Vt.IntArray(obj.faces.reshape(-1).tolist()))
    geo.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    geo.CreateExtentAttr(Vt.Vec3fArray.FromNumpy(np.stack([points.min(0), points.max(0)])))

    route = np.array([[-13, -5, 5], [-7, -5, 5.5], [-2, -5, 3.5], [3, -5, -1], [7, -5, -5], [12, -5, -7]], float)
    holder = UsdGeom.Xform.Define(stage, "/World/path")  # the curve object at 5 m depth, its points in its plane
    holder.AddTranslateOp().Set(Gf.Vec3d(0, 0, -500))
    curve = UsdGeom.BasisCurves.Define(stage, "/World/path/path_curve")
    controls = bezier_through(to_set(route) - [0, 0, -500])
    curve.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(controls.astype(np.float32)))
    curve.CreateCurveVertexCountsAttr(Vt.IntArray([len(controls)]))
    curve.CreateTypeAttr(UsdGeom.Tokens.cubic)
    curve.CreateBasisAttr(UsdGeom.Tokens.bezier)
    curve.CreateWrapAttr(UsdGeom.Tokens.nonperiodic)
    curve.CreateWidthsAttr(Vt.FloatArray([10.0]))

    shark = UsdGeom.Xform.Define(stage, "/World/shark")  # crosses the stream at 1 m/s from 0 to 32 s
    move = shark.AddTranslateOp()
    shark.AddRotateXYZOp().Set(Gf.Vec3f(0, 0, -90))  # heading along the simulation's +z (the set's -y)
    start, end, seconds = to_set([2.0, -5.0, -10.0]), to_set([2.0, -5.0, 22.0]), 32
    for frame in range(1, 1 + seconds * FPS + 1):
        w = (frame - 1) / (seconds * FPS)
        move.Set(Gf.Vec3d(*(start * (1 - w) + end * w)), frame)
    stage.GetRootLayer().documentation = "reef set for examples/shots/reef_pass.toml (examples/shots/make_reef_set.py)"
    stage.GetRootLayer().Export(str(out))


if __name__ == "__main__":
    main()
