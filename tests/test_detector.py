"""The fish detector (issue 26): the isolation rule on hand-built tracks, the real-frame box of a known fish, the
COCO metrics against pycocotools, `cbil detect` end to end with a tiny model, `cbil train-detector --resume` after
a kill, and bad inputs (one line, exit code 2, nothing written)."""

from __future__ import annotations

import csv
import json
import math
import signal
import subprocess
import sys
import time

import cv2
import numpy as np
import pytest

from detector_data import draw_fish, write_dataset
from inprocess import ROOT, run_cbil

from cbil_taichi.detect.evaluate import evaluate
from cbil_taichi.detect.isolation import isolated_mask, min_run_frames
from cbil_taichi.detect.real_truth import fish_boxes, real_ground_truth

TINY = ["--batch", "2", "--crop", "64", "--width", "4", "--input-body-length", "14", "--threads", "1", "--quiet"]


# -- the isolation rule and the real ground truth ----------------------------------------------------------------


def _school(frames=60, fps=28.0, bl=58.0):
    """Three fish side by side 1 BL apart (px), all still."""
    tracks = np.zeros((frames, 3, 2))
    tracks[:, :, 0] = 300.0 + bl * np.arange(3)
    tracks[:, :, 1] = 200.0
    return tracks


def test_isolation_needs_four_body_lengths_for_a_second():
    bl, fps = 58.0, 28.0
    assert min_run_frames(fps) == 28 and min_run_frames(30.0) == 30 and min_run_frames(27.5) == 28
    tracks = _school()
    tracks[10:38, 2, 0] = 300 + 6 * bl   # 5 BL from its nearest neighbour for exactly 28 frames (1 s)
    tracks[45:72, 0, 0] = 300 - 5 * bl   # fish 0 far for 15 frames only (the clip ends): too short
    iso = isolated_mask(tracks, bl, fps)
    assert iso[10:38, 2].all() and not iso[:10, 2].any() and not iso[38:, 2].any()
    assert not iso[:, 0].any() and not iso[:, 1].any()
    tracks[20:38, 2, 0] = 300 + 4 * bl   # back within 3 BL of fish 1 after 10 frames: too short
    assert not isolated_mask(tracks, bl, fps)[:, 2].any()
    # exactly 4 BL is not "farther than 4 BL"; a missing frame ends a run
    tracks = _school(frames=50)
    tracks[:, 2, 0] = 300 + bl + 4 * bl
    assert not isolated_mask(tracks, bl, fps)[:, 2].any()
    tracks[:, 2, 0] += 1.0
    assert isolated_mask(tracks, bl, fps)[:, 2].all()
    tracks[30, 2] = np.nan
    iso = isolated_mask(tracks, bl, fps)
    assert iso[:30, 2].all() and not iso[30:, 2].any()   # 30 frames before the gap, only 19 after it


def test_isolation_after_a_gap_counts_again():
    bl, fps = 58.0, 28.0
    tracks = _school(frames=70)
    tracks[:, 2, 0] = 300 + 8 * bl
    tracks[30, 2] = np.nan
    iso = isolated_mask(tracks, bl, fps)
    assert iso[:30, 2].all() and not iso[30, 2] and iso[31:, 2].all()   # 30 and 39 frames: both >= 28
    tracks[30, 1] = np.nan   # a neighbour that is not tracked is unknown, not near: fish 2 stays isolated
    assert isolated_mask(tracks, bl, fps)[29:32, 2].tolist() == [True, False, True]


def test_real_box_of_a_known_fish():
    bl, fps = 58.0, 28.0
    t = np.arange(20) / fps
    tracks = np.zeros((20, 2, 2))
    tracks[:, 0] = np.stack([300 + 2 * bl * t, np.full(20, 200.0)], 1)       # swims along +x at 2 BL/s
    d = 2 * bl * t / math.sqrt(2)
    tracks[:, 1] = np.stack([600 + d, 400 + d], 1)                          # swims down-right at 45 degrees
    boxes = fish_boxes(tracks, fps, bl, (1160, 938))
    width, behind = 0.155 * bl, 0.11 * bl
    x, y = tracks[10, 0]
    assert np.allclose(boxes[10, 0], [x - behind - bl / 2, y - width / 2, bl, width], atol=1.0)
    half = math.hypot(bl / 2 * math.cos(math.pi / 4), width / 2 * math.sin(math.pi / 4))
    cx, cy = tracks[10, 1] - behind / math.sqrt(2)
    assert np.allclose(boxes[10, 1], [cx - half, cy - half, 2 * half, 2 * half], atol=1.0)
    # at the frame's edge the box is cut to the frame; a resting fish keeps the heading it had
    edge = np.array([[[5.0, 200.0]]] * 3)
    assert fish_boxes(edge, fps, bl, (1160, 938))[0, 0, 0] == 0.0
    gt = real_ground_truth(np.concatenate([tracks, np.full((1, 2, 2), np.nan)]), fps, bl, (1160, 938), every=10)
    assert [im["id"] for im in gt["images"]] == [0, 10] and gt["info"]["excluded_frames"] == [20]
    assert {a["category_id"] for a in gt["annotations"]} == {1}  # 300 px apart = 5 BL, but not for 1 s


def test_metrics_match_pycocotools_and_give_intervals():
    rng = np.random.default_rng(3)
    images = [{"id": i, "width": 200, "height": 200} for i in range(8)]
    anns, dets = [], []
    for i in range(8):
        for j in range(4):
            x, y, w, h = *rng.uniform(0, 150, 2), *rng.uniform(8, 40, 2)
            anns.append({"id": len(anns) + 1, "image_id": i, "category_id": 2 if j == 0 else 1, "bbox": [x, y, w, h],
                         "area": w * h, "iscrowd": 0})
            if rng.random() < 0.7:
                dets.append({"image_id": i, "category_id": 2 if j == 0 else 1, "score": float(rng.random()),
                             "bbox": [x + rng.normal(0, 2), y + rng.normal(0, 2), w, h]})
        dets.append({"image_id": i, "category_id": 1, "bbox": [150, 150, 10, 10], "score": 0.9})
    gt = {"images": images, "annotations": anns, "categories": [{"id": 1, "name": "normal"},
                                                                  {"id": 2, "name": "isolated"}]}
    r = evaluate(gt, dets, 0.0, bootstrap=200)
    assert r["mAP50"] == pytest.approx(r["pycocotools"]["mAP50"], abs=1e-12)
    assert r["mAP50_95"] == pytest.approx(r["pycocotools"]["mAP50_95"], abs=1e-12)
    assert r["instances"] == 32 and r["detections"] == len(dets)
    assert r["true_positives"] <= len(dets) - 8 and r["recall"] == pytest.approx(r["true_positives"] / 32)
    lo, hi = r["ci95"]["recall"]
    assert lo <= r["recall"] <= hi and hi - lo > 0
    iso = evaluate(gt, dets, 0.0, category="isolated", bootstrap=0)
    assert iso["instances"] == 8 and iso["detections"] == sum(d["category_id"] == 2 for d in dets)


def test_baseline_boxes_and_isolation_on_a_drawn_clip():
    from cbil_taichi.detect.baseline import clip_baseline, link_tracks
    from detector_data import fish_box

    bl = 29.0
    fish = [(60, 60, 0.0), (60, 95, 0.5), (230, 200, 1.2)]   # two close together, one 6 BL away
    clip = np.full((3, 260, 300), 185, np.uint8)
    for f in clip:
        f[:] = np.clip(185 + np.random.default_rng(0).normal(0, 2, f.shape), 0, 255)
        for x, y, a in fish:
            draw_fish(f, x, y, a, bl, 0.18 * bl)
    boxes, isolated = clip_baseline(clip, bl)
    assert len(boxes) == 3
    order = np.argsort(boxes[:, 1] + boxes[:, 0])
    for b, (x, y, a) in zip(boxes[order], fish):
        t = fish_box(x, y, a, bl, 0.18 * bl, 300, 260)
        ix = max(0.0, min(b[0] + b[2], t[0] + t[2]) - max(b[0], t[0]))
        iy = max(0.0, min(b[1] + b[3], t[1] + t[3]) - max(b[1], t[1]))
        iou = ix * iy / (b[2] * b[3] + t[2] * t[3] - ix * iy)
        assert iou > 0.5 and b[2] >= t[2] - 1 and b[3] >= t[3] - 1   # blur and closing fatten blobs a little
    assert isolated[order].tolist() == [False, False, True]
    tracks, ids = link_tracks([np.array([[0.0, 0.0], [50.0, 0.0]]), np.array([[52.0, 1.0], [1.0, 1.0]]),
                               np.array([[200.0, 0.0]])], max_link_px=10.0)
    assert tracks.shape == (3, 3, 2) and ids[1].tolist() == [1, 0] and ids[2].tolist() == [2]


def test_augmented_boxes_follow_the_fish_of_the_last_frame():
    from cbil_taichi.detect.dataset import Augment

    clip = np.full((3, 90, 120), 200, np.uint8)
    clip[:, 30:36, 50:80] = 40   # a 30 x 6 px "fish" at x 50, y 30, the same in every frame
    box = np.array([[50.0, 30.0, 30.0, 6.0]])
    aug = Augment(scale=1.0, crop=128, scale_jitter=0.0, photometric=False, camera_motion=8.0)
    moved = 0
    for seed in range(8):
        out, b, c = aug(clip, box, np.array([1]), np.random.default_rng(seed))
        ys, xs = np.nonzero(out[-1] < 0.5)
        assert len(b) == 1 and c.tolist() == [1]
        assert np.allclose(b[0], [xs.min(), ys.min(), xs.max() + 1 - xs.min(), ys.max() + 1 - ys.min()], atol=1.0)
        first = np.argwhere(out[0] < 0.5).mean(axis=0) - np.argwhere(out[-1] < 0.5).mean(axis=0)
        moved += np.hypot(*first) > 1.0   # the camera panned: the fish sits elsewhere in the first frame
    assert moved >= 4


# -- a tiny detector ------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A tiny dataset and a detector trained on it for 2 epochs (in process)."""
    root = tmp_path_factory.mktemp("det")
    ds = write_dataset(root / "ds")
    result = run_cbil("train-detector", "--data", ds, "--out", root / "run", "--epochs", "2", *TINY)
    assert result.returncode == 0, result.stderr
    return ds, root / "run"


def _video(path, frames=12, size=(96, 80)):
    from cbil_taichi.exporters.video import write_video

    imgs = []
    for t in range(frames):
        img = np.full((size[1], size[0]), 190, np.uint8)
        draw_fish(img, 20 + 2 * t, 30, 0.0, 14, 2.2)
        draw_fish(img, 70, 20 + 1.5 * t, math.pi / 2, 14, 2.2)
        imgs.append(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))
    write_video(path, imgs, 10.0, size)
    return path


def test_detect_a_short_clip_end_to_end(tiny, tmp_path):
    ds, run = tiny
    meta = json.loads((run / "detector.json").read_text())
    assert meta["config"]["classes"] == ["normal", "isolated"] and meta["config"]["frames"] == 3
    assert meta["train_body_length_px"] == 14.0 and meta["frame_interval_s"] == 0.1
    assert meta["training"]["epochs"] == 2 and "fish" in meta["validation"]
    video = _video(tmp_path / "clip.mp4")
    out, preview = tmp_path / "boxes.json", tmp_path / "preview.mp4"
    result = run_cbil("detect", video, "--detector", run / "detector.npz", "--out", out, "--preview", preview,
                      "--score", "0.0", "--every", "2", "--quiet")
    assert result.returncode == 0, result.stderr
    assert "frames/s" in result.stdout
    boxes = json.loads(out.read_text())
    assert boxes and {b["image_id"] for b in boxes} <= set(range(0, 12, 2))
    for b in boxes:
        x, y, w, h = b["bbox"]
        assert 0 <= x and 0 <= y and x + w <= 96 + 1e-6 and y + h <= 80 + 1e-6 and w >= 0 and h >= 0
        assert b["category"] in ("normal", "isolated") and b["category_id"] in (1, 2) and 0 <= b["score"] <= 1
    cap = cv2.VideoCapture(str(preview))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 6 and int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)) == 96
    # body-length rescaling changes the network's input; a folder of frames works as a sequence
    frames = tmp_path / "frames"
    frames.mkdir()
    for k, name in enumerate(sorted(p.name for p in (ds / "images" / "val").iterdir())[:3]):
        (frames / f"f{k}.png").write_bytes((ds / "images" / "val" / name).read_bytes())
    result = run_cbil("detect", frames, "--detector", run / "detector.npz", "--out", tmp_path / "f.json",
                      "--body-length-px", "28", "--score", "0.0", "--quiet")
    assert result.returncode == 0, result.stderr
    assert "network input 48x48 px" in result.stdout
    assert all("file_name" in b for b in json.loads((tmp_path / "f.json").read_text()))


def test_evaluate_detector_on_synthetic_clips(tiny, tmp_path):
    ds, run = tiny
    out = tmp_path / "eval.json"
    result = run_cbil("evaluate-detector", "--detector", run / "detector.npz", "--data", ds, "--baseline",
                      "--bootstrap", "20", "--out", out, "--table", tmp_path / "t.md", "--quiet")
    assert result.returncode == 0, result.stderr
    rows = json.loads(out.read_text())["rows"]
    assert [(r["method"], r["category"]) for r in rows] == [
        ("detector", "fish (any class)"), ("detector", "isolated"),
        ("background segmentation", "fish (any class)"), ("background segmentation", "isolated")]
    assert rows[0]["instances"] == 8 and rows[1]["instances"] == 1
    assert rows[2]["instances"] == 8 and rows[2]["detections"] > 0 and rows[2]["score_threshold"] == 1.0
    assert "| background segmentation |" in (tmp_path / "t.md").read_text()


def test_resume_continues_from_the_checkpoint_bit_for_bit(tiny, tmp_path):
    ds, _ = tiny
    from cbil_taichi.weights import read_weights

    a, b = tmp_path / "a", tmp_path / "b"
    assert run_cbil("train-detector", "--data", ds, "--out", a, "--epochs", "2", *TINY).returncode == 0
    assert run_cbil("train-detector", "--data", ds, "--out", b, "--epochs", "1", *TINY).returncode == 0
    resumed = run_cbil("train-detector", "--data", ds, "--out", b, "--epochs", "2", "--resume", *TINY)
    assert resumed.returncode == 0, resumed.stderr
    wa, _ = read_weights(a / "detector", format="cbil-detector", version=1, what="d", fix="")
    wb, _ = read_weights(b / "detector", format="cbil-detector", version=1, what="d", fix="")
    assert all(np.array_equal(wa[k], wb[k]) for k in wa)
    assert [r["epoch"] for r in csv.DictReader((b / "log.csv").open())] == ["1", "2"]
    # another setting is refused on resume; a finished run needs more epochs
    wider = [("96" if prev == "--crop" else v) for prev, v in zip([None] + TINY, TINY)]
    other = run_cbil("train-detector", "--data", ds, "--out", b, "--epochs", "3", "--resume", *wider)
    assert other.returncode == 2 and "differs in settings" in other.stderr
    again = run_cbil("train-detector", "--data", ds, "--out", b, "--epochs", "2", "--resume", *TINY)
    assert again.returncode == 2 and "larger --epochs" in again.stderr


def test_train_detector_resumes_after_a_kill(tiny, tmp_path):
    ds, _ = tiny
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "cbil_taichi.cli", "train-detector", "--data", str(ds), "--out", str(out),
           "--epochs", "1000", *TINY]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    saved = 0
    while time.time() < deadline:
        try:
            saved = json.loads((out / "checkpoint.json").read_text())["epoch"]
        except (OSError, ValueError, KeyError):
            saved = 0
        if saved >= 2:
            break
        if proc.poll() is not None:
            pytest.fail(f"training exited early: {proc.stderr.read()[-2000:]}")
        time.sleep(0.1)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    saved = json.loads((out / "checkpoint.json").read_text())["epoch"]
    rows = list(csv.DictReader((out / "log.csv").open()))
    assert saved >= 2 and len(rows) - saved in (0, 1)   # at most the epoch after the checkpoint is logged
    assert not (out / "detector.npz").exists()
    result = run_cbil("train-detector", "--data", ds, "--out", out, "--epochs", str(saved + 2), "--resume", *TINY)
    assert result.returncode == 0, result.stderr
    rows = list(csv.DictReader((out / "log.csv").open()))
    assert [int(r["epoch"]) for r in rows] == list(range(1, saved + 3))
    steps = [int(r["step"]) for r in rows]
    assert steps == [3 * e for e in range(1, saved + 3)]   # 6 clips, batch 2: 3 steps an epoch, none lost
    assert json.loads((out / "detector.json").read_text())["training"]["epochs"] == saved + 2


# -- bad inputs: one line, exit code 2, nothing written -------------------------------------------------------------


def _one_line_error(result, needle):
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and needle in lines[0], result.stderr


def test_training_refuses_bad_datasets(tmp_path):
    out = tmp_path / "run"
    empty = write_dataset(tmp_path / "empty", clips={"train": 1})
    for png in (empty / "images" / "train").iterdir():
        png.unlink()
    _one_line_error(run_cbil("train-detector", "--data", empty, "--out", out, *TINY), "no images")
    _one_line_error(run_cbil("train-detector", "--data", tmp_path / "nowhere", "--out", out, *TINY), "does not exist")
    ds = write_dataset(tmp_path / "ds", clips={"train": 2})
    path = ds / "annotations" / "train.json"
    good = json.loads(path.read_text())
    bad = json.loads(path.read_text())
    bad["annotations"][0]["image_id"] = 99
    path.write_text(json.dumps(bad))
    _one_line_error(run_cbil("train-detector", "--data", ds, "--out", out, *TINY), "do not match their images")
    bad = json.loads(json.dumps(good))
    bad["images"][0]["width"] = 200
    path.write_text(json.dumps(bad))
    _one_line_error(run_cbil("train-detector", "--data", ds, "--out", out, *TINY), "do not match their images")
    bad = json.loads(json.dumps(good))
    bad["annotations"][0]["bbox"] = [90, 90, 30, 30]
    path.write_text(json.dumps(bad))
    _one_line_error(run_cbil("train-detector", "--data", ds, "--out", out, *TINY), "not inside its 96x96 image")
    bad = json.loads(json.dumps(good))
    bad["annotations"][0]["category_id"] = 7
    path.write_text(json.dumps(bad))
    _one_line_error(run_cbil("train-detector", "--data", ds, "--out", out, *TINY), "not one of the declared")
    assert not out.exists()


def test_detection_refuses_bad_inputs(tiny, tmp_path):
    ds, run = tiny
    det = run / "detector.npz"
    out, preview = tmp_path / "boxes.json", tmp_path / "p.mp4"
    garbage = tmp_path / "broken.mp4"
    garbage.write_bytes(b"\x00\x00\x00\x18ftypmp42" + bytes(range(256)) * 8)
    _one_line_error(run_cbil("detect", garbage, "--detector", det, "--out", out, "--preview", preview, "--quiet"),
                    "broken.mp4")
    empty = tmp_path / "frames"
    empty.mkdir()
    _one_line_error(run_cbil("detect", empty, "--detector", det, "--out", out, "--quiet"), "no images")
    video = _video(tmp_path / "clip.mp4")
    _one_line_error(run_cbil("detect", video, "--detector", det, "--out", out, "--classes", "normal,erratic"),
                    "erratic is not a class the detector was trained on")
    _one_line_error(run_cbil("detect", video, "--detector", tmp_path / "none.npz", "--out", out), "not found")
    assert not out.exists() and not preview.exists() and not (tmp_path / "p_frames").exists()
    # a dataset with a class the detector does not know
    other = write_dataset(tmp_path / "other", clips={"val": 2})
    path = other / "annotations" / "val.json"
    data = json.loads(path.read_text())
    data["categories"].append({"id": 4, "name": "erratic"})
    data["annotations"][0]["category_id"] = 4
    path.write_text(json.dumps(data))
    _one_line_error(run_cbil("evaluate-detector", "--detector", det, "--data", other, "--out", tmp_path / "e.json"),
                    "erratic that the detector was not trained on")
    assert not (tmp_path / "e.json").exists()


def test_real_frames_of_test_b(shared_data, tmp_path, tiny):
    """The real ground truth of test_B: 8 fish a frame in 46 of its 51 tenth frames, no fish isolated by the rule."""
    from cbil_taichi.video.tracks import load_tracks

    tracks = load_tracks(shared_data / "idtrackerai_zebrafish8" / "test_trajectories_idtrackerai.npy")
    gt = real_ground_truth(tracks.positions, tracks.fps, 58.0, (1160, 938), every=10)
    assert len(gt["images"]) == 46 and len(gt["annotations"]) == 46 * 8
    assert gt["info"]["excluded_frames"] == [0, 230, 240, 250, 260]
    assert gt["info"]["isolated_fish_frames"] == 0
    for a in gt["annotations"]:
        x, y, w, h = a["bbox"]
        assert 8.5 < w <= 58.5 and 8.5 < h <= 58.5 and (66 < w + h < 84 or min(x, y) == 0)


def test_shipped_detector_is_small_and_loads():
    from cbil_taichi.detect.model import load_detector, resolve_detector, shipped_detectors

    if "zebrafish_tank" not in shipped_detectors():
        pytest.skip("no shipped detector in this checkout")
    path = resolve_detector("zebrafish_tank")
    assert path.stat().st_size < 2_000_000
    d = load_detector(path)
    assert d.config.classes[0] == "normal" and d.meta["dataset"]["info"]["scene"] == "zebrafish_tank"
    assert (ROOT / "cbil_taichi" / "detectors" / "zebrafish_tank.json").is_file()
