"""Primal heuristics of the ``exact`` method (numpy, one instance): the count-aware greedy,
the realisation of the counting bound's counts and the local search (moves and swaps)."""

from __future__ import annotations

import heapq
import time

import numpy as np

from marl_irs.assignment.base import served_by_train


def greedy_pick(w: np.ndarray, order: np.ndarray) -> np.ndarray:
    """The worst-off train takes its best remaining element, until all are taken (ties between
    trains at the same served weight: the smaller train index first)."""
    n, m = w.shape
    taken = bytearray(n)
    t = [0] * n
    ptr = [0] * m
    heap = [(0.0, j) for j in range(m)]
    ordl = order.T.tolist()
    wl = w.T.tolist()
    replace = heapq.heapreplace
    for _ in range(n):
        s, j = heap[0]
        col = ordl[j]
        p = ptr[j]
        e = col[p]
        while taken[e]:
            p += 1
            e = col[p]
        ptr[j] = p + 1
        taken[e] = 1
        t[e] = j
        replace(heap, (s + wl[j][e], j))
    return np.array(t, dtype=np.int64)


def realize_counts(
    w: np.ndarray, order: np.ndarray, pref: np.ndarray, z: float, need: np.ndarray
) -> np.ndarray:
    """Trains in increasing order of slack take their top ``need_m`` remaining elements; the
    leftovers go one by one to the currently worst-off train."""
    n, m = w.shape
    base = pref[np.arange(m), need]
    per = np.maximum(pref[:, -1] / n, 1e-300)
    slack = (base - z) / per  # in element units
    taken = np.zeros(n, dtype=bool)
    t = np.full(n, -1, dtype=np.int64)
    served = np.zeros(m)
    for j in np.argsort(slack, kind="stable"):
        col = order[:, j]
        free = col[~taken[col]][: need[j]]
        taken[free] = True
        t[free] = j
        served[j] = w[free, j].sum()
    rest = np.flatnonzero(~taken)
    if rest.size:
        # leftovers: each to the worst-off train relative to its value for it
        for e in rest[np.argsort(-w[rest].max(1), kind="stable")]:
            j = int(np.argmin(served))
            t[e] = j
            served[j] += w[e, j]
    return t


def local_search(
    w: np.ndarray,
    t: np.ndarray,
    target: float,
    deadline: float,
    max_iter: int = 100_000,
    k_swap: int = 48,
) -> np.ndarray:
    """Improving moves and swaps for the worst-off train until none is left (or ``target``).

    A move gives element ``a`` of train ``j`` to the worst train ``m0``; a swap also gives an
    element ``b`` of ``m0`` back to ``j``. Accepted when both new sums exceed the old minimum,
    which strictly improves the sorted vector of served weights, so the search terminates.
    Swap candidates are, per partner train, the ``k_swap`` elements of best ratio.
    """
    n, m = w.shape
    t = t.copy()
    served = served_by_train(w, t)
    ar = np.arange(n)
    own = w[ar, t]
    for it in range(max_iter):
        m0 = int(np.argmin(served))
        z = served[m0]
        if z >= target:
            break
        if (it & 7) == 7 and time.perf_counter() > deadline:
            break
        in0 = t == m0
        # moves
        val = np.minimum(served[t] - own, z + w[:, m0])
        val[in0] = -np.inf
        a = int(np.argmax(val))
        best, move = val[a], (a, -1)
        # swaps, per partner train j, among ratio-ranked candidates
        b_idx = np.flatnonzero(in0)
        if b_idx.size:
            for j in range(m):
                if j == m0:
                    continue
                a_idx = np.flatnonzero(t == j)
                if a_idx.size == 0:
                    continue
                if a_idx.size > k_swap:
                    r = w[a_idx, m0] / np.maximum(w[a_idx, j], 1e-300)
                    a_idx = a_idx[np.argpartition(-r, k_swap - 1)[:k_swap]]
                bj = b_idx
                if bj.size > k_swap:
                    r = w[bj, j] / np.maximum(w[bj, m0], 1e-300)
                    bj = bj[np.argpartition(-r, k_swap - 1)[:k_swap]]
                s0 = z + w[a_idx, m0][:, None] - w[bj, m0][None, :]
                sj = served[j] - w[a_idx, j][:, None] + w[bj, j][None, :]
                v = np.minimum(s0, sj)
                k = int(np.argmax(v))
                ka, kb = divmod(k, bj.size)
                if v[ka, kb] > best:
                    best, move = v[ka, kb], (int(a_idx[ka]), int(bj[kb]))
        if not best > z * (1.0 + 4e-16) or not best > z:
            break
        a, b = move
        j = t[a]
        served[j] -= w[a, j]
        served[m0] += w[a, m0]
        t[a] = m0
        own[a] = w[a, m0]
        if b >= 0:
            served[m0] -= w[b, m0]
            served[j] += w[b, j]
            t[b] = j
            own[b] = w[b, j]
    return t
