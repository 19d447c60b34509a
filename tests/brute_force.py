"""The brute-force optimum of eq. 9 that several test files check solvers against."""

from __future__ import annotations

import itertools

import numpy as np


def eq9_optimum(w: np.ndarray) -> float:
    """max over all ``M^N`` assignments of ``min_m`` served weight (eq. 9) for ``w [N, M]``."""
    n, m = w.shape
    t = np.array(list(itertools.product(range(m), repeat=n)))  # [M^N, N]
    picked = w[np.arange(n), t]  # [M^N, N]
    served = np.stack([(picked * (t == j)).sum(1) for j in range(m)], 1)
    return float(served.min(1).max())
