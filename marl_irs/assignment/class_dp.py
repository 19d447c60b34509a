"""The exact count relaxation of :mod:`.class_exact` for two classes (two UAV-IRSs), compiled
(numba): a bisection on ``Z`` whose feasibility test is a dynamic programme over the trains.

With classes ``a`` and ``b`` (``|a| <= |b|``) and the prefix sums ``Pa_m(k)``, ``Pb_m(k)`` of
each class's sorted weights for train ``m``, counts reach ``Z`` iff every train has
``Pa_m(ka_m) + Pb_m(kb_m) >= Z`` with ``sum_m ka_m <= |a|`` and ``sum_m kb_m <= |b|`` (left
over elements go anywhere: the prefix sums never decrease). For each ``ka`` a train needs at
least ``need_m(ka) = min {kb : Pa_m(ka) + Pb_m(kb) >= Z}`` of class ``b`` (non-increasing in
``ka``: one pointer walk per train), and ``F_m(q) = min_{k <= q} F_{m-1}(q - k) + need_m(k)``
is the fewest of class ``b`` that the first ``m`` trains need with ``q`` of class ``a``:
``Z`` is reachable iff ``min_q F_M(q) <= |b|``. That is ``O(M |a|^2)`` per test, ~30 µs at
100 elements and 4 trains, against milliseconds for CP-SAT on the same model.

Float64 prefix sums of at most a few thousand positive terms: their rounding (< 1e-12
relative) is covered by ``BOUND_SLACK``, which the caller adds to the bound.
"""

from __future__ import annotations

import numba
import numpy as np

_INF = 1 << 40


@numba.njit(cache=True)
def _reachable(pa, pb, z, need, f, g, choice) -> bool:
    """Whether counts reach ``z`` (module docstring); fills ``choice[m, q]`` (the count of
    class ``a`` train ``m`` takes in the best split of ``q``) and ``f`` (``F_M``)."""
    m, na1 = pa.shape
    nb = pb.shape[1] - 1
    for j in range(m):  # need[j, k]: class b elements train j needs with k of class a
        kb = nb
        for ka in range(na1):
            if pa[j, ka] + pb[j, nb] < z:
                need[j, ka] = _INF
                continue
            while kb > 0 and pa[j, ka] + pb[j, kb - 1] >= z:
                kb -= 1
            need[j, ka] = kb
    f[:] = _INF
    f[0] = 0
    for j in range(m):
        for q in range(na1):
            best, arg = _INF, 0
            for k in range(q + 1):
                v = f[q - k] + need[j, k]
                if v < best:
                    best, arg = v, k
            g[q] = best
            choice[j, q] = arg
        f[:] = g
    return f.min() <= nb


@numba.njit(cache=True)
def two_class_bound(pa, pb, lo, hi, rtol):
    """Bisection for the count relaxation's optimum between ``lo`` (reachable: an
    assignment's objective) and ``hi`` (the bound so far), to ``rtol`` relative. Returns
    (the largest reachable ``z`` found, the smallest unreachable one, or ``hi`` if that is
    reachable, and the counts ``[2, M]`` (rows: class ``a``, class ``b``) at the former, the
    left-over elements given one by one to the train lowest at that moment; all -1 where
    ``lo`` itself is not reachable)."""
    m, na1 = pa.shape
    nb = pb.shape[1] - 1
    need = np.empty((m, na1), np.int64)
    f = np.empty(na1, np.int64)
    g = np.empty(na1, np.int64)
    choice = np.empty((m, na1), np.int64)
    if _reachable(pa, pb, hi, need, f, g, choice):
        lo = hi
    else:
        while hi - lo > rtol * lo:
            mid = 0.5 * (lo + hi)
            if _reachable(pa, pb, mid, need, f, g, choice):
                lo = mid
            else:
                hi = mid
    counts = np.zeros((2, m), np.int64)
    if not _reachable(pa, pb, lo, need, f, g, choice):
        counts[:] = -1  # ``lo`` not reachable after all (float64 rounding): no counts
        return lo, hi, counts
    q = int(np.argmin(f))
    for j in range(m - 1, -1, -1):  # backtrack the best split
        k = choice[j, q]
        counts[0, j] = k
        counts[1, j] = need[j, k]
        q -= k
    for c in range(2):  # the left-over elements: to the lowest train, one at a time
        total = pa.shape[1] - 1 if c == 0 else nb
        for _ in range(total - counts[c].sum()):
            low, arg = np.inf, 0
            for j in range(m):
                level = pa[j, counts[0, j]] + pb[j, counts[1, j]]
                if level < low:
                    low, arg = level, j
            counts[c, arg] += 1
    return lo, hi, counts
