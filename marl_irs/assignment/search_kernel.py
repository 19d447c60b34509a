"""The compiled (numba) loop of the local search of ``exact``
(:func:`marl_irs.assignment.heuristics.local_search` describes the method and is the
interface): improving moves and swaps for the worst-off train.

One file on purpose: numba's on-disk cache (``cache=True``) is keyed on the source file of each
compiled function only (see :mod:`.class_kernels`).
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def _top(idx, r, k):  # pragma: no cover - compiled
    """The ``k`` entries of ``idx`` with the largest ``r`` (all of them if there are fewer),
    in decreasing order of ``r`` (ties: the earlier entry first)."""
    if idx.size <= k:
        return idx
    o = np.argsort(-r, kind="mergesort")
    return idx[o[:k]]


@numba.njit(cache=True)
def search_steps(w, t, served, own, target, iters, k_swap):  # pragma: no cover - compiled
    """At most ``iters`` steps of the local search on ``train_of = t [N]`` with its served
    weights ``served [M]`` and ``own[n] = w[n, t[n]]`` (all updated in place). Returns ``1``
    when it stopped (``target`` reached or no improving step), ``0`` when ``iters`` ran out."""
    n, m = w.shape
    for _ in range(iters):
        m0 = 0
        for j in range(1, m):
            if served[j] < served[m0]:
                m0 = j
        z = served[m0]
        if z >= target:
            return 1
        # moves: element a of another train to m0
        best = -np.inf
        ma = -1
        mb = -1
        for a in range(n):
            if t[a] == m0:
                continue
            v = min(served[t[a]] - own[a], z + w[a, m0])
            if v > best:
                best = v
                ma = a
        # swaps, per partner train j, among ratio-ranked candidates
        b_all = np.flatnonzero(t == m0)
        if b_all.size:
            for j in range(m):
                if j == m0:
                    continue
                a_idx = np.flatnonzero(t == j)
                if a_idx.size == 0:
                    continue
                ra = np.empty(a_idx.size)
                for i in range(a_idx.size):
                    ra[i] = w[a_idx[i], m0] / max(w[a_idx[i], j], 1e-300)
                a_idx = _top(a_idx, ra, k_swap)
                rb = np.empty(b_all.size)
                for i in range(b_all.size):
                    rb[i] = w[b_all[i], j] / max(w[b_all[i], m0], 1e-300)
                bj = _top(b_all, rb, k_swap)
                for ia in range(a_idx.size):
                    a = a_idx[ia]
                    for ib in range(bj.size):
                        b = bj[ib]
                        v = min(z + w[a, m0] - w[b, m0], served[j] - w[a, j] + w[b, j])
                        if v > best:
                            best = v
                            ma = a
                            mb = b
        if not best > z * (1.0 + 4e-16) or not best > z:
            return 1
        j = t[ma]
        served[j] -= w[ma, j]
        served[m0] += w[ma, m0]
        t[ma] = m0
        own[ma] = w[ma, m0]
        if mb >= 0:
            served[m0] -= w[mb, m0]
            served[j] += w[mb, j]
            t[mb] = j
            own[mb] = w[mb, j]
    return 0
