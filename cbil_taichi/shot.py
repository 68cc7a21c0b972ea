"""A shot end to end: School + controller -> AnimationCache -> rig + swim cycle -> USD files."""

import dataclasses
import time
from importlib import resources
from pathlib import Path
from typing import Callable

import numpy as np

from .config import TASKS, CageConfig, SimConfig, SpeciesConfig, TaskConfig, load_species
from .controllers.registry import SHOT_CONTROLLERS
from .errors import UserError

STARTS = ("shot", "training")
"""How a shot lays its fish out; see ``ShotSettings.start``."""
USD_EXTENSIONS = (".usda", ".usdc", ".usd")
OUT_EXTENSIONS = USD_EXTENSIONS + (".glb", ".npz")
"""What ``--out`` writes: USD (text .usda, binary .usdc / .usd), glTF 2.0 binary (.glb, exporters/gltf.py)
or the point cache (.npz, see exporters/points.py)."""
INSTANCING_EXTENSIONS = USD_EXTENSIONS
"""The outputs that can be instanced (the glTF writer has one skin per fish, the point cache no meshes)."""
INSTANCING_THRESHOLD = 1000
"""A USD shot of more fish than this is written instanced unless ``instancing`` is False. Measured on a
2-core AMD machine, 300 frames (docs/export.md, ``benchmarks/bench_export.py --sweep``): 1,000 skinned
fish write in 12 to 26 s to 112 MB, Blender 5.0 imports them in 15 to 43 s and then takes 0.6 to 1.5 s
per frame change; instanced, 0.3 to 1.1 s, 15 MB and a 0.5 to 1.6 s import with no wait per frame."""
PREVIEW_EXTENSIONS = (".png", ".mp4")
"""What ``--preview`` writes: a still PNG of the last frame or an mp4 of the whole shot."""
MAX_SHOT_HOURS = 24.0
"""Shots estimated to take longer than this are refused before they start (``estimate_shot``)."""
DOMINANT_COLOR = (0.85, 0.12, 0.1)
SUBORDINATE_COLOR = (0.95, 0.8, 0.15)


@dataclasses.dataclass(frozen=True)
class ScheduleSegment:
    """One behaviour of a shot's schedule (a shot file's ``[[schedule]]``; docs/shots.md)."""

    start: float
    """Seconds from the first frame."""
    task: str
    """The behaviour: a task (circling, alignment, aggregation, cohesion, chasing, feeding)."""
    controller: str = "learned"
    """'learned' (the task's prior), 'rules' or 'boids'."""
    blend: float = 0.0
    """Seconds over which this segment's actions blend in from the previous segment's."""
    seed: int = 0
    """The segment's own seed (its goals), so that editing a later segment leaves earlier frames alone."""
    direction: str = "clockwise"
    target_speed: float = 1.1
    prior: Path | None = None
    path: str | None = None
    """The name of a PathSpec the school streams along in this segment (behaviour/paths.py PathFollow)."""
    target: tuple | None = None
    """(time s, x, y, z m) rows: a keyframed point the school gathers at in this segment (TargetSeek)."""
    target_radius: float = 2.0
    """Fish nearer the target than this (m) are left to the segment's controller."""


@dataclasses.dataclass(frozen=True)
class PathSpec:
    """A path a school streams along (a shot file's ``[path]``; behaviour/paths.py)."""

    name: str
    points: tuple
    """(x, y, z) rows in metres, in the direction of travel."""
    closed: bool = False
    """Join the last point to the first and loop."""
    speed: float = 1.0
    """m/s, within the species' speed range."""
    width: float = 4.0
    """The stream's full width, m."""
    follow: float = 0.6
    """Weight of the path steering against the segment's controller, 0-1."""
    source: Path | None = None
    """The USD set whose curve gave the points (``[path] usd``; the export references it), or None."""

    def rule(self):
        from .behaviour.paths import Path as PolylinePath, PathFollow

        return PathFollow(PolylinePath(self.points, closed=self.closed), speed=self.speed, width=self.width,
                          follow=self.follow)


@dataclasses.dataclass(frozen=True)
class PredatorSpec:
    """A keyframed point predator the school flees (behaviour/rules.py ``PredatorFlight``)."""

    keys: tuple
    """(time s, x, y, z m) rows, times increasing."""
    radius: float = 0.5
    flight_distance: float = 3.0
    alert_distance: float | None = None
    loop: bool = False
    source: Path | None = None
    """The USD set whose animated Xform gave the keys (the export references it), or None."""

    def path(self):
        from .behaviour.keyframes import Keyframes

        keys = np.asarray(self.keys, np.float64)
        return Keyframes(keys[:, 0], keys[:, 1:4], loop=self.loop)


@dataclasses.dataclass(frozen=True)
class ObstacleSpec:
    """A closed mesh inside the cage (OBJ, STL, PLY, GLB), scaled, turned about +Y and placed (sim/obstacles.py);
    with ``keys``, moved rigidly over time instead of placed once."""

    path: Path
    position: tuple = (0.0, 0.0, 0.0)
    """Where the mesh's origin goes, metres."""
    scale: float = 1.0
    yaw_deg: float = 0.0
    """Turn about the vertical axis, degrees (counterclockwise seen from above)."""
    keys: tuple = ()
    """(t s, x, y, z m, yaw degrees) rows, times increasing: the mesh's origin and turn over time, linear
    between the rows (``position`` and ``yaw_deg`` then unused); empty: the mesh stays put."""
    loop: bool = False
    """Repeat the keyed span."""

    def transform(self) -> np.ndarray:
        """The 4x4 mesh-to-world matrix: scale, then turn, then move."""
        from .sim.motion import yaw_matrix

        m = np.eye(4)
        m[:3, :3] = self.scale * yaw_matrix(self.yaw_deg)
        m[:3, 3] = self.position
        return m

    def parts(self) -> list:
        """[(closed trimesh, RigidMotion or None)]: the mesh in the world, or (keyed) scaled in its own frame
        with its motion."""
        from .sim.motion import RigidMotion
        from .sim.obstacles import load_obstacle_mesh

        if not self.keys:
            return [(load_obstacle_mesh(self.path, self.transform()), None)]
        return [(load_obstacle_mesh(self.path, np.diag([self.scale, self.scale, self.scale, 1.0])),
                 RigidMotion.from_yaw_keys(self.keys, loop=self.loop))]


@dataclasses.dataclass(frozen=True)
class SetObstacleSpec:
    """Obstacles from a USD set (usd_set.py): every visible Mesh of ``path`` (or of ``prims`` in it), or the
    one prim ``prim``; placed, and animated where the set animates them, by the set."""

    path: Path
    prim: str | None = None
    prims: tuple = ()
    field: str = "[obstacles] usd"
    """The shot file's field it came from, for errors."""

    def parts(self) -> list:
        from .usd_set import read_set_meshes

        spec = str(self.path) if self.prim is None else f"{self.path}:{self.prim}"
        return [(m.mesh, m.motion) for m in read_set_meshes(spec, None, self.field, prims=list(self.prims) or None)]


@dataclasses.dataclass(frozen=True)
class FloorSpec:
    """A floor plane (a seabed) through (0, ``height``, 0), the water on the side ``normal`` points to."""

    height: float
    normal: tuple = (0.0, 1.0, 0.0)

    def plane(self):
        from .sim.obstacles import FloorPlane

        return FloorPlane((0.0, float(self.height), 0.0), tuple(self.normal))


@dataclasses.dataclass(frozen=True)
class FoodSpec:
    """A drop of food pellets (a shot file's ``[[food]]``; sim/food.py): ``count`` pellets enter the water at
    ``time``, scattered over a horizontal disc of radius ``spread`` around ``position``, then sink."""

    time: float
    """Seconds from the first frame."""
    position: tuple
    """The drop's centre (x, y, z), metres; y = 0 is the water surface."""
    count: int
    spread: float = 1.0
    """Radius of the disc the pellets scatter over, metres."""
    sink_speed: float = 0.1
    """Terminal sinking speed, m/s: the middle of the 0.087 to 0.144 m/s that Vassallo et al. (2006, Aquaculture
    Research 37:119-126) measured for 3 to 6 mm sea bream and sea bass feed pellets in sea water."""
    bottom_seconds: float = 600.0
    """How long a pellet rests on the bottom (still edible) before it dissolves, s: Vassallo et al.'s pellets kept
    their size after 10 minutes in water. 0: gone on landing, as through a net pen's floor."""


MAX_PELLETS = 20000
"""At most this many pellets in a shot: each fish looks for the nearest of them every step."""
DEFAULT_DROP_EVERY = 2.0
DEFAULT_DROP_COUNT = 12
"""A feeding shot without drops of its own (``cbil simulate --task feeding``, examples/feeding.py) gets a drop of
this many pellets at the surface every ``DEFAULT_DROP_EVERY`` seconds (``default_food``)."""


MAX_OBSTACLE_SHARE = 0.9
"""An obstacle set that fills more of the cage than this leaves the school no water: refused."""


@dataclasses.dataclass(frozen=True)
class ShotSettings:
    """What to simulate and where to write it."""

    out: Path
    """File to write: USD (.usda text, .usdc or .usd binary; the rig asset goes beside it) or the
    point cache (.npz: positions, orientations, speeds, ... per frame; see exporters/points.py)."""
    fish: int = 100
    """Number of agents."""
    seconds: float = 10.0
    """Length of the shot."""
    fps: float = 30.0
    """Frames per second of the exported animation."""
    seed: int = 0
    """Seed of the initial state and per-fish size, colour and swim phase."""
    task: str = "circling"
    """Behaviour: circling, alignment, aggregation, cohesion, chasing or feeding."""
    direction: str = "clockwise"
    """Circling direction seen from above."""
    target_speed: float = 1.1
    """Circling: desired speed v*, m/s (the paper's range is [0.8, 1.5])."""
    species: str = "tuna"
    """Built-in species name or path to a species TOML."""
    controller: str = "learned"
    """'learned' (the task's motion prior), 'rules' (the task's rule controller) or 'boids'."""
    prior: Path | None = None
    """Motion prior .npz for 'learned'; default: the shipped prior of the task."""
    cage: CageConfig | None = None
    """The cage; None: the species' own volume (for fish the paper's 12 m x 9 m sea cage), widened for a big school
    (``shot_cage``). A cage given, even one equal to the default, is used as it is (a group runs in its shot's)."""
    scene: str | None = None
    """A reference scene (built-in name such as 'zebrafish_tank', or a .toml): a lab tank filmed
    like its recording. It sets the species and the cage (``species`` and ``cage`` are then
    ignored), and the rule controllers measure their wall distances in the species' body lengths
    (their defaults are tuned on 1 m tuna), so that they see the tank as a tuna sees its cage."""
    start: str = "shot"
    """Initial layout: 'shot' starts a circling school (any controller but boids) already swimming
    round the cage, every other shot with random headings; 'training' starts as the priors were
    trained (``SchoolEnv``): random positions, headings within +-45 degrees of one random
    direction, so that the controller itself has to turn the school in."""
    preroll: float = 1.0
    """Seconds simulated before the first frame so that the school has settled."""
    speed_variation: float = 0.0
    """Each fish's speed wanders around its controller's by this standard deviation (a fraction, 0-0.5; 0: off,
    the rule controllers then hold one speed exactly), over ``speed_variation_seconds`` (behaviour/rules.py
    SpeedVariation)."""
    speed_variation_seconds: float = 2.0
    """The wander's correlation time, seconds."""
    avoid_obstacles: bool = True
    """Every fish steers round the obstacles whatever its controller (behaviour/rules.py ObstacleAvoidance); False:
    each controller on its own (the clamp still keeps every body out)."""
    mode: str | None = None
    """Birds: 'fly' or 'walk' in place of the species' own mode (the same birds on the ground)."""
    decision_period: int = 1
    """'learned': ask the prior for 1/k of the fish each simulation step, in turn, the others keeping
    their last output (Unity ML-Agents' DecisionRequester); k = 1 decides for every fish every step. The
    shipped circling prior keeps its task return up to k = 8 (experiments/decision_period.py), which makes a
    10,000-fish step about 2.5 times faster."""
    instancing: bool | None = None
    """USD as one PointInstancer over baked swim poses (exporters/usd_instanced.py) instead of a skinned
    SkelRoot per fish: True, False, or None (default) for automatically above ``INSTANCING_THRESHOLD``
    fish. Only USD outputs can be instanced."""
    preview: Path | None = None
    """Optional preview, top and side views with the fish's trails: a .png of the last frame or an
    .mp4 of the whole shot at its fps."""
    schedule: tuple = ()
    """ScheduleSegments, the first at 0 s: the behaviour changes over the shot, blended (behaviour/layer.py);
    empty: ``task`` and ``controller`` for the whole shot. A shot file sets ``task``, ``controller``,
    ``direction`` and ``target_speed`` to its first segment's, for the layout."""
    predators: tuple = ()
    """PredatorSpecs the school flees; each exported as a point set ``predator_<i>`` to attach a model to."""
    paths: tuple = ()
    """PathSpecs that schedule segments name (``ScheduleSegment.path``)."""
    obstacles: tuple = ()
    """ObstacleSpecs (mesh files, placed or keyed), SetObstacleSpecs (meshes of a USD set) and FloorSpecs (floor
    planes): what every fish's head, middle and tail keep out of, and that the rules, the priors' observation and
    the clamp see as walls (one clearance)."""
    sets: tuple = ()
    """USD sets (paths) the shot was made with: a USD export references them under /World/set, lined up."""
    food: tuple = ()
    """FoodSpecs: drops of sinking pellets, exported as the point set ``food`` (one point per pellet on every
    frame, zero width while it is not in the water); a feeding shot without any gets ``default_food``."""
    groups: tuple = ()
    """groups.GroupSpecs: other Schools (their own species, count and schedule) in the same volume, stepped in
    lockstep with this one and each written beside the shot (groups.group_path); they see one another only as
    points (a group the school flees, a group that chases the school)."""


def shipped_prior(task: str, species: str | None = None, scene: str | None = None) -> Path:
    """Path of the prior shipped for ``task`` in cbil_taichi/priors/: in a reference scene with a prior of its
    own, ``<scene>.npz`` (free swimming, ``task`` none: the ring's is ``zebrafish_ring.npz``); else
    ``<species>_<task>.npz`` when there is one (the zebrafish prior learned from video is
    ``zebrafish_none.npz``), else ``<task>.npz``; with ``species``, a UserError naming the tasks that do have
    a prior when that one is another species'."""
    folder = resources.files("cbil_taichi.priors")
    path = Path(str(folder.joinpath(f"{task}.npz")))
    if species is not None and Path(str(folder.joinpath(f"{species}_{task}.npz"))).is_file():
        path = Path(str(folder.joinpath(f"{species}_{task}.npz")))
    if scene is not None and task == "none" and Path(str(folder.joinpath(f"{scene}.npz"))).is_file():
        path = Path(str(folder.joinpath(f"{scene}.npz")))
    if not path.is_file():
        raise UserError(f"no shipped motion prior for {task} ({path}); train one with "
                        f"`cbil train --task {task} --out runs/{task}` and pass --prior, or use --controller rules")
    if species is not None and _prior_meta(path.with_suffix(".json")).get("species") != species:
        tasks = shipped_tasks(species)
        have = f"{species} has priors for --task {', '.join(tasks)}" if tasks else f"none is shipped for {species}"
        raise UserError(f"no shipped motion prior for {task} with {species} ({have}); pass "
                        + (f"--task {tasks[0]}, " if tasks else "") + "--prior P or --controller rules")
    return path


def _prior_meta(meta_path: Path) -> dict:
    """A shipped prior's .json ({} when it cannot be read: load_prior then says why)."""
    import json

    try:
        meta = json.loads(meta_path.read_text())
    except (OSError, ValueError):
        return {}
    return meta if isinstance(meta, dict) else {}


def shipped_tasks(species: str) -> list[str]:
    """Tasks that have a motion prior shipped for ``species`` in cbil_taichi/priors/, sorted."""
    metas = (_prior_meta(p) for p in Path(str(resources.files("cbil_taichi.priors"))).glob("*.json"))
    return sorted({m["task"] for m in metas if m.get("species") == species and isinstance(m.get("task"), str)})


def build_controller(settings: ShotSettings, task: TaskConfig, prior, food=None):
    """The controller for a shot (``controllers.registry.shot_controller``); ``prior`` is the loaded
    prior for 'learned', ``food`` the shot's pellets (``shot_food``). In a reference scene the rules measure
    their metre lengths in the species' body lengths (see ``ShotSettings.scene``)."""
    from .controllers.registry import shot_controller

    scale = 1.0 if settings.scene is None else float(_scene(settings).species_config.body_length)
    return shot_controller(settings.controller, task, prior=prior, seed=settings.seed, length_scale=scale,
                           decision_period=settings.decision_period, food=food)


def _scene(settings: ShotSettings):
    from .video.scene import load_scene

    return load_scene(settings.scene)


def build_rig(species: SpeciesConfig):
    """The procedural rig of a species, with its TOML [rig] overrides applied (a bird rig for birds)."""
    if species.kind == "bird":
        from .rigs.bird import BirdRigParams, build_bird_rig

        try:
            return build_bird_rig(BirdRigParams(**species.rig), name=species.name)
        except (TypeError, ValueError) as exc:
            raise UserError(f"species '{species.name}': bad bird rig ({exc})") from exc
    from .rigs.fish import FishRigParams, build_fish_rig

    fields = {f.name for f in dataclasses.fields(FishRigParams)}
    unknown = sorted(set(species.rig) - fields)
    if unknown:
        raise UserError(f"species '{species.name}': unknown rig field(s) {', '.join(unknown)}; "
                        f"known: {', '.join(sorted(fields))}")
    try:
        return build_fish_rig(FishRigParams(**species.rig), name=species.name)
    except (TypeError, ValueError) as exc:
        raise UserError(f"species '{species.name}': bad rig proportions ({exc})") from exc


def animate_rig(rig, cache, species: SpeciesConfig):
    """The shot's joint animation: the swim cycle for fish, the flap or walk cycle for birds."""
    if species.kind == "bird":
        from .rigs.flap import BirdMotion, animate_bird

        return animate_bird(rig, cache, BirdMotion(
            mode=species.mode, wingbeat_hz=species.wingbeat_hz, cruise_speed=species.cruise_speed,
            speed_exponent=species.wingbeat_speed_exponent, glide_fraction=species.glide_fraction))
    from .rigs.swim import animate_swim

    return animate_swim(rig, cache, species.swim_params())


def shot_cage(settings: "ShotSettings", species: SpeciesConfig) -> CageConfig:
    """The cage a shot runs in: the scene's, else ``settings.cage``, else (the default cage) the
    species' own volume (a bird's patch of sky)."""
    if settings.scene is not None:
        return _scene(settings).cage
    if settings.cage is None:
        from .config import default_cage

        cage = default_cage(species)
        return roomy_cage(cage, settings.fish) if species.kind == "fish" else cage
    return settings.cage


MAX_FISH_PER_M3 = 1.0
"""The default cage holds at most this many fish per cubic metre (the paper's 12 m x 9 m sea cage:
1,018 fish); a bigger school widens it (``roomy_cage``)."""


def roomy_cage(cage: CageConfig, fish: int) -> CageConfig:
    """``cage`` widened (width and length, not depth: the species' preferred depth stays inside) so that
    ``fish`` fish have at least 1 / MAX_FISH_PER_M3 cubic metres each; unchanged when they already do.
    10,000 tuna get a 37.6 m cage, as offshore tuna cages are (30 to 50 m across)."""
    volume = cage.floor_area * cage.depth
    if fish <= MAX_FISH_PER_M3 * volume:
        return cage
    grow = float(np.sqrt(fish / (MAX_FISH_PER_M3 * volume)))
    return dataclasses.replace(cage, width=cage.width * grow, length=cage.length * grow,
                               inner_width=cage.inner_width * grow)


def run_shot(settings: ShotSettings, log: Callable[[str], None] = print) -> list[Path]:
    """Simulate a shot and write it as USD or a point cache; returns the files written (shot first).

    Everything a user passed is checked before anything is written: the cheap checks (extensions,
    the memory and time estimate) come first, so that an impossible shot is refused at once.
    """
    _check_extension("--out", settings.out, OUT_EXTENSIONS)
    ext = settings.out.suffix.lower()
    if settings.instancing and ext not in INSTANCING_EXTENSIONS:
        raise UserError(f"--instancing --out {settings.out}: a {ext} file cannot hold instances; write "
                        f"{', '.join(INSTANCING_EXTENSIONS)} or drop --instancing")
    if settings.preview is not None:
        _check_extension("--preview", settings.preview, PREVIEW_EXTENSIONS)
    check_resources(estimate_shot(dataclasses.replace(settings, fish=settings.fish + sum(g.fish for g in settings.groups))))
    species, task, prior = _check(settings)
    npz = ext == ".npz"
    instanced = uses_instancing(settings) and getattr(species, "kind", "fish") == "fish"
    if settings.instancing and not instanced:
        raise UserError(f"--instancing: {species.name} is a {species.kind}; instancing bakes fish swim poses, "
                        "so write its shot without --instancing")
    rig = None if npz else build_rig(species)
    out, _ = _prepare_outputs(settings.out, settings.preview)

    from .runtime import init_taichi

    init_taichi()
    t0 = time.perf_counter()
    group_caches = {}
    cache, controller = _simulate(settings, species, task, prior, groups_out=group_caches)
    t1 = time.perf_counter()
    from .progress import progress_bar

    bar = progress_bar(1 + len(group_caches) + (settings.preview is not None), unit="file", desc="export")
    written, groups_written = [], {}
    if settings.groups:  # first: the shot's USD references their files
        groups_written = _write_groups(settings, group_caches, shot_cage(settings, species), bar)
        written += [p for files in groups_written.values() for p in files]
    bar.set_postfix_str(out.name)
    try:
        written = _write_cache(out, cache, species, rig, instanced, sets=_sets(settings),
                               groups=[(name, files[0]) for name, files in groups_written.items()],
                               obstacles=export_obstacles(settings, cache.num_frames, cache.fps,
                                                          shot_cage(settings, species))) + written
    except BaseException:
        for path in written:  # no group files left behind by a shot that was not written
            Path(path).unlink(missing_ok=True)
        raise
    bar.update(1)
    if settings.preview is not None:
        from .exporters.preview import write_preview

        bar.set_postfix_str(settings.preview.name)
        cage = shot_cage(settings, species)
        written.append(write_preview(settings.preview, cache, cage.half_extents, cage.shape == "cylinder",
                                     bottom_y=cage.bounds_y(species.kind)[0], scenery=preview_scenery(settings)))
        bar.update(1)
    bar.close()
    t2 = time.perf_counter()
    widened = shot_cage(settings, species)
    if settings.scene is None and settings.cage is None and widened != shot_cage(
            dataclasses.replace(settings, fish=1), species):
        log(f"{settings.fish:,} fish: the default cage is widened to {widened.width:.1f} m "
            f"(at most {MAX_FISH_PER_M3:g} fish per m^3; pass --cage-width to choose another)")
    behaviour = "free swimming" if task.name == "none" else task.name
    log(f"simulated {settings.fish} {species.name} {behaviour} for {settings.seconds:g} s "
        f"({cache.num_frames} frames at {cache.fps:g} fps, {controller.name} controller) in {t1 - t0:.1f} s")
    for group in settings.groups:
        log(f"with group {group.name}: {group.fish} {Path(group.species).stem}"
            + (" (the school flees it)" if group.flee else "") + (" (chasing the school)" if group.chase else ""))
    if not npz:
        log(f"plays at {cache.fps:g} fps, frames 0-{cache.num_frames - 1}: set the scene's frame rate to {cache.fps:g} "
            f"before importing (docs/export.md)")
    for path in written:
        log(f"wrote {Path(path).resolve()}")
    log(f"exported in {t2 - t1:.1f} s")
    return [Path(p) for p in written]


def _write_cache(out: Path, cache, species: SpeciesConfig, rig, instanced: bool, sets=(), groups=(),
                 obstacles=()) -> list:
    """Write ``cache`` to ``out`` by its extension (the point cache, instanced or skinned USD, glTF); ``sets`` and
    ``groups`` ((name, file) of each group's shot) are referenced by a USD shot, which also holds ``obstacles``
    (exporters/obstacles.ObstacleMesh; a glTF too). Returns the files written."""
    ext = Path(out).suffix.lower()
    if ext == ".npz":
        from .exporters.points import write_point_cache

        return [write_point_cache(out, cache)]
    if instanced:
        from .exporters.usd_instanced import write_school_instanced_usd

        return list(write_school_instanced_usd(out, cache, rig, swim=species.swim_params(), sets=sets, groups=groups,
                                               obstacles=obstacles))
    if ext == ".glb":
        from .exporters.gltf import write_school_glb

        return list(write_school_glb(out, cache, rig, animate_rig(rig, cache, species), obstacles=obstacles))
    from .exporters.usd import write_school_usd

    return list(write_school_usd(out, cache, rig, animate_rig(rig, cache, species), sets=sets, groups=groups,
                                 obstacles=obstacles))


def _sets(settings: ShotSettings) -> list:
    """The SetInfo of each USD set the shot was made with (the export references them)."""
    from .usd_set import set_info

    return [set_info(path) for path in settings.sets]


def export_obstacles(settings: ShotSettings, frames: int, fps: float, cage: CageConfig | None = None) -> list:
    """The shot file's obstacles for the export (exporters/obstacles.ObstacleMesh): a mesh (``[[obstacle]] mesh``)
    in the world, or keyed, in its own frame with its matrix at every frame; a floor plane as a square of it (named
    ``floor``) under the cage (``cage``; without one, 100 m across). Obstacles from a USD set come with the set's
    reference."""
    from .exporters.obstacles import ObstacleMesh

    out = []
    for spec in settings.obstacles:
        if isinstance(spec, FloorSpec):
            out.append(ObstacleMesh("floor", *_floor_square(spec.plane(), cage)))
        elif isinstance(spec, ObstacleSpec):
            for mesh, motion in spec.parts():
                matrices = None if motion is None else np.stack([motion.matrix(k / fps) for k in range(frames)])
                out.append(ObstacleMesh(spec.path.stem, np.asarray(mesh.vertices), np.asarray(mesh.faces), matrices))
    return out


def _floor_square(plane, cage: CageConfig | None) -> tuple[np.ndarray, np.ndarray]:
    """(vertices [4, 3], faces [2, 3]) of a square in ``plane`` centred on its point under the cage's axis, as wide
    as the cage's diagonal (a tilted floor still spans it), facing the water."""
    n = np.asarray(plane.normal, np.float64)
    half = 50.0 if cage is None else 0.5 * float(np.linalg.norm([cage.width, cage.depth, cage.length]))
    centre = np.asarray(plane.point, np.float64)  # (0, height, 0): on the cage's axis
    u = np.cross(n, [0.0, 0.0, 1.0] if abs(n[2]) < 0.9 else [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    corners = np.array([centre + half * (a * u + b * v) for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    if np.dot(np.cross(corners[1] - corners[0], corners[2] - corners[0]), n) < 0:
        faces = faces[:, ::-1]  # counter-clockwise seen from the water
    return corners, faces


def preview_scenery(settings: ShotSettings):
    """The shot's paths and obstacle meshes (where they are at the first frame) for its preview."""
    from .exporters.preview import Scenery

    solids = []
    for spec in settings.obstacles:
        for mesh, motion in (spec.parts() if hasattr(spec, "parts") else []):  # floor planes draw nothing
            vertices = np.asarray(mesh.vertices, np.float64)
            if motion is not None:
                m = motion.matrix(0.0)
                vertices = vertices @ m[:3, :3].T + m[:3, 3]
            solids.append(vertices)
    paths = [np.vstack([p.points, p.points[:1]]) if p.closed else np.asarray(p.points) for p in settings.paths]
    return Scenery(paths=tuple(paths), solids=tuple(solids))


def uses_instancing(settings: ShotSettings) -> bool:
    """Whether the shot is written instanced: ``settings.instancing``, or when that is None, a USD
    output of more than ``INSTANCING_THRESHOLD`` fish."""
    if settings.instancing is None:
        return settings.out.suffix.lower() in INSTANCING_EXTENSIONS and settings.fish > INSTANCING_THRESHOLD
    return bool(settings.instancing)


def _check_extension(flag: str, path: Path, extensions) -> None:
    if Path(path).suffix.lower() not in extensions:
        raise UserError(f"{flag} {path}: unknown extension '{Path(path).suffix}'; use one of {', '.join(extensions)}")


def _prepare_outputs(out: Path, preview: Path | None):
    """prepare_output for --out and --preview; folders made here are removed again if either fails."""
    from .cli_support import prepare_output

    made = [f for f in {Path(out).parent.absolute(), *([] if preview is None else [Path(preview).parent.absolute()])}
            for f in [f, *f.parents] if not f.exists()]
    try:
        return (prepare_output(str(out), OUT_EXTENSIONS),
                None if preview is None else prepare_output(str(preview), PREVIEW_EXTENSIONS, "--preview"))
    except UserError:
        for folder in sorted(set(made), key=lambda f: len(f.parts), reverse=True):
            try:
                folder.rmdir()
            except OSError:
                pass
        raise


# What a shot costs, for refusing impossible ones up front (estimate_shot). Memory was measured
# with /usr/bin/time (peak RSS) on tuna_circle.py, learned prior, 30 fps, on a 2-core AMD machine:
# 50 fish x 300 frames 0.52 GiB, 400 x 300 0.76 GiB, 400 x 1200 1.58 GiB: 0.5 GiB of interpreter,
# Taichi and torch, and 2.4 kB per fish-frame for the USD path (the recorded steps, the cache, the
# swim skeleton of 12 joints and the writer's float64 transforms and skinned extents). The point
# cache path keeps only the steps and the cache: 50 x 300 0.32 GiB, 400 x 1200 0.39 GiB, 160 B per
# fish-frame. Times are lower bounds (a shot is refused only when even these say it cannot finish):
# a 10,000-fish learned step runs at 24 to 32 steps/s on that machine (3 to 4 us per fish-step, so
# no step costs much more than 1 ms of fixed overhead; a 50-fish step took 79 ms here, loaded),
# Boids at about 1 us per fish-step; USD export took 3.7 s for 400 x 300 fish-frames (31 us each),
# the mp4 preview 39 us. The instanced USD path (--instancing) keeps the cache, each fish's swim
# phase and prototype index, velocities and angular velocities (peak RSS 0.66 GiB for 2,000 x 300,
# 0.75 GiB for 10,000 x 90, 1.47 GiB for 10,000 x 300 frames): about 260 B per fish-frame over the
# steps; its export took 1.0 s for 2,000 x 300 fish-frames (1.7 us each).
BASE_BYTES = 0.3 * 2**30
BYTES_PER_FISH_STEP = 80
USD_BYTES_PER_FISH_FRAME = 2320
NPZ_BYTES_PER_FISH_FRAME = 80
INSTANCED_BYTES_PER_FISH_FRAME = 240
BYTES_PER_FISH = 4096
SECONDS_PER_STEP = 1e-3
SECONDS_PER_FISH_STEP = 1e-6
SECONDS_PER_FISH_FRAME_EXPORT = 1e-6


@dataclasses.dataclass(frozen=True)
class ShotEstimate:
    """What ``estimate_shot`` predicts for a shot."""

    fish: int
    frames: float
    steps: float
    memory_bytes: float
    seconds: float


def estimate_shot(settings: ShotSettings) -> ShotEstimate:
    """Memory and time of a shot from its fish count, length and fps (constants above), in floats so
    that absurd arguments (1e9 fish, 1e9 fps) neither overflow nor allocate anything."""
    fish = float(settings.fish)
    frames = max(1.0, round(float(settings.seconds) * float(settings.fps)))
    dt = SimConfig().dt
    steps = (float(settings.seconds) + float(settings.preroll)) / dt
    if settings.out.suffix.lower() == ".npz":
        per_frame = NPZ_BYTES_PER_FISH_FRAME
    elif uses_instancing(settings):
        per_frame = INSTANCED_BYTES_PER_FISH_FRAME
    else:
        per_frame = USD_BYTES_PER_FISH_FRAME
    memory = BASE_BYTES + fish * (BYTES_PER_FISH + steps * BYTES_PER_FISH_STEP + frames * per_frame)
    seconds = steps * (SECONDS_PER_STEP + fish * SECONDS_PER_FISH_STEP) + fish * frames * SECONDS_PER_FISH_FRAME_EXPORT
    return ShotEstimate(fish=settings.fish, frames=frames, steps=steps, memory_bytes=memory, seconds=seconds)


def available_memory_bytes() -> float:
    """MemAvailable from /proc/meminfo, else free physical pages from os.sysconf, else 8 GiB."""
    import os

    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return float(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (OSError, ValueError, AttributeError):
        return 8.0 * 2**30


def check_resources(est: ShotEstimate, available: float | None = None, max_hours: float = MAX_SHOT_HOURS) -> None:
    """Refuse (UserError, one line naming the estimate) a shot that cannot fit memory or time."""
    available = available_memory_bytes() if available is None else available
    what = f"{est.fish:,} fish x {est.frames:,.0f} frames, {est.steps:,.0f} simulation steps"
    if est.memory_bytes > available:
        raise UserError(f"this shot needs about {_bytes(est.memory_bytes)} of memory ({what}); this machine has "
                        f"{_bytes(available)} available: use fewer --fish, --seconds or a lower --fps")
    if est.seconds > max_hours * 3600:
        raise UserError(f"this shot would take at least {_duration(est.seconds)} ({what}), more than the "
                        f"{max_hours:g} h limit: use fewer --fish or --seconds")


def _bytes(n: float) -> str:
    for unit in ("B", "kB", "MB", "GB", "TB", "PB", "EB"):
        if n < 1000 or unit == "EB":
            return f"{n:.3g} {unit}"
        n /= 1000
    return f"{n:.3g} EB"


def _duration(s: float) -> str:
    if s < 2 * 3600:
        return f"{s / 60:.3g} min"
    if s < 3 * 86400:
        return f"{s / 3600:.3g} h"
    if s < 2 * 365 * 86400:
        return f"{s / 86400:.3g} days"
    return f"{s / (365.25 * 86400):.3g} years"


def simulate_shot(settings: ShotSettings, controller=None, groups_out: dict | None = None):
    """Simulate a shot without writing anything; returns (AnimationCache, the controller that ran); each of
    ``settings.groups``' caches goes into ``groups_out`` (a dict) by the group's name.

    ``controller`` replaces the one ``settings.controller`` names, and a shot file's schedule and predators
    with it: any object with ``bind(school)`` and ``act(school)`` (see controllers/base.py), run through the
    same layout, preroll and recording as a shot's own controller (checks use this to run a do-nothing
    controller).
    """
    species, task, prior = _check(settings, need_prior=controller is None)
    return _simulate(settings, species, task, prior, controller, groups_out=groups_out)


def _check(settings: ShotSettings, need_prior: bool = True):
    """Validate what a user passed; returns (species, task, loaded prior or None)."""
    if settings.controller not in SHOT_CONTROLLERS:
        raise UserError(f"unknown controller '{settings.controller}'; choose one of {', '.join(SHOT_CONTROLLERS)}")
    if settings.task not in TASKS:
        raise UserError(f"unknown task '{settings.task}'; choose one of {', '.join(TASKS)}")
    if settings.start not in STARTS:
        raise UserError(f"unknown start '{settings.start}'; choose one of {', '.join(STARTS)}")
    if settings.scene is not None:
        scene = _scene(settings)
        settings = dataclasses.replace(settings, species=scene.species, cage=scene.cage)
    species = load_species(settings.species)
    if settings.mode is not None:
        species = species.with_mode(settings.mode)
    task = TaskConfig(name=settings.task, direction=settings.direction,
                      min_target_speed=settings.target_speed, max_target_speed=settings.target_speed)
    prior = None
    from .behaviour.rules import SpeedVariation

    try:  # the rule's own checks, before anything runs
        SpeedVariation(settings.speed_variation, settings.speed_variation_seconds)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    if settings.controller == "learned" and need_prior:
        prior = load_shot_prior(settings.prior, settings.task, species,
                                None if settings.scene is None else _scene(settings).name)
    for obstacle in settings.obstacles:  # a missing, unreadable or open mesh fails before anything runs
        if isinstance(obstacle, FloorSpec):
            obstacle.plane()
        else:
            obstacle.parts()
    obstacle_set(settings, shot_cage(settings, species), species)  # the fill check, before anything is written
    check_food(settings, species)
    for seg in settings.schedule[1:]:  # the first is the shot's own task and controller, checked above
        if seg.controller == "learned":
            _segment_prior(seg, species, settings)
    shot_cage(settings, species)  # configs validate when made: these raise on bad input
    SimConfig(num_agents=settings.fish, seed=settings.seed)
    if settings.groups:
        _check_groups(settings, shot_cage(settings, species))
    return species, task, prior


def _simulate(settings: ShotSettings, species: SpeciesConfig, task: TaskConfig, prior, controller=None,
              groups_out: dict | None = None):
    """Lay the school out by ``settings.start``, run the controller, record; (cache, controller). With
    ``settings.groups``, the groups run in lockstep and their caches go into ``groups_out`` by name."""
    from .animate import record_lockstep
    from .runtime import init_taichi

    init_taichi()
    cage = shot_cage(settings, species)
    _, field = obstacle_grid(settings, cage, species)
    school = _shot_school(settings, species, task, cage, field)
    food = shot_food(settings, species, school)
    builtin = controller is None
    if builtin:
        controller = build_controller(settings, task, prior, food=food)
    extra = {} if food is None else {"food": lambda: _step_food(food)}
    groups, points = [], []
    if settings.groups:
        from .groups import SchoolPoints

        points = [SchoolPoints(school)]
        groups = _start_groups(settings, cage, field, prey=points[0])
        points += [g.points for g in groups]
    if builtin and (settings.schedule or settings.predators or groups or settings.speed_variation > 0
                    or settings.obstacles and settings.avoid_obstacles):
        flee = [rule for g in groups for rule in g.flight_rules()]
        controller, predator_points = _behaviour_layer(settings, species, controller, food, extra_rules=flee)
        extra.update(predator_points)
    from .progress import progress_bar

    bar = progress_bar(1, unit="step", desc="simulate")

    def advanced(done: int, total: int) -> None:
        bar.total = total
        bar.update(done - bar.n)

    runs = [(school, controller, extra)] + [(g.school, g.controller, g.extra_points) for g in groups]
    after = None
    if groups:
        from .groups import refresh

        after = refresh(points)
    caches = record_lockstep(runs, settings.seconds, fps=settings.fps, preroll_seconds=settings.preroll,
                             progress=advanced, after_step=after)
    bar.close()
    cache = caches[0]
    if builtin:
        cache = _task_colors(cache, controller, task)
    for g, group_cache in zip(groups, caches[1:]):
        if groups_out is not None:
            groups_out[g.spec.name] = _task_colors(group_cache, g.controller, g.task)
    return cache, controller


def _shot_school(settings: ShotSettings, species: SpeciesConfig, task: TaskConfig, cage: CageConfig, field):
    """The shot's School in ``cage`` (obstacles ``field``), laid out by ``settings.start`` (and its first path)."""
    from .sim.school import School

    sim = SimConfig(num_agents=settings.fish, seed=settings.seed)
    school = School(species, cage, sim, neighbour_radius=max(species.neighbour_radius, task.radius), obstacles=field)
    if settings.start == "training":
        from .env.vec_env import HEADING_SPREAD_DEG

        school.reset(settings.seed, heading="spread", spread_deg=HEADING_SPREAD_DEG)
    else:
        # a circling shot starts already swimming round (a user wants circling from the first frame)
        circling = task.name == "circling" and settings.controller != "boids"
        school.reset(settings.seed, heading=settings.direction if circling else "random")
    if settings.schedule and settings.schedule[0].path is not None:
        _on_path(school, settings, species)
    if field is not None:
        _out_of_obstacles(school, field)
    return school


def obstacle_grid(settings: ShotSettings, cage: CageConfig, species: SpeciesConfig):
    """The shot's obstacles as (sim.obstacles.ObstacleSet, ObstacleField), or (None, None) without any (see
    ``obstacle_set``). The field's clock starts at -preroll."""
    obstacles = obstacle_set(settings, cage, species)
    if obstacles is None:
        return None, None
    from .sim.obstacles import ObstacleField

    return obstacles, ObstacleField(obstacles, start_time=-float(settings.preroll))


def obstacle_set(settings: ShotSettings, cage: CageConfig, species: SpeciesConfig):
    """The shot's obstacles as one sim.obstacles.ObstacleSet (the static meshes in one grid, each moving one in a
    grid of its own, floor planes; grids cached by content), or None; a set that fills the cage at the first frame
    is refused. No Taichi: checked before anything runs or is written."""
    if not settings.obstacles:
        return None
    from .sim.obstacles import MovingObstacle, ObstacleSet, SignedDistanceGrid

    static, moving, planes = [], [], []
    for spec in settings.obstacles:
        if isinstance(spec, FloorSpec):
            planes.append(spec.plane())
            continue
        for mesh, motion in spec.parts():
            if motion is None:
                static.append(mesh)
            else:
                moving.append(MovingObstacle(SignedDistanceGrid.from_meshes(mesh), motion))
    obstacles = ObstacleSet(SignedDistanceGrid.from_meshes(static) if static else None, moving, planes)
    rng = np.random.default_rng(0)
    (hx, _, hz), (bottom, top) = cage.half_extents, cage.bounds_y(species.kind)
    probe = np.column_stack([rng.uniform(-hx, hx, 4096), rng.uniform(bottom, top, 4096), rng.uniform(-hz, hz, 4096)])
    probe = probe[cage.side_clearance(probe) > 0]
    if len(probe) and np.mean(obstacles.contains(probe)) > MAX_OBSTACLE_SHARE:
        raise UserError(f"the obstacles fill {100 * np.mean(obstacles.contains(probe)):.0f} % of the cage: no water "
                        "is left for the school; scale them down or widen the volume")
    return obstacles


def _on_path(school, settings: ShotSettings, species: SpeciesConfig) -> None:
    """A shot that starts on a path starts as a school at the path's start, headed along it."""
    from .behaviour.paths import Path as PolylinePath, path_layout

    spec = next(p for p in settings.paths if p.name == settings.schedule[0].path)
    rng = np.random.default_rng([settings.seed, 7])
    positions, yaw, pitch = path_layout(PolylinePath(spec.points, closed=spec.closed),
                                        school.body_length.to_numpy(), spec.width, rng)
    speeds = np.full(len(yaw), np.clip(spec.speed, *species.speed_range))
    school.place(positions, yaw, np.clip(pitch, -school.pitch_limit, school.pitch_limit), speeds)


def _out_of_obstacles(school, field) -> None:
    """Fish the layout put inside (or against) an obstacle moved out along its normal (at the field's time)."""
    positions = school.pos.to_numpy()
    lengths = school.body_length.to_numpy()
    for _ in range(3):
        dist, grad = field.sample(positions)
        need = np.maximum(lengths - dist, 0.0)  # a body length of water around each centre
        if not need.any():
            break
        norm = np.maximum(np.linalg.norm(grad, axis=1, keepdims=True), 1e-9)
        positions = positions + need[:, None] * grad / norm
    school.pos.from_numpy(positions.astype(np.float32))


def _behaviour_layer(settings: ShotSettings, species: SpeciesConfig, first, food=None, extra_rules=(),
                     steering_rules=()):
    """The shot's schedule and predators as one BehaviourLayer (the first segment's controller is ``first``, made
    by the caller as a single-behaviour shot's; every segment steers by the shot's ``food``), ``steering_rules`` (a
    group's chase) before the obstacle avoidance, so that a hunter heading for a rock still turns off it, and
    ``extra_rules`` (a group's fish to flee) after the predators'; returns it and the predators' recorded points."""
    from .behaviour.keyframes import Keyframes
    from .behaviour.layer import BehaviourLayer, Segment
    from .behaviour.paths import TargetSeek
    from .behaviour.rules import ObstacleAvoidance, PredatorFlight, SpeedVariation

    paths = {p.name: p for p in settings.paths}

    def segment_rules(seg: ScheduleSegment) -> tuple:
        rules = []
        if seg.path is not None:
            rules.append(paths[seg.path].rule())
        if seg.target is not None:
            keys = np.asarray(seg.target, np.float64)
            rules.append(TargetSeek(Keyframes(keys[:, 0], keys[:, 1:4]), radius=seg.target_radius))
        return tuple(rules)

    schedule = settings.schedule or (ScheduleSegment(0.0, settings.task),)
    segments = [Segment(0.0, first, name=settings.task, rules=segment_rules(schedule[0]))]
    for seg in schedule[1:]:
        task = TaskConfig(name=seg.task, direction=seg.direction, min_target_speed=seg.target_speed,
                          max_target_speed=seg.target_speed)
        prior = _segment_prior(seg, species, settings) if seg.controller == "learned" else None
        one = dataclasses.replace(settings, controller=seg.controller, seed=seg.seed)
        segments.append(Segment(seg.start, build_controller(one, task, prior, food), blend=seg.blend, name=seg.task,
                                rules=segment_rules(seg)))
    rules = [PredatorFlight(p.path(), radius=p.radius, flight_distance=p.flight_distance,
                            alert_distance=p.alert_distance) for p in settings.predators]
    # first: fleeing fish sprint at top speed, and abnormal ones keep their own speed, whatever the wander
    variation = [SpeedVariation(settings.speed_variation, settings.speed_variation_seconds, settings.seed)] \
        if settings.speed_variation > 0 else []
    # after the controllers' blend, before the predators: a fleeing fish may still pass close to a rock
    avoidance = [ObstacleAvoidance()] if settings.avoid_obstacles and settings.obstacles else []
    layer = BehaviourLayer(segments, variation + list(steering_rules) + avoidance + rules + list(extra_rules),
                           start_time=-settings.preroll)
    layer.name = " -> ".join(f"{s.name} ({s.controller.name})" for s in segments)
    points = {}
    for i, rule in enumerate(rules):
        points[f"predator_{i}"] = lambda rule=rule: rule.path(layer.time)[None, :3].astype(np.float32)
    return layer, points


def load_shot_prior(prior: Path | None, task: str, species: SpeciesConfig, scene_name: str | None = None):
    """The motion prior a learned controller runs: ``prior``, or the shipped one of ``task`` (``shipped_prior``),
    checked for an observation layout this build writes and for ``species`` (one line otherwise)."""
    from .learn.prior import load_prior
    from .sim.observe import OBS_LAYOUT, OBS_LAYOUT_VERSIONS

    loaded = load_prior(prior or shipped_prior(task, species.name, scene_name))
    loaded.check_compatible(OBS_LAYOUT, OBS_LAYOUT_VERSIONS, species.name)
    return loaded


def _segment_prior(seg: ScheduleSegment, species: SpeciesConfig, settings: ShotSettings):
    """A learned segment's prior: its own, or the task's shipped one; checked for this species and its task."""
    scene_name = None if settings.scene is None else _scene(settings).name
    prior = load_shot_prior(seg.prior, seg.task, species, scene_name)
    if prior.metadata["task"] != seg.task:
        raise UserError(f"[[schedule]] at {seg.start:g} s: prior {prior.path.name} was trained for "
                        f"{prior.metadata['task']}, not {seg.task}; pass a {seg.task} prior or drop prior")
    return prior


def default_food(settings: ShotSettings, cage: CageConfig) -> tuple:
    """The drops of a feeding shot that has none of its own: ``DEFAULT_DROP_COUNT`` pellets at the surface every
    ``DEFAULT_DROP_EVERY`` seconds from 0, each drop at a point drawn from the shot's seed within half the
    distance from the cage's centre to its side wall (a ring: along the middle of its corridor)."""
    rng = np.random.default_rng([settings.seed, 5])
    drops = []
    reach = cage.radius if cage.is_round else min(cage.width, cage.length) / 2
    for t in np.arange(0.0, settings.seconds, DEFAULT_DROP_EVERY):
        a = rng.uniform(0.0, 2.0 * np.pi)
        if cage.shape == "ring":
            r = 0.5 * (cage.radius + cage.inner_radius)
        else:
            r = 0.5 * reach * np.sqrt(rng.uniform())
        drops.append(FoodSpec(time=float(t), position=(float(r * np.cos(a)), 0.0, float(r * np.sin(a))),
                              count=DEFAULT_DROP_COUNT))
    return tuple(drops)


def shot_drops(settings: ShotSettings, species: SpeciesConfig) -> tuple:
    """The shot's food drops: its own, else ``default_food`` for a feeding shot (any segment feeding), else ()."""
    if settings.food:
        return tuple(settings.food)
    feeding = settings.task == "feeding" or any(seg.task == "feeding" for seg in settings.schedule)
    return default_food(settings, shot_cage(settings, species)) if feeding else ()


def check_food(settings: ShotSettings, species: SpeciesConfig, label: Callable[[int], str] | None = None) -> None:
    """A UserError (one line naming the drop: ``label(n)`` for the n-th, from 1) for food that no shot can drop: a
    drop outside the volume or the shot, a count or speed out of range, too many pellets, or food for birds."""
    if not settings.food:
        return
    label = label or (lambda n: f"food drop #{n}")
    if species.kind != "fish":
        raise UserError(f"{label(1)}: food drops are pellets sinking in water; {species.name} is a {species.kind}: "
                        "remove the drops")
    cage = shot_cage(settings, species)
    bottom, top = cage.bounds_y(species.kind)
    total = 0
    for n, drop in enumerate(settings.food, start=1):
        what = label(n)
        if not 0.0 <= drop.time <= settings.seconds:
            raise UserError(f"{what} time = {drop.time:g}: give seconds from 0 to the shot's {settings.seconds:g}")
        if isinstance(drop.count, bool) or not isinstance(drop.count, (int, np.integer)) or drop.count < 1:
            raise UserError(f"{what} count = {drop.count!r}: give a whole number of pellets >= 1")
        p = np.asarray(drop.position, np.float64)
        if p.shape != (3,) or not np.isfinite(p).all() or not bottom <= p[1] <= top or cage.side_clearance(p) < 0:
            raise UserError(f"{what} position = {list(drop.position)}: outside the volume (y from {bottom:g} to "
                            f"{top:g} m, inside the side walls); move it into the water")
        if not (drop.spread >= 0 and drop.sink_speed >= 0 and drop.bottom_seconds >= 0):
            raise UserError(f"{what}: spread, sink_speed and bottom_seconds must be >= 0")
        total += int(drop.count)
    if total > MAX_PELLETS:
        raise UserError(f"{label(len(settings.food))}: the drops hold {total:,} pellets, more than {MAX_PELLETS:,}; "
                        "drop fewer")


def shot_food(settings: ShotSettings, species: SpeciesConfig, school):
    """The shot's pellets on ``school`` (sim/food.py ``Food``, every drop's pellets scattered by the shot's seed),
    or None for a shot without food."""
    drops = shot_drops(settings, species)
    if not drops:
        return None
    from .sim.food import Food, PelletPlan, scatter_drop

    rng = np.random.default_rng([settings.seed, 7])
    cage = shot_cage(settings, species)
    positions = [scatter_drop(rng, cage, d.position, int(d.count), d.spread) for d in drops]
    per = lambda key: np.concatenate([np.full(int(d.count), getattr(d, key), np.float32) for d in drops])  # noqa: E731
    plan = PelletPlan(times=per("time"), positions=np.concatenate(positions), sink_speeds=per("sink_speed"),
                      bottom_seconds=per("bottom_seconds"))
    return Food(school, TaskConfig(name="feeding").feed_reach_bl, plan=plan)


def _step_food(food) -> np.ndarray:
    """One step of the shot's pellets; their positions, NaN where not in the water (the recorded point set)."""
    food.advance()
    return food.visible()


def _task_colors(cache, controller, task: TaskConfig):
    """Chasing shots colour dominant fish red and subordinates yellow (displayColor)."""
    if task.name == "chasing" and hasattr(controller, "segments"):  # a behaviour layer: its first segment's
        controller = controller.segments[0].controller
    if task.name != "chasing" or not hasattr(controller, "tasks"):
        return cache
    rank = controller.tasks.rank.to_numpy()[: cache.num_agents]
    colors = np.where(rank[:, None] == 1, DOMINANT_COLOR, SUBORDINATE_COLOR).astype(np.float32)
    return dataclasses.replace(cache, colors=colors)


def _check_groups(settings, cage) -> None:
    """Check each group as a shot of its own (species, priors, schedule): UserError before anything runs."""
    for spec in settings.groups:
        _check(spec.settings(settings, cage))


def _start_groups(settings, cage, field, prey) -> list:
    """Each group's School laid out in the shot's ``cage`` (``field``: the main school's obstacles, on a clock of
    its own) and its controller, chasing ``prey`` where the group says so."""
    from .behaviour.rules import Chase
    from .groups import GroupRun, SchoolPoints, gather

    runs = []
    for spec in settings.groups:
        one = spec.settings(settings, cage)
        species, task, prior = _check(one)
        own_field = None if field is None else type(field)(field.obstacles, start_time=-float(settings.preroll))
        school = _shot_school(one, species, task, cage, own_field)
        if spec.start_position is not None:
            gather(school, np.asarray(spec.start_position, np.float64), np.random.default_rng([spec.seed, 11]))
            if own_field is not None:
                _out_of_obstacles(school, own_field)
        first = build_controller(one, task, prior)  # a group feeds on pellets of its own, not the shot's drops
        extra = {}
        chase = [Chase(prey, target=spec.chase_target, weight=spec.chase_weight, speed=spec.chase_speed)] \
            if spec.chase else []
        layer, _ = _behaviour_layer(one, species, first, steering_rules=chase)
        runs.append(GroupRun(spec, one, species, task, school, layer, SchoolPoints(school), extra))
    return runs


def _write_groups(settings, caches: dict, cage, bar=None) -> dict:
    """Write each group's cache as a shot of its own beside ``settings.out`` (group_path: the same kind of file,
    by the same writer as the main shot); returns {name: [files, its shot first]}."""
    written = {}
    for spec in settings.groups:
        one = spec.settings(settings, cage)
        species = _check(one, need_prior=False)[0]
        npz = one.out.suffix.lower() == ".npz"
        rig = None if npz else build_rig(species)
        instanced = uses_instancing(one) and species.kind == "fish"
        if bar is not None:
            bar.set_postfix_str(one.out.name)
        written[spec.name] = _write_cache(one.out, caches[spec.name], species, rig, instanced)
        if bar is not None:
            bar.update(1)
    return written
