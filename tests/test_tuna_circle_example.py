"""The user's first command, run as a user runs it: examples/tuna_circle.py in a subprocess (the
acceptance shot and one bad input); the other shots and bad inputs run its ``main`` in this process."""

import os
import subprocess
import sys
from pathlib import Path

import inprocess
import numpy as np
import pytest
from pxr import Usd, UsdGeom, UsdSkel
from scipy.spatial import cKDTree

from cbil_taichi.config import CageConfig

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "tuna_circle.py"


def run_example(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.run([sys.executable, str(EXAMPLE), *args], capture_output=True, text=True,
                          timeout=300, cwd=cwd, env=env)


def run_in_process(*args: str) -> subprocess.CompletedProcess:
    return inprocess.run_example(EXAMPLE.name, *args)


@pytest.fixture(scope="module")
def shots(tmp_path_factory):
    """The issue's acceptance shot (37 fish, 3 s, seed 1), and 8 s shots from the training start
    (random positions, headings within 45 degrees) circling clockwise and counterclockwise."""
    base = tmp_path_factory.mktemp("shots")
    out = {}
    training = ["--seconds", "8", "--fps", "10", "--start", "training"]
    for name, extra in (("cw", ["--seconds", "3"]), ("cw_training", training),
                        ("ccw_training", [*training, "--ccw"])):
        path = base / name / "out" / "tuna.usda"  # "out" does not exist yet: it must be created
        run = run_example if name == "cw" else run_in_process
        proc = run("--out", str(path), "--fish", "37", "--seed", "1", *extra)
        assert proc.returncode == 0, proc.stderr
        out[name] = (path, proc)
    return out


def fish_tracks(stage) -> np.ndarray:
    """World positions [T, N, 3] of every SkelRoot, read from its animated transform."""
    roots = [p for p in stage.Traverse() if p.IsA(UsdSkel.Root)]
    start, end = int(stage.GetStartTimeCode()), int(stage.GetEndTimeCode())
    cache = UsdGeom.XformCache()
    tracks = np.zeros((end - start + 1, len(roots), 3))
    for t in range(start, end + 1):
        cache.SetTime(t)
        for i, root in enumerate(roots):
            tracks[t - start, i] = cache.GetLocalToWorldTransform(root).ExtractTranslation()
    return tracks


def test_prints_what_it_wrote(shots):
    path, proc = shots["cw"]
    assert str(path.resolve()) in proc.stdout
    assert "37 tuna" in proc.stdout and proc.stderr == ""


def test_stage_has_37_skinned_swimming_fish(shots):
    path, _ = shots["cw"]
    stage = Usd.Stage.Open(str(path))
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0 and UsdGeom.GetStageUpAxis(stage) == "Y"
    assert stage.GetTimeCodesPerSecond() == 30 and stage.GetFramesPerSecond() == 30
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (0, 89)
    roots = [p for p in stage.Traverse() if p.IsA(UsdSkel.Root)]
    assert len(roots) == 37
    skel_cache = UsdSkel.Cache()
    for root in roots:
        xf = UsdGeom.Xformable(root)
        assert xf.TransformMightBeTimeVarying()
        skel_cache.Populate(UsdSkel.Root(root), Usd.TraverseInstanceProxies())
        binding = skel_cache.ComputeSkelBindings(UsdSkel.Root(root), Usd.TraverseInstanceProxies())
        assert len(binding) == 1
        anim = skel_cache.GetSkelQuery(binding[0].GetSkeleton()).GetAnimQuery()
        prim = UsdSkel.Animation(anim.GetPrim())
        counts = {a: prim.GetPrim().GetAttribute(a).GetNumTimeSamples() for a in ("translations", "rotations", "scales")}
        assert counts == {"translations": 0, "rotations": 90, "scales": 0}  # the swim cycle turns joints only
        assert len(prim.GetPrim().GetAttribute("translations").Get()) == len(prim.GetPrim().GetAttribute("rotations").Get(0))


def test_usd_validation_reports_no_errors(shots):
    from test_usd_export import validation_errors

    path, _ = shots["cw"]
    assert validation_errors(Usd.Stage.Open(str(path))) == []


def test_tail_moves_more_than_head(shots):
    path, _ = shots["cw"]
    stage = Usd.Stage.Open(str(path))
    root = next(p for p in stage.Traverse() if p.IsA(UsdSkel.Root))
    cache = UsdSkel.Cache()
    cache.Populate(UsdSkel.Root(root), Usd.TraverseInstanceProxies())
    binding = cache.ComputeSkelBindings(UsdSkel.Root(root), Usd.TraverseInstanceProxies())[0]
    skel_query = cache.GetSkelQuery(binding.GetSkeleton())
    target = binding.GetSkinningTargets()[0]
    rest = np.array(UsdGeom.Mesh(target.GetPrim()).GetPointsAttr().Get())
    head, tail = rest[:, 0] > 0.4, rest[:, 0] < -0.4
    moved = []
    for t in (10, 13):
        xforms = skel_query.ComputeSkinningTransforms(t)
        points = target.GetPrim().GetAttribute("points").Get()
        target.ComputeSkinnedPoints(xforms, points, t)
        moved.append(np.array(points))
    delta = np.linalg.norm(moved[1] - moved[0], axis=1)
    assert delta[tail].mean() > 3 * delta[head].mean() > 0


@pytest.mark.parametrize("name,direction", [("cw_training", "clockwise"), ("ccw_training", "counterclockwise")])
def test_fish_circle_in_the_commanded_direction_from_the_training_start(shots, name, direction):
    """From the training start zero actions leave about half the fish going each way (see
    test_circling_check.py); the shipped prior turns them in within about 3 s."""
    from cbil_taichi.behaviour.checks import circling_fraction

    path, _ = shots[name]
    p = fish_tracks(Usd.Stage.Open(str(path)))
    fraction = circling_fraction(p, 10.0, direction)
    assert fraction >= 0.9, f"only {fraction:.0%} of the fish circle {direction} in the last 5 s"


@pytest.mark.parametrize("name", ["cw", "cw_training", "ccw_training"])
def test_fish_stay_inside_the_cage_apart(shots, name):
    path, _ = shots[name]
    p = fish_tracks(Usd.Stage.Open(str(path)))
    cage = CageConfig()
    assert np.all(np.hypot(p[..., 0], p[..., 2]) < cage.radius)
    assert np.all((p[..., 1] < 0) & (p[..., 1] > -cage.depth))
    nearest = min(cKDTree(frame).query(frame, k=2)[0][:, 1].min() for frame in p)
    assert nearest > 0.25 * 1.3, f"two fish centres {nearest:.2f} m apart"  # 0.25 BL of the largest tuna


def test_same_seed_same_file_other_seed_other_file(shots, tmp_path):
    path, _ = shots["cw"]
    again, other = tmp_path / "again.usda", tmp_path / "other.usda"
    for out, seed in ((again, "1"), (other, "2")):
        proc = run_in_process("--out", str(out), "--fish", "37", "--seconds", "3", "--seed", seed)
        assert proc.returncode == 0, proc.stderr

    def body(p: Path) -> bytes:  # the rig file name differs with the shot's name; compare the rest
        return p.read_bytes().replace(p.stem.encode(), b"SHOT")

    shot_text = path.read_bytes().replace(b"tuna_tuna_rig", b"SHOT_tuna_rig")
    assert body(again) == shot_text
    assert body(other) != shot_text
    assert (tmp_path / "again_tuna_rig.usda").read_bytes() == (path.parent / "tuna_tuna_rig.usda").read_bytes()


BAD_INPUTS = [
    (["--fish", "0"], "--fish"),
    (["--fish", "-5"], "--fish"),
    (["--fish", "abc"], "--fish"),
    (["--seconds", "0"], "--seconds"),
    (["--out", "/proc/cbil-no-such/tuna.usda"], "cannot write"),
    (["--out", "/proc/tuna.usda"], "cannot write"),
    (["--out", "{tmp}/x.txt"], "extension"),
    (["--species", "marlin"], "unknown species"),
    (["--species", "{tmp}/slow.toml"], "min_speed"),
    (["--start", "circle"], "--start"),
]


@pytest.mark.parametrize("args,needle", BAD_INPUTS, ids=[" ".join(a) for a, _ in BAD_INPUTS])
def test_bad_input_is_one_line_exit_2_and_no_file(tmp_path, args, needle):
    (tmp_path / "slow.toml").write_text('name = "slowfish"\nmin_speed = 2.0\nmax_speed = 1.5\n')
    out_dir = tmp_path / "shot"
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    full = (["--out", str(out_dir / "tuna.usda")] if "--out" not in args else []) + args
    before = set(tmp_path.rglob("*"))
    run = run_example if args == BAD_INPUTS[0][0] else run_in_process  # one through the real script
    proc = run(*full, "--seconds", "0.2", "--fish", "3") if args[0] not in ("--fish", "--seconds") else run(*full)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr
    assert set(tmp_path.rglob("*")) == before  # nothing written, not even the output folder


@pytest.mark.blender
def test_blender_imports_the_example_shot(shots, bpy_python):
    """Blender (PyPI bpy, own venv) imports the 37-fish shot as 37 deforming skinned fish."""
    from test_blender_import import _blender_summary

    path, _ = shots["cw"]
    summary = _blender_summary(bpy_python, path, 0, 11)  # 11 frames: not a whole number of tail beats
    assert summary["num_armatures"] == 37 and summary["num_skinned_meshes"] == 37, summary
    assert summary["frame_start"] <= 0 and summary["frame_end"] >= 89, summary
    assert summary["max_local_displacement"] > 0.02, summary  # the swim cycle deforms the meshes


from test_blender_import import bpy_python  # noqa: E402,F401  (the session fixture that builds the bpy venv)
