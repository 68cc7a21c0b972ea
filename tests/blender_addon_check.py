"""Run inside Blender's Python (the bpy venv of tests/test_blender_import.py), headless:

    python blender_addon_check.py ADDON.zip CBIL_EXECUTABLE WORK_DIR GLB_SHOT

Installs the add-on zip as an extension, points its preferences at ``CBIL_EXECUTABLE``, runs **Simulate**
(20 tuna for 2 s, blocking), **Import shot** on a .glb and again on the simulated .usdc (replacing its first
import), a cancelled simulation, and the panel's draw code; prints one JSON line with what it found.
"""

import json
import sys
import time
from pathlib import Path

import bpy


def fish_summary(collection):
    objects = list(collection.all_objects)
    arms = sorted(o.name for o in objects if o.type == "ARMATURE")
    bodies = sorted(o.name for o in objects if o.type == "MESH")
    moved = None
    skinned = [o for o in objects if o.type == "MESH" and any(m.type == "ARMATURE" for m in o.modifiers)]
    if skinned:
        scene = bpy.context.scene
        positions = []
        for frame in (scene.frame_start, scene.frame_end):
            scene.frame_set(frame)
            dg = bpy.context.evaluated_depsgraph_get()
            ob = skinned[0].evaluated_get(dg)
            mesh = ob.to_mesh()
            positions.append([tuple(ob.matrix_world @ v.co) for v in list(mesh.vertices)[:50]])
            ob.to_mesh_clear()
        moved = max(sum((a - b) ** 2 for a, b in zip(p, q)) ** 0.5 for p, q in zip(*positions))
    return {"armatures": arms, "meshes": bodies, "moved": moved, "props": {k: collection[k] for k in collection.keys()}}


class Layout:
    """A stand-in for a UILayout that records what the panel draws."""

    def __init__(self, calls):
        self.calls = calls

    def column(self):
        return self

    def __getattr__(self, name):
        return lambda *args, **kwargs: self.calls.append(f"{name}:{args[-1] if args else ''}")


def main(argv):
    zip_path, cbil, work, glb = argv
    work = Path(work)
    out = {}
    out["install"] = list(bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default",
                                                                   enable_on_install=True))
    name = "bl_ext.user_default.cbil_taichi_blender"
    addon = sys.modules[name]
    bpy.context.preferences.addons[name].preferences.cbil_path = cbil
    s = bpy.context.scene.cbil
    s.species, s.task, s.fish, s.seconds, s.output = "tuna", "alignment", 20, 2.0, str(work / "sim.usdc")
    t0 = time.time()
    out["simulate"] = list(bpy.ops.cbil.simulate())
    out["simulate_s"] = round(time.time() - t0, 1)
    scene = bpy.context.scene
    out["timing"] = [scene.render.fps / scene.render.fps_base, scene.frame_start, scene.frame_end]
    sim = bpy.data.collections.get("CBIL sim.usdc")
    out["sim"] = fish_summary(sim) if sim else None
    # Import shot: a glTF shot, then the simulated shot again (its first import is replaced)
    s.shot = glb
    out["import_glb"] = list(bpy.ops.cbil.import_shot())
    glb_coll = bpy.data.collections.get("CBIL " + Path(glb).name)
    out["glb"] = fish_summary(glb_coll) if glb_coll else None
    out["glb_timing"] = [scene.render.fps / scene.render.fps_base, scene.frame_start, scene.frame_end]
    s.shot = str(work / "sim.usdc")
    out["import_again"] = list(bpy.ops.cbil.import_shot())
    out["collections"] = sorted(c.name for c in bpy.data.collections if c.name.startswith("CBIL "))
    out["armatures_total"] = sum(o.type == "ARMATURE" for o in bpy.data.objects)
    # an error from cbil reaches Blender's reports as its one line
    s.shot = str(work / "missing.usdc")
    try:  # headless, an ERROR report is raised
        out["import_missing"] = list(bpy.ops.cbil.import_shot())
    except RuntimeError as exc:
        out["import_missing"] = str(exc).strip()
    # cancel: a long simulation stopped while it runs leaves nothing half-written
    s.fish, s.seconds, s.output = 200, 120.0, str(work / "long" / "long.usdc")
    job = addon.SimulationJob(cbil, s, work / "long" / "long.usdc")
    deadline = time.time() + 120
    while time.time() < deadline and job.poll() is None and job.fraction <= 0.0:
        time.sleep(0.2)
    out["cancel_fraction"] = job.fraction
    job.cancel()
    out["cancel_code"] = job.poll()
    out["cancel_error"] = job.error
    out["long_files"] = sorted(p.name for p in (work / "long").iterdir())
    calls = []
    addon.CBIL_PT_panel.draw(type("P", (), {"layout": Layout(calls)})(), bpy.context)
    out["panel"] = calls
    print("ADDON_CHECK " + json.dumps(out))


if __name__ == "__main__":
    main(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:])
