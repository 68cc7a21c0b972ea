"""Frechet distance between Gaussians fitted to two feature sets (the formula of FID).

The features here are MVAE latents of generated and reference clips, not Inception / ResNet-50
activations: ImageNet weights cannot be downloaded in this project, so the values are on the MVAE's
own scale and are **not comparable** with the paper's absolute FID numbers, only between methods
measured with the same MVAE.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import linalg

#: diagonal offset added to both covariances when their product has no finite square root
DEFAULT_EPS = 1e-6


def _features(x, name: str) -> np.ndarray:
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2:
        raise ValueError(f"{name} must be [N, D] features, got shape {arr.shape}")
    if arr.shape[0] < 2:
        raise ValueError(f"{name} needs at least 2 samples, got {arr.shape[0]}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} has non-finite values")
    return arr


def frechet_distance(feats_a, feats_b, eps: float = DEFAULT_EPS) -> float:
    """Frechet distance ``|mu_a - mu_b|^2 + Tr(S_a + S_b - 2 (S_a S_b)^(1/2))`` between Gaussians
    fitted to features ``[N_a, D]`` and ``[N_b, D]`` (sample means, covariances with ddof = 1).

    Numerical fixes as in the reference FID code: when ``scipy.linalg.sqrtm`` of the product is not
    finite (singular covariances, e.g. fewer samples than dimensions), ``eps`` times the identity is
    added to both covariances and it is recomputed; a complex result whose diagonal's imaginary part
    is below 1e-3 is taken as real (a larger one raises ValueError); the result is clipped at 0.
    Values are on the MVAE feature scale, not comparable with the paper's FID (module notes).
    """
    a, b = _features(feats_a, "feats_a"), _features(feats_b, "feats_b")
    if a.shape[1] != b.shape[1]:
        raise ValueError(f"feats_a and feats_b must have the same dimension, got {a.shape[1]} and {b.shape[1]}")
    if not (eps > 0 and math.isfinite(eps)):
        raise ValueError(f"eps must be a positive number, got {eps}")
    mu_a, mu_b = a.mean(axis=0), b.mean(axis=0)
    s_a = np.atleast_2d(np.cov(a, rowvar=False))
    s_b = np.atleast_2d(np.cov(b, rowvar=False))
    return _frechet_gaussians(mu_a, s_a, mu_b, s_b, eps)


def _frechet_gaussians(mu_a, s_a, mu_b, s_b, eps: float) -> float:
    diff = mu_a - mu_b
    covmean = linalg.sqrtm(s_a @ s_b)
    if not np.all(np.isfinite(covmean)):
        offset = np.eye(s_a.shape[0]) * eps
        covmean = linalg.sqrtm((s_a + offset) @ (s_b + offset))
    if np.iscomplexobj(covmean):
        if not np.allclose(np.diagonal(covmean).imag, 0.0, atol=1e-3):
            raise ValueError("feats_a and feats_b give a covariance product with no real square root")
        covmean = covmean.real
    value = float(diff @ diff + np.trace(s_a) + np.trace(s_b) - 2.0 * np.trace(covmean))
    return max(0.0, value)
