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
