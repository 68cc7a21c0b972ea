"""A shot end to end: School + controller -> AnimationCache -> rig + swim cycle -> USD files."""

import dataclasses
import time
from importlib import resources
from pathlib import Path
from typing import Callable

import numpy as np

from .config import TASKS, CageConfig, SimConfig, SpeciesConfig, TaskConfig, load_species
from .errors import UserError

CONTROLLERS = ("learned", "rules", "boids")
STARTS = ("shot", "training")
"""How a shot lays its fish out; see ``ShotSettings.start``."""
USD_EXTENSIONS = (".usda", ".usdc", ".usd")
DOMINANT_COLOR = (0.85, 0.12, 0.1)
SUBORDINATE_COLOR = (0.95, 0.8, 0.15)


@dataclasses.dataclass(frozen=True)
class ShotSettings:
    """What to simulate and where to write it."""

    out: Path
    """USD file to write (.usda text, .usdc or .usd binary); the rig asset goes beside it."""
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
    cage: CageConfig = CageConfig()
    """The cage (the paper's 12 m x 12 m x 9 m sea cage by default)."""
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
    preview: Path | None = None
    """Optional PNG with a top and a side view of the last frame and the fish's trails."""


def shipped_prior(task: str, species: str | None = None) -> Path:
    """Path of the prior shipped for ``task`` in cbil_taichi/priors/: ``<species>_<task>.npz`` when
    there is one (the zebrafish prior learned from video is ``zebrafish_none.npz``), else ``<task>.npz``."""
    folder = resources.files("cbil_taichi.priors")
    path = Path(str(folder.joinpath(f"{task}.npz")))
    if species is not None and Path(str(folder.joinpath(f"{species}_{task}.npz"))).is_file():
        path = Path(str(folder.joinpath(f"{species}_{task}.npz")))
    if not path.is_file():
        raise UserError(f"no shipped motion prior for {task} ({path}); train one with "
                        f"`cbil train --task {task} --out runs/{task}` and pass --prior, or use --controller rules")
    return path


def build_controller(settings: ShotSettings, task: TaskConfig, prior):
    """The controller for a shot; ``prior`` is the loaded prior for 'learned'."""
    from .controllers.boids import BoidsController
    from .controllers.circling import CirclingController, CirclingParams
    from .controllers.learned import LearnedController
    from .controllers.task_rules import GoalRuleController

    from .controllers.boids import BoidsParams
    from .controllers.task_rules import GoalRuleParams

    scale = 1.0
    if settings.scene is not None:  # distances in the species' body lengths (module docstring)
        scale = float(_scene(settings).species_config.body_length)
    if settings.controller == "learned":
        return LearnedController(prior, task, seed=settings.seed)
    if settings.controller == "boids":
        return BoidsController(BoidsParams(wall_look=BoidsParams().wall_look * scale))
    if task.name == "circling":
        return CirclingController(CirclingParams(direction=settings.direction, target_speed=settings.target_speed,
                                                 wall_look=CirclingParams().wall_look * scale))
    rules = GoalRuleParams(wall_look=GoalRuleParams().wall_look * scale)
    return _TaskRules(task, settings.seed, lambda tasks: GoalRuleController(tasks, rules))


def _scene(settings: ShotSettings):
    from .video.reference import load_scene

    return load_scene(settings.scene)


class _TaskRules:
    """Binds a GoalRuleController to a fresh TaskState of the school it drives."""

    name = "rules"

    def __init__(self, task, seed, cls):
        self.task, self.seed, self.cls = task, seed, cls

    def bind(self, school):
        from .sim.tasks import TaskState

        self.tasks = TaskState(school, self.task)
        self.tasks.reset(np.random.default_rng(self.seed))
        self.inner = self.cls(self.tasks)
        self.inner.bind(school)

    def act(self, school):
        return self.inner.act(school)


def build_rig(species: SpeciesConfig):
    """The procedural rig of a species, with its TOML [rig] overrides applied."""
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


def run_shot(settings: ShotSettings, log: Callable[[str], None] = print) -> list[Path]:
    """Simulate a shot and write it as USD; returns the files written (shot first).

    Everything a user passed is checked before anything is written.
    """
    from .cli_support import prepare_output

    species, task, prior = _check(settings)
    rig = build_rig(species)
    if settings.preview is not None and settings.preview.suffix.lower() != ".png":
        raise UserError(f"--preview {settings.preview}: use a .png file name")
    out = prepare_output(str(settings.out), USD_EXTENSIONS)
    if settings.preview is not None:
        prepare_output(str(settings.preview), (".png",))

    from .exporters.usd import write_school_usd
    from .rigs.swim import animate_swim
    from .runtime import init_taichi

    init_taichi()
    t0 = time.perf_counter()
    cache, controller = _simulate(settings, species, task, prior)
    t1 = time.perf_counter()
    skel = animate_swim(rig, cache)
    written = write_school_usd(out, cache, rig, skel)
    if settings.preview is not None:
        from .exporters.preview import write_preview_png

        cage = _scene(settings).cage if settings.scene is not None else settings.cage
        written.append(write_preview_png(settings.preview, cache, cage.half_extents, cage.shape == "cylinder"))
    t2 = time.perf_counter()
    log(f"simulated {settings.fish} {species.name} {task.name} for {settings.seconds:g} s "
        f"({cache.num_frames} frames at {cache.fps:g} fps, {controller.name} controller) in {t1 - t0:.1f} s")
    for path in written:
        log(f"wrote {Path(path).resolve()}")
    log(f"exported in {t2 - t1:.1f} s")
    return [Path(p) for p in written]


def simulate_shot(settings: ShotSettings, controller=None):
    """Simulate a shot without writing anything; returns (AnimationCache, the controller that ran).

    ``controller`` replaces the one ``settings.controller`` names: any object with ``bind(school)``
    and ``act(school)`` (see controllers/base.py), run through the same layout, preroll and
    recording as a shot's own controller (tests use this to run a do-nothing controller).
    """
    species, task, prior = _check(settings, need_prior=controller is None)
    return _simulate(settings, species, task, prior, controller)


def _check(settings: ShotSettings, need_prior: bool = True):
    """Validate what a user passed; returns (species, task, loaded prior or None)."""
    if settings.controller not in CONTROLLERS:
        raise UserError(f"unknown controller '{settings.controller}'; choose one of {', '.join(CONTROLLERS)}")
    if settings.task not in TASKS:
        raise UserError(f"unknown task '{settings.task}'; choose one of {', '.join(TASKS)}")
    if settings.start not in STARTS:
        raise UserError(f"unknown start '{settings.start}'; choose one of {', '.join(STARTS)}")
    if settings.scene is not None:
        scene = _scene(settings)
        settings = dataclasses.replace(settings, species=scene.species, cage=scene.cage)
    species = load_species(settings.species)
    task = TaskConfig(name=settings.task, direction=settings.direction,
                      min_target_speed=settings.target_speed, max_target_speed=settings.target_speed).validate()
    prior = None
    if settings.controller == "learned" and need_prior:
        from .learn.prior import load_prior
        from .sim.observe import OBS_LAYOUT, OBS_LAYOUT_VERSION

        prior = load_prior(settings.prior or shipped_prior(settings.task, species.name))
        prior.check_compatible(OBS_LAYOUT, OBS_LAYOUT_VERSION, species.name)
    settings.cage.validate()
    SimConfig(num_agents=settings.fish, seed=settings.seed).validate()
    return species, task, prior


def _simulate(settings: ShotSettings, species: SpeciesConfig, task: TaskConfig, prior, controller=None):
    """Lay the school out by ``settings.start``, run the controller, record; (cache, controller)."""
    from .animate import record
    from .runtime import init_taichi
    from .sim.school import School

    init_taichi()
    cage = _scene(settings).cage if settings.scene is not None else settings.cage
    sim = SimConfig(num_agents=settings.fish, seed=settings.seed)
    school = School(species, cage, sim, neighbour_radius=max(species.neighbour_radius, task.radius))
    if settings.start == "training":
        from .learn.vec_env import HEADING_SPREAD_DEG

        school.reset(settings.seed, heading="spread", spread_deg=HEADING_SPREAD_DEG)
    else:
        # a circling shot starts already swimming round (a user wants circling from the first frame)
        circling = task.name == "circling" and settings.controller != "boids"
        school.reset(settings.seed, heading=settings.direction if circling else "random")
    builtin = controller is None
    if builtin:
        controller = build_controller(settings, task, prior)
    extra = _extra_points(controller, task) if builtin and settings.controller != "boids" else {}
    cache = record(school, controller, settings.seconds, fps=settings.fps, preroll_seconds=settings.preroll,
                   extra_points=extra)
    if builtin:
        cache = _task_colors(cache, controller, task)
    return cache, controller


def _extra_points(controller, task: TaskConfig) -> dict:
    """Feeding shots also record the food, stepped (eaten and respawned) with the school."""
    if task.name != "feeding":
        return {}
    tasks = lambda: controller.tasks  # bound at record time  # noqa: E731

    def food():
        tasks().step_food()
        return tasks().food_pos.to_numpy()[: task.food_per_env]
    return {"food": food}


def _task_colors(cache, controller, task: TaskConfig):
    """Chasing shots colour dominant fish red and subordinates yellow (displayColor)."""
    if task.name != "chasing" or not hasattr(controller, "tasks"):
        return cache
    rank = controller.tasks.rank.to_numpy()[: cache.num_agents]
    colors = np.where(rank[:, None] == 1, DOMINANT_COLOR, SUBORDINATE_COLOR).astype(np.float32)
    return dataclasses.replace(cache, colors=colors)
