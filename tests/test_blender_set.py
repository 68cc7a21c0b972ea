"""Blender 5.0.1 (the PyPI bpy, headless) imports a shot made with an artist's set and shows the set where the
fish saw it: the rock of examples/shots/reef_set.usda (Z up, centimetres) lands on the same Blender box imported on
its own and through the shot's /World/set reference, the box the simulation's rock maps to; the shark is at the
predator's keyframed positions at the shot's frames (30 fps against the set's 24); an obstacle mesh of the shot's own,
keyed, moves as it was keyed.

Uses the ``bpy_python`` session fixture of tests/test_blender_import.py; deselect with ``-m "not blender"``.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

if str(Path(__file__).parent) not in sys.path:
    sys.path.insert(0, str(Path(__file__).parent))
from inprocess import ROOT  # noqa: E402
from test_blender_import import bpy_python  # noqa: E402,F401  (the session fixture)

pytestmark = pytest.mark.blender

CHECK = Path(__file__).with_name("blender_set_check.py")


def to_blender(p):
    """Simulation (Y up, metres) -> Blender (Z up, metres): Blender turns a Y-up stage +90 degrees about x."""
    p = np.asarray(p, np.float64)
    return np.stack([p[..., 0], -p[..., 2], p[..., 1]], axis=-1)


def test_blender_shows_the_set_where_the_fish_saw_it(bpy_python, tmp_path):  # noqa: F811
    from cbil_taichi.cache import AnimationCache
    from cbil_taichi.exporters.usd_instanced import write_school_instanced_usd
    from cbil_taichi.rigs.fish import build_fish_rig
    from cbil_taichi.usd_set import read_set_meshes, read_set_motion, set_info

    reef = ROOT / "examples" / "shots" / "reef_set.usda"
    frames, fish, fps = 31, 2, 30.0
    cache = AnimationCache(positions=np.zeros((frames, fish, 3), np.float32),
                           orientations=np.tile([1.0, 0, 0, 0], (frames, fish, 1)).astype(np.float32),
                           speeds=np.ones((frames, fish), np.float32), turn_rates=np.zeros((frames, fish), np.float32),
                           ids=np.arange(fish, dtype=np.int32), body_lengths=np.ones(fish, np.float32),
                           colors=np.full((fish, 3), 0.5, np.float32), phase_offsets=np.zeros(fish, np.float32),
                           fps=fps, species="tuna")
    import trimesh

    from cbil_taichi.exporters.obstacles import ObstacleMesh

    box = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    keyed = np.tile(np.eye(4), (frames, 1, 1))
    keyed[:, :3, 3] = np.stack([np.linspace(-3, 3, frames), np.full(frames, -4.0), np.full(frames, 2.0)], axis=1)
    shot = tmp_path / "shot.usda"
    write_school_instanced_usd(shot, cache, build_fish_rig(), sets=[set_info(reef)],
                               obstacles=[ObstacleMesh("crate", box.vertices, box.faces, matrices=keyed)])
    shown = (0, 15, 30)
    proc = subprocess.run([str(bpy_python), str(CHECK), str(reef), str(shot), *map(str, shown)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    result = json.loads(next(line for line in proc.stdout.splitlines() if line.startswith("RESULT "))[7:])
    alone, through = np.array(result["alone"]), np.array(result["shot"])
    assert np.allclose(alone, through, atol=1e-4)
    (rock,) = read_set_meshes(f"{reef}:/World/rock")
    lo, hi = to_blender(rock.mesh.bounds)
    assert np.allclose(np.sort([lo, hi], axis=0), through, atol=1e-3)  # the simulation's rock, in Blender
    times, matrices = read_set_motion(f"{reef}:/World/shark")
    want = [to_blender(matrices[int(np.argmin(np.abs(times - f / fps))), :3, 3]) for f in shown]
    for f, got, expected in zip(shown, result["shark"], want):
        assert np.allclose(got, expected, atol=0.02), (f, got, expected)
    assert len(result["crate"]) == len(shown)
    for f, got in zip(shown, result["crate"]):
        assert np.allclose(got, to_blender(keyed[f, :3, 3]), atol=1e-4), (f, got)
