"""Species look like their species: countershading strong enough to read (back a fifth of the colour, belly
near white), the zebrafish's dark horizontal stripes, carried into the exported colours; and, in Blender's
Cycles (headless bpy), a belly at least twice as bright as the back and bands down the zebrafish's flank."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cbil_taichi.config import load_species
from cbil_taichi.rigs.shading import rig_vertex_colors, stripe_mask
from cbil_taichi.shot import build_rig

if str(Path(__file__).parent) not in sys.path:
    sys.path.insert(0, str(Path(__file__).parent))

COUNTERSHADED = ("tuna", "sardine", "shark", "salmon")
"""Pelagic and open-water species: dark above, silvery below (the red sea bream is red all over, lighter below:
1.7 in the render; the emperor angelfish is striped blue and yellow)."""
CHECK = Path(__file__).with_name("blender_look_check.py")


def _mid_body_line(species_name: str):
    """Luminance of the right flank's body vertices at mid-length, from belly to back."""
    species = load_species(species_name)
    rig = build_rig(species)
    colors = rig_vertex_colors(rig, np.array([species.color]))[0]
    pts = rig.points
    body = np.zeros(len(pts), bool)
    for name, a, b in rig.parts:
        body[a:b] |= name == "body"
    xs = np.unique(np.round(pts[body, 0], 4))
    x0 = xs[np.argmin(np.abs(xs))]
    sel = body & (np.abs(pts[:, 0] - x0) < 1e-3) & (pts[:, 2] >= 0)
    return colors[sel].mean(axis=1)[np.argsort(pts[sel, 1])]


@pytest.mark.parametrize("species", COUNTERSHADED)
def test_countershading_reads_belly_against_back(species):
    line = _mid_body_line(species)
    k = max(1, len(line) // 4)
    assert line[:k].mean() > 4.0 * line[-k:].mean()  # linear RGB; about 2 once displayed (the render test)


def test_zebrafish_has_dark_stripes_down_its_flank_and_tuna_none():
    line = _mid_body_line("zebrafish")
    dark = line < 0.3
    assert np.sum(dark[1:] != dark[:-1]) >= 7  # four dark stripes between light bands, then the dark back
    assert (stripe_mask(build_rig(load_species("tuna"))) < 0).all()


def test_the_exported_shot_carries_the_stripes(tmp_path):
    from inprocess import run_cbil
    from pxr import Usd, UsdGeom, UsdSkel

    shot = tmp_path / "z.usda"
    assert run_cbil("simulate", "--task", "none", "--species", "zebrafish", "--fish", "2", "--seconds",
                    "0.1", "--out", str(shot), "--quiet").returncode == 0
    stage = Usd.Stage.Open(str(shot))
    meshes = [p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh) and p.GetParent().IsA(UsdSkel.Root)]
    species = load_species("zebrafish")
    rig = build_rig(species)
    for mesh in meshes:
        color = np.asarray(UsdGeom.PrimvarsAPI(mesh).GetPrimvar("displayColor").Get())
        fish = np.asarray(UsdGeom.PrimvarsAPI(mesh).GetPrimvar("fishColor").Get())
        np.testing.assert_allclose(color, rig_vertex_colors(rig, fish[None])[0], atol=1e-6)
        striped = stripe_mask(rig) == 1.0
        assert color[striped].mean() < 0.3 * color[stripe_mask(rig) == 0.0].mean()


def _one_fish_shot(species_name: str, path: Path) -> Path:
    from cbil_taichi.animate import AnimationCache
    from cbil_taichi.exporters.usd import write_school_usd
    from cbil_taichi.shot import animate_rig

    species = load_species(species_name)
    cache = AnimationCache(positions=np.zeros((1, 1, 3), np.float32), orientations=np.array([[[1, 0, 0, 0]]], np.float32),
                           speeds=np.zeros((1, 1), np.float32), turn_rates=np.zeros((1, 1), np.float32),
                           ids=np.zeros(1, np.int32), body_lengths=np.ones(1, np.float32),
                           colors=np.asarray([species.color], np.float32), phase_offsets=np.zeros(1, np.float32),
                           fps=30.0, species=species.name, extra_points={})
    rig = build_rig(species)
    write_school_usd(path, cache, rig, animate_rig(rig, cache, species))
    return path


@pytest.mark.blender
def test_cycles_renders_show_countershading_and_stripes(bpy_python, tmp_path):
    shots = [_one_fish_shot(s, tmp_path / f"{s}.usdc") for s in COUNTERSHADED + ("zebrafish",)]
    proc = subprocess.run([str(bpy_python), str(CHECK), str(tmp_path / "renders"), *map(str, shots)],
                          capture_output=True, text=True, timeout=600)
    lines = [line for line in proc.stdout.splitlines() if line.startswith("LOOK_CHECK ")]
    assert proc.returncode == 0 and lines, (proc.stderr or proc.stdout)[-3000:]
    result = json.loads(lines[-1][len("LOOK_CHECK "):])
    for species in COUNTERSHADED:
        assert result[species]["belly_back"] >= 2.0, (species, result[species])
    # bands down the flank (4 stripes of about 2 pixels at 128 x 128), where the tuna darkens once
    assert result["zebrafish"]["changes"] >= 4 and result["tuna"]["changes"] <= 2, result


from test_blender_import import bpy_python  # noqa: E402,F401  (the session fixture)
