"""The discriminator's motion features: speeds, turning, walls, neighbours and polarisation of hand-built clips,
teleports left out, the same under the tank's symmetries, and beside the latents in reference transitions."""

import numpy as np
import pytest

from cbil_taichi.config import CageConfig
from cbil_taichi.learn.motion_features import MOTION_FEATURES, TELEPORT_BL_S, clip_motion_features

BL, FPS = 0.04, 30.0
BOX = CageConfig(shape="box", width=2.0, length=2.0, depth=0.2)
RING = CageConfig(shape="ring", width=0.6, inner_width=0.4, depth=0.05)
F = dict(zip(MOTION_FEATURES, range(len(MOTION_FEATURES))))


def straight(speed_bl=(2.0, 2.0, 2.0), frames=10, gap_bl=3.0):
    """Fish side by side, ``gap_bl`` apart across x, swimming +z at their speeds (BL/s)."""
    n = len(speed_bl)
    t = np.arange(frames)[:, None] / FPS
    p = np.zeros((frames, n, 3))
    p[:, :, 0] = (np.arange(n) - (n - 1) / 2) * gap_bl * BL
    p[:, :, 1] = -0.1
    p[:, :, 2] = -0.2 + np.asarray(speed_bl)[None, :] * BL * t
    return p[None]


def test_a_straight_school_at_known_speeds():
    f = clip_motion_features(straight((1.0, 2.0, 3.0)), FPS, BL, BOX)[0]
    assert f[F["speed"]] == pytest.approx(2.0, rel=1e-6)
    assert f[F["speed_spread"]] == pytest.approx(np.std([1.0, 2.0, 3.0]), rel=1e-6)
    assert f[F["turning"]] == pytest.approx(0.0, abs=1e-9)
    assert f[F["polarisation"]] == pytest.approx(1.0, abs=1e-9)
    assert f[F["wall"]] == pytest.approx(5.0)                      # capped: the box's walls are 25 BL away
    assert clip_motion_features(straight(), FPS, BL, BOX)[0, F["neighbour"]] == pytest.approx(3.0, rel=1e-6)


def test_turning_rate_of_fish_on_circles():
    omega = 1.5                                                    # rad/s
    t = np.arange(12) / FPS
    r = 0.25
    p = np.zeros((1, 12, 2, 3))
    for k, phase in enumerate((0.0, np.pi)):
        p[0, :, k, 0] = r * np.cos(omega * t + phase)
        p[0, :, k, 2] = r * np.sin(omega * t + phase)
    p[..., 1] = -0.02
    f = clip_motion_features(p, FPS, BL, RING)[0]
    assert f[F["turning"]] == pytest.approx(omega, rel=1e-3)
    assert f[F["speed"]] == pytest.approx(omega * r / BL, rel=1e-3)
    assert f[F["polarisation"]] == pytest.approx(0.0, abs=1e-6)    # opposite sides of the circle
    assert f[F["wall"]] == pytest.approx(0.05 / BL, rel=1e-3)      # mid-corridor: 5 cm from both walls


def test_a_respawn_jump_is_not_speed():
    p = straight((2.0, 2.0, 2.0))
    jumped = p.copy()
    jumped[0, 6:, 0, 0] += 0.5                                     # fish 0 teleported 12.5 BL
    assert 0.5 * FPS / BL > TELEPORT_BL_S
    a, b = clip_motion_features(np.concatenate([p, jumped]), FPS, BL, BOX)
    assert b[F["speed"]] == pytest.approx(a[F["speed"]], rel=1e-6)


def test_the_same_under_mirror_and_turn_of_the_tank():
    rng = np.random.default_rng(0)
    r = rng.uniform(0.21, 0.29, (1, 10, 4))
    th = np.cumsum(rng.normal(0.02, 0.05, (1, 10, 4)), axis=1) + rng.uniform(0, 6, (1, 1, 4))
    p = np.stack([r * np.cos(th), np.full_like(r, -0.02), r * np.sin(th)], axis=-1)
    mirrored = p * np.array([-1.0, 1.0, 1.0])
    c, s = np.cos(0.7), np.sin(0.7)
    turned = p.copy()
    turned[..., 0], turned[..., 2] = c * p[..., 0] - s * p[..., 2], s * p[..., 0] + c * p[..., 2]
    base = clip_motion_features(p, FPS, BL, RING)
    for other in (mirrored, turned):
        np.testing.assert_allclose(clip_motion_features(other, FPS, BL, RING), base, rtol=1e-4, atol=1e-5)


def test_a_school_that_does_nothing_reads_still():
    p = np.repeat(straight()[:, :1], 10, axis=1)
    f = clip_motion_features(p, FPS, BL, BOX)[0]
    assert f[F["speed"]] == 0.0 and f[F["turning"]] == 0.0 and f[F["polarisation"]] == 0.0


def test_bad_shapes_are_refused():
    with pytest.raises(ValueError, match="positions must be"):
        clip_motion_features(np.zeros((10, 3, 3)), FPS, BL, BOX)


def test_reference_transitions_carry_the_motion_of_their_clips(tmp_path, monkeypatch):
    from cbil_taichi.learn.imitation import split_track_transitions
    from cbil_taichi.mvae.checkpoint import load_frozen_mvae
    from test_track_reference import scene, write_tracks

    monkeypatch.setenv("CBIL_CACHE_DIR", str(tmp_path / "cache"))
    a = write_tracks(tmp_path / "a.txt", frames=120)
    s = scene(train=["a.txt"], symmetry="mirror")
    mvae, _ = load_frozen_mvae(None)
    plain, _ = split_track_transitions([str(a)], s, mvae, "m")
    moving, _ = split_track_transitions([str(a)], s, mvae, "m", motion=True)
    assert moving.shape == (plain.shape[0], plain.shape[1] + 12)
    np.testing.assert_array_equal(moving[:, :plain.shape[1]], plain)
    per_copy = len(plain) // 4                                     # mirror: 4 copies of 11 starts
    m = moving[:, plain.shape[1]:]
    np.testing.assert_array_equal(m[:per_copy], m[per_copy:2 * per_copy])
    # a random walk of 1 px steps at 30 fps, 45 px a body length: about 0.8 BL/s
    assert 0.3 < m[:, F["speed"]].mean() < 2.0


def test_motion_features_need_track_references_of_a_split_scene():
    from cbil_taichi.errors import UserError
    from cbil_taichi.learn.imitation import build_imitation
    from cbil_taichi.video.scene import load_scene

    with pytest.raises(UserError, match="needs track references"):
        build_imitation("cbil", ["test_B.avi"], load_scene("zebrafish_tank"), 2, 8, style_input="latents+motion")
    with pytest.raises(UserError, match="--style-input"):
        build_imitation("cbil", ["a.txt"], load_scene("zebrafish_ring"), 2, 6, style_input="pixels")
