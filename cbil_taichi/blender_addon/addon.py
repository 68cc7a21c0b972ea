"""cbil-taichi in Blender: simulate a school or flock with the project's `cbil` and import it, from the sidebar.

This file is the add-on's ``__init__.py`` (`cbil blender-addon --out cbil_taichi_blender.zip` packs it with its
``blender_manifest.toml`` as a Blender extension). It needs nothing of the project inside Blender: it runs the
`cbil` executable (the add-on's preferences, else the one on PATH) in a background process, reads its JSON
progress lines, and imports what it wrote with Blender's own USD and glTF importers. Panel: 3D viewport >
Sidebar > CBIL.
"""

import json
import os
import shutil
import subprocess
from pathlib import Path

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, PointerProperty, StringProperty

SPECIES = ("tuna", "sardine", "shark", "angelfish", "salmon", "sea_bream", "zebrafish", "jackdaw", "starling")
TASKS = ("circling", "alignment", "aggregation", "cohesion", "chasing", "feeding")
CONTROLLERS = ("learned", "rules", "boids")
COLLECTION_PREFIX = "CBIL "


def _enum(names):
    return [(n, n.replace("_", " "), "") for n in names]


def cbil_executable(context) -> str:
    """The `cbil` the add-on runs: its preferences' path, else the one on PATH (a UserError-like RuntimeError)."""
    prefs = context.preferences.addons[__package__].preferences if __package__ in context.preferences.addons else None
    path = (prefs.cbil_path if prefs else "") or shutil.which("cbil") or ""
    if not path or not Path(bpy.path.abspath(path)).is_file():
        raise RuntimeError("cbil executable not found: set its path in the add-on's preferences "
                           "(Edit > Preferences > Add-ons > CBIL) or put it on PATH")
    return bpy.path.abspath(path)


class CbilPreferences(bpy.types.AddonPreferences):
    bl_idname = __package__
    cbil_path: StringProperty(name="cbil executable", subtype="FILE_PATH",
                              description="the project's `cbil` (empty: the one on PATH)")

    def draw(self, context):
        self.layout.prop(self, "cbil_path")


class CbilSettings(bpy.types.PropertyGroup):
    species: EnumProperty(name="Species", items=_enum(SPECIES), default="tuna")
    task: EnumProperty(name="Behaviour", items=_enum(TASKS), default="circling")
    fish: IntProperty(name="Count", default=100, min=1, max=100000)
    seconds: FloatProperty(name="Seconds", default=10.0, min=0.1, max=3600.0)
    seed: IntProperty(name="Seed", default=0, min=0)
    controller: EnumProperty(name="Controller", items=_enum(CONTROLLERS), default="learned")
    output: StringProperty(name="Output", subtype="FILE_PATH", default="//shots/school.usdc",
                           description="the shot file to write (.usdc, .usda or .glb)")
    shot: StringProperty(name="Shot", subtype="FILE_PATH", description="an existing shot to import")
    progress: FloatProperty(name="Progress", default=0.0, min=0.0, max=1.0, subtype="FACTOR")
    status: StringProperty(name="Status", default="")
    running: BoolProperty(default=False)


class SimulationJob:
    """One `cbil simulate` in a background process: :meth:`poll` reads its progress, :meth:`cancel` stops it
    (SIGTERM: the command removes what it was writing)."""

    def __init__(self, executable: str, settings, out: Path):
        self.out = out
        cmd = [executable, "simulate", "--task", settings.task, "--species", settings.species,
               "--fish", str(settings.fish), "--seconds", f"{settings.seconds:g}", "--seed", str(settings.seed),
               "--controller", settings.controller, "--out", str(out), "--progress-json"]
        self.command = cmd
        out.parent.mkdir(parents=True, exist_ok=True)
        self.process = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, bufsize=1)
        os.set_blocking(self.process.stderr.fileno(), False)
        self.fraction, self.stage, self.error, self._buffer = 0.0, "starting", "", ""

    def poll(self):
        """None while running; then the exit code (with ``error`` set to the command's one line on failure)."""
        try:
            chunk = self.process.stderr.read() or ""
        except (BlockingIOError, TypeError):
            chunk = ""
        self._buffer += chunk
        *lines, self._buffer = self._buffer.split("\n")
        for line in lines:
            self._read(line)
        code = self.process.poll()
        if code is None:
            return None
        rest = self.process.stderr.read() or ""
        for line in (self._buffer + rest).splitlines():
            self._read(line)
        self._buffer = ""
        self.process.stdout.close()
        self.process.stderr.close()
        return code

    def _read(self, line: str) -> None:
        line = line.strip()
        if not line:
            return
        if line.startswith("{"):
            try:
                event = json.loads(line)
            except ValueError:
                return
            self.stage = event.get("stage") or self.stage
            # simulation is most of the time, export the rest
            weight = {"simulate": (0.0, 0.8), "export": (0.8, 0.2)}.get(self.stage, (0.0, 1.0))
            if event.get("fraction") is not None:
                self.fraction = weight[0] + weight[1] * float(event["fraction"])
        elif line.startswith("error:"):
            self.error = line[len("error:"):].strip()

    def cancel(self) -> None:
        if self.process.poll() is None:
            self.process.terminate()
            self.process.wait(timeout=60)


def _shot_info(executable: str, path: Path) -> dict:
    proc = subprocess.run([executable, "info", str(path), "--json"], capture_output=True, text=True, timeout=120)
    if proc.returncode != 0:
        raise RuntimeError((proc.stderr.strip().splitlines() or ["cbil info failed"])[-1].removeprefix("error: "))
    return json.loads(proc.stdout)


def set_scene_timing(scene, fps: float, first: int, last: int) -> None:
    """The scene's frame rate (``fps_base`` for rates such as 28.07) and frame range, from the shot."""
    whole = max(1, int(round(fps)))
    scene.render.fps, scene.render.fps_base = whole, whole / float(fps)
    scene.frame_start, scene.frame_end = int(first), int(last)


def import_shot(context, path: Path, info: dict):
    """Import ``path`` into a collection of its own (replacing an earlier import of the same shot), with the
    scene set to its frame rate and range, objects named after their fish, and its paths as custom properties."""
    scene = context.scene
    set_scene_timing(scene, info["fps"], info["first_frame"], info["last_frame"])
    name = COLLECTION_PREFIX + path.name
    old = bpy.data.collections.get(name)
    if old is not None:
        for obj in list(old.all_objects):
            bpy.data.objects.remove(obj, do_unlink=True)
        bpy.data.collections.remove(old)
    before = set(bpy.data.objects)
    if info["format"] == "usd":
        bpy.ops.wm.usd_import(filepath=str(path), set_frame_range=True, scale=float(info["meters_per_unit"]))
    else:
        bpy.ops.import_scene.gltf(filepath=str(path))
    new = [o for o in bpy.data.objects if o not in before]
    collection = bpy.data.collections.new(name)
    scene.collection.children.link(collection)
    for obj in new:
        for owner in list(obj.users_collection):
            owner.objects.unlink(obj)
        collection.objects.link(obj)
    set_scene_timing(scene, info["fps"], info["first_frame"], info["last_frame"])  # the importer may move it
    collection["cbil_shot"] = str(path)
    collection["cbil_rig_assets"] = ";".join(info.get("rig_assets", []))
    collection["cbil_fps"] = float(info["fps"])
    _name_fish(new, info.get("species") or "fish", bool(info.get("instanced")))
    return collection


def _fish_root(obj):
    """The object that stands for one fish: the top of its hierarchy within the import."""
    while obj.parent is not None:
        obj = obj.parent
    return obj


def _name_fish(objects, species: str, instanced: bool) -> None:
    """``<species>_0001`` for each fish's top object, ``_skel`` its armature, ``_body`` its mesh, actions
    ``<species>_0001_swim``; an instanced shot's objects as a group, ``<species>_instances``."""
    if instanced:
        for k, obj in enumerate(sorted(objects, key=lambda o: o.name)):
            obj.name = f"{species}_instances" if k == 0 else f"{species}_instances_{k:02d}"
        return
    armatures = sorted((o for o in objects if o.type == "ARMATURE"), key=lambda o: (_fish_root(o).name, o.name))
    for k, arm in enumerate(armatures, start=1):
        label = f"{species}_{k:04d}"
        root = _fish_root(arm)
        if root is not arm:
            root.name = label
        arm.name = f"{label}_skel" if root is not arm else label
        arm.data.name = f"{label}_skel"
        if arm.animation_data and arm.animation_data.action:
            arm.animation_data.action.name = f"{label}_swim"
        for child in arm.children_recursive:
            if child.type == "MESH":
                child.name = f"{label}_body"
        for mesh in (o for o in objects if o.type == "MESH" and any(m.type == "ARMATURE" and m.object is arm
                                                                   for m in o.modifiers)):
            mesh.name = f"{label}_body"


class CBIL_OT_simulate(bpy.types.Operator):
    """Simulate a school with cbil in the background, then import it"""

    bl_idname = "cbil.simulate"
    bl_label = "Simulate"
    _timer = None
    _job = None

    def _start(self, context):
        s = context.scene.cbil
        out = Path(bpy.path.abspath(s.output))
        if out.suffix.lower() not in (".usdc", ".usda", ".usd", ".glb"):
            raise RuntimeError(f"output {out}: give a .usdc, .usda or .glb file")
        self._exe = cbil_executable(context)
        self._job = SimulationJob(self._exe, s, out)
        s.running, s.progress, s.status = True, 0.0, "simulating"

    def _finish(self, context, code):
        s = context.scene.cbil
        s.running = False
        if code != 0:
            s.status = self._job.error or f"cbil exited with {code}"
            self.report({"ERROR"}, s.status)
            return {"CANCELLED"}
        import_shot(context, self._job.out, _shot_info(self._exe, self._job.out))
        s.progress, s.status = 1.0, f"imported {self._job.out.name}"
        self.report({"INFO"}, s.status)
        return {"FINISHED"}

    def execute(self, context):  # blocking: scripts and headless runs
        import time

        try:
            self._start(context)
        except RuntimeError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        while (code := self._job.poll()) is None:
            context.scene.cbil.progress = self._job.fraction
            time.sleep(0.2)
        return self._finish(context, code)

    def invoke(self, context, event):  # interactive: a timer polls, Blender stays responsive
        try:
            self._start(context)
        except RuntimeError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self._timer = context.window_manager.event_timer_add(0.25, window=context.window)
        context.window_manager.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        s = context.scene.cbil
        if event.type == "ESC" or not s.running:
            self._job.cancel()
            self._job.poll()
            context.window_manager.event_timer_remove(self._timer)
            s.running, s.status = False, "cancelled"
            return {"CANCELLED"}
        if event.type == "TIMER":
            code = self._job.poll()
            s.progress = self._job.fraction
            for area in context.screen.areas if context.screen else ():
                area.tag_redraw()
            if code is not None:
                context.window_manager.event_timer_remove(self._timer)
                return self._finish(context, code)
        return {"PASS_THROUGH"}


class CBIL_OT_cancel(bpy.types.Operator):
    """Stop the running simulation (nothing half-written is left)"""

    bl_idname = "cbil.cancel"
    bl_label = "Cancel"

    def execute(self, context):
        context.scene.cbil.running = False  # the running operator's next timer event stops its process
        return {"FINISHED"}


class CBIL_OT_import_shot(bpy.types.Operator):
    """Import a shot written by cbil (USD or glTF), at its frame rate and range"""

    bl_idname = "cbil.import_shot"
    bl_label = "Import shot"

    def execute(self, context):
        path = Path(bpy.path.abspath(context.scene.cbil.shot))
        try:
            if not path.is_file():
                raise RuntimeError(f"shot {path} does not exist; pick a .usdc, .usda or .glb file")
            collection = import_shot(context, path, _shot_info(cbil_executable(context), path))
        except RuntimeError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self.report({"INFO"}, f"imported {path.name} into {collection.name}")
        return {"FINISHED"}


class CBIL_PT_panel(bpy.types.Panel):
    bl_label = "CBIL schools"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "CBIL"

    def draw(self, context):
        s = context.scene.cbil
        col = self.layout.column()
        for prop in ("species", "task", "fish", "seconds", "seed", "controller", "output"):
            col.prop(s, prop)
        if s.running:
            col.prop(s, "progress", text=s.status or "simulating")
            col.operator("cbil.cancel", icon="CANCEL")
        else:
            col.operator("cbil.simulate", icon="PLAY")
        col.separator()
        col.prop(s, "shot")
        col.operator("cbil.import_shot", icon="IMPORT")
        if s.status and not s.running:
            col.label(text=s.status)


CLASSES = (CbilPreferences, CbilSettings, CBIL_OT_simulate, CBIL_OT_cancel, CBIL_OT_import_shot, CBIL_PT_panel)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.Scene.cbil = PointerProperty(type=CbilSettings)


def unregister():
    del bpy.types.Scene.cbil
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
