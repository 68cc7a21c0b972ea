"""examples/shots/shark_group.toml three ways: as written, with the tuna not fleeing the sharks (flee = false), and
with the sharks not hunting (chase = false). Prints, for each, the largest and the mean share of tuna within a shark's
flight distance per frame and the median distance (m) from each shark's surface to its nearest tuna.

    python benchmarks/check_shark_group.py [--seconds S]
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    import torch

    from cbil_taichi.shot import simulate_shot
    from cbil_taichi.shotfile import load_shot_file

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=None, help="shorter than the example's 20 s")
    args = parser.parse_args()
    torch.set_num_threads(1)
    settings = load_shot_file(ROOT / "examples" / "shots" / "shark_group.toml", Path("unused.npz"))
    if args.seconds is not None:
        settings = dataclasses.replace(settings, seconds=args.seconds)
    (group,) = settings.groups
    print("| variant | largest share within flight distance | mean share | sharks' median distance to nearest tuna (m) |")
    print("|---|---:|---:|---:|")
    for name, change in (("as written", {}), ("flee = false", {"flee": False}), ("chase = false", {"chase": False})):
        one = dataclasses.replace(group, **change)
        out = {}
        cache, _ = simulate_shot(dataclasses.replace(settings, groups=(one,)), groups_out=out)
        sharks = out[one.name].positions
        d = np.linalg.norm(cache.positions[:, :, None, :] - sharks[:, None, :, :], axis=3) - one.radius  # [T, N, S]
        inside = (d.min(axis=2) < one.flight_distance).mean(axis=1)
        print(f"| {name} | {inside.max():.3f} | {inside.mean():.4f} | {np.median(d.min(axis=1)):.2f} |", flush=True)


if __name__ == "__main__":
    main()
