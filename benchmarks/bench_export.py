"""Export time of a 1,000-fish x 300-frame shot (10 s at 30 fps) to USD, .usdc and .usda; with --cli, the
instanced 10,000-fish shot against the 1,000-fish skeletal shot through the example, as a user runs them.

    python benchmarks/bench_export.py [--fish 1000] [--frames 300]
    python benchmarks/bench_export.py --cli [--big 10000] [--small 1000] [--seconds 10]
    python benchmarks/bench_export.py --sweep 100 300 1000 [--frames 300] [--blender BPY_VENV_PYTHON]
        [--forms skeletal,instanced]

Without --cli the shot is simulated first (rule-based circling, in a cage scaled to keep the paper cage's
density of about 100 tuna); the swim cycle (joint rotations), the skeletal USD write and the instanced
USD write (exporters/usd_instanced.py) are timed separately.

--cli runs, one after the other in the same run, ``examples/tuna_circle.py --out big.usdc --fish BIG
--seconds S --instancing`` and ``examples/tuna_circle.py --out small.usdc --fish SMALL --seconds S``
(the learned prior, the default), each in a fresh interpreter under ``/usr/bin/time -v`` when it is
there (peak RSS), and prints their wall times, the ratio (the target: the instanced shot in at
most 3x the skeletal one), file sizes and how long usd-core takes to open each file and traverse its
prims (a fresh interpreter each, so nothing is cached).

--sweep writes a synthetic circling school (no simulation) both ways at each count and prints write
time, size, usd-core's open + traverse time and, with --blender, Blender's import time and one frame
change: the figures behind the instancing threshold (cbil_taichi.shot.INSTANCING_THRESHOLD).
"""

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OPEN_SCRIPT = ("import sys, time; t0 = time.perf_counter(); from pxr import Usd; t1 = time.perf_counter(); "
               "stage = Usd.Stage.Open(sys.argv[1]); n = sum(1 for _ in stage.Traverse()); "
               "print(f'OPEN {time.perf_counter() - t1:.4f} {n}')")


def export_times(fish: int, frames: int) -> None:
    from cbil_taichi.animate import record
    from cbil_taichi.config import CageConfig, SimConfig, load_species
    from cbil_taichi.controllers.circling import CirclingController
    from cbil_taichi.exporters.usd import write_school_usd
    from cbil_taichi.exporters.usd_instanced import write_school_instanced_usd
    from cbil_taichi.rigs.swim import animate_swim
    from cbil_taichi.runtime import init_taichi
    from cbil_taichi.shot import build_rig
    from cbil_taichi.sim.school import School

    init_taichi()
    species = load_species("tuna")
    scale = (fish / 100) ** (1 / 3)
    cage = CageConfig(width=12 * scale, depth=9 * scale)
    school = School(species, cage, SimConfig(num_agents=fish))
    school.reset(0, heading="clockwise")
    t0 = time.perf_counter()
    cache = record(school, CirclingController(), seconds=frames / 30.0)
    t1 = time.perf_counter()
    rig = build_rig(species)
    skel = animate_swim(rig, cache, species.swim_params())
    t2 = time.perf_counter()
    print(f"{fish} fish x {cache.num_frames} frames, rig {rig.num_joints} joints / {rig.num_points} points")
    print(f"simulate {t1 - t0:6.2f} s   swim cycle {t2 - t1:6.2f} s")
    with tempfile.TemporaryDirectory() as tmp:
        for ext in (".usdc", ".usda"):
            out = Path(tmp) / f"school{ext}"
            t3 = time.perf_counter()
            write_school_usd(out, cache, rig, skel)
            t4 = time.perf_counter()
            print(f"write {ext}  {t4 - t3:6.2f} s   {out.stat().st_size / 1e6:7.1f} MB  skeletal", flush=True)
            out = Path(tmp) / f"instanced{ext}"
            write_school_instanced_usd(out, cache, rig, swim=species.swim_params())
            t5 = time.perf_counter()
            print(f"write {ext}  {t5 - t4:6.2f} s   {out.stat().st_size / 1e6:7.1f} MB  instanced", flush=True)


def circling_cache(fish: int, frames: int, fps: float = 30.0):
    """A synthetic school for the sweep: ``fish`` tuna on circles of radius 2 to 20 m at 1.1 m/s, no simulation."""
    import numpy as np

    from cbil_taichi.cache import AnimationCache

    rng = np.random.default_rng(0)
    t = np.arange(frames)[:, None] / fps
    radius = rng.uniform(2.0, 20.0, fish)[None, :]
    ang = 1.1 / radius * t + rng.uniform(0, 2 * np.pi, fish)[None, :]
    y = np.broadcast_to(rng.uniform(-8.5, -0.5, fish)[None, :], ang.shape)
    pos = np.stack([radius * np.cos(ang), y, -radius * np.sin(ang)], axis=-1)
    yaw = ang + np.pi / 2
    zero = np.zeros_like(yaw)
    quat = np.stack([np.cos(yaw / 2), zero, np.sin(yaw / 2), zero], axis=-1)
    return AnimationCache(
        positions=pos.astype(np.float32), orientations=quat.astype(np.float32),
        speeds=np.full(ang.shape, 1.1, np.float32),
        turn_rates=np.broadcast_to(1.1 / radius, ang.shape).astype(np.float32),
        ids=np.arange(fish, dtype=np.int32), body_lengths=rng.uniform(0.92, 1.08, fish).astype(np.float32),
        colors=np.clip(np.array([0.32, 0.38, 0.48]) + 0.035 * rng.standard_normal((fish, 3)), 0, 1).astype(np.float32),
        phase_offsets=rng.uniform(0, 2 * np.pi, fish).astype(np.float32), fps=fps, species="tuna")


def sweep(counts: list[int], frames: int, blender: str | None, forms=("skeletal", "instanced")) -> None:
    """Skeletal against instanced export of the synthetic school at each count (``forms``: which of the
    two): write time, size, the time usd-core takes to open the file and traverse it and, with ``blender``
    (a bpy venv's python), Blender's import time and the time of one frame change after it."""
    from cbil_taichi.config import load_species
    from cbil_taichi.exporters.usd import write_school_usd
    from cbil_taichi.exporters.usd_instanced import write_school_instanced_usd
    from cbil_taichi.rigs.swim import animate_swim
    from cbil_taichi.shot import build_rig

    species = load_species("tuna")
    rig = build_rig(species)
    blender_script = ("import bpy, sys, time; bpy.ops.wm.read_factory_settings(use_empty=True); "
                      "t0 = time.perf_counter(); bpy.ops.wm.usd_import(filepath=sys.argv[1]); "
                      "t1 = time.perf_counter(); bpy.context.scene.frame_set(10); "
                      "print(f'BLENDER {t1 - t0:.2f} {time.perf_counter() - t1:.2f}')")
    with tempfile.TemporaryDirectory() as tmp:
        for fish in counts:
            cache = circling_cache(fish, frames)
            for name in forms:
                out = Path(tmp) / f"{name}{fish}.usdc"
                t0 = time.perf_counter()
                if name == "skeletal":
                    write_school_usd(out, cache, rig, animate_swim(rig, cache, species.swim_params()))
                else:
                    write_school_instanced_usd(out, cache, rig, swim=species.swim_params())
                wall = time.perf_counter() - t0
                size = sum(f.stat().st_size for f in out.parent.glob(f"{out.stem}*"))
                opened, prims = _open_time(out)
                line = (f"{fish:6,} fish x {frames} frames {name:9s}: write {wall:6.2f} s, {size / 1e6:6.1f} MB, "
                        f"usd-core open + traverse {opened:.3f} s ({prims:,} prims)")
                if blender:
                    proc = subprocess.run([blender, "-c", blender_script, str(out)], capture_output=True, text=True)
                    found = re.search(r"BLENDER ([0-9.]+) ([0-9.]+)", proc.stdout)
                    line += (f", Blender import {found.group(1)} s, frame change {found.group(2)} s" if found
                             else f", Blender failed: {proc.stderr.strip()[-300:]}")
                print(line, flush=True)
                for f in out.parent.glob(f"{out.stem}*"):
                    f.unlink()


def _timed(cmd: list[str]) -> tuple[float, float | None, str]:
    """(wall seconds, peak RSS in GiB or None, output) of a command; exits on failure."""
    full = (["/usr/bin/time", "-v"] if os.path.exists("/usr/bin/time") else []) + cmd
    t0 = time.perf_counter()
    proc = subprocess.run(full, capture_output=True, text=True, cwd=ROOT)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed ({proc.returncode}): {proc.stderr.strip()[-2000:]}")
    rss = re.search(r"Maximum resident set size \(kbytes\): (\d+)", proc.stderr)
    return wall, (int(rss.group(1)) / 2**20 if rss else None), proc.stdout + proc.stderr


def _open_time(path: Path) -> tuple[float, int]:
    proc = subprocess.run([sys.executable, "-c", OPEN_SCRIPT, str(path)], capture_output=True, text=True,
                          check=True)
    _, seconds, prims = proc.stdout.split()[-3:]
    return float(seconds), int(prims)


def cli_comparison(big: int, small: int, seconds: float) -> None:
    example = str(ROOT / "examples" / "tuna_circle.py")
    with tempfile.TemporaryDirectory() as tmp:
        runs = [("instanced", big, Path(tmp) / "big.usdc", ["--instancing"]),
                ("skeletal", small, Path(tmp) / "small.usdc", ["--no-instancing"])]
        results = {}
        for name, fish, out, extra in runs:
            cmd = [sys.executable, example, "--out", str(out), "--fish", str(fish), "--seconds", f"{seconds:g}",
                   *extra]
            wall, rss, _ = _timed(cmd)
            size = sum(f.stat().st_size for f in out.parent.glob(f"{out.stem}*"))  # the shot and its rig asset
            opened, prims = _open_time(out)
            results[name] = wall
            rss_text = f"{rss:5.2f} GiB peak RSS" if rss is not None else "peak RSS n/a"
            print(f"{name:9s} {fish:6,} fish x {seconds:g} s: {wall:7.1f} s wall, {rss_text}, "
                  f"{size / 1e6:7.1f} MB, usd-core opens it in {opened:.3f} s ({prims:,} prims)", flush=True)
            for f in out.parent.iterdir():
                f.unlink()
        ratio = results["instanced"] / results["skeletal"]
        print(f"ratio instanced {big:,} / skeletal {small:,}: {ratio:.2f} (target <= 3)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fish", type=int, default=1000)
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--cli", action="store_true", help="time the instanced and skeletal shots through the example")
    ap.add_argument("--big", type=int, default=10000, help="--cli: fish in the instanced shot")
    ap.add_argument("--small", type=int, default=1000, help="--cli: fish in the skeletal shot")
    ap.add_argument("--seconds", type=float, default=10.0, help="--cli: shot length of both")
    ap.add_argument("--sweep", type=int, nargs="+", metavar="FISH",
                    help="skeletal against instanced export of a synthetic school at these counts (--frames long)")
    ap.add_argument("--blender", default=None, metavar="PYTHON",
                    help="--sweep: also time Blender's import with this bpy venv's python")
    ap.add_argument("--forms", default="skeletal,instanced", help="--sweep: which forms, comma-separated")
    args = ap.parse_args()
    if args.sweep:
        sweep(args.sweep, args.frames, args.blender, tuple(f for f in args.forms.split(",") if f))
    elif args.cli:
        cli_comparison(args.big, args.small, args.seconds)
    else:
        export_times(args.fish, args.frames)


if __name__ == "__main__":
    main()
