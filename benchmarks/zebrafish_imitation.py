"""How close do learned priors and rule controllers swim to real zebrafish? Held-out comparison.

    python benchmarks/zebrafish_imitation.py [--prior NAME=PATH ...] [--episodes 8] [--seconds 20]
        [--seed 0] [--json out.json]

Without --prior it compares the shipped zebrafish priors: cbil (cbil_taichi/priors/zebrafish_none),
amp (zebrafish_none_amp) and task-only (zebrafish_none_task), each trained by the command in its .json.

Reference: idtracker.ai's test_B recording (8 adult zebrafish; video and tracks of the same
frames, ../shared/data/idtrackerai_zebrafish8), in the `zebrafish_tank` scene. Only its held-out
time block (the last 20 % of its frames, which no training run sees) is compared with.

Each controller drives ``--episodes`` schools of 8 fish in the scene's tank (animation mode, as a
shot; random layout, headings within +-45 degrees of one direction, the training start), for
``--seconds`` after a 3 s settling period. From the positions: polarisation, milling, nearest-
neighbour distance, speed and turning rate (cbil_taichi.metrics.collective), each as a JS
divergence of its distribution to the held-out real tracks' (bins fixed by the reference). From the
scene renderer's clips: the JS divergence of the MVAE latents to the held-out video clips' (with
their copies under the tank's 8 symmetries, as training sees the references) and the Frechet
distance between them; and the latent JS to the training block the priors imitated. The row "real,
training block" compares the recording's own first 80 % with its last 20 %: the floor set by how
much the fish changed their behaviour within these 18 seconds. Rule controllers' distances given in metres (tuned on 1 m tuna) are
scaled by the species' body length, so that they see the small tank as a tuna sees its cage.
"""

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from reference_data import data_root  # the benchmarks' folder is on sys.path when run

ROOT = Path(__file__).resolve().parents[1]
DATA = data_root() / "idtrackerai_zebrafish8"
STATS = ("polarisation", "milling", "nearest_neighbour_distance", "speed", "turning_rate")
SHORT = {"polarisation": "polar.", "milling": "milling", "nearest_neighbour_distance": "NND",
         "speed": "speed", "turning_rate": "turning"}
VIDEO_FPS = 28.07  # test_B.avi; its tracks file says 28


def reference_data(scene, mvae, video: Path, tracks: Path):
    """Held-out and training-block real statistics (samples), latents of the held-out and of the
    training-block video clips, and the block boundary."""
    from cbil_taichi.metrics import collective_statistics
    from cbil_taichi.video.clips import TEST, TRAIN
    from cbil_taichi.video.reference import reference_windows
    from cbil_taichi.video.symmetry import symmetric_copies
    from cbil_taichi.video.tracks import load_tracks

    windows = reference_windows(video, scene, T=10, stride=1)
    test = windows.clips.split == TEST
    boundary = int(windows.source_starts[test].min())

    def encode(clips):
        # under the tank's symmetries, as training sees the references (a school in one corner of the
        # square tank is as real in any other)
        return mvae.encode(np.concatenate(symmetric_copies(clips, scene)).astype(np.float32))

    z_test = encode(windows.clips.clips[test])
    z_train = encode(windows.clips.clips[windows.clips.split == TRAIN][::3])
    tr = load_tracks(tracks)
    held = collective_statistics(tr.positions[boundary:], VIDEO_FPS, scene.body_length_px)
    seen = collective_statistics(tr.positions[:boundary], VIDEO_FPS, scene.body_length_px)
    return held, seen, z_test, z_train, boundary, len(tr.positions)


def controllers(species, priors: dict):
    """name -> factory() of an unbound controller for the zebrafish scene."""
    from cbil_taichi.config import TaskConfig
    from cbil_taichi.controllers.learned import LearnedController
    from cbil_taichi.controllers.registry import WithTaskState, rule_controller
    from cbil_taichi.learn.prior import load_prior

    bl = float(species.body_length)  # the rules' metre lengths measured in zebrafish body lengths
    task = TaskConfig(name="none")
    out = {}
    for name, path in priors.items():
        prior = load_prior(path)
        out[name] = lambda prior=prior: LearnedController(prior, task, precision="float32")
    out["boids"] = lambda: rule_controller("boids", length_scale=bl)
    out["rules"] = lambda: WithTaskState(task, "rules", length_scale=bl)
    out["random walk"] = lambda: rule_controller("random_walk", length_scale=bl)
    return out


def simulate(scene, factory, episodes: int, seconds: float, seed: int, settle_s: float = 3.0):
    """Positions [E, F, N, 3] and clips [E * C, 10, H, W] of one controller in the scene."""
    from cbil_taichi.config import SimConfig
    from cbil_taichi.sim.school import School
    from cbil_taichi.render.scene_renderer import make_scene_renderer

    school = School(scene.species_config, scene.cage, SimConfig(num_agents=scene.fish, num_envs=episodes,
                                                                seed=seed, mode="animation"))
    school.reset(seed, heading="spread", spread_deg=45.0)
    ctrl = factory()
    ctrl.bind(school)
    renderer = make_scene_renderer(scene, episodes, scene.fish)
    for _ in range(int(round(settle_s / school.dt))):
        school.step(ctrl.act(school))
        renderer.render_school(school)
    steps = int(round(seconds / school.dt)) // 10 * 10
    pos = np.zeros((steps, episodes * scene.fish, 3), np.float32)
    frames = np.zeros((steps, episodes, scene.res, scene.res), bool)
    for t in range(steps):
        school.step(ctrl.act(school))
        pos[t] = school.pos.to_numpy()
        frames[t] = renderer.render_school(school)
    pos = pos.reshape(steps, episodes, scene.fish, 3).transpose(1, 0, 2, 3)
    clips = frames.reshape(steps // 10, 10, episodes, scene.res, scene.res).transpose(2, 0, 1, 3, 4)
    return pos, clips.reshape(-1, 10, scene.res, scene.res)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--prior", action="append", default=[], metavar="NAME=PATH",
                    help="a learned prior to compare (repeatable), e.g. cbil=cbil_taichi/priors/zebrafish.npz")
    ap.add_argument("--episodes", type=int, default=8)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--mvae", default=None)
    ap.add_argument("--json", default=None, help="also write the results here")
    ap.add_argument("--tsne", default=None, help="also draw a t-SNE of every controller's latents against the "
                                                  "real clips into this PNG")
    args = ap.parse_args()
    if not DATA.is_dir():
        print(f"error: {DATA} not found: this benchmark needs the idtracker.ai zebrafish recording", file=sys.stderr)
        return 2
    from cbil_taichi.mvae.checkpoint import load_frozen_mvae
    from cbil_taichi.metrics import collective_statistics, compare_collective, frechet_distance, js_divergence
    from cbil_taichi.runtime import init_taichi
    from cbil_taichi.video.scene import load_scene

    init_taichi()
    priors = {}
    if not args.prior:
        shipped = ROOT / "cbil_taichi" / "priors"
        priors = {"cbil": shipped / "zebrafish_none.npz", "amp": shipped / "zebrafish_none_amp.npz",
                  "task only": shipped / "zebrafish_none_task.npz"}
    for item in args.prior:
        name, _, path = item.partition("=")
        if not path:
            print(f"error: --prior {item}: give NAME=PATH", file=sys.stderr)
            return 2
        priors[name] = path
    scene = load_scene("zebrafish_tank")
    mvae, _ = load_frozen_mvae(args.mvae)
    t0 = time.perf_counter()
    ref_stats, seen_stats, ref_z, train_z, boundary, total = reference_data(
        scene, mvae, DATA / "test_B.avi", DATA / "test_trajectories_idtrackerai.npy")
    print(f"reference: test_B held-out frames {boundary}-{total} ({len(ref_z)} clips with their mirror images "
          f"and turns); training block 0-{boundary}")

    def row(stats, z):
        js = compare_collective(stats, ref_stats)
        out = {k: float(js[k]) for k in STATS}
        out["mean"] = float(np.mean([js[k] for k in STATS]))
        out["latent_js"] = float(js_divergence(z, ref_z, seed=0))
        out["latent_js_train"] = float(js_divergence(z, train_z, seed=0))
        out["frechet"] = float(frechet_distance(z, ref_z))
        out["median"] = {k: float(np.nanmedian(stats[k])) for k in STATS}
        return out

    results, latents = {}, {"real, held-out": ref_z, "real, training block": train_z}
    bl = float(scene.species_config.body_length)
    for name, factory in controllers(scene.species_config, priors).items():
        pos, clips = simulate(scene, factory, args.episodes, args.seconds, args.seed)
        samples = {k: [] for k in STATS}
        for e in range(len(pos)):
            for k, v in collective_statistics(pos[e], 30.0, bl).items():
                samples[k].append(v)
        latents[name] = mvae.encode(clips.astype(np.float32))
        results[name] = row({k: np.concatenate(v) for k, v in samples.items()}, latents[name])
    # the floor: the real fish's own training block against their held-out block
    results["real, training block"] = {**row(seen_stats, train_z), "latent_js_train": 0.0}
    results["real (held-out)"] = {"median": {k: float(np.nanmedian(ref_stats[k])) for k in STATS}}
    header = ("| controller | " + " | ".join(SHORT[k] for k in STATS)
              + " | mean of 5 | latent JS | latent JS to the training block | Frechet |")
    print(header)
    print("|" + "---|" * (len(STATS) + 5))
    for name, r in results.items():
        if "mean" not in r:
            continue
        print(f"| {name} | " + " | ".join(f"{r[k]:.3f}" for k in STATS)
              + f" | {r['mean']:.3f} | {r['latent_js']:.3f} | {r['latent_js_train']:.3f} | {r['frechet']:.1f} |")
    print("\nmedians (polarisation, milling, NND body lengths, speed BL/s, turning rad/s):")
    for name, r in results.items():
        print(f"  {name:>16}: " + ", ".join(f"{r['median'][k]:.3f}" for k in STATS))
    print(f"({time.perf_counter() - t0:.0f} s)")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))
    if args.tsne:
        from sklearn.manifold import TSNE

        from cbil_taichi.commands.latents import tsne_image, write_png

        rng = np.random.default_rng(0)
        parts = {k: v[np.sort(rng.permutation(len(v))[:300])] for k, v in latents.items()}
        z = np.concatenate(list(parts.values()))
        labels = np.concatenate([np.full(len(v), k) for k, v in enumerate(parts.values())])
        xy = TSNE(n_components=2, perplexity=30, init="pca", random_state=0).fit_transform(z)
        names = [f"{k} ({len(v)})" for k, v in parts.items()]
        write_png(Path(args.tsne), tsne_image(xy, labels, names, 800, "t-SNE of MVAE latents, zebrafish_tank scene"))
        print(f"wrote {args.tsne}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
