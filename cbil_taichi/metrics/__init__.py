"""Evaluation metrics (numpy / scipy / scikit-learn only: no torch, no Taichi).

* :func:`js_divergence`: Jensen-Shannon divergence in bits ([0, 1]) between two sample sets: shared
  histograms for 1-D samples, K-means cluster occupancies for latents ``[N, D]``.
* :func:`frechet_distance`: the FID formula on MVAE features (not comparable with the paper's FID).
* :func:`apd`: the paper's average pairwise distance of a set of trajectories.
* :func:`collective_statistics` and its parts (:func:`polarisation`, :func:`milling`,
  :func:`nearest_neighbour_distance`, :func:`speed`, :func:`turning_rate`) from positions ``[F, N, D]``,
  and :func:`compare_collective`: their JS divergences against a reference recording.
"""

from .collective import (
    STATISTICS,
    collective_statistics,
    compare_collective,
    headings,
    milling,
    nearest_neighbour_distance,
    polarisation,
    reference_edges,
    speed,
    turning_rate,
)
from .divergence import auto_cells, js_divergence, js_from_counts
from .diversity import apd
from .frechet import frechet_distance

__all__ = [
    "STATISTICS",
    "apd",
    "auto_cells",
    "collective_statistics",
    "compare_collective",
    "frechet_distance",
    "headings",
    "js_divergence",
    "js_from_counts",
    "milling",
    "nearest_neighbour_distance",
    "polarisation",
    "reference_edges",
    "speed",
    "turning_rate",
]
