"""Run inside Blender's Python (the bpy venv of tests/test_blender_import.py), headless:

    python blender_look_check.py [--above SIZE] OUT_DIR SHOT.usdc [SHOT.usdc ...]

Renders each one-fish shot once with Cycles on the CPU (128 x 128, 8 samples, an orthographic side view,
one sun from the camera's side so that back and belly are lit alike, turned 40 degrees about the vertical,
the Standard view transform) into ``OUT_DIR/<shot stem>.png`` and prints one JSON line: per shot, the ratio
of the mean brightness of the belly's rows to the back's (the lowest and highest quarter of the fish's rows,
over the middle 40 % of its length, so that head, tail and fins stay out), the back's mean RGB
(``back_rgb``), the number of dark/light changes down the middle column, and ``spots``: the most dark runs
along one image row that stays on the fish from 20 % to 60 % of its length from the snout (the right of the
image; dark below 0.8 of the row's median), a row of spots. ``--above SIZE`` renders SIZE x SIZE pictures
from above, ahead and to the right instead (32 samples; a bird's spread wings, docs/gallery/look_jackdaw.png)
and prints no measures.
"""

import json
import math
import sys
from pathlib import Path

import bpy
import mathutils


def render(shot: Path, out: Path, above: int = 0) -> dict:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.wm.usd_import(filepath=str(shot))
    scene = bpy.context.scene
    mesh = next(o for o in scene.objects if o.type == "MESH")
    dg = bpy.context.evaluated_depsgraph_get()
    ob = mesh.evaluated_get(dg)
    pts = [ob.matrix_world @ v.co for v in ob.to_mesh().vertices]
    centre = sum(pts, mathutils.Vector()) / len(pts)
    size = max((p - centre).length for p in pts)
    cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    cam.data.type, cam.data.ortho_scale = "ORTHO", 2.2 * size
    scene.collection.objects.link(cam)
    cam.location = centre + mathutils.Vector((0.0, -10.0 * size, 0.0))
    cam.rotation_euler = (math.pi / 2, 0.0, 0.0)
    scene.camera = cam
    if above:
        cam.location = centre + 10.0 * size * mathutils.Vector((0.45, -0.55, 0.7)).normalized()
        cam.rotation_euler = (centre - cam.location).to_track_quat("-Z", "Y").to_euler()
        cam.data.ortho_scale = 1.8 * size
    sun = bpy.data.objects.new("sun", bpy.data.lights.new("sun", "SUN"))
    sun.data.energy = 4.0
    # from the camera's side, so that back and belly are lit alike, but 40 degrees to the head's side:
    # a sun behind the camera mirrors into it off the flank (roughness 0.35) and washes out a flank's pattern
    sun.rotation_euler = (math.pi / 2, 0.0, math.radians(40.0))
    scene.collection.objects.link(sun)
    scene.world = bpy.data.worlds.new("world")
    scene.world.use_nodes = True
    scene.world.node_tree.nodes["Background"].inputs[0].default_value = (0.02, 0.02, 0.02, 1.0)
    scene.render.engine, scene.cycles.device, scene.cycles.samples = "CYCLES", "CPU", 8
    scene.render.film_transparent = True
    scene.view_settings.view_transform = "Standard"
    scene.render.resolution_x = scene.render.resolution_y = above or 128
    scene.render.filepath = str(out)
    if above:
        sun.rotation_euler = (math.radians(35.0), 0.0, math.radians(40.0))
        scene.cycles.samples = 32
        bpy.ops.render.render(write_still=True)
        return {}
    bpy.ops.render.render(write_still=True)
    img = bpy.data.images.load(str(out))
    w, h = img.size
    px = list(img.pixels)

    def at(x, y):
        k = (y * w + x) * 4
        return px[k + 3] > 0.9, sum(px[k:k + 3]) / 3.0

    cols = [x for x in range(w) if any(at(x, y)[0] for y in range(h))]
    x0, x1 = cols[0] + int(0.3 * (cols[-1] - cols[0])), cols[0] + int(0.7 * (cols[-1] - cols[0]))
    belly, back, back_rgb = [], [], []
    for x in range(x0, x1 + 1):
        ys = [y for y in range(h) if at(x, y)[0]]
        if len(ys) < 8:
            continue
        q = max(1, len(ys) // 4)
        belly += [at(x, y)[1] for y in ys[:q]]      # image rows run bottom to top
        back += [at(x, y)[1] for y in ys[-q:]]
        back_rgb += [px[(y * w + x) * 4:(y * w + x) * 4 + 3] for y in ys[-q:]]
    mid = (x0 + x1) // 2
    column = [at(mid, y)[1] for y in range(h) if at(mid, y)[0]]
    lo, hi = min(column), max(column)
    dark = [v < lo + 0.5 * (hi - lo) for v in column]
    changes = sum(a != b for a, b in zip(dark, dark[1:]))
    s0, s1 = cols[-1] - int(0.6 * (cols[-1] - cols[0])), cols[-1] - int(0.2 * (cols[-1] - cols[0]))
    spots = 0
    for y in range(h):
        line = [at(x, y) for x in range(s0, s1 + 1)]
        values = sorted(v for inside, v in line if inside)
        if len(values) < 0.8 * len(line):
            continue  # a row that leaves the body (over the back, through a fin)
        median = values[len(values) // 2]
        dark = [inside and v < 0.8 * median for inside, v in line]
        spots = max(spots, sum(1 for a, b in zip([False] + dark, dark) if b and not a))
    return {"belly_back": (sum(belly) / len(belly)) / max(1e-6, sum(back) / len(back)), "changes": changes,
            "spots": spots, "back_rgb": [sum(c[i] for c in back_rgb) / len(back_rgb) for i in range(3)]}


def main(argv):
    above = 0
    if argv[0] == "--above":
        above, argv = int(argv[1]), argv[2:]
    out_dir = Path(argv[0])
    out_dir.mkdir(parents=True, exist_ok=True)
    result = {Path(s).stem: render(Path(s), out_dir / (Path(s).stem + ".png"), above) for s in argv[1:]}
    print("LOOK_CHECK " + json.dumps(result))


if __name__ == "__main__":
    main(sys.argv[1:])
