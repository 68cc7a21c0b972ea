"""The Blender add-on, installed from `cbil blender-addon`'s zip into Blender 5.0.1 (the PyPI bpy, headless):
Simulate, Import shot (glTF, and USD again, replacing its first import), Cancel, the panel's draw code.

One bpy process runs every check (tests/blender_addon_check.py); it uses the bpy venv of
tests/test_blender_import.py (built on first use, or the test skips with the reason).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from inprocess import run_cbil

if str(Path(__file__).parent) not in sys.path:
    sys.path.insert(0, str(Path(__file__).parent))
from test_blender_import import bpy_python  # noqa: E402,F401  (the session fixture)

CHECK = Path(__file__).with_name("blender_addon_check.py")


def test_the_addon_zip_is_an_extension_and_the_same_bytes_every_time(tmp_path):
    a, b = tmp_path / "a.zip", tmp_path / "b.zip"
    assert run_cbil("blender-addon", "--out", str(a)).returncode == 0
    assert run_cbil("blender-addon", "--out", str(b)).returncode == 0
    assert a.read_bytes() == b.read_bytes()
    with zipfile.ZipFile(a) as zf:
        assert sorted(zf.namelist()) == ["cbil_taichi_blender/__init__.py", "cbil_taichi_blender/blender_manifest.toml"]
        manifest = zf.read("cbil_taichi_blender/blender_manifest.toml").decode()
    assert 'id = "cbil_taichi_blender"' in manifest and 'version = "0.1.0"' in manifest and "{version}" not in manifest
    res = run_cbil("blender-addon", "--out", str(tmp_path / "addon.txt"))
    assert res.returncode == 2 and res.stderr.count("\n") == 1


def test_cbil_info_reads_a_shots_timing_units_and_fish(tmp_path):
    shot = tmp_path / "s.usda"
    assert run_cbil("simulate", "--task", "alignment", "--fish", "3", "--seconds", "0.5", "--fps", "24", "--out",
                    str(shot), "--quiet").returncode == 0
    info = json.loads(run_cbil("info", str(shot), "--json").stdout)
    assert (info["fps"], info["first_frame"], info["last_frame"], info["fish"]) == (24.0, 0, 11, 3)
    assert info["species"] == "tuna" and info["up_axis"] == "Y" and info["meters_per_unit"] == 1.0
    assert info["rig_assets"] == [str((tmp_path / "s_tuna_rig.usda").resolve())]
    for bad in (tmp_path / "none.usdc", tmp_path / "s_tuna_rig.txt"):
        res = run_cbil("info", str(bad))
        assert res.returncode == 2 and res.stderr.count("\n") == 1


@pytest.mark.blender
def test_the_addon_simulates_imports_and_cancels_in_blender(bpy_python, tmp_path):
    addon = tmp_path / "addon.zip"
    assert run_cbil("blender-addon", "--out", str(addon)).returncode == 0
    glb = tmp_path / "g.glb"
    assert run_cbil("simulate", "--task", "circling", "--fish", "4", "--seconds", "1", "--fps", "24", "--out",
                    str(glb), "--quiet").returncode == 0
    cbil = Path(sys.executable).with_name("cbil")
    env = {**os.environ, "BLENDER_USER_RESOURCES": str(tmp_path / "blender_user")}  # not the user's own Blender
    proc = subprocess.run([str(bpy_python), str(CHECK), str(addon), str(cbil), str(tmp_path), str(glb)],
                          capture_output=True, text=True, timeout=600, env=env)
    lines = [line for line in proc.stdout.splitlines() if line.startswith("ADDON_CHECK ")]
    assert proc.returncode == 0 and lines, (proc.stderr or proc.stdout)[-3000:]
    out = json.loads(lines[-1][len("ADDON_CHECK "):])
    assert out["install"] == ["FINISHED"] and out["simulate"] == ["FINISHED"], out
    sim = out["sim"]
    assert len(sim["armatures"]) == 20 and sim["armatures"][0] == "tuna_0001_skel" and "tuna_0020_skel" in sim["armatures"]
    assert "tuna_0001_body" in sim["meshes"] and sim["moved"] > 0.1  # the fish swim over the frame range
    assert sim["props"]["cbil_shot"].endswith("sim.usdc") and sim["props"]["cbil_rig_assets"].endswith("sim_tuna_rig.usdc")
    assert out["timing"] == [30.0, 0, 59]  # 2 s at 30 fps: the shot's rate and range, not Blender's 24 / 1-250
    glb_fish = out["glb"]
    assert len(glb_fish["armatures"]) == 4 and glb_fish["armatures"][0].startswith("tuna_0001")
    assert out["glb_timing"] == [24.0, 0, 23]
    # importing sim.usdc again replaced its first import: two collections, 24 armatures in all
    assert out["import_again"] == ["FINISHED"] and out["collections"] == ["CBIL g.glb", "CBIL sim.usdc"]
    assert out["armatures_total"] == 24
    assert "missing.usdc does not exist" in out["import_missing"]  # reported in Blender in one line
    # the cancelled run stopped with the CLI's own line and left no file, whole or partial
    assert out["cancel_code"] == 130 and "interrupted" in out["cancel_error"] and out["long_files"] == []
    assert "operator:cbil.simulate" in out["panel"] and "prop:species" in out["panel"]
