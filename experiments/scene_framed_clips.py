"""Would an MVAE that has seen the sea-cage framing still tell the simulation from the recording?

    python experiments/scene_framed_clips.py --base runs/mvae/clips_s2.npz --out runs/mvae/clips_scene.npz
        [--scenes tuna_sea_cage sardine_sea_cage] [--frames 0 144] [--sim-clips 600] [--stride 2]

Adds to the MVAE's clip set (``--base``, what ``cbil clips`` wrote) the clips of the two sea-cage scenes of
`cbil report`: the trajectorytools 100-zebrafish recording drawn in each scene's framing, only the frames
``--frames`` (0-144: before every report entry's held-out block, so the feature extractor never sees the
clips it is evaluated on), and ``--sim-clips`` clips per scene of rule-controlled schools (Boids, the goal
rules of every sea-cage task, a random walk) rendered there from the training start. Train an MVAE on the
result with ``cbil train-mvae`` and run ``cbil report --mvae`` with it (docs/report.md has the outcome). The
recordings are read from ``$CBIL_DATA``, else ../shared/data.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))  # its helpers
from reference_data import data_root  # noqa: E402

RECORDING = "trajectorytools_zebrafish100/test_trajectories.npy"
CONTROLLERS = (("boids", None), ("rules", "circling"), ("rules", "alignment"), ("rules", "aggregation"),
               ("random_walk", None))


def scene_clips(scene, recording: Path, frames: tuple[int, int], sim_clips: int, stride: int, seed: int):
    """ClipSet of the recording's frames drawn in ``scene`` (split 4:1 by time) and of rule-controlled
    schools rendered there (one school in five is test)."""
    from cbil_taichi.config import SimConfig, TaskConfig
    from cbil_taichi.controllers.registry import WithTaskState, rule_controller
    from cbil_taichi.report.run import film_school
    from cbil_taichi.sim.school import School
    from cbil_taichi.video.clips import TEST, TRAIN, ClipSet
    from cbil_taichi.render.scene_renderer import make_scene_renderer
    from cbil_taichi.video.reference import reference_windows

    a, b = frames
    ref = reference_windows(recording, scene, T=10, stride=stride, max_frames=b)
    keep = ref.source_starts >= a
    ref_set = ClipSet(ref.clips.clips[keep], ref.clips.split[keep],
                      np.array([f"{scene.name}:{recording.name}"] * int(keep.sum())), ref.clips.fps)
    envs, t = 5, 10
    per_controller = max(1, sim_clips // len(CONTROLLERS))
    steps = max(t, per_controller // envs * t)
    renderer = make_scene_renderer(scene, envs, scene.fish)
    parts, splits, sources = [], [], []
    length_scale = scene.species_config.body_length  # the rules' metre lengths are tuned on 1 m tuna
    for k, (kind, task) in enumerate(CONTROLLERS):
        school = School(scene.species_config, scene.cage, SimConfig(num_agents=scene.fish, num_envs=envs,
                                                                    seed=seed + k, mode="animation"))
        school.reset(seed + k, heading="spread", spread_deg=45.0)
        if kind == "rules":
            ctrl = WithTaskState(TaskConfig(name=task), "rules", length_scale=length_scale, seed=seed + k)
        else:
            ctrl = rule_controller(kind, length_scale=length_scale, seed=seed + k)
        ctrl.bind(school)
        _, clips = film_school(school, ctrl, renderer, 3.0, steps * school.dt, t)  # as cbil report films
        parts.append(clips)
        splits.append(np.repeat(np.where(np.arange(envs) == envs - 1, TEST, TRAIN), steps // t).astype(np.uint8))
        sources.append(np.full(envs * (steps // t), f"sim:{scene.name}:{kind}:{task or ''}"))
    sim_set = ClipSet(np.concatenate(parts), np.concatenate(splits), np.concatenate(sources), ref.clips.fps)
    return ClipSet.concatenate([ref_set, sim_set])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", required=True, help="the clip set to extend (cbil clips' output)")
    ap.add_argument("--out", required=True)
    ap.add_argument("--scenes", nargs="+", default=["tuna_sea_cage", "sardine_sea_cage"])
    ap.add_argument("--frames", nargs=2, type=int, default=[0, 144])
    ap.add_argument("--sim-clips", type=int, default=600)
    ap.add_argument("--stride", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    recording = data_root() / RECORDING
    if not recording.is_file():
        print(f"error: {recording} not found; set CBIL_DATA to the folder of the recordings", file=sys.stderr)
        return 2
    if not Path(args.base).is_file():
        print(f"error: --base {args.base} not found; make it with cbil clips (docs/mvae.md)", file=sys.stderr)
        return 2
    if not 0 <= args.frames[0] < args.frames[1] or args.sim_clips < 0 or args.stride < 1:
        print("error: --frames A B with 0 <= A < B, --sim-clips >= 0, --stride >= 1", file=sys.stderr)
        return 2

    from cbil_taichi.runtime import init_taichi
    from cbil_taichi.video.clips import TEST, TRAIN, ClipSet
    from cbil_taichi.video.scene import load_scene

    init_taichi()
    sets = [ClipSet.load(args.base)]
    for name in args.scenes:
        sets.append(scene_clips(load_scene(name), recording, tuple(args.frames), args.sim_clips, args.stride,
                                args.seed))
        print(f"{name}: {sets[-1].num_clips} clips")
    out = ClipSet.concatenate(sets)
    out.save(args.out)
    print(f"wrote {args.out}: {out.num_clips} clips ({int((out.split == TRAIN).sum())} train, "
          f"{int((out.split == TEST).sum())} test)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
