"""Jensen-Shannon divergence between two sets of samples, in bits (bounded in [0, 1]).

Two estimators, picked by the shape of the samples:

* **1-D samples** (``[N]`` or ``[N, 1]``, e.g. per-frame polarisation): histograms of both sets on the
  same bins, then the JS divergence of the two histograms.
* **N x D samples** (D > 1, e.g. MVAE latents z of 100 dimensions): vector quantisation. K-means is
  fitted on the pooled samples; the JS divergence of the two cluster-occupancy histograms is the
  estimate.

Both are the exact JS divergence of two *discrete* distributions (the sample sets seen through a
partition of space), so they lie in [0, 1] with log base 2. By the data-processing inequality a
partition can only lose information, so with exact probabilities they would lower-bound the JS of
the underlying continuous distributions. With finite samples the plug-in estimate has a positive
bias of about ``(k - 1) / (8 ln 2) * (1/n_a + 1/n_b)`` bits for ``k`` occupied cells, which is why
the default number of cells grows only as the square root of the smaller sample size.
"""

from __future__ import annotations

import math

import numpy as np

#: added to every cell's probability (then renormalised) before the divergence; JS is finite without
#: it (the mixture is positive wherever either histogram is), it only keeps the logs clear of zero.
DEFAULT_SMOOTHING = 1e-10
#: most cells the automatic rules choose (histogram bins or K-means clusters)
MAX_AUTO_CELLS = 50


def auto_cells(n_a: int, n_b: int) -> int:
    """Number of cells (bins or clusters) for samples of sizes ``n_a`` and ``n_b``: floor(sqrt(min)),
    clipped to [2, 50]. For equal sizes n the plug-in bias is then about ``0.36 / sqrt(n)`` bits."""
    n = min(int(n_a), int(n_b))
    return int(min(MAX_AUTO_CELLS, max(2, math.isqrt(max(n, 0)))))


def js_from_counts(counts_a, counts_b, smoothing: float = DEFAULT_SMOOTHING) -> float:
    """JS divergence in bits between two histograms (counts or probabilities on the same cells)."""
    p = np.asarray(counts_a, dtype=np.float64).ravel()
    q = np.asarray(counts_b, dtype=np.float64).ravel()
    if p.shape != q.shape or p.size == 0:
        raise ValueError(f"counts_a and counts_b must be non-empty and the same length, got {p.size} and {q.size}")
    if not (np.all(np.isfinite(p)) and np.all(p >= 0) and p.sum() > 0):
        raise ValueError("counts_a must be finite, non-negative and not all zero")
    if not (np.all(np.isfinite(q)) and np.all(q >= 0) and q.sum() > 0):
        raise ValueError("counts_b must be finite, non-negative and not all zero")
    if not (smoothing >= 0 and math.isfinite(smoothing)):
        raise ValueError(f"smoothing must be a non-negative number, got {smoothing}")
    p = p / p.sum() + smoothing
    q = q / q.sum() + smoothing
    p, q = p / p.sum(), q / q.sum()
    m = 0.5 * (p + q)

    def kl(x, y):
        nz = x > 0
        return float(np.sum(x[nz] * np.log2(x[nz] / y[nz])))

    return float(min(1.0, max(0.0, 0.5 * kl(p, m) + 0.5 * kl(q, m))))


def _as_samples(x, name: str) -> np.ndarray:
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim == 1:
        return arr[:, None]
    if arr.ndim != 2:
        raise ValueError(f"{name} must be [N] or [N, D] samples, got shape {arr.shape}")
    return arr


def js_divergence(a, b, bins=None, *, edges=None, smoothing: float = DEFAULT_SMOOTHING, seed: int = 0,
                  n_init: int = 4) -> float:
    """Jensen-Shannon divergence in bits, in [0, 1], between sample sets ``a`` and ``b``.

    1-D samples ``[N]`` / ``[N, 1]``: non-finite values are dropped; both sets are histogrammed on
    ``bins`` equal bins over the pooled range (default :func:`auto_cells` of the two sizes), or on
    the given increasing ``edges``, in which case values outside them are clipped into the end bins
    (so several methods compared against one reference can share its edges).

    Samples ``[N, D]`` with D > 1 (latents): rows must be finite; K-means with ``bins`` clusters
    (default :func:`auto_cells`) is fitted on the pooled rows (scikit-learn, k-means++,
    ``n_init`` restarts, ``random_state=seed``: deterministic for a seed) and the JS divergence of
    the two cluster-occupancy histograms is returned. K-means rather than a classifier because the
    result is a true JS of two discrete distributions (bounded, symmetric, 0 for equal occupancies)
    with no held-out split, training schedule or calibration to choose; clusters fitted on the
    pooled set (not on one side) keep regions that only one set visits separate.

    ``smoothing`` is added to every cell's probability before the divergence (numerical safety).
    """
    xa, xb = _as_samples(a, "a"), _as_samples(b, "b")
    if xa.shape[1] != xb.shape[1]:
        raise ValueError(f"a and b must have the same dimension, got {xa.shape[1]} and {xb.shape[1]}")
    if bins is not None and (isinstance(bins, bool) or int(bins) != bins or int(bins) < 1):
        raise ValueError(f"bins must be a positive integer, got {bins!r}")
    if xa.shape[1] == 1:
        return _js_1d(xa[:, 0], xb[:, 0], bins, edges, smoothing)
    if edges is not None:
        raise ValueError("edges applies to 1-D samples only; got [N, D] samples with D > 1")
    return _js_kmeans(xa, xb, bins, smoothing, seed, n_init)


def _js_1d(a: np.ndarray, b: np.ndarray, bins, edges, smoothing: float) -> float:
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    if a.size == 0:
        raise ValueError("a has no finite samples")
    if b.size == 0:
        raise ValueError("b has no finite samples")
    if edges is not None:
        e = np.asarray(edges, dtype=np.float64).ravel()
        if e.size < 2 or not np.all(np.isfinite(e)) or not np.all(np.diff(e) > 0):
            raise ValueError("edges must be at least 2 finite, strictly increasing values")
        if bins is not None and int(bins) != e.size - 1:
            raise ValueError(f"bins must match edges ({e.size - 1} bins), got {bins}")
    else:
        k = int(bins) if bins is not None else auto_cells(a.size, b.size)
        lo = float(min(a.min(), b.min()))
        hi = float(max(a.max(), b.max()))
        if hi <= lo:  # every value equal: one cell holds everything
            return 0.0
        e = np.linspace(lo, hi, k + 1)
    return js_from_counts(_counts(a, e), _counts(b, e), smoothing)


def _counts(x: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Histogram on ``edges`` with values outside them counted in the end bins."""
    k = edges.size - 1
    idx = np.searchsorted(edges, x, side="right") - 1
    idx = np.clip(idx, 0, k - 1)  # below -> first bin, above (and the last edge) -> last bin
    return np.bincount(idx, minlength=k).astype(np.float64)


def _js_kmeans(a: np.ndarray, b: np.ndarray, bins, smoothing: float, seed: int, n_init: int) -> float:
    from sklearn.cluster import KMeans
    from threadpoolctl import threadpool_limits

    for name, x in (("a", a), ("b", b)):
        if x.shape[0] == 0:
            raise ValueError(f"{name} has no samples")
        if not np.all(np.isfinite(x)):
            raise ValueError(f"{name} has non-finite values; latent samples must be finite")
    if int(n_init) < 1:
        raise ValueError(f"n_init must be a positive integer, got {n_init}")
    pooled = np.concatenate([a, b], axis=0)
    k = int(bins) if bins is not None else auto_cells(a.shape[0], b.shape[0])
    distinct = np.unique(pooled, axis=0).shape[0]
    k = min(k, distinct)
    if k < 2:
        return 0.0
    km = KMeans(n_clusters=k, n_init=int(n_init), random_state=int(seed))
    # one thread: latent sets here are thousands of rows, where OpenMP start-up and contention with
    # other processes cost far more than the parallel speed-up
    with threadpool_limits(1):
        labels = km.fit_predict(pooled)
    ca = np.bincount(labels[: a.shape[0]], minlength=k)
    cb = np.bincount(labels[a.shape[0]:], minlength=k)
    return js_from_counts(ca, cb, smoothing)
