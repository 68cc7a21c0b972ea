"""Run by tests/test_blender_set.py in the bpy venv: imports an artist's set alone, then a shot that references it,
and prints (JSON) the rock's world box from each import and the shark's position at the given frames of the shot
(and the shot's own moving obstacle ``crate``'s, where it has one).

    python blender_set_check.py SET.usda SHOT.usda FRAME [FRAME ...]
"""

import json
import sys

import bpy
from mathutils import Vector


def imported(path: str) -> None:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.wm.usd_import(filepath=path, apply_unit_conversion_scale=True)


def rock_box() -> list:
    rock = next(o for o in bpy.context.scene.objects if o.type == "MESH" and o.name.startswith("rock_geo"))
    corners = [rock.matrix_world @ Vector(c) for c in rock.bound_box]
    return [[min(p[i] for p in corners) for i in range(3)], [max(p[i] for p in corners) for i in range(3)]]


def main() -> None:
    set_path, shot_path, frames = sys.argv[1], sys.argv[2], [int(f) for f in sys.argv[3:]]
    imported(set_path)
    alone = rock_box()
    imported(shot_path)
    through_shot = rock_box()
    shark, crate = [], []
    for frame in frames:
        bpy.context.scene.frame_set(frame)
        shark.append(list(bpy.data.objects["shark"].matrix_world.translation))
        if "crate" in bpy.data.objects:
            crate.append(list(bpy.data.objects["crate"].matrix_world.translation))
    print("RESULT " + json.dumps({"alone": alone, "shot": through_shot, "shark": shark, "crate": crate}))


main()
