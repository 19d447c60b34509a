"""The compiled (numba) kernels of the class counts (:mod:`.counts_np` describes the method
and is the interface) after the LP (:mod:`.class_lp`): the water-fill of one class onto given
levels, the placement of the elements the rounded LP leaves, the class trades, and the loop
over a batch of instances.

One file on purpose: numba's on-disk cache (``cache=True``) is keyed on the source file of each
compiled function only, so a kernel calling a kernel of another file would keep running a
stale copy of it after that file changes (the LP's counts therefore come in as arrays).

Every kernel takes its float constants in ``cst = [0, 1, 1 - 16 eps, 1 + 4 eps, inf]`` of the
weights' dtype (numba would promote float32 arithmetic with Python constants to float64) and
its work arrays from the caller (no allocation per instance).
"""

from __future__ import annotations

import numba
import numpy as np

#: instances of at most this many (class, train) pairs also run the trades from the sequential
#: fill and keep the better counts (both are cheap there; the two local optima differ)
BOTH_STARTS_MAX_PAIRS = 16


@numba.njit(cache=True)
def _fill_levels(s, h, cnt, cst, k, lv, order):  # pragma: no cover - compiled
    """:func:`fill_levels` compiled: counts ``k [M]`` (floats, integral, ``sum = cnt``) of
    ``cnt`` alike elements with weights ``h [M]`` onto levels ``s [M]`` (``order``: work)."""
    m = h.shape[0]
    zero, one, shrink, inf = cst[0], cst[1], cst[2], cst[4]
    base = cnt - m
    if base < zero:
        base = zero
    anys = False
    for j in range(m):
        if s[j] != 0:
            anys = True
    if anys:  # the water level: the lowest over prefixes of the trains sorted by level
        for j in range(m):  # stable insertion sort of the train indices by level
            order[j] = j
            i = j
            while i > 0 and s[order[i - 1]] > s[j]:
                order[i] = order[i - 1]
                i -= 1
            order[i] = j
        num = zero
        den = zero
        lev = inf
        for jj in range(m):
            j = order[jj]
            inv = one / h[j]
            num = num + s[j] * inv
            den = den + inv
            v = (base + num) / den
            if v < lev:
                lev = v
    else:
        tot = zero
        for j in range(m):
            tot = tot + one / h[j]
        lev = base / tot
    total = zero
    for j in range(m):
        q = (lev - s[j]) / h[j]
        if q > 0 and q != inf:
            c = np.ceil(q * shrink)
            k[j] = c if c < cnt else cnt
        else:
            k[j] = zero
        total = total + k[j]
        lv[j] = s[j] + k[j] * h[j]
    for _ in range(m):  # the last elements one at a time to the first worst train
        if total >= cnt:
            break
        i = 0
        for j in range(1, m):
            if lv[j] < lv[i]:
                i = j
        k[i] = k[i] + one
        lv[i] = s[i] + k[i] * h[i]
        total = total + one
    if total < cnt:  # float rounding: the rest to the worst train
        i = 0
        for j in range(1, m):
            if lv[j] < lv[i]:
                i = j
        k[i] = k[i] + (cnt - total)
    elif total > cnt:  # an overshoot from the largest count
        i = 0
        for j in range(1, m):
            if k[j] > k[i]:
                i = j
        k[i] = k[i] - (total - cnt)


@numba.njit(cache=True)
def _trade_round(kk, h, cst, ws, iws):  # pragma: no cover - compiled
    """One trade (module docstring, step 3) on ``kk [G, M]`` in place, the levels ``ws[0]``
    kept up to date; whether it made one. ``ws``, ``iws``: as :func:`_trades`."""
    g, m = h.shape
    zero, one, grow = cst[0], cst[1], cst[3]
    s, hva, hvb, ymax, sv, ysv, hb, kb = ws[0], ws[1], ws[2], ws[3], ws[4], ws[5], ws[6], ws[7]
    vs, onb = iws[0], iws[1]
    b = 0
    for j in range(1, m):
        if s[j] < s[b]:
            b = j
    sb = s[b]
    nb = 0
    for c in range(g):
        hb[c] = h[c, b]
        kb[c] = kk[c, b]
        if kb[c] > 0:
            onb[nb] = c  # the classes on b
            nb += 1
    for j in range(m):  # v*(a): the class on b giving a the most per unit b loses
        bc = -1
        for i in range(nb):  # the largest h[c, j] / hb[c] (compared by cross-multiplying)
            c = onb[i]
            if bc < 0 or h[c, j] * hb[bc] > h[bc, j] * hb[c]:
                bc = c
        if bc < 0:
            vs[j] = -1
            hva[j] = zero
            hvb[j] = one
            ymax[j] = zero
        else:
            vs[j] = bc
            hva[j] = h[bc, j]
            hvb[j] = hb[bc]
            ymax[j] = kb[bc]
        sv[j] = hva[j] + hvb[j]
        ysv[j] = ymax[j] * sv[j] + (s[j] - sb)
    best = sb * grow  # a trade must lift the pair's lower level above this
    found = False
    bu = 0
    ba = 0
    bx = zero
    by = zero
    for c in range(g):
        hub = hb[c]
        for j in range(m):
            xm = kk[c, j]
            if xm <= 0 or j == b:  # x = 0 leaves b at most where it is
                continue
            hua = h[c, j]
            sj = s[j]
            su = hua + hub
            ym = ymax[j] if c != vs[j] else zero
            hv_a = hva[j]
            hv_b = hvb[j]
            # no (x, y) lifts min(f1, f2) above (hub f1 + hua f2) / su, f2(x_max, 0) or
            # f1(0, y_max)
            if not (xm * hub + sb > best and ym * hv_a + sj > best):
                continue
            gain = hub * hv_a - hua * hv_b
            top = hub * sj + hua * sb
            if gain > 0:
                top = top + ym * gain
            if not top * grow > best * su:
                continue
            dj = sj - sb
            # y = 0: x where the levels meet (rounded both ways) and x = x_max
            z = np.floor(dj / su)
            for t in range(3):
                if t == 0:
                    x = z
                elif t == 1:
                    x = z + one
                else:
                    x = xm
                x = min(max(x, zero), xm)
                if x > 0:
                    lo = min(sj - x * hua, x * hub + sb)
                    if lo > best:
                        best, found, bu, ba, bx, by = lo, True, c, j, x, zero
            if ym > 0:
                # y = y_max: x where the levels meet, and x = x_max (then y where they meet)
                z = np.floor(ysv[j] / su)
                for t in range(3):
                    if t == 0:
                        x = z
                    elif t == 1:
                        x = z + one
                    else:
                        x = xm
                    x = min(max(x, zero), xm)
                    lo = min((sj - x * hua) + ym * hv_a, (x * hub + sb) - ym * hv_b)
                    if lo > best:
                        best, found, bu, ba, bx, by = lo, True, c, j, x, ym
                if xm > 0:
                    z = np.floor((xm * su - dj) / sv[j])
                    for t in range(2):
                        y = z if t == 0 else z + one
                        y = min(max(y, zero), ym)
                        lo = min((sj - xm * hua) + y * hv_a, (xm * hub + sb) - y * hv_b)
                        if lo > best:
                            best, found, bu, ba, bx, by = lo, True, c, j, xm, y
    if not found:
        return False
    kk[bu, ba] -= bx
    kk[bu, b] += bx
    if by > 0:
        v = vs[ba]
        kk[v, b] -= by
        kk[v, ba] += by
    _level(kk, h, s, ba)  # only the two trains' levels change
    _level(kk, h, s, b)
    return True


@numba.njit(cache=True)
def _level(kk, h, s, j):  # pragma: no cover - compiled
    """``s[j] = sum_g kk[g, j] h[g, j]`` (the trades' train levels, always summed this way)."""
    v = kk[0, j] * h[0, j]
    for c in range(1, h.shape[0]):
        v = v + kk[c, j] * h[c, j]
    s[j] = v


@numba.njit(cache=True)
def _place_rest(h, cnt, cst, kk, ws, iws):  # pragma: no cover - compiled
    """Each class's elements that ``kk [G, M]`` does not place yet, water-filled
    (:func:`_fill_levels`) onto the levels reached, class by class (from empty counts: the
    sequential fill)."""
    g, m = h.shape
    acc, k, lv = ws[0], ws[1], ws[2]
    for j in range(m):
        v = cst[0]
        for c in range(g):
            v = v + kk[c, j] * h[c, j]
        acc[j] = v
    for c in range(g):
        left = cnt[c]
        for j in range(m):
            left = left - kk[c, j]
        if left > 0:
            _fill_levels(acc, h[c], left, cst, k, lv, iws[0])
            for j in range(m):
                kk[c, j] += k[j]
                acc[j] = acc[j] + k[j] * h[c, j]


@numba.njit(cache=True)
def _place_greedy(h, cnt, cst, kk, ws):  # pragma: no cover - compiled
    """The elements ``kk [G, M]`` does not place yet one at a time: to the worst train, from
    the class (with elements left) that serves it best."""
    g, m = h.shape
    acc, left = ws[0], ws[1]
    for j in range(m):
        v = cst[0]
        for c in range(g):
            v = v + kk[c, j] * h[c, j]
        acc[j] = v
    tot = cst[0]
    for c in range(g):
        v = cnt[c]
        for j in range(m):
            v = v - kk[c, j]
        left[c] = v
        tot = tot + v
    while tot > 0:
        b = 0
        for j in range(1, m):
            if acc[j] < acc[b]:
                b = j
        bc = -1
        for c in range(g):
            if left[c] > 0 and (bc < 0 or h[c, b] > h[bc, b]):
                bc = c
        kk[bc, b] += cst[1]
        left[bc] -= cst[1]
        acc[b] = acc[b] + h[bc, b]
        tot = tot - cst[1]


@numba.njit(cache=True)
def _trades(kk, h, cst, rounds, ws, iws):  # pragma: no cover - compiled
    """At most ``rounds`` trades (:func:`_trade_round`) on ``kk``; how many were made. ``ws``
    ``[8, max(G, M)]`` and ``iws`` ``[2, max(G, M)]``: work arrays (``ws[0]``: the levels)."""
    for j in range(h.shape[1]):
        _level(kk, h, ws[0], j)
    made = 0
    for _ in range(rounds):
        if not _trade_round(kk, h, cst, ws, iws):
            break
        made += 1
    return made


@numba.njit(cache=True)
def _one_instance(h, cnt, kf, lp_ok, cst, rounds, kk, k2, ws, iws):  # pragma: no cover
    """Class counts of one instance ``h [G, M]``, ``cnt [G]`` into ``kk [G, M]``: the LP's
    counts ``kf [G, M]`` rounded down and the rest placed greedily (where the simplex finished,
    ``lp_ok``; else the sequential fill), then at most ``rounds`` trades; with at most
    ``BOTH_STARTS_MAX_PAIRS`` (class, train) pairs also the trades from the sequential fill
    (in ``k2 [G, M]``), the better result kept. Returns the trades made."""
    g, m = h.shape
    kk[:, :] = cst[0]
    full = 0  # classes with elements (batches pad with empty ones: they change nothing)
    for c in range(g):
        full += cnt[c] > 0
    if full <= 1 or m == 1:
        _place_rest(h, cnt, cst, kk, ws, iws)  # one class: the water-fill is the optimum
        return 0
    if lp_ok:
        for c in range(g):
            for j in range(m):
                kk[c, j] = min(max(np.floor(kf[c, j] + 1e-6), 0.0), float(cnt[c]))
        _place_greedy(h, cnt, cst, kk, ws)
    else:
        _place_rest(h, cnt, cst, kk, ws, iws)
    made = _trades(kk, h, cst, rounds, ws[3:], iws)
    if full * m <= BOTH_STARTS_MAX_PAIRS:  # small: the sequential fill's trades too, the better
        k2[:, :] = cst[0]
        _place_rest(h, cnt, cst, k2, ws, iws)
        made += _trades(k2, h, cst, rounds, ws[3:], iws)
        if _worst(k2, h) > _worst(kk, h):
            kk[:, :] = k2
    return made


@numba.njit(cache=True)
def _worst(kk, h):  # pragma: no cover - compiled
    """``min_m sum_g kk[g, m] h[g, m]``."""
    g, m = h.shape
    lo = np.inf
    for j in range(m):
        v = kk[0, j] * h[0, j]
        for c in range(1, g):
            v = v + kk[c, j] * h[c, j]
        lo = min(lo, v)
    return lo


@numba.njit(cache=True)
def counts_kernel(h, cnt, kf, lp_ok, cst, rounds, out):  # pragma: no cover - compiled
    """:func:`_one_instance` for every instance of ``h [B, G, M]``, ``cnt [B, G]`` (``h``'s
    dtype) with the LP counts ``kf [B, G, M]`` and flags ``lp_ok [B]`` of
    :func:`.class_lp.lp_counts_batch` into ``out [B, G, M]``; returns the trades made in all."""
    bsz, g, m = h.shape
    mx = max(g, m)
    k2 = np.zeros((g, m), h.dtype)
    ws = np.zeros((11, mx), h.dtype)
    iws = np.zeros((2, mx), np.int64)
    made = 0
    for i in range(bsz):
        made += _one_instance(h[i], cnt[i], kf[i], lp_ok[i], cst, rounds, out[i], k2, ws, iws)
    return made


@numba.njit(cache=True)
def swaps_kernel(kk, h, cst, rounds):  # pragma: no cover - compiled
    """Trades only (step 3) on every instance of ``kk [B, G, M]`` in place."""
    bsz, g, m = h.shape
    mx = max(g, m)
    ws = np.zeros((8, mx), h.dtype)
    iws = np.zeros((2, mx), np.int64)
    for i in range(bsz):
        _trades(kk[i], h[i], cst, rounds, ws, iws)


@numba.njit(cache=True)
def realize_kernel(score, starts, kk, t):  # pragma: no cover - compiled
    """The selection of :func:`.multiclass.realize_class_counts`: within every class
    ``starts[c]:starts[c + 1]``, the trains in increasing order of ``kk[c]`` (int64, stable)
    take the ``kk[c, j]`` free elements of highest ``score[:, j]`` (stable: ties the lower
    index first) into ``t``."""
    for c in range(starts.size - 1):
        lo = starts[c]
        size = starts[c + 1] - lo
        free = np.ones(size, np.bool_)
        idx = np.empty(size, np.int64)
        key = np.empty(size)
        for j in np.argsort(kk[c], kind="mergesort"):
            if kk[c, j] == 0:
                continue
            nf = 0
            for i in range(size):
                if free[i]:
                    idx[nf] = i
                    key[nf] = -score[lo + i, j]
                    nf += 1
            o = np.argsort(key[:nf], kind="mergesort")
            for q in range(min(kk[c, j], nf)):
                e = idx[o[q]]
                t[lo + e] = j
                free[e] = False
