"""`cbil synth`: the box of a fish at a known pose, labels that round-trip through pycocotools and YOLO text, the
same bytes from the same seed, one-line errors on bad input with nothing written, and the command end to end."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from cbil_taichi.errors import UserError
from cbil_taichi.synth.spec import CATEGORIES, SynthSpec, parse_abnormal

from inprocess import run_cbil

TINY = ["--images", "3", "--fish", "4", "--size", "160", "130", "--frames", "2", "--clips-per-school", "1",
        "--controller", "boids", "--val", "0.34", "--quiet"]


def _hashes(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory):
    """A tiny dataset made twice with one seed, each from its own working folder (the same command line)."""
    import os

    folders = []
    for name in ("a", "b"):
        cwd = tmp_path_factory.mktemp(name)
        here = os.getcwd()
        os.chdir(cwd)
        try:
            result = run_cbil("synth", "--out", "ds", "--seed", "3", *TINY)
        finally:
            os.chdir(here)
        assert result.returncode == 0, result.stderr
        folders.append(cwd / "ds")
    return folders


def test_the_command_writes_the_contract_files_that_pycocotools_loads(tiny_dataset):
    from cbil_taichi.synth.labels import decode_mask, load_coco, read_yolo

    ds = tiny_dataset[0]
    for name in ("card.json", "card.md", "contact_sheet.png", "annotations/train.json", "annotations/val.json"):
        assert (ds / name).is_file(), name
    card = json.loads((ds / "card.json").read_text())
    assert card["clips"] == {"train": 2, "val": 1} and card["scene"] == "zebrafish_tank"
    declared = {c["id"] for c in CATEGORIES}
    seen = 0
    for split in ("train", "val"):
        coco = load_coco(ds / "annotations" / f"{split}.json")
        info = coco.dataset["info"]
        assert info["frames"] == 2 and info["frame_interval_s"] == pytest.approx(0.2) and info["seed"] == 3
        assert [c["name"] for c in coco.dataset["categories"]] == ["normal", "isolated", "lethargic", "erratic"]
        for image in coco.dataset["images"]:
            assert image["clip_files"][-1] == image["file_name"] and len(image["clip_files"]) == 2
            for name in image["clip_files"]:
                assert (ds / "images" / split / name).is_file()
            anns = coco.loadAnns(coco.getAnnIds(imgIds=image["id"]))
            yolo = read_yolo(ds / "labels" / split / (image["file_name"].rsplit("_", 1)[0] + ".txt"),
                             image["width"], image["height"])
            assert [c for c, _ in yolo] == [a["category_id"] for a in anns]
            for a, (_, box) in zip(anns, yolo):
                x, y, w, h = a["bbox"]
                assert 0 <= x and 0 <= y and x + w <= image["width"] and y + h <= image["height"] and w > 0 < h
                assert a["category_id"] in declared and 0.0 <= a["occlusion"] <= 1.0
                assert np.allclose(box, a["bbox"], atol=0.01)  # YOLO text keeps 6 decimals of the image size
                mask = decode_mask(a["segmentation"])
                assert mask.shape == (image["height"], image["width"]) and mask.sum() == a["area"] > 0
                assert coco.annToMask(a).sum() == a["area"]
                seen += 1
    assert seen > 0


def test_the_same_seed_gives_the_same_bytes(tiny_dataset):
    a, b = (_hashes(f) for f in tiny_dataset)
    assert a == b and len(a) > 10


@pytest.mark.parametrize("args,message", [
    (["--images", "0"], "at least one image"),
    (["--abnormal", "isolated=1.5"], r"in \[0, 1\]"),
    (["--abnormal", "isolated=-0.1"], r"in \[0, 1\]"),
    (["--abnormal", "sleepy=0.1"], "unknown behaviour 'sleepy'"),
    (["--abnormal", "isolated=0.6,erratic=0.6"], "sum to"),
    (["--scene", "no_such_tank"], "unknown scene"),
    (["--species", "no_such_fish"], "no_such_fish"),
    (["--scene", "zebrafish_tank", "--species", "tuna"], "exclude each other"),
    (["--size", "10", "10"], "--size 10 10"),
    (["--size", "40", "40"], "would be"),
])
def test_bad_input_is_one_line_exit_2_and_nothing_written(tmp_path, args, message):
    import re

    out = tmp_path / "sub" / "ds"
    base = ["--images", "2", "--quiet"]
    result = run_cbil("synth", "--out", str(out), *base, *args)
    assert result.returncode == 2, result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and re.search(message, lines[0]), result.stderr
    assert not (tmp_path / "sub").exists()


def test_a_full_out_folder_is_refused_unless_overwrite(tmp_path):
    out = tmp_path / "ds"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    result = run_cbil("synth", "--out", str(out), "--images", "2", "--quiet")
    assert result.returncode == 2 and "not empty" in result.stderr
    assert (out / "keep.txt").read_text() == "mine" and len(list(tmp_path.iterdir())) == 1


def test_parse_abnormal():
    assert parse_abnormal("isolated=0.1,lethargic=0.05") == {"isolated": 0.1, "lethargic": 0.05}
    assert parse_abnormal("none") == {} and parse_abnormal("") == {}
    with pytest.raises(UserError, match="twice"):
        parse_abnormal("erratic=0.1,erratic=0.2")
    with pytest.raises(UserError, match="unknown behaviour"):
        SynthSpec(out=Path("x"), images=1, abnormal={"surface": 0.1})


@pytest.mark.parametrize("yaw", [0.0, -np.pi / 2, 0.6])
def test_a_straight_fish_at_a_known_pose_gives_its_analytic_box(yaw):
    from cbil_taichi.render.body import build_body_model
    from cbil_taichi.render.cameras import TopDownCamera
    from cbil_taichi.rigs.fish import HEAD_X, FishRigParams
    from cbil_taichi.sim.orientation import forward_from_angles_np, quat_from_angles_np
    from cbil_taichi.synth.render import FishRenderer, label_fish

    rig = FishRigParams(width_ratio=0.16)
    camera = TopDownCamera(center=(0.1, -0.05), extent_x=0.8, extent_z=0.6, width=200, height=150)  # 250 px/m
    bl, pos = 0.12, np.array([0.137, -0.2, -0.0313])  # a 30 px fish off the pixel grid
    renderer = FishRenderer(camera, 30.0, rig, batch=4)
    q = quat_from_angles_np(np.array([yaw]), np.zeros(1))
    crops = renderer.draw(pos[None], q, [bl], amplitudes=0.0)
    (label,) = label_fish(crops, (camera.height, camera.width))
    # the body seen from above: the ellipsoid chain from its rear end to the snout (the tail fin is edge-on),
    # as wide as its widest ellipsoid; each ellipse's extent along image x and y in closed form
    model = build_body_model(rig=rig)
    fwd = forward_from_angles_np(np.array([yaw]), np.zeros(1))[0][[0, 2]]
    side = np.array([-fwd[1], fwd[0]])
    centres = pos[[0, 2]] + model.x[:, None] * bl * fwd
    a, c = model.semi[:, 0] * bl, model.semi[:, 2] * bl
    half = np.sqrt((a[:, None] * fwd) ** 2 + (c[:, None] * side) ** 2)  # [K, (x, z)]
    lo, hi = (centres - half).min(axis=0), (centres + half).max(axis=0)
    (u0, v0), _ = camera.project([lo[0], 0.0, lo[1]])
    (u1, v1), _ = camera.project([hi[0], 0.0, hi[1]])
    x, y, w, h = label.bbox
    assert np.allclose([x, y, x + w, y + h], [u0, v0, u1, v1], atol=1.0), (label.bbox, (u0, v0, u1, v1))
    assert model.x[0] + model.semi[0, 0] == pytest.approx(HEAD_X) and label.occlusion == 0.0


def test_the_fish_above_hides_the_one_below():
    from cbil_taichi.render.cameras import TopDownCamera
    from cbil_taichi.rigs.fish import FishRigParams
    from cbil_taichi.sim.orientation import quat_from_angles_np
    from cbil_taichi.synth.render import FishRenderer, label_fish

    camera = TopDownCamera(center=(0.0, 0.0), extent_x=0.4, extent_z=0.4, width=100, height=100)
    renderer = FishRenderer(camera, 30.0, FishRigParams(), batch=4)
    positions = np.array([[0.0, -0.10, 0.0], [0.0, -0.05, 0.0], [0.3, -0.2, 0.3]])  # the second is higher
    q = quat_from_angles_np(np.array([0.0, np.pi / 2, 0.0]), np.zeros(3))  # crossing at right angles
    labels = label_fish(renderer.draw(positions, q, [0.1, 0.1, 0.1], amplitudes=0.0), (100, 100))
    assert [lab.index for lab in labels] == [0, 1]  # the third fish is outside the image
    below, above = labels
    assert above.occlusion == 0.0 and 0.05 < below.occlusion < 0.5
    assert not (below.visible & above.visible).any()
    assert below.visible.sum() == pytest.approx(below.body_area * (1 - below.occlusion), abs=1)


def test_each_school_isolates_its_own_fish():
    """Two schools side by side in one School: an isolated fish moves away from its own group's centre."""
    from cbil_taichi.behaviour.abnormal import AbnormalFish
    from cbil_taichi.config import CageConfig, SimConfig, load_species
    from cbil_taichi.sim.school import School

    n = 6
    school = School(load_species("tuna"), CageConfig(), SimConfig(num_agents=n, num_envs=2, seed=1))
    rng = np.random.default_rng(0)
    positions = np.concatenate([np.column_stack([rng.uniform(-0.5, 0.5, n) + dx, np.full(n, -4.0),
                                              rng.uniform(-0.5, 0.5, n)]) for dx in (-1.0, 1.0)])
    school.set_state(positions, yaw=np.zeros(2 * n), pitch=np.zeros(2 * n), speeds=np.full(2 * n, 1.0))
    rule = AbnormalFish("isolated", [0, n], distance_bl=1.5)
    rule.bind(school)
    rule.apply(school, np.zeros((2 * n, 3), np.float32), 0.0)
    moved = school.pos.to_numpy()
    for env, fish in ((0, 0), (1, n)):
        others = positions[env * n + 1:(env + 1) * n]
        centre = others.mean(axis=0)
        before = np.linalg.norm((positions[fish] - centre)[[0, 2]])
        after = np.linalg.norm((moved[fish] - centre)[[0, 2]])
        assert after == pytest.approx(before + 1.5, abs=1e-3)  # 1.5 BL of a 1 m tuna, away from its own group


def test_atomic_folder_replaces_only_when_told_and_leaves_nothing_on_failure(tmp_path):
    from cbil_taichi.atomic import atomic_folder

    target = tmp_path / "ds"
    with atomic_folder(target) as folder:
        (folder / "a.txt").write_text("one")
    assert (target / "a.txt").read_text() == "one"
    with pytest.raises(RuntimeError):
        with atomic_folder(target, overwrite=True) as folder:
            (folder / "b.txt").write_text("half")
            raise RuntimeError("stopped")
    with pytest.raises(FileExistsError):
        with atomic_folder(target) as folder:
            (folder / "c.txt").write_text("two")
    assert sorted(p.name for p in target.iterdir()) == ["a.txt"]
    with atomic_folder(target, overwrite=True) as folder:
        (folder / "d.txt").write_text("three")
    assert sorted(p.name for p in target.iterdir()) == ["d.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]  # no temporary folder left beside it


def test_set_rig_redraws_the_body_without_a_new_renderer():
    from cbil_taichi.render.body import build_body_model
    from cbil_taichi.render.cameras import TopDownCamera
    from cbil_taichi.rigs.fish import FishRigParams
    from cbil_taichi.synth.render import FishRenderer, label_fish

    camera = TopDownCamera(center=(0.0, 0.0), extent_x=0.4, extent_z=0.4, width=100, height=100)
    renderer = FishRenderer(camera, 30.0, FishRigParams(width_ratio=0.12), batch=4)
    kernel_owner = renderer.renderer
    heights = []
    for width in (0.12, 0.24):
        rig = FishRigParams(width_ratio=width)
        renderer.set_rig(rig)
        (label,) = label_fish(renderer.draw([[0.0, -0.1, 0.002]], [[1.0, 0.0, 0.0, 0.0]], [0.1], amplitudes=0.0),
                              (100, 100))
        half = build_body_model(rig=rig).semi[:, 2].max() * 0.1 * 250  # px at 250 px/m, about row 50.5
        assert np.allclose([label.bbox[1], label.bbox[1] + label.bbox[3]], [50.5 - half, 50.5 + half], atol=1.0)
        heights.append(label.bbox[3])
    assert heights[1] > 1.6 * heights[0] and renderer.renderer is kernel_owner
