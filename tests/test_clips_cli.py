"""`cbil clips`: bad input is a one-line error with exit code 2 and writes nothing."""

import pytest

from cbil_taichi.cli import main


@pytest.mark.parametrize("args,needle", [
    (["--video", "missing.avi"], "does not exist"),
    (["--tracks", "missing.npy"], "does not exist"),
    (["--sim-clips", "0"], "nothing to do"),
    (["--sim-clips", "-3"], "--sim-clips"),
])
def test_clips_bad_input(tmp_path, capsys, args, needle):
    out = tmp_path / "sub" / "clips.npz"
    assert main(["clips", "--out", str(out), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0]
    assert not out.parent.exists()  # not even the folder


def test_clips_rejects_a_non_npz_output(tmp_path, capsys):
    assert main(["clips", "--out", str(tmp_path / "clips.txt")]) == 2
    assert "extension" in capsys.readouterr().err


def _ring_tracks(path, frames=240, fps=15.0):
    """6 fish circling the ring scene's corridor (camera pixels about its centre), as idTracker writes them."""
    import numpy as np

    t = np.arange(frames) / fps
    cols = []
    for k in range(6):
        angle = 0.6 * t + k * np.pi / 3
        radius = 220.0 + 15.0 * np.sin(0.5 * t + k)
        cols += [530.1 + radius * np.cos(angle), 490.5 + radius * np.sin(angle), np.ones(frames)]
    header = "\t".join(f"{c}{k + 1}" for k in range(6) for c in ("X", "Y", "ProbId"))
    path.write_text(header + "\n" + "\n".join("\t".join(f"{v:.3f}" for v in row) for row in np.stack(cols, 1)) + "\n")
    return path


def test_scene_clips_draw_the_training_tracks_in_the_scene_at_each_speed(tmp_path):
    import numpy as np

    from cbil_taichi.video.clips import TEST, ClipSet

    tracks = _ring_tracks(tmp_path / "my_trial.txt")
    out = tmp_path / "clips.npz"
    from inprocess import run_cbil

    res = run_cbil("clips", "--out", str(out), "--scene", "zebrafish_ring", "--tracks", str(tracks), "--speeds",
                   "1,1.5", "--sim-clips", "0", "--scene-rules", "4", "--progress-json")
    assert res.returncode == 0, res.stderr
    import json

    done = [json.loads(line) for line in res.stderr.splitlines() if line.startswith("{")][-1]
    assert done["event"] == "stage_done" and done["done"] == done["total"] == 2 + 4  # 2 speeds, 4 rule schools
    clips = ClipSet.load(out)
    assert clips.clips.shape[1:] == (10, 64, 64)
    sources = set(clips.source.tolist())
    assert {"my_trial.txt@x1", "my_trial.txt@x1.5", "sim:boids@zebrafish_ring", "sim:random@zebrafish_ring"} <= sources
    x1, faster = clips.source == "my_trial.txt@x1", clips.source == "my_trial.txt@x1.5"
    assert x1.sum() > faster.sum() > 0  # 16 s of tracks: 480 frames at 30 fps as recorded, 320 played 1.5x
    # split by contiguous time: the test clips are the piece's last ones, never interleaved
    split = clips.split[x1]
    assert (split == TEST).any() and np.all(np.diff((split == TEST).astype(int)) >= 0)
    assert 0.001 < clips.clips[x1].mean() < 0.2  # fish drawn, and small


def test_scene_clips_refuse_held_out_files_and_bad_options(tmp_path, capsys):
    held = _ring_tracks(tmp_path / "trial_3_trajectories_nogaps.txt")  # a test trial of the ring scene, by name
    out = tmp_path / "clips.npz"
    for args, needle in ((["--scene", "zebrafish_ring", "--tracks", str(held)], "test file"),
                         (["--scene", "zebrafish_ring", "--size", "32", "--tracks", str(held)], "--size"),
                         (["--scene", "zebrafish_ring", "--speeds", "fast"], "--speeds"),
                         (["--scene-rules", "5"], "give --scene"),
                         (["--scene", "nowhere_tank", "--sim-clips", "1"], "nowhere_tank")):
        assert main(["clips", "--out", str(out), *args]) == 2, args
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and needle in err[0], (args, err)
        assert not out.exists()
