"""`cbil info SHOT`: what a shot file holds, for a user or an importer (the Blender add-on)."""

import json
from pathlib import Path

from ..errors import UserError

HELP = "what a shot (.usda / .usdc / .usd / .glb) holds: frame rate, frame range, units, up axis, species, fish"


def add_arguments(parser) -> None:
    parser.add_argument("shot", help="a shot written by the examples or `cbil simulate`")
    parser.add_argument("--json", action="store_true", help="one JSON object (for programs)")


def shot_info(path: str | Path) -> dict:
    """fps, first and last frame, metres per unit, up axis, species, fish count, whether it is instanced and the
    rig asset beside it (USD), read from ``path``; a UserError names a missing or unreadable file."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"shot {path} does not exist; check the path")
    suffix = path.suffix.lower()
    if suffix in (".usda", ".usdc", ".usd"):
        return _usd_info(path)
    if suffix == ".glb":
        return _glb_info(path)
    raise UserError(f"shot {path}: give a .usda, .usdc, .usd or .glb file")


def _usd_info(path: Path) -> dict:
    from pxr import Sdf, Usd, UsdGeom

    try:
        layer = Sdf.Layer.FindOrOpen(str(path))
    except Exception as exc:  # pxr raises Tf errors of its own types
        raise UserError(f"shot {path} cannot be read as USD ({str(exc).splitlines()[0] if str(exc) else exc})") from None
    if layer is None:
        raise UserError(f"shot {path} cannot be read as USD")
    stage = Usd.Stage.Open(layer)
    own = dict(layer.customLayerData.get("cbil", {}))
    instanced = any(p.IsA(UsdGeom.PointInstancer) for p in stage.Traverse())
    rigs = sorted({ref.assetPath for prim_spec in _prim_specs(layer.pseudoRoot)
                   for ref in prim_spec.referenceList.GetAddedOrExplicitItems()})
    fish = own.get("fish")
    if fish is None:
        fish = sum(1 for p in stage.Traverse() if p.GetTypeName() == "SkelRoot")
    return {"format": "usd", "path": str(path.resolve()), "fps": float(stage.GetTimeCodesPerSecond()),
            "first_frame": int(stage.GetStartTimeCode()), "last_frame": int(stage.GetEndTimeCode()),
            "meters_per_unit": float(UsdGeom.GetStageMetersPerUnit(stage)), "up_axis": str(UsdGeom.GetStageUpAxis(stage)),
            "species": own.get("species"), "fish": int(fish), "instanced": bool(instanced),
            "rig_assets": [str((path.parent / r).resolve()) for r in rigs]}


def _prim_specs(spec):
    for child in spec.nameChildren:
        yield child
        yield from _prim_specs(child)


def _glb_info(path: Path) -> dict:
    import struct

    data = path.read_bytes()
    try:
        magic, _, _ = struct.unpack_from("<4sII", data, 0)
        length, kind = struct.unpack_from("<I4s", data, 12)
        if magic != b"glTF" or kind != b"JSON":
            raise ValueError("not a glTF binary")
        doc = json.loads(data[20:20 + length])
    except (struct.error, ValueError) as exc:
        raise UserError(f"shot {path} is not a glTF binary ({exc})") from None
    extras = (doc.get("scenes") or [{}])[0].get("extras", {})
    frames = int(extras.get("frames", 0))
    fish = sum(1 for n in doc.get("nodes", []) if "fishId" in n.get("extras", {}))
    return {"format": "glb", "path": str(path.resolve()), "fps": float(extras.get("fps", 0.0)) or None,
            "first_frame": 0, "last_frame": max(0, frames - 1), "meters_per_unit": 1.0, "up_axis": "Y",
            "species": extras.get("species"), "fish": fish, "instanced": False, "rig_assets": []}


def run(args) -> int:
    info = shot_info(args.shot)
    if args.json:
        print(json.dumps(info))
        return 0
    print(f"{info['path']}: {info['fish']} {info['species'] or 'animals'}"
          f"{' (instanced)' if info['instanced'] else ''}, {info['fps']:g} fps, frames {info['first_frame']}-"
          f"{info['last_frame']}, {info['meters_per_unit']:g} m per unit, {info['up_axis']} up")
    for rig in info["rig_assets"]:
        print(f"rig asset {rig}")
    return 0
