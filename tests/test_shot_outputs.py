"""--out picks the writer (.npz point cache), --preview .mp4 writes a video, impossible shots are refused."""

import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from cbil_taichi import cli
from cbil_taichi.cache import AnimationCache
from cbil_taichi.errors import UserError
from cbil_taichi.shot import ShotSettings, check_resources, estimate_shot

TINY = ["--fish", "6", "--seconds", "1", "--controller", "rules"]


def simulate(*args: str) -> int:
    return cli.main(["simulate", *args])


@pytest.fixture(scope="module")
def shot(tmp_path_factory):
    """One tiny shot written as a point cache with an mp4 preview, into a folder that does not exist yet."""
    base = tmp_path_factory.mktemp("shot") / "new"
    assert simulate("--out", str(base / "s.npz"), "--preview", str(base / "s.mp4"), "--fps", "24", *TINY) == 0
    return base


def test_npz_out_is_a_readable_point_cache(shot):
    cache = AnimationCache.load_npz(shot / "s.npz")
    assert cache.num_frames == 24 and cache.num_agents == 6 and cache.fps == 24
    assert cache.positions.shape == (24, 6, 3) and cache.orientations.shape == (24, 6, 4)
    assert cache.speeds.shape == (24, 6) and cache.colors.shape == (6, 3)
    assert np.allclose(np.linalg.norm(cache.orientations, axis=-1), 1, atol=1e-4)
    with np.load(shot / "s.npz") as raw:  # what a custom importer reads: plain arrays, no pickles
        assert {"positions", "orientations", "fps", "body_lengths"} <= set(raw.files)
        assert float(raw["fps"]) == 24
    assert not list(shot.glob("*.usd*"))  # no USD, no rig asset beside a point cache


def test_mp4_preview_is_h264_with_a_counter_and_readable_by_opencv(shot):
    import imageio_ffmpeg

    meta = next(imageio_ffmpeg.read_frames(str(shot / "s.mp4")))
    assert meta["codec"] == "h264" and meta["fps"] == pytest.approx(24)  # what browsers and players open
    video = cv2.VideoCapture(str(shot / "s.mp4"))
    assert video.isOpened()
    assert int(video.get(cv2.CAP_PROP_FRAME_WIDTH)) == 960 and int(video.get(cv2.CAP_PROP_FRAME_HEIGHT)) == 480
    assert video.get(cv2.CAP_PROP_FPS) == pytest.approx(24)
    frames = []
    while True:
        ok, frame = video.read()
        if not ok:
            break
        frames.append(frame)
    assert len(frames) == 24 and frames[0].shape == (480, 960, 3)
    assert np.abs(frames[-1].astype(int) - frames[0]).max() > 50  # the fish move
    corner = (slice(440, 480), slice(700, 960))  # the frame and time counter changes every frame
    assert all(np.abs(a[corner].astype(int) - b[corner]).max() > 50 for a, b in zip(frames[:3], frames[1:4]))


def test_a_preview_without_an_encoder_is_png_frames_said_in_one_line(tmp_path, monkeypatch, capsys):
    import sys

    from cbil_taichi.exporters import video

    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # import fails: no encoder
    frames = [np.full((4, 6, 3), k, np.uint8) for k in range(3)]
    result = video.write_video(tmp_path / "v.mp4", frames, 24.0, (6, 4))
    assert result.path == tmp_path / "v_frames" and result.fallback_reason
    assert sorted(p.name for p in result.path.iterdir()) == ["frame_00000.png", "frame_00001.png", "frame_00002.png"]
    assert not (tmp_path / "v.mp4").exists() and not list(tmp_path.glob("*.partial"))


def run_example(argv: list[str]) -> int:
    """examples/tuna_circle.py in this process, as its ``__main__`` runs it (one-line errors, exit codes)."""
    import importlib.util

    from cbil_taichi.cli_support import run_cli

    path = Path(__file__).resolve().parents[1] / "examples" / "tuna_circle.py"
    spec = importlib.util.spec_from_file_location("tuna_circle_example", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return run_cli(module.main, argv)


def test_instancing_through_the_example_writes_one_point_instancer(tmp_path):
    from pxr import Usd, UsdGeom

    out = tmp_path / "new" / "big.usdc"
    assert run_example(["--out", str(out), "--fish", "12", "--seconds", "1", "--fps", "24", "--controller", "rules",
                        "--instancing"]) == 0
    assert sorted(p.name for p in out.parent.iterdir()) == ["big.usdc"]  # one file: no rig asset
    stage = Usd.Stage.Open(str(out))
    inst = UsdGeom.PointInstancer(stage.GetPrimAtPath("/World/School"))
    assert inst and not any(p.GetTypeName() == "SkelRoot" for p in stage.Traverse())
    assert inst.GetPositionsAttr().GetTimeSamples() == list(range(24))
    assert len(inst.GetProtoIndicesAttr().Get(0)) == 12 and len(inst.GetVelocitiesAttr().Get(23)) == 12
    speeds = np.linalg.norm(np.asarray(inst.GetVelocitiesAttr().Get(12)), axis=1)
    assert np.all((speeds > 0.3) & (speeds < 3.0)), speeds  # tuna cruising, in m/s


def test_glb_through_the_example(tmp_path):
    from cbil_taichi.exporters.gltf import glb_json

    out = tmp_path / "tuna.glb"
    assert run_example(["--out", str(out), "--fish", "3", "--seconds", "0.5", "--controller", "rules"]) == 0
    gltf = glb_json(out)
    assert len(gltf["skins"]) == 3 and gltf["animations"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tuna.glb"]


def test_instancing_is_automatic_above_the_threshold_for_usd_only():
    from cbil_taichi.shot import INSTANCING_THRESHOLD, uses_instancing

    def settings(fish, out="x.usdc", instancing=None):
        return ShotSettings(out=Path(out), fish=fish, instancing=instancing)

    assert not uses_instancing(settings(INSTANCING_THRESHOLD))
    assert uses_instancing(settings(INSTANCING_THRESHOLD + 1)) and uses_instancing(settings(20_000, "x.usda"))
    assert not uses_instancing(settings(INSTANCING_THRESHOLD + 1, instancing=False))
    assert uses_instancing(settings(2, instancing=True))
    assert not uses_instancing(settings(20_000, "x.npz")) and not uses_instancing(settings(20_000, "x.glb"))


def test_instanced_estimate_is_smaller_and_big_schools_get_a_wider_cage():
    from cbil_taichi.config import CageConfig
    from cbil_taichi.shot import roomy_cage

    big = dict(out=Path("x.usdc"), fish=10_000, seconds=10)
    assert (estimate_shot(ShotSettings(**big, instancing=True)).memory_bytes
            < 0.3 * estimate_shot(ShotSettings(**big, instancing=False)).memory_bytes)
    assert roomy_cage(CageConfig(), 1000) == CageConfig()  # the paper's cage holds 1,018 fish at 1 per m^3
    wide = roomy_cage(CageConfig(), 10_000)
    assert wide.depth == CageConfig().depth and wide.width == pytest.approx(37.6, abs=0.1)
    assert np.pi * (wide.width / 2) ** 2 * wide.depth == pytest.approx(10_000)  # 1 fish per m^3


def test_instancing_flags_reach_the_settings(monkeypatch):
    from cbil_taichi.commands import simulate as simulate_command

    seen = []
    monkeypatch.setattr(simulate_command, "run_shot", lambda settings: seen.append(settings.instancing))
    for flag, expected in (([], None), (["--instancing"], True), (["--no-instancing"], False)):
        assert simulate("--out", "x.usdc", *flag) == 0
    assert seen == [None, True, False]


BAD = [
    (["--out", "{tmp}/out/x.abc"], "unknown extension"),
    (["--out", "{tmp}/out/x.npz", "--instancing"], "cannot hold instances"),
    (["--out", "{tmp}/out/x.glb", "--instancing"], "cannot hold instances"),
    (["--species", "jackdaw", "--instancing"], "instancing bakes fish swim poses"),
    (["--preview", "{tmp}/out/x.gif"], "unknown extension"),
    (["--preview", "/proc/cbil-no-such/x.mp4"], "cannot write"),
    (["--fish", "1000000000"], "memory"),
    (["--fps", "1e9"], "memory"),
    (["--seconds", "1e9"], "memory"),
]


@pytest.mark.parametrize("args,needle", BAD, ids=[" ".join(a) for a, _ in BAD])
def test_bad_input_is_one_line_exit_2_and_nothing_written(tmp_path, capsys, args, needle):
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    out = [] if "--out" in args else ["--out", str(tmp_path / "out" / "x.usda")]
    start = time.perf_counter()
    code = simulate(*out, *TINY, *args)  # cli.main turns a UserError into one line and exit code 2
    elapsed = time.perf_counter() - start
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err
    assert elapsed < 2.0
    assert list(tmp_path.iterdir()) == []


def test_estimate_names_the_numbers_and_the_time_limit():
    est = estimate_shot(ShotSettings(out=Path("x.npz"), fish=1, seconds=1e6))
    assert est.frames == 3e7 and est.memory_bytes < 16 * 2**30
    with pytest.raises(UserError, match=r"at least .* more than the 1 h limit"):
        check_resources(est, available=64 * 2**30, max_hours=1)
    check_resources(estimate_shot(ShotSettings(out=Path("x.usda"), fish=10000, seconds=10)),
                    available=8 * 2**30)  # the 10,000-fish shot fits a small machine


@pytest.mark.parametrize("args", [["--fish", "1000000000"], ["--fps", "1e9"], ["--seconds", "1e9"]])
def test_impossible_shots_are_refused_at_once_from_the_command_line(tmp_path, args):
    """As a user runs it: a fresh interpreter, refused before torch, Taichi or the rig are imported."""
    import subprocess
    import sys

    example = Path(__file__).resolve().parents[1] / "examples" / "tuna_circle.py"
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, str(example), "--out", str(tmp_path / "o" / "t.usdc"), *args],
                          capture_output=True, text=True, timeout=60)
    elapsed = time.perf_counter() - start
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "GB available" in proc.stderr and "frames" in proc.stderr
    assert elapsed < 2.0 and list(tmp_path.iterdir()) == []


def test_decision_period_reaches_the_learned_controller_and_bad_values_exit_2(tmp_path, capsys):
    from cbil_taichi.shot import simulate_shot

    settings = ShotSettings(out=tmp_path / "x.npz", fish=12, seconds=0.5, preroll=0.0, decision_period=3)
    cache, controller = simulate_shot(settings)
    assert controller.decision_period == 3 and cache.num_agents == 12
    assert simulate("--out", str(tmp_path / "y.npz"), "--fish", "6", "--seconds", "1", "--decision-period", "0") == 2
    assert "--decision-period" in capsys.readouterr().err
    assert not (tmp_path / "y.npz").exists()


@pytest.mark.parametrize("bottom_y, y", [(None, -5.0), (0.0, 5.0)])  # fish under the surface, birds over the ground
def test_preview_side_view_frames_the_volume(tmp_path, bottom_y, y):
    from types import SimpleNamespace

    from exporters.preview import write_preview_png

    frames = 3
    cache = SimpleNamespace(positions=np.tile(np.array([0.0, y, 0.0], np.float32), (frames, 1, 1)),
                            orientations=np.tile(np.array([1.0, 0, 0, 0], np.float32), (frames, 1, 1)),
                            colors=np.zeros((1, 3), np.float32), body_lengths=np.ones(1, np.float32), fps=30.0,
                            num_frames=frames, num_agents=1, extra_points={})
    png = write_preview_png(tmp_path / "p.png", cache, (10.0, 5.0, 10.0), cylinder=False, bottom_y=bottom_y)
    side = cv2.imread(str(png))[:, 480:]
    dark = np.argwhere(side.min(axis=-1) < 60)  # the fish's body line (the box and labels are grey)
    dark = dark[dark[:, 0] > 40]
    assert len(dark) and abs(dark[:, 0].mean() - 240) < 4 and abs(dark[:, 1].mean() - 240) < 30
