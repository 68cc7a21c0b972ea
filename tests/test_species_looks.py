"""Species look like their species: countershading strong enough to read (back a fifth of the colour, belly
near white), the zebrafish's dark horizontal stripes, the tuna's dark blue back, the sardine's row of dark
spots, the blacktip reef shark's black fin tips and the emperor angelfish's yellow stripes on blue, carried
into the exported colours (USD displayColor and glTF COLOR_0); and, in Blender's Cycles (headless bpy), a belly
at least twice as bright as the back, bands down the zebrafish's and the angelfish's flank, the sardine's
spots and the tuna's blue back."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cbil_taichi.config import load_species
from cbil_taichi.rigs.shading import _body_heights, fin_tip_mask, rig_vertex_colors, spot_mask, stripe_mask
from cbil_taichi.shot import build_rig

if str(Path(__file__).parent) not in sys.path:
    sys.path.insert(0, str(Path(__file__).parent))

COUNTERSHADED = ("tuna", "sardine", "shark", "salmon")
"""Pelagic and open-water species: dark above, silvery below (the red sea bream is red all over, lighter below:
1.7 in the render; the emperor angelfish is striped blue and yellow)."""
CHECK = Path(__file__).with_name("blender_look_check.py")


def _body(rig) -> np.ndarray:
    body = np.zeros(rig.num_points, bool)
    for name, a, b in rig.parts:
        body[a:b] |= name == "body"
    return body


def _mid_body_rgb(rig, colors: np.ndarray) -> np.ndarray:
    """[K, 3] colours of the right flank's body vertices at mid-length, from belly to back."""
    pts, body = rig.points, _body(rig)
    xs = np.unique(np.round(pts[body, 0], 4))
    x0 = xs[np.argmin(np.abs(xs))]
    sel = body & (np.abs(pts[:, 0] - x0) < 1e-3) & (pts[:, 2] >= 0)
    return colors[sel][np.argsort(pts[sel, 1])]


def _mid_body_line(species_name: str):
    """Luminance of the right flank's body vertices at mid-length, from belly to back."""
    species = load_species(species_name)
    rig = build_rig(species)
    return _mid_body_rgb(rig, rig_vertex_colors(rig, np.array([species.color]))[0]).mean(axis=1)


def _spot_row_runs(rig, colors: np.ndarray, start: float = 0.2, end: float = 0.56, height: float = 0.1) -> int:
    """Dark runs (below half the row's brightest luminance) along the right flank's row of body vertices nearest
    ``height`` within the section, from ``start`` to ``end`` body lengths behind the snout."""
    u, body = _body_heights(rig)
    pts = rig.points
    head = pts[body, 0].max()
    flank = body & (pts[:, 2] > 0) & (pts[:, 0] < head - start) & (pts[:, 0] > head - end)
    row = flank & (np.abs(u - u[flank][np.argmin(np.abs(u[flank] - height))]) < 0.05)
    line = colors[row].mean(axis=1)[np.argsort(pts[row, 0])]
    dark = line < 0.5 * line.max()
    return int(dark[0]) + int(np.sum(dark[1:] & ~dark[:-1]))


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


def _lum(c: np.ndarray) -> np.ndarray:
    return c @ np.array([0.2126, 0.7152, 0.0722])


def _tuna_back_is_dark_blue(rig, colors):
    back = _mid_body_rgb(rig, colors)[-3:]
    assert np.all(back[:, 2] > 3.0 * back[:, 0]) and np.all(back[:, 2] > 2.0 * back[:, 1]), back  # blue
    assert back.mean() < 0.05, back


def _sardine_has_five_spots(rig, colors):
    assert _spot_row_runs(rig, colors, height=rig.pattern.spot_height) == 5


def _shark_fins_have_black_tips(rig, colors):
    pts = rig.points
    for name, a, b in rig.parts:
        if name == "body":
            continue
        r = np.hypot(pts[a:b, 1], pts[a:b, 2])
        lum = _lum(colors[a:b])
        lobes = (pts[a:b, 1] >= 0, pts[a:b, 1] < 0) if name == "caudal_fin" else (np.ones(b - a, bool),)
        for lobe in lobes:  # the lower caudal lobe has its own black tip
            lo, hi = r[lobe].min(), r[lobe].max()
            assert np.all(lum[lobe & (r > hi - 0.15 * (hi - lo))] < 0.03), name  # the tip black
            assert np.all(lum[lobe & (r < lo + 0.3 * (hi - lo))] > 0.1), name  # the rest of the fin not


def _angelfish_has_yellow_stripes_on_blue(rig, colors):
    line = _mid_body_rgb(rig, colors)[_mid_body_rgb(rig, stripe_mask(rig)[:, None])[:, 0] >= 0]  # the flank
    blue = line[:, 2] > line[:, 0]
    assert np.sum(blue[1:] != blue[:-1]) >= 14  # 8 blue stripes with 7 yellow between them
    yellow = line[~blue]
    assert np.all(yellow[:, 0] > 3.0 * yellow[:, 2]) and np.all(yellow[:, 1] > 2.0 * yellow[:, 2]), yellow
    np.testing.assert_allclose(colors[rig.part("caudal_fin")], 0 * colors[rig.part("caudal_fin")]
                               + load_species("angelfish").color, atol=1e-4)  # the yellow tail


PATTERNS = {"tuna": _tuna_back_is_dark_blue, "sardine": _sardine_has_five_spots,
            "shark": _shark_fins_have_black_tips, "angelfish": _angelfish_has_yellow_stripes_on_blue}


@pytest.mark.parametrize("species", sorted(PATTERNS))
def test_each_species_pattern_shows_in_its_vertex_colours(species):
    rig = build_rig(load_species(species))
    PATTERNS[species](rig, rig_vertex_colors(rig, np.array([load_species(species).color]))[0])


def test_the_patterns_are_their_species_own():
    tuna = build_rig(load_species("tuna"))
    colors = rig_vertex_colors(tuna, np.array([load_species("tuna").color]))[0]
    assert _spot_row_runs(tuna, colors) == 0 and not spot_mask(tuna).any() and not fin_tip_mask(tuna).any()
    with pytest.raises(AssertionError):
        _angelfish_has_yellow_stripes_on_blue(tuna, colors)
    salmon = build_rig(load_species("salmon"))
    with pytest.raises(AssertionError):
        _tuna_back_is_dark_blue(salmon, rig_vertex_colors(salmon, np.array([load_species("salmon").color]))[0])
    shark = load_species("shark")
    assert max(shark.color) <= 1.25 * min(shark.color)  # a brownish grey, not a yellow-brown


def test_a_species_file_with_a_bad_pattern_colour_names_the_field(tmp_path):
    from importlib import resources

    from cbil_taichi.errors import UserError

    text = resources.files("cbil_taichi.species").joinpath("tuna.toml").read_text()
    bad = tmp_path / "tuna.toml"
    bad.write_text(text.replace("back_color = [0.01, 0.02, 0.08]", "back_color = [0.01, 2.0, 0.08]"))
    with pytest.raises(UserError, match=r"\[rig\].*back_color = \[0.01, 2.0, 0.08\] must be three numbers"):
        load_species(bad)
    bad.write_text(text.replace("back_color = [0.01, 0.02, 0.08]", "back_color = 0.5"))
    with pytest.raises(UserError, match=r"\[rig\].*back_color = 0.5 must be three numbers"):
        load_species(bad)
    bad.write_text(text)
    assert build_rig(load_species(bad)).pattern.back_color == (0.01, 0.02, 0.08)  # TOML's list, as a tuple


def test_usd_and_gltf_carry_the_patterns(tmp_path):
    """One fish of each patterned species, exported to USD and glTF: both hold the rig's pattern colours, and
    the pattern shows in what each file holds."""
    from pxr import Usd, UsdGeom
    from test_gltf_export import Glb, body_node

    from cbil_taichi.exporters.gltf import write_school_glb
    from cbil_taichi.shot import animate_rig

    for name, check in PATTERNS.items():
        species = load_species(name)
        rig = build_rig(species)
        shot, cache = _one_fish_shot(name, tmp_path / f"{name}.usdc", with_cache=True)
        stage = Usd.Stage.Open(str(shot))
        (mesh,) = [p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]
        usd = np.asarray(UsdGeom.PrimvarsAPI(mesh).GetPrimvar("displayColor").Get())
        np.testing.assert_allclose(usd, rig_vertex_colors(rig, cache.colors)[0], atol=1e-6)
        check(rig, usd)
        write_school_glb(tmp_path / f"{name}.glb", cache, rig, animate_rig(rig, cache, species))
        glb = Glb(tmp_path / f"{name}.glb")
        prim = glb.doc["meshes"][glb.doc["nodes"][body_node(glb, 0)]["mesh"]]["primitives"][0]
        gltf = glb.array(prim["attributes"]["COLOR_0"])[:, :3]
        np.testing.assert_allclose(gltf, usd, atol=1e-4)
        check(rig, gltf)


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


def _one_fish_shot(species_name: str, path: Path, with_cache: bool = False):
    """A one-fish USD shot of a species at rest, in its own colour (and its AnimationCache if ``with_cache``)."""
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
    return (path, cache) if with_cache else path


@pytest.mark.blender
def test_cycles_renders_show_countershading_and_patterns(bpy_python, tmp_path):
    shots = [_one_fish_shot(s, tmp_path / f"{s}.usdc") for s in COUNTERSHADED + ("zebrafish", "angelfish")]
    proc = subprocess.run([str(bpy_python), str(CHECK), str(tmp_path / "renders"), *map(str, shots)],
                          capture_output=True, text=True, timeout=600)
    lines = [line for line in proc.stdout.splitlines() if line.startswith("LOOK_CHECK ")]
    assert proc.returncode == 0 and lines, (proc.stderr or proc.stdout)[-3000:]
    result = json.loads(lines[-1][len("LOOK_CHECK "):])
    for species in COUNTERSHADED:
        assert result[species]["belly_back"] >= 2.0, (species, result[species])
    # bands down the flank (4 stripes of about 2 pixels at 128 x 128; the angelfish's 8), where the tuna darkens once
    assert result["zebrafish"]["changes"] >= 4 and result["tuna"]["changes"] <= 2, result
    assert result["angelfish"]["changes"] >= 10, result["angelfish"]
    # the sardine's row of 5 spots along a row of pixels, where the other fish show at most 2 dark runs
    assert result["sardine"]["spots"] >= 4, result["sardine"]
    assert all(result[s]["spots"] <= 2 for s in ("tuna", "shark", "salmon")), result
    red, green, blue = result["tuna"]["back_rgb"]
    assert blue > 1.5 * red and blue > 1.3 * green, result["tuna"]  # a blue back, not a grey one


from test_blender_import import bpy_python  # noqa: E402,F401  (the session fixture)
