"""Track references: splits by whole files or contiguous blocks, identity by content, no piece across files,
and held-out files refused for training."""

import shutil

import numpy as np
import pytest

from cbil_taichi.errors import UserError
from cbil_taichi.video.scene import scene_from_mapping
from cbil_taichi.video.track_reference import check_training_files, load_track_reference, parse_block


def write_tracks(path, frames=300, fish=5, seed=0, gap_at=None):
    rng = np.random.default_rng(seed)
    pos = 200 + np.cumsum(rng.normal(0, 1.0, (frames, fish, 2)), axis=0)
    if gap_at is not None:
        pos[gap_at:gap_at + 40, 0] = np.nan          # 40 frames lost: longer than max_gap_s at 30 fps
    header = "\t".join(f"{c}{i}" for i in range(1, fish + 1) for c in ("X", "Y", "ProbId")) + "\n"
    rows = ["\t".join(f"{v:.3f}" if np.isfinite(v) else "NaN" for xy in row for v in (*xy, 1.0)) for row in pos]
    path.write_text(header + "\n".join(rows) + "\n")
    return path


def scene(**splits):
    return scene_from_mapping({"scene": {"name": "t", "species": "zebrafish", "fish": 5, "frame_size": [500, 400],
                                         "tank_px": [10.0, 10.0, 490.0, 390.0], "body_length_px": 45.0,
                                         "fps": 30.0, **splits}, "cage": {"shape": "box", "depth": 0.06}})


def test_blocks_and_whole_files(tmp_path):
    a = write_tracks(tmp_path / "a.txt", gap_at=150)
    b = write_tracks(tmp_path / "b.txt", seed=1)
    s = scene(train=["a.txt[0:200]"], test=["a.txt[200:300]"], validation=["b.txt"])
    assert parse_block("a.txt[0:200]") == ("a.txt", 0, 200) and parse_block("b.txt") == ("b.txt", 0, None)
    train = load_track_reference([a, b], s, splits=("train",))
    assert {p.file for p in train} == {"a.txt"} and {p.split for p in train} == {"train"}
    # the 40-frame gap at 150 splits the training block in two; no piece leaves its block or its file
    assert [(p.tracks.start_frame, p.tracks.num_frames) for p in train] == [(0, 150), (190, 10)]
    held = load_track_reference([a, b], s, splits=("validation", "test"), min_frames=20)
    assert sorted((p.file, p.split, p.tracks.start_frame) for p in held) == [("a.txt", "test", 200),
                                                                          ("b.txt", "validation", 0)]
    every = load_track_reference([a, b, a], s)                  # a file given twice counts once
    assert sum(p.tracks.num_frames for p in every) == 150 + 10 + 100 + 300


def test_held_out_files_never_reach_training(tmp_path):
    write_tracks(tmp_path / "a.txt")
    b = write_tracks(tmp_path / "b.txt", seed=1)
    s = scene(train=["a.txt"], test=["b.txt"])
    check_training_files([tmp_path / "a.txt"], s)
    with pytest.raises(UserError, match="test file"):
        check_training_files([b], s)
    renamed = tmp_path / "copy_of_b.txt"                        # a copy under another name is still b
    shutil.copy(b, renamed)
    with pytest.raises(UserError, match="test file"):
        check_training_files([renamed], s)
    for overlapping in (dict(train=["a.txt"], test=["a.txt"]), dict(train=["a.txt[0:200]"], test=["a.txt[150:]"])):
        with pytest.raises(UserError, match="in two splits"):
            scene(**overlapping)


def test_latent_cache_hits_and_misses(tmp_path, monkeypatch):
    from cbil_taichi.mvae.checkpoint import load_frozen_mvae
    from cbil_taichi.learn.track_transitions import cache_dir, piece_transitions

    monkeypatch.setenv("CBIL_CACHE_DIR", str(tmp_path / "cache"))
    a = write_tracks(tmp_path / "a.txt", frames=120)
    s = scene(train=["a.txt"], symmetry="mirror")
    piece = load_track_reference([a], s)[0]
    mvae, _ = load_frozen_mvae(None)
    first, hit = piece_transitions(piece, s, mvae, "mvae-1")
    assert not hit and first.shape == (((120 - 20) // 10 + 1) * 4, 200)   # 11 starts x 4 mirror copies
    again, hit = piece_transitions(piece, s, mvae, "mvae-1")
    assert hit and np.array_equal(again, first)
    assert not piece_transitions(piece, s, mvae, "mvae-2")[1]          # another MVAE
    import dataclasses

    gliding = dataclasses.replace(s, cage=dataclasses.replace(s.cage, glancing_deg=30.0))
    assert piece_transitions(piece, gliding, mvae, "mvae-1")[1]        # a training rule draws no other frame
    b = write_tracks(tmp_path / "b.txt", frames=120, seed=5)           # another file
    other = load_track_reference([b], scene(train=["b.txt"], symmetry="mirror"))[0]
    assert not piece_transitions(other, s, mvae, "mvae-1")[1]
    assert len(list(cache_dir().glob("*.npz"))) == 3
