"""`cbil clips`: build an MVAE training set from videos, real tracks and rendered simulation.

Every source goes through the same path as in the paper: binary silhouettes -> T-frame clips at
30 fps, split 4:1 by contiguous time blocks (rendered schools: by environment). Videos are
segmented by background subtraction; track files (2D pixels or 3D metres) are drawn by the
silhouette renderer; simulated schools of rule controllers with randomised parameters are rendered
from randomised cameras.

With ``--scene``, track files are drawn in that scene's framing (the clips the style reward and `cbil
compare` encode), only the blocks of the scene's training split (a validation or test file is refused: held-out
recordings never reach an MVAE fit), optionally played faster and slower (``--speeds``), and rule schools
(Boids, the circling rule, the random walk, the goal rules) are filmed in the scene (``--scene-rules``).
"""

from pathlib import Path

import numpy as np

from ..cli_support import non_negative_int, positive_int, prepare_output
from ..errors import UserError

HELP = "build a clip set for the MVAE from videos, track files and rendered simulation"


def add_arguments(parser) -> None:
    parser.add_argument("--out", required=True, help="clip set to write (.npz)")
    parser.add_argument("--video", action="append", default=[], help="a video to segment (repeatable)")
    parser.add_argument("--tracks", action="append", default=[], help="a track file: .npy, .csv or .mat (repeatable)")
    parser.add_argument("--sim-clips", type=non_negative_int, default=2000,
                        help="rendered clips of rule-controlled schools (default 2000; 0 for none)")
    parser.add_argument("--size", type=positive_int, default=64, help="clip resolution (default 64)")
    parser.add_argument("--frames", type=positive_int, default=10, help="frames per clip T (default 10)")
    parser.add_argument("--stride", type=positive_int, default=5, help="window stride for videos and tracks")
    parser.add_argument("--seed", type=non_negative_int, default=0)
    parser.add_argument("--scene", default=None, help="draw --tracks in this scene's framing, its training split only "
                        "(a built-in scene such as zebrafish_ring, or a scene .toml)")
    parser.add_argument("--speeds", default="1", help="with --scene: playback speeds of the tracks, comma-separated "
                        "(e.g. 1,1.5,0.667: so that reconstructing a clip needs its speed)")
    parser.add_argument("--scene-rules", type=float, default=0.0, metavar="SECONDS",
                        help="with --scene: seconds of each rule controller's schools filmed in the scene (default 0)")


def run(args) -> int:
    if not (args.video or args.tracks or args.sim_clips):
        raise UserError("nothing to do: pass --video, --tracks or --sim-clips > 0")
    for path in args.video + args.tracks:
        if not Path(path).is_file():
            raise UserError(f"{path} does not exist; check the path")
    scene = _scene_options(args)
    out = prepare_output(args.out, (".npz",))
    from ..runtime import init_taichi

    init_taichi()
    from ..video.clips import TEST, TRAIN, ClipSet
    from ..video.windows import windows_to_clipset

    sets = []
    if scene is not None:
        sets += scene_clipsets(scene, args.tracks, _speeds(args.speeds), args.frames, args.stride, args.scene_rules,
                               args.seed)
        args.tracks = []
    for path in args.video:
        from ..video.io import read_video
        from ..video.segment import BackgroundSegmenter, resize_keep_aspect

        frames, fps = read_video(path)
        masks = BackgroundSegmenter().segment(frames)
        if not masks.any():
            raise UserError(f"{path}: no foreground found; is the background static?")
        small = resize_keep_aspect(masks, size=args.size)
        sets.append(windows_to_clipset(small, fps, Path(path).name, T=args.frames, stride=args.stride))
        print(f"{path}: {sets[-1].num_clips} clips")
    for path in args.tracks:
        from ..render.tracks import render_tracks
        from ..video.tracks import load_tracks

        tracks = load_tracks(path)
        body = tracks.body_length if np.isfinite(tracks.body_length) else _guess_body_length(tracks)
        frames = render_tracks(tracks.positions, tracks.fps, body, res=args.size)
        sets.append(windows_to_clipset(frames, tracks.fps, Path(path).name, T=args.frames, stride=args.stride))
        print(f"{path}: {sets[-1].num_clips} clips")
    if args.sim_clips:
        sets.append(simulated_clipset(args.sim_clips, args.size, args.frames, args.seed))
        print(f"rendered simulation: {sets[-1].num_clips} clips")
    clips = ClipSet.concatenate(sets)
    clips.save(out)
    print(f"wrote {out.resolve()}: {clips.num_clips} clips ({int((clips.split == TRAIN).sum())} train, "
          f"{int((clips.split == TEST).sum())} test), {args.frames} x {args.size} x {args.size}")
    return 0


def _speeds(text: str) -> list[float]:
    try:
        speeds = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        speeds = []
    if not speeds or not all(0.1 <= v <= 10.0 for v in speeds):
        raise UserError(f"--speeds {text}: give playback speeds between 0.1 and 10, comma-separated, e.g. 1,1.5,0.667")
    return speeds


def _scene_options(args):
    """The scene of ``--scene`` (None without it), with its options checked before any work."""
    if args.scene is None:
        if args.scene_rules or args.speeds != "1":
            raise UserError("--speeds and --scene-rules draw in a scene: give --scene too")
        return None
    from ..video.scene import load_scene
    from ..video.track_reference import check_training_files

    scene = load_scene(args.scene)
    if args.video:
        raise UserError("--scene draws track files; a video is segmented in its own framing (leave out --video, or "
                        "--scene)")
    if args.size != scene.res:
        raise UserError(f"--size {args.size}: scene '{scene.name}' films {scene.res} px clips; leave out --size")
    if not (args.scene_rules >= 0 and np.isfinite(args.scene_rules)):
        raise UserError(f"--scene-rules {args.scene_rules} must be a number of seconds >= 0")
    _speeds(args.speeds)
    check_training_files(args.tracks, scene)
    return scene


SCENE_RULES = ("boids", "circling", "random", "rules")


def scene_clipsets(scene, tracks, speeds, frames: int, stride: int, rule_seconds: float, seed: int) -> list:
    """Clip sets of the track files' training blocks drawn in ``scene`` at each playback speed (each piece split
    4:1 by contiguous time), and of ``rule_seconds`` of each rule controller's schools filmed there (one school
    in five is test)."""
    import dataclasses

    from ..video.clips import TEST, TRAIN, ClipSet
    from ..video.reference import draw_tracks
    from ..video.track_reference import load_track_reference
    from ..video.windows import TARGET_FPS, windows_to_clipset

    sets = []
    fps = float(scene.fps) if scene.fps else TARGET_FPS
    from ..progress import progress_bar

    pieces = load_track_reference(tracks, scene, splits=("train",), min_frames=int(np.ceil(2 * frames * fps / TARGET_FPS)))
    rules = SCENE_RULES if rule_seconds > 0 else ()
    bar = progress_bar(len(pieces) * len(speeds) + len(rules), unit="part", desc="clips")
    for piece in pieces:
        for speed in speeds:
            bar.set_postfix_str(f"{piece.file} x{speed:g}")
            played = dataclasses.replace(piece.tracks, fps=piece.tracks.fps * speed).resample(TARGET_FPS)
            if played.num_frames >= frames:
                drawn = draw_tracks(played, scene, piece.file)
                sets.append(windows_to_clipset(drawn, TARGET_FPS, f"{piece.file}@x{speed:g}", T=frames,
                                               stride=stride))
            bar.update(1)
        print(f"{piece.file} [{piece.split or 'whole'}]: drawn at x{', x'.join(f'{v:g}' for v in speeds)}")
    if tracks and not sets:
        bar.close()
        raise UserError(f"no training block of the tracks is {frames} frames long in scene '{scene.name}'; give its "
                        f"train files ({', '.join(scene.train) or 'none named'})")
    if rule_seconds > 0:
        from ..config import SimConfig
        from ..report.compare_run import make_controller
        from ..report.run import film_school
        from ..sim.school import School
        from ..render.scene_renderer import make_scene_renderer

        envs = 5
        school = School(scene.species_config, scene.cage, SimConfig(num_agents=scene.fish, num_envs=envs, seed=seed,
                                                                     mode="animation"))
        renderer = make_scene_renderer(scene, envs, scene.fish)
        for name in rules:
            bar.set_postfix_str(f"{name} in {scene.name}")
            ctrl = make_controller(name, scene, seed=seed)
            school.reset(seed)
            ctrl.bind(school)
            _, clips = film_school(school, ctrl, renderer, 5.0, rule_seconds / envs, frames)
            school_of = np.arange(len(clips)) // (len(clips) // envs)
            split = np.where(school_of == envs - 1, TEST, TRAIN).astype(np.uint8)
            sets.append(ClipSet(clips.astype(bool), split, np.full(len(clips), f"sim:{name}@{scene.name}"), TARGET_FPS))
            print(f"{name} in {scene.name}: {len(clips)} clips")
            bar.update(1)
    bar.close()
    return sets


def _guess_body_length(tracks) -> float:
    """Track files without a body length: a tenth of the median nearest-neighbour spacing x 5."""
    from scipy.spatial import cKDTree

    gaps = []
    for frame in tracks.positions[:: max(1, len(tracks.positions) // 20)]:
        ok = np.isfinite(frame).all(axis=1)
        if ok.sum() > 2:
            gaps.append(np.median(cKDTree(frame[ok]).query(frame[ok], k=2)[0][:, 1]))
    return float(np.median(gaps)) * 0.5 if gaps else 1.0


def simulated_clipset(num_clips: int, size: int, frames: int, seed: int):
    """Rendered clips of every behaviour x camera, fish counts randomised; one env in five is test."""
    from ..video.clips import TEST, TRAIN, ClipSet
    from ..video.synthetic import BEHAVIOURS, CAMERAS, render_behaviour_clips

    rng = np.random.default_rng(seed)
    combos = [(b, c) for b in BEHAVIOURS for c in CAMERAS]
    per_combo = max(1, num_clips // len(combos))
    envs, clips_per_env = 10, max(1, per_combo // 10)
    parts, splits, sources = [], [], []
    for k, (behaviour, camera) in enumerate(combos):
        fish = int(rng.integers(20, 90))
        clips = render_behaviour_clips(behaviour, camera, envs, fish, clips_per_env, seed=seed + k, res=size,
                                       frames=frames)
        parts.append(clips)
        env_of_clip = np.repeat(np.arange(envs), clips_per_env)
        splits.append(np.where(env_of_clip % 5 == 4, TEST, TRAIN).astype(np.uint8))
        sources.append(np.full(len(clips), f"sim:{behaviour}:{camera}"))
    return ClipSet(np.concatenate(parts), np.concatenate(splits), np.concatenate(sources))
