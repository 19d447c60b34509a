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
def _top_into(src, lo, hi, r, k, out, rk):  # pragma: no cover - compiled
    """The ``k >= 0`` entries of ``src[lo:hi]`` with the largest ``r`` (``r[i]`` belongs to
    ``src[lo + i]``) into ``out``, in decreasing order of ``r`` (ties: the earlier entry
    first), or all of them in their own order if there are at most ``k``; returns how many.
    ``rk [k]``: work (the kept ``r``)."""
    size = hi - lo
    if k == 0:
        return 0
    if size <= k:
        for i in range(size):
            out[i] = src[lo + i]
        return size
    cnt = 0
    for i in range(size):
        v = r[i]
        if cnt == k and not v > rk[k - 1]:
            continue
        p = cnt if cnt < k else k - 1  # insertion point: after every entry with r >= v
        while p > 0 and rk[p - 1] < v:  # p <= k - 1 throughout
            rk[p] = rk[p - 1]
            out[p] = out[p - 1]
            p -= 1
        rk[p] = v
        out[p] = src[lo + i]
        if cnt < k:
            cnt += 1
    return cnt


@numba.njit(cache=True)
def search_steps(w, t, served, own, target, iters, k_swap):  # pragma: no cover - compiled
    """At most ``iters`` steps of the local search on ``train_of = t [N]`` with its served
    weights ``served [M]`` and ``own[n] = w[n, t[n]]`` (all updated in place). Returns ``1``
    when it stopped (``target`` reached or no improving step), ``0`` when ``iters`` ran out.

    Each step buckets the elements by train (in increasing index) once, keeps the swap
    candidates in work arrays allocated once per call, and skips an element ``a`` when no
    candidate ``b`` can make the swap better than the best step so far (an upper bound from
    the smallest ``w[b, m0]`` and the largest ``w[b, j]`` among them: every operation is
    monotone in them, so the step chosen is the same as without the bound)."""
    n, m = w.shape
    start = np.zeros(m + 1, np.int64)
    members = np.empty(n, np.int64)
    fill = np.empty(m, np.int64)
    r = np.empty(n)
    a_top = np.empty(k_swap, np.int64)
    b_top = np.empty(k_swap, np.int64)
    rk = np.empty(k_swap)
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
        # swaps, per partner train j, among ratio-ranked candidates; the elements of every
        # train in increasing index (a counting sort of t)
        for j in range(m + 1):
            start[j] = 0
        for a in range(n):
            start[t[a] + 1] += 1
        for j in range(m):
            start[j + 1] += start[j]
            fill[j] = start[j]
        for a in range(n):
            members[fill[t[a]]] = a
            fill[t[a]] += 1
        b0, b1 = start[m0], start[m0 + 1]
        if b1 > b0:
            for j in range(m):
                if j == m0:
                    continue
                a0, a1 = start[j], start[j + 1]
                if a1 == a0:
                    continue
                for i in range(a1 - a0):
                    e = members[a0 + i]
                    r[i] = w[e, m0] / max(w[e, j], 1e-300)
                na = _top_into(members, a0, a1, r, k_swap, a_top, rk)
                for i in range(b1 - b0):
                    e = members[b0 + i]
                    r[i] = w[e, j] / max(w[e, m0], 1e-300)
                nb = _top_into(members, b0, b1, r, k_swap, b_top, rk)
                lo0 = np.inf
                hij = -np.inf
                for ib in range(nb):
                    lo0 = min(lo0, w[b_top[ib], m0])
                    hij = max(hij, w[b_top[ib], j])
                for ia in range(na):
                    a = a_top[ia]
                    if not min(z + w[a, m0] - lo0, served[j] - w[a, j] + hij) > best:
                        continue
                    for ib in range(nb):
                        b = b_top[ib]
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
