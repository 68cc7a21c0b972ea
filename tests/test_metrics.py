"""Evaluation metrics on hand-checkable inputs: JS divergence, Frechet distance, APD, collective statistics."""

import math

import numpy as np
import pytest

from cbil_taichi.metrics import (
    STATISTICS,
    apd,
    collective_statistics,
    compare_collective,
    frechet_distance,
    js_divergence,
    js_from_counts,
    milling,
    nearest_neighbour_distance,
    polarisation,
    reference_edges,
    speed,
    turning_rate,
)


# ----------------------------------------------------------------------------- JS divergence

def test_js_from_counts_closed_form():
    assert js_from_counts([1, 0], [0, 1]) == pytest.approx(1.0, abs=1e-6)
    assert js_from_counts([3, 1], [6, 2]) == pytest.approx(0.0, abs=1e-12)
    # P = (1, 0), Q = (1/2, 1/2): M = (3/4, 1/4); JS = 1/2 log2(4/3) + 1/2 (1/2 log2(2/3) + 1/2 log2 2)
    expected = 0.5 * math.log2(4 / 3) + 0.25 * math.log2(2 / 3) + 0.25
    assert js_from_counts([1, 0], [1, 1]) == pytest.approx(expected, abs=1e-8)


def test_js_1d_identical_disjoint_bounded_symmetric():
    rng = np.random.default_rng(0)
    a = rng.normal(size=4000)
    assert js_divergence(a, a) == pytest.approx(0.0, abs=1e-9)
    same = js_divergence(a, rng.normal(size=4000))
    assert 0.0 <= same < 0.02
    far = js_divergence(a, rng.normal(size=4000) + 50.0)
    assert far == pytest.approx(1.0, abs=1e-6)
    b = rng.normal(0.7, 1.5, size=3000)
    ab, ba = js_divergence(a, b), js_divergence(b, a)
    assert ab == pytest.approx(ba, abs=1e-12)
    assert 0.0 < ab < 1.0


def test_js_1d_fixed_edges_clip_overflow_into_end_bins():
    edges = np.linspace(0.0, 1.0, 11)
    # everything above the last edge lands in the last bin, like values just below 1
    assert js_divergence([5.0, 7.0, 9.0], [0.95, 0.99, 0.97], edges=edges) == pytest.approx(0.0, abs=1e-9)
    assert js_divergence([-3.0], [0.01], edges=edges) == pytest.approx(0.0, abs=1e-9)
    assert js_divergence([0.05], [0.95], edges=edges) == pytest.approx(1.0, abs=1e-6)
    # NaN samples are dropped
    assert js_divergence([0.05, np.nan], [0.05], edges=edges) == pytest.approx(0.0, abs=1e-9)


def test_js_latent_kmeans_identical_disjoint_deterministic():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(400, 16))
    b = rng.normal(size=(400, 16))
    assert js_divergence(a, a) == pytest.approx(0.0, abs=1e-9)
    same = js_divergence(a, b, seed=3)
    assert 0.0 <= same < 0.05
    assert js_divergence(a, b, seed=3) == same  # deterministic for a seed
    assert js_divergence(b, a, seed=3) == pytest.approx(same, abs=0.03)
    far = js_divergence(a, b + 20.0)
    assert far == pytest.approx(1.0, abs=1e-6)
    partly = js_divergence(a, np.concatenate([b[:200], b[200:] + 20.0]))
    assert partly == pytest.approx(0.311, abs=0.05)  # half the mass moved: JS((1, 0), (1/2, 1/2)) = 0.311


def test_js_bad_arguments():
    with pytest.raises(ValueError, match="same dimension"):
        js_divergence(np.zeros((5, 2)), np.zeros((5, 3)))
    with pytest.raises(ValueError, match="edges"):
        js_divergence([1.0, 2.0], [1.0], edges=[0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="bins"):
        js_divergence([1.0, 2.0], [1.0], bins=0)
    with pytest.raises(ValueError, match="b has no finite"):
        js_divergence([1.0], [np.nan])
    with pytest.raises(ValueError, match="non-finite"):
        js_divergence(np.full((4, 2), np.nan), np.zeros((4, 2)))


# ----------------------------------------------------------------------------- Frechet distance

def _exact_gaussian_samples(mean, cov, n, rng):
    """Samples whose sample mean and (ddof = 1) covariance are exactly ``mean`` and ``cov``."""
    d = len(mean)
    z = rng.normal(size=(n, d))
    z -= z.mean(axis=0)
    z = z @ np.linalg.inv(np.linalg.cholesky(np.cov(z, rowvar=False))).T  # sample covariance = I
    return z @ np.linalg.cholesky(cov).T + mean


def test_frechet_identical_is_zero():
    rng = np.random.default_rng(2)
    x = rng.normal(size=(300, 8))
    assert frechet_distance(x, x) == pytest.approx(0.0, abs=1e-6)


def test_frechet_matches_closed_form():
    rng = np.random.default_rng(3)
    # diagonal: |mu_a - mu_b|^2 = 9 + 16 = 25; Tr = 1 + 4 + 9 + 1 - 2 (sqrt(9) + sqrt(4)) = 5
    a = _exact_gaussian_samples(np.array([0.0, 0.0]), np.diag([1.0, 4.0]), 200, rng)
    b = _exact_gaussian_samples(np.array([3.0, 4.0]), np.diag([9.0, 1.0]), 300, rng)
    assert frechet_distance(a, b) == pytest.approx(30.0, rel=1e-8)
    assert frechet_distance(b, a) == pytest.approx(30.0, rel=1e-8)
    # full covariances: compare with the formula through eigenvalues of S_a S_b
    m = rng.normal(size=(4, 4))
    s_a = m @ m.T + np.eye(4)
    m = rng.normal(size=(4, 4))
    s_b = m @ m.T + 0.5 * np.eye(4)
    mu_a, mu_b = rng.normal(size=4), rng.normal(size=4)
    a = _exact_gaussian_samples(mu_a, s_a, 100, rng)
    b = _exact_gaussian_samples(mu_b, s_b, 100, rng)
    tr_sqrt = np.sum(np.sqrt(np.linalg.eigvals(s_a @ s_b).real))
    expected = np.sum((mu_a - mu_b) ** 2) + np.trace(s_a) + np.trace(s_b) - 2 * tr_sqrt
    assert frechet_distance(a, b) == pytest.approx(expected, rel=1e-6)


def test_frechet_singular_covariance_and_bad_arguments():
    rng = np.random.default_rng(4)
    a, b = rng.normal(size=(5, 20)), rng.normal(size=(6, 20))  # fewer samples than dimensions
    value = frechet_distance(a, b)
    assert math.isfinite(value) and value > 0
    with pytest.raises(ValueError, match="feats_a needs at least 2"):
        frechet_distance(np.zeros((1, 3)), np.zeros((4, 3)))
    with pytest.raises(ValueError, match="same dimension"):
        frechet_distance(np.zeros((4, 3)), np.zeros((4, 2)))


# ----------------------------------------------------------------------------- APD

def test_apd_hand_computed():
    # three 1-fish trajectories of 2 frames in 3D, offset along x by 0, 1 and 4 at every frame
    base = np.zeros((2, 1, 3))
    traj = np.stack([base + [d, 0.0, 0.0] for d in (0.0, 1.0, 4.0)])  # [S=3, T=2, N=1, 3]
    # pair distances summed over 2 frames: 2, 8, 6 -> sqrt each, every ordered pair twice, / (3 * 2)
    expected = 2 * (math.sqrt(2) + math.sqrt(8) + math.sqrt(6)) / 6
    assert apd(traj) == pytest.approx(expected)
    # squared norms: sqrt(2 * d^2) = d sqrt(2)
    assert apd(traj, squared=True) == pytest.approx(2 * math.sqrt(2) * (1 + 4 + 3) / 6)
    # [S, T, D] gives the same as [S, T, N, 3] flattened
    assert apd(traj.reshape(3, 2, 3)) == pytest.approx(expected)
    # 2 fish per frame: the state norm is over all fish (3-4-5 triangle per frame)
    two = np.zeros((2, 1, 2, 3))
    two[1, 0, 0, 0], two[1, 0, 1, 1] = 3.0, 4.0
    assert apd(two) == pytest.approx(math.sqrt(5.0))
    assert apd(np.zeros((4, 5, 3))) == 0.0


def test_apd_bad_arguments():
    with pytest.raises(ValueError, match="at least 2"):
        apd(np.zeros((1, 5, 3)))
    with pytest.raises(ValueError, match="trajectories must be"):
        apd(np.zeros((5, 3)))
    with pytest.raises(ValueError, match="non-finite"):
        apd(np.full((2, 2, 3), np.nan))


# ----------------------------------------------------------------------------- collective statistics

FPS = 30.0


def _mill(frames=60, n=12, radius=2.0, omega=0.5, dims=2):
    """n fish evenly on a circle of ``radius`` around the origin, all moving counter-clockwise."""
    t = np.arange(frames)[:, None] / FPS
    phase = omega * t + 2 * np.pi * np.arange(n)[None, :] / n
    x, y = radius * np.cos(phase), radius * np.sin(phase)
    if dims == 2:
        return np.stack([x, y], axis=-1)
    return np.stack([x, np.full_like(x, 1.5), y], axis=-1)  # 3D: the circle in the XZ plane at y = 1.5


def test_perfect_mill_2d_and_3d():
    for dims in (2, 3):
        pos = _mill(dims=dims)
        m = milling(pos, FPS, 0.1)
        p = polarisation(pos, FPS, 0.1)
        assert m.shape == (60,) and p.shape == (60,)
        # interior frames use central differences (exact tangents), the two end frames one-sided ones
        np.testing.assert_allclose(m[1:-1], 1.0, atol=1e-9)
        np.testing.assert_allclose(p[1:-1], 0.0, atol=1e-9)
        np.testing.assert_allclose(m, 1.0, atol=1e-3)
        np.testing.assert_allclose(p, 0.0, atol=1e-3)


def test_perfect_polarised_school():
    rng = np.random.default_rng(5)
    start = rng.uniform(-3, 3, size=(1, 20, 3))
    velocity = np.array([0.3, 0.1, -0.2])
    pos = start + np.arange(40)[:, None, None] / FPS * velocity
    np.testing.assert_allclose(polarisation(pos, FPS, 0.05), 1.0, atol=1e-12)
    assert np.all(milling(pos, FPS, 0.05) < 0.35)
    # a lattice translating: every fish's r_i is balanced by its mirror image, milling exactly ~0
    gx, gz = np.meshgrid(np.arange(-2, 3), np.arange(-2, 3))
    lattice = np.stack([gx.ravel(), np.zeros(25), gz.ravel()], axis=-1).astype(float)
    pos = lattice[None] + np.arange(10)[:, None, None] / FPS * np.array([1.0, 0.0, 0.0])
    np.testing.assert_allclose(polarisation(pos, FPS, 0.05), 1.0, atol=1e-12)
    np.testing.assert_allclose(milling(pos, FPS, 0.05), 0.0, atol=1e-9)


def test_nearest_neighbour_distance_of_a_lattice():
    # a 4 x 3 square lattice of spacing 0.5 m, body length 0.25 m -> every fish 2 body lengths away
    gx, gy = np.meshgrid(np.arange(4) * 0.5, np.arange(3) * 0.5)
    pos = np.stack([gx.ravel(), gy.ravel()], axis=-1)[None].repeat(3, axis=0)  # [3, 12, 2]
    nnd = nearest_neighbour_distance(pos, 0.25)
    assert nnd.shape == (3, 12)
    np.testing.assert_allclose(nnd, 2.0)
    # per-fish body lengths scale each fish's own distance
    bl = np.full(12, 0.25)
    bl[0] = 0.5
    np.testing.assert_allclose(nearest_neighbour_distance(pos, bl)[:, 0], 1.0)


def test_speed_and_turning_rate_on_a_circle():
    radius, omega, bl = 2.0, 0.5, 0.1  # 1 m/s = 10 body lengths per second, turning 0.5 rad/s
    pos = _mill(frames=90, n=3, radius=radius, omega=omega)
    v = speed(pos, FPS, bl)
    # central differences of a circle: R sin(w dt) / dt, within 1e-4 of R w here
    np.testing.assert_allclose(v[1:-1], radius * omega / bl, rtol=1e-4)
    np.testing.assert_allclose(v, radius * omega / bl, rtol=1e-3)
    w = turning_rate(pos, FPS, bl)
    assert np.all(np.isnan(w[-1]))
    # central-difference headings are exact tangents, so interior turning is exactly omega
    np.testing.assert_allclose(w[1:-2], omega, rtol=1e-9)
    np.testing.assert_allclose(w[:-1], omega, rtol=2e-2)


def test_nan_handling():
    pos = _mill(frames=30, n=6, dims=3)
    pos[10:13, 0] = np.nan          # fish 0 missing for three frames
    pos[:, 5] = np.nan              # fish 5 never there
    pos[20, 1, 1] = np.nan          # one coordinate missing counts as missing
    m, p = milling(pos, FPS, 0.1), polarisation(pos, FPS, 0.1)
    assert np.all(np.isfinite(m)) and np.all(np.isfinite(p))
    # the four fish left on the circle still form a mill around their own centroid,
    # so milling stays high and polarisation below 1
    assert np.all(m > 0.6) and np.all(p < 0.7)
    s = speed(pos, FPS, 0.1)
    assert np.all(np.isnan(s[10:13, 0])) and np.all(np.isnan(s[:, 5])) and np.isnan(s[20, 1])
    assert np.isfinite(s[9, 0]) and np.isfinite(s[13, 0])  # one-sided differences next to the gap
    nnd = nearest_neighbour_distance(pos, 0.1)
    assert np.all(np.isnan(nnd[:, 5])) and np.isnan(nnd[11, 0]) and np.all(np.isfinite(nnd[11, 1:5]))
    # one fish alone, or none: no polarisation, no neighbour
    lone = np.full((5, 3, 2), np.nan)
    lone[:, 0] = np.arange(5)[:, None] * 0.1
    assert np.all(np.isnan(polarisation(lone, FPS, 0.1)))
    assert np.all(np.isnan(nearest_neighbour_distance(lone, 0.1)))


def test_still_fish_have_no_heading():
    pos = np.zeros((10, 3, 2))
    pos[:, 1, 0] = np.arange(10) * 0.01   # 0.3 m/s = 3 body lengths per second
    pos[:, 2, 1] = np.arange(10) * 1e-5   # 0.003 body lengths per second: below the threshold
    assert np.all(np.isnan(polarisation(pos, FPS, 0.1)))  # only one fish has a heading
    np.testing.assert_allclose(polarisation(pos, FPS, 0.1, min_fish=1), 1.0)
    w = turning_rate(pos, FPS, 0.1)
    assert np.all(np.isnan(w[:, [0, 2]])) and np.all(w[:-1, 1] == 0.0)


def test_collective_statistics_and_compare():
    mill = _mill(frames=120, n=10, radius=1.0, omega=1.0)
    stats = collective_statistics(mill, FPS, 0.1)
    assert tuple(stats) == STATISTICS
    assert stats["polarisation"].shape == (120,) and stats["speed"].shape == (1200,)
    assert stats["turning_rate"].shape == (1190,)
    assert all(np.all(np.isfinite(v)) for v in stats.values())
    same = compare_collective(stats, stats)
    assert set(same) == set(STATISTICS)
    assert all(v == pytest.approx(0.0, abs=1e-9) for v in same.values())
    # a straight polarised school against the mill: far apart on every statistic
    school = mill[:1] + np.arange(120)[:, None, None] / FPS * np.array([0.4, 0.0])
    other = compare_collective(collective_statistics(school, FPS, 0.1), stats)
    # (one of the mill's 120 polarisation samples lies above its window, in the overflow cell the
    # straight school fills: 0.965)
    assert other["polarisation"] > 0.95 and other["milling"] > 0.99 and other["turning_rate"] > 0.99
    assert all(0.0 <= v <= 1.0 for v in other.values())
    edges = reference_edges(stats, bins=10)
    assert len(edges["milling"]) == 11 and edges["milling"][-1] == 1.0
    # default: floor(sqrt(n)) bins of the reference's own sample count (120 frames, 1200 speeds)
    default = reference_edges(stats)
    assert len(default["polarisation"]) == 10 + 1 and len(default["speed"]) == 34 + 1
    assert edges["speed"][0] == 0.0 and edges["speed"][-1] == pytest.approx(1.5 * np.quantile(stats["speed"], 0.99))


def test_unit_statistics_get_a_window_as_wide_as_the_reference_needs():
    rng = np.random.default_rng(0)
    spread = {"polarisation": rng.uniform(0.0, 1.0, 400), "milling": rng.uniform(0.0, 0.4, 400)}
    e = reference_edges(spread, bins=8)
    np.testing.assert_allclose(e["polarisation"], np.linspace(0, 1, 9), atol=0.02)  # the whole interval
    assert e["milling"][0] == 0.0 and e["milling"][-1] == pytest.approx(1.5 * np.quantile(spread["milling"], 0.99))
    # a flock between 0.982 and 0.992 (the jackdaw tracks): 0.999 and 0.99 no longer share a bin
    flock = {"polarisation": rng.uniform(0.982, 0.992, 400)}
    e = reference_edges(flock, bins=14)["polarisation"]
    q01 = np.quantile(flock["polarisation"], 0.01)
    assert e[0] == pytest.approx(1 - 1.5 * (1 - q01)) and e[-1] == 1.0
    assert np.searchsorted(e, 0.999) != np.searchsorted(e, 0.99)
    tight = {"polarisation": np.full(50, 0.9999)}
    assert np.searchsorted(e, 0.9999) - 1 == len(e) - 2  # (the top bin)
    far = compare_collective(tight, flock)["polarisation"]
    close = compare_collective({"polarisation": rng.uniform(0.982, 0.992, 400)}, flock)["polarisation"]
    assert far > 0.9 and close < 0.1
    # a reference at one value: the whole interval
    np.testing.assert_allclose(reference_edges({"milling": np.ones(20)}, bins=4)["milling"], np.linspace(0, 1, 5))


def test_collective_bad_arguments():
    pos = _mill(frames=5, n=3)
    with pytest.raises(ValueError, match="positions"):
        polarisation(np.zeros((5, 3)), FPS, 0.1)
    with pytest.raises(ValueError, match="fps"):
        speed(pos, 0.0, 0.1)
    with pytest.raises(ValueError, match="body_length"):
        speed(pos, FPS, -1.0)
    with pytest.raises(ValueError, match="body_length"):
        nearest_neighbour_distance(pos, [0.1, 0.1])
    stats = collective_statistics(pos, FPS, 0.1)
    with pytest.raises(ValueError, match="generated_stats lacks 'speed'"):
        compare_collective({k: v for k, v in stats.items() if k != "speed"}, stats)
