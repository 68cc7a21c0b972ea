"""Images per second of `cbil synth`, and where the time goes, against the same clips without camera effects.

    python benchmarks/bench_synth.py [--clips 96] [--scene zebrafish_tank] [--threads N] [--end-to-end 200]

After a warm-up run (kernels compiled), the same settings as `cbil synth`'s defaults simulate and write
``--clips`` clips into a temporary folder, timing the simulation (ClipSimulator.run: the school, its controller
and the abnormal fish) apart from the rest (ClipWriter.write: drawing every fish, the background, shading, the
camera effects, PNG and label files). The peer is the same clips written with ``--no-augment`` (no blur, noise,
contrast or JPEG): the cost of the camera effects. ``--end-to-end N`` also times the whole command
`cbil synth --out TMP --images N` in a fresh process (start-up, compiling and the final files included).
"""

from __future__ import annotations

import argparse
import dataclasses
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def timed_clips(spec, clips: int) -> tuple[float, float, int]:
    """(simulation seconds, writing seconds, clips) for ``clips`` clips of ``spec`` written into a temporary folder."""
    from cbil_taichi.synth.clips import ClipSimulator
    from cbil_taichi.synth.dataset import ClipWriter
    from cbil_taichi.synth.world import build_world

    world = build_world(spec)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for sub in ("images/train", "labels/train"):
            (folder / sub).mkdir(parents=True)
        simulator = ClipSimulator(world, spec.frames, spec.frame_interval_s, spec.abnormal, spec.seed,
                                  spec.clips_per_school, isolation_bl=spec.isolation_bl)
        writer = ClipWriter(spec, world, folder)
        sim_s = write_s = 0.0
        done, run = 0, 0
        while done < clips:
            t0 = time.perf_counter()
            batch = simulator.run(0, run)[:clips - done]
            t1 = time.perf_counter()
            for clip in batch:
                writer.write("train", done, clip)
                done += 1
            sim_s += t1 - t0
            write_s += time.perf_counter() - t1
            run += 1
    return sim_s, write_s, done


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clips", type=int, default=96)
    ap.add_argument("--scene", default="zebrafish_tank")
    ap.add_argument("--threads", type=int, default=None, help="Taichi CPU threads (default: all)")
    ap.add_argument("--end-to-end", type=int, default=0, metavar="N", help="also time `cbil synth --images N`")
    args = ap.parse_args()
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from machine import cpu_description

    from cbil_taichi.runtime import init_taichi
    from cbil_taichi.synth.spec import SynthSpec

    init_taichi(threads=args.threads)
    print(cpu_description())
    spec = SynthSpec(out=Path("unused"), images=args.clips, scene=args.scene)
    timed_clips(spec, 8)  # compile the school, the controller and the renderer
    for name, s in (("cbil synth defaults", spec), ("peer: --no-augment", dataclasses.replace(spec, augment=False))):
        sim_s, write_s, n = timed_clips(s, args.clips)
        total = sim_s + write_s
        print(f"{name:>22}: {n / total:6.2f} clips/s = {n * s.frames / total:6.1f} frames/s "
              f"({s.frames} frames a clip); simulation {1e3 * sim_s / n:5.1f} ms, drawing and writing "
              f"{1e3 * write_s / n:5.1f} ms per clip")
    if args.end_to_end:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "cbil_taichi.cli", "synth", "--out", str(Path(tmp) / "ds"),
                            "--images", str(args.end_to_end), "--scene", args.scene, "--quiet"], check=True)
            wall = time.perf_counter() - t0
        print(f"`cbil synth --images {args.end_to_end}` end to end: {wall:.1f} s ({args.end_to_end / wall:.2f} clips/s "
              "with start-up and compiling)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
