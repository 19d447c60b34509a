"""The LP relaxation of the class counts (:mod:`.counts_np` describes the method) by the
revised simplex, compiled (numba): :func:`lp_counts` for one instance (whose dual prices also
give ``exact`` a class bound, :func:`.multiclass.class_lp_bound`) and :func:`lp_counts_batch`,
the start of :func:`.class_kernels.counts_kernel` for a batch of instances.

No kernel here calls a kernel of another file, nor is called by one: numba's on-disk cache
(``cache=True``) is keyed on the source file of each compiled function only, so a caller in
another file would keep running a stale copy after this file changes. The batch's LP counts
therefore pass between the two files as arrays (through :func:`.counts_np.class_counts_batch`).
"""

from __future__ import annotations

import numba
import numpy as np

#: the simplex stops after this many pivots per row (the callers then fall back)
LP_PIVOTS_PER_ROW = 50


@numba.njit(cache=True)
def lp_counts(h, cnt, off, binv, xb, basis, kout, lam):  # pragma: no cover - compiled
    """The LP relaxation ``max Z`` s.t. ``Z <= off[m] + sum_g k[g, m] h[g, m]`` for every train
    (``off >= 0``), ``sum_m k[g, m] <= cnt[g]``, ``k >= 0`` by the revised primal simplex from
    the slack basis (float64, explicit basis inverse ``binv [R, R]``, ``R = M + G`` rows;
    ``h`` (scaled in place) and ``off`` divided by the largest weight; Dantzig's entering rule,
    ties and the ratio test's ties to the lowest index; empty classes never enter). Columns:
    ``k[g, m]`` at ``g * M + m``, ``Z`` at ``G M``, the train rows' slacks, then the class
    rows'. Writes the counts into ``kout [G, M]`` and the train rows' dual prices (normalised
    to sum 1, the LP's ``lambda``) into ``lam [M]``; returns whether it reached the optimum
    within ``LP_PIVOTS_PER_ROW`` pivots per row."""
    g, m = h.shape
    gm = g * m
    rows = m + g
    sc = 0.0
    for c in range(g):
        for j in range(m):
            sc = max(sc, h[c, j])
    for c in range(g):
        for j in range(m):
            h[c, j] /= sc
    binv[:, :] = 0.0
    for r in range(rows):
        binv[r, r] = 1.0
        basis[r] = gm + 1 + r
        xb[r] = off[r] / sc if r < m else cnt[r - m]
    u = np.empty(rows)
    zcol = np.empty(rows)  # B^-1 times Z's column (the sum of the train columns of B^-1)
    for r in range(rows):
        zcol[r] = 1.0 if r < m else 0.0
    tol = 1e-12
    rz = -1  # the row where Z is basic
    done = False
    for _ in range(LP_PIVOTS_PER_ROW * rows):
        # reduced costs d_j = c_j - y A_j with y = c_B B^-1 (row rz of binv, or 0)
        e = -1
        best = tol
        if rz >= 0:
            y = binv[rz]
            for c in range(g):
                if cnt[c] <= 0:
                    continue  # an empty class (batches pad with them): as if absent
                yc = y[m + c]
                for j in range(m):
                    d = y[j] * h[c, j] - yc
                    if d > best:
                        best = d
                        e = c * m + j
            d = 1.0
            for j in range(m):
                d -= y[j]
            if d > best:
                best = d
                e = gm
            for r in range(rows):
                if -y[r] > best:
                    best = -y[r]
                    e = gm + 1 + r
        else:
            e = gm  # only Z has a positive cost
        if e < 0:
            done = True
            break
        # the entering column in the current basis: u = B^-1 A_e
        if e < gm:
            c, j = e // m, e % m
            hc = h[c, j]
            for r in range(rows):
                u[r] = binv[r, m + c] - hc * binv[r, j]
        elif e == gm:
            for r in range(rows):
                u[r] = zcol[r]
        else:
            for r in range(rows):
                u[r] = binv[r, e - gm - 1]
        lv = -1
        br = 0.0
        for r in range(rows):
            if u[r] > tol:
                q = xb[r] / u[r]
                if lv < 0 or q < br or (q == br and basis[r] < basis[lv]):
                    lv = r
                    br = q
        if lv < 0:
            break  # unbounded: cannot happen (Z <= the weakest train's total)
        for r in range(rows):
            if r != lv:
                xb[r] -= br * u[r]
        xb[lv] = br
        p = u[lv]
        for i in range(rows):
            binv[lv, i] /= p
        zcol[lv] /= p
        for r in range(rows):
            f = u[r]
            if r != lv and f != 0.0:
                for i in range(rows):
                    binv[r, i] -= f * binv[lv, i]
                zcol[r] -= f * zcol[lv]
        if basis[lv] == gm:
            rz = -1
        basis[lv] = e
        if e == gm:
            rz = lv
    kout[:, :] = 0.0
    for r in range(rows):
        v = basis[r]
        if v < gm:
            kout[v // m, v % m] = xb[r]
    tot = 0.0
    for j in range(m):
        lam[j] = max(binv[rz, j], 0.0) if rz >= 0 else 1.0
        tot += lam[j]
    for j in range(m):
        lam[j] = lam[j] / tot if tot > 0 else 1.0 / m
    return done


@numba.njit(cache=True)
def lp_counts_batch(h, cnt, kout, ok):  # pragma: no cover - compiled
    """:func:`lp_counts` (no offsets) for every instance of ``h [B, G, M]``, ``cnt [B, G]``
    (float32 or float64): the LP counts into ``kout [B, G, M]`` (float64) and whether the
    simplex finished into ``ok [B]`` (bool). Instances with at most one non-empty class or one
    train are skipped (``ok`` False: the water-fill is their optimum)."""
    bsz, g, m = h.shape
    rows = m + g
    binv = np.zeros((rows, rows))
    xb = np.zeros(rows)
    basis = np.zeros(rows, np.int64)
    h64 = np.zeros((g, m))
    c64 = np.zeros(g)
    off = np.zeros(m)
    lam = np.zeros(m)
    for i in range(bsz):
        full = 0  # classes with elements (batches pad with empty ones: they change nothing)
        for c in range(g):
            full += cnt[i, c] > 0
        ok[i] = False
        if full <= 1 or m == 1:
            continue
        for c in range(g):
            c64[c] = cnt[i, c]
            for j in range(m):
                h64[c, j] = h[i, c, j]
        ok[i] = lp_counts(h64, c64, off, binv, xb, basis, kout[i], lam)


@numba.njit(cache=True)
def _residual_lp(h, cnt, off, kfix, free, work, binv, xb, basis, kout, lam):  # pragma: no cover
    """:func:`lp_counts` on what the fixed counts ``kfix [G, M]`` leave: the classes' remaining
    supply, the trains' levels so far as offsets, only the ``free`` pairs. The LP's value
    (``-inf`` if the simplex did not finish or a class is over-committed); its counts in
    ``kout``."""
    g, m = h.shape
    cc = np.empty(g)
    oo = np.empty(m)
    for c in range(g):
        s = cnt[c]
        for j in range(m):
            s -= kfix[c, j]
        if s < 0:
            return -np.inf
        cc[c] = s
    wmax = 0.0
    for j in range(m):
        s = off[j]
        for c in range(g):
            s += kfix[c, j] * h[c, j]
            work[c, j] = h[c, j] if free[c, j] else 0.0
            wmax = max(wmax, work[c, j])
        oo[j] = s
    kout[:, :] = 0.0
    if wmax > 0.0 and not lp_counts(work, cc, oo, binv, xb, basis, kout, lam):
        return -np.inf
    val = np.inf
    for j in range(m):
        s = oo[j]
        for c in range(g):
            if free[c, j]:
                s += kout[c, j] * h[c, j]
        val = min(val, s)
    return val


@numba.njit(cache=True)
def lp_dive(h, cnt, off, kfix):  # pragma: no cover - compiled
    """Integer class counts ``kfix [G, M]`` by diving on the LP of :func:`lp_counts` (weights
    ``h [G, M] >= 0``, supplies ``cnt [G]``, offsets ``off [M] >= 0``; ``h`` is not changed):
    solve the LP, fix its fractional count of the largest weight (the pair whose rounding
    costs a train most) at its floor or its ceiling, whichever leaves the larger LP value, and
    repeat until the LP's counts are integral (then rounded into ``kfix``). The counts may
    leave a few elements of a class unused (the LP's supply rows are ``<=``); the caller
    places them. Returns whether every LP finished (``kfix`` holds the counts fixed so far
    otherwise)."""
    g, m = h.shape
    rows = m + g
    binv = np.zeros((rows, rows))
    xb = np.zeros(rows)
    basis = np.zeros(rows, np.int64)
    kout = np.zeros((g, m))
    kbr = np.zeros((g, m))
    lam = np.zeros(m)
    work = np.zeros((g, m))
    free = np.ones((g, m), np.bool_)
    kfix[:, :] = 0
    val = _residual_lp(h, cnt, off, kfix, free, work, binv, xb, basis, kout, lam)
    if val == -np.inf:
        return False
    for _ in range(g * m + 1):  # each round fixes one pair
        pick = -1
        wbest = -1.0
        for c in range(g):
            for j in range(m):
                f = kout[c, j] - np.floor(kout[c, j])
                if free[c, j] and 1e-7 < f < 1.0 - 1e-7 and h[c, j] > wbest:
                    wbest = h[c, j]
                    pick = c * m + j
        if pick < 0:
            for c in range(g):
                for j in range(m):
                    if free[c, j]:
                        kfix[c, j] = np.rint(kout[c, j])
            return True
        c, j = pick // m, pick % m
        lo = np.floor(kout[c, j])
        free[c, j] = False
        kfix[c, j] = lo + 1.0
        v_up = _residual_lp(h, cnt, off, kfix, free, work, binv, xb, basis, kbr, lam)
        kfix[c, j] = lo
        v_lo = _residual_lp(h, cnt, off, kfix, free, work, binv, xb, basis, kout, lam)
        if v_up > v_lo:
            kfix[c, j] = lo + 1.0
            kout[:, :] = kbr
            v_lo = v_up
        if v_lo == -np.inf:
            return False
    return False
