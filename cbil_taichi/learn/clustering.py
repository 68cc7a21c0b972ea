"""Implicit-state clustering (paper, section 3.2): K-means over the reference transitions after a
dimensionality reduction, K in 1..10 by the elbow of the SSE, cluster weights W_i from the group
frequencies, and every policy transition assigned to its nearest centre.

The paper reduces with t-SNE, which has no out-of-sample transform: a policy transition seen
during training could not be placed in the reference's t-SNE map without refitting it. Here the
reduction is PCA (centred inputs divided by their RMS distance from the mean, ``components``
principal axes, fitted on the reference transitions; one scale for all dimensions so that
low-variance latent dimensions are not inflated into noise), a linear map that places any new transition; t-SNE stays for the pictures
(``cbil latents``).

The elbow: with SSE(K) for K = 1..k_max, the chosen K is the one farthest below the straight
line from (1, SSE(1)) to (k_max, SSE(k_max)) (the "kneedle" rule on the normalised curve); when
no K lies clearly below it (less than ``min_gain`` of the normalised range), or when k_max groups
explain less than ``min_drop`` of SSE(1), the data has one group.
"""

from __future__ import annotations

import numpy as np
from sklearn.cluster import KMeans

K_MAX = 10


def elbow(sse: np.ndarray, min_gain: float = 0.05, min_drop: float = 0.3) -> int:
    """The elbow K (1-based) of SSE values for K = 1..len(sse) (see the module docstring)."""
    sse = np.asarray(sse, np.float64)
    if sse.ndim != 1 or len(sse) == 0:
        raise ValueError(f"sse must be a non-empty 1-D array, got shape {sse.shape}")
    if len(sse) < 3 or sse[0] <= 0 or sse[0] - sse[-1] < min_drop * sse[0]:
        return 1
    k = np.arange(1, len(sse) + 1, dtype=np.float64)
    x = (k - 1) / (len(sse) - 1)
    y = (sse - sse[-1]) / (sse[0] - sse[-1])
    gap = (1.0 - x) - y  # how far below the chord from (0, 1) to (1, 0)
    best = int(np.argmax(gap))
    return int(k[best]) if gap[best] > min_gain else 1


class ImplicitStateClusters:
    """Centre and scale -> PCA -> K-means over reference transitions; weights from group frequencies."""

    def __init__(self, mean, scale, components, centres, counts, sse):
        self.mean = np.asarray(mean, np.float64)
        self.scale = np.asarray(scale, np.float64)
        self.components = np.asarray(components, np.float64)
        self.centres = np.asarray(centres, np.float64)
        self.counts = np.asarray(counts, np.int64)
        self.sse = np.asarray(sse, np.float64)
        if len(self.centres) != len(self.counts) or self.counts.sum() < 1:
            raise ValueError("clusters need one count per centre and at least one sample")

    @classmethod
    def fit(cls, reference: np.ndarray, components: int = 2, k_max: int = K_MAX, seed: int = 0,
            k: int | None = None) -> "ImplicitStateClusters":
        """Cluster reference transitions [R, D]; ``k`` fixes K instead of the elbow."""
        x = np.asarray(reference, np.float64)
        if x.ndim != 2 or len(x) < 2:
            raise ValueError(f"reference transitions must be [R >= 2, D], got shape {x.shape}")
        mean = x.mean(axis=0)
        scale = np.full(x.shape[1], float(np.sqrt(((x - mean) ** 2).sum(axis=1).mean())) + 1e-8)
        xs = (x - mean) / scale
        _, _, vt = np.linalg.svd(xs - xs.mean(axis=0), full_matrices=False)
        comp = vt[: max(1, min(int(components), vt.shape[0]))]
        y = xs @ comp.T
        k_top = max(1, min(int(k_max), len(np.unique(np.round(y, 9), axis=0))))
        sse, fits = [], []
        for kk in range(1, k_top + 1):
            km = KMeans(n_clusters=kk, n_init=10, random_state=seed).fit(y)
            sse.append(float(km.inertia_))
            fits.append(km)
        chosen = elbow(np.array(sse)) if k is None else int(k)
        if not 1 <= chosen <= k_top:
            raise ValueError(f"k = {k} must be in [1, {k_top}]")
        km = fits[chosen - 1]
        counts = np.bincount(km.labels_, minlength=chosen)
        return cls(mean, scale, comp, km.cluster_centers_, counts, sse)

    @property
    def k(self) -> int:
        return int(len(self.centres))

    @property
    def frequencies(self) -> np.ndarray:
        """W_i = N_i / sum N (paper, eq. of W^FG): sums to 1."""
        return self.counts / self.counts.sum()

    @property
    def reward_weights(self) -> np.ndarray:
        """W_i / max W: the most frequent group weighs 1 (see learn/style.py for why not / sum W)."""
        f = self.frequencies
        return f / f.max()

    def project(self, x: np.ndarray) -> np.ndarray:
        """Transitions [B, D] in the reduced space [B, components]."""
        return ((np.asarray(x, np.float64) - self.mean) / self.scale) @ self.components.T

    def assign(self, x: np.ndarray) -> np.ndarray:
        """Index of the nearest centre of each transition [B, D] (int64 [B])."""
        y = self.project(x)
        d = ((y[:, None, :] - self.centres[None]) ** 2).sum(-1)
        return np.argmin(d, axis=1)

    def arrays(self) -> dict[str, np.ndarray]:
        return {"mean": self.mean, "scale": self.scale, "components": self.components,
                "centres": self.centres, "counts": self.counts, "sse": self.sse}

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> "ImplicitStateClusters":
        return cls(**{k: arrays[k] for k in ("mean", "scale", "components", "centres", "counts", "sse")})

    @classmethod
    def single(cls, dim: int) -> "ImplicitStateClusters":
        """One group weighing 1: no clustering (the AMP baseline)."""
        return cls(np.zeros(dim), np.ones(dim), np.zeros((1, dim)), np.zeros((1, 1)), np.ones(1, np.int64),
                   np.zeros(1))

    def summary(self) -> dict:
        """K, frequencies and SSE curve, for JSON."""
        return {"k": self.k, "frequencies": [round(float(f), 4) for f in self.frequencies],
                "sse": [round(float(s), 4) for s in self.sse],
                "reduction": f"PCA to {self.components.shape[0]} components of the centred transitions"}
