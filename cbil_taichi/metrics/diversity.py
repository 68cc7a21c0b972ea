"""Diversity of a set of generated trajectories: the paper's average pairwise distance (APD).

The paper (section 4, "Diversity Analysis") rolls out 50 trajectories of 50 frames from one initial
state and reports

    APD(M) = 1 / (S (S - 1)) * sum_i sum_{j != i} ( sum_t || s_i^t - s_j^t ||_2 )^(1/2)

over the S trajectories, with s_i^t the state of trajectory i at frame t.
"""

from __future__ import annotations

import numpy as np


def apd(trajectories, squared: bool = False) -> float:
    """Average pairwise distance of ``S`` trajectories ``[S, T, N, 3]`` (N fish) or ``[S, T, D]``.

    The state ``s_i^t`` of trajectory i at frame t is everything after the first two axes, flattened
    (for ``[S, T, N, 3]``: all fish positions of that frame, one vector of 3N numbers). As printed in
    the paper: ``APD = 1/(S(S-1)) sum_i sum_{j!=i} (sum_t ||s_i^t - s_j^t||_2)^(1/2)``.
    ``squared=True`` sums squared norms instead, ``(sum_t ||s_i^t - s_j^t||^2)^(1/2)`` = the Euclidean
    distance between whole flattened trajectories, the APD of DLow (Yuan & Kitani 2020), which the
    paper cites. Values are finite; ``S >= 2``.
    """
    x = np.asarray(trajectories, dtype=np.float64)
    if x.ndim not in (3, 4):
        raise ValueError(f"trajectories must be [S, T, N, 3] or [S, T, D], got shape {x.shape}")
    s, t = x.shape[:2]
    if s < 2:
        raise ValueError(f"trajectories needs at least 2 trajectories, got {s}")
    if t < 1 or x[0, 0].size == 0:
        raise ValueError(f"trajectories has no frames or no state values, got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("trajectories has non-finite values")
    x = x.reshape(s, t, -1)
    total = 0.0
    for i in range(s):
        d = x - x[i]                                    # [S, T, D]
        if squared:
            per_pair = np.einsum("std,std->s", d, d)    # sum_t ||.||^2
        else:
            per_pair = np.linalg.norm(d, axis=2).sum(axis=1)  # sum_t ||.||
        total += float(np.sqrt(per_pair).sum())         # the j == i term is 0
    return total / (s * (s - 1))
