"""Primal heuristics of the ``exact`` method (numpy, one instance): the count-aware greedy,
the realisation of the counting bound's counts and the local search (moves and swaps)."""

from __future__ import annotations

import heapq
import math
import time

import numpy as np

from marl_irs.assignment.base import served_by_train
from marl_irs.assignment.search_kernel import search_steps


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
    Swap candidates are, per partner train, the ``k_swap`` elements of best ratio. At most
    ``max_iter`` steps; a finite ``deadline`` (``time.perf_counter()``) is checked every 8.
    """
    t = np.ascontiguousarray(t, dtype=np.int64).copy()
    w = np.ascontiguousarray(w, dtype=np.float64)
    served = served_by_train(w, t).astype(np.float64)
    own = w[np.arange(w.shape[0]), t]
    # the compiled steps (:mod:`.search_kernel`), in chunks between clock checks where a
    # deadline is set (none by default: deterministic)
    chunk = max_iter if deadline == math.inf else 8
    done = 0
    while done < max_iter:
        steps = min(chunk, max_iter - done)
        if search_steps(w, t, served, own, float(target), steps, k_swap):
            break
        done += steps
        if time.perf_counter() > deadline:
            break
    return t
