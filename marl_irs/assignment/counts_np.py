"""The ``fast`` class counts for one instance in numpy (``B = 1``): :func:`class_counts_np` is
:func:`marl_irs.assignment.counts.class_counts` (the water-fill onto the levels, then the class
trades) for one instance, with the same candidates, tie order, acceptance test and arithmetic
in the weights' dtype, so that it returns the same counts (tests/test_sim_single.py checks 400
random instances per dtype). At ``B = 1`` every eager torch operation costs ~2-5 µs of
dispatch; these run on Python floats and small numpy arrays instead. Used by the simulator's
one-environment kernels (:mod:`marl_irs.sim.single`) and by ``exact``'s class stage (its warm
start)."""

from __future__ import annotations

import math

import numpy as np

from marl_irs.assignment.classes import CLASS_SWAP_ROUNDS

__all__ = ["class_counts_np", "class_swaps_np", "fill_class", "fill_levels"]

_SHRINK: dict = {}  # fill_class's 1 - 16 eps per dtype


def fill_class(h: np.ndarray, cnt: int) -> np.ndarray:
    """Counts ``k [M]`` (int64, ``sum k = cnt``) of ``cnt`` identical elements with weights
    ``h [M] > 0`` that maximise ``min_m k_m h_m``: :func:`marl_irs.assignment.counts.count_split`
    (:func:`fill_levels` from empty trains, whose water level is ``(cnt - M)^+ / sum_m 1/h_m``).
    Python floats (float64): M is small."""
    shrink = _SHRINK.get(h.dtype)
    if shrink is None:
        shrink = _SHRINK[h.dtype] = 1.0 - 16.0 * float(np.finfo(h.dtype).eps)
    return np.array(fill_levels([0.0] * h.shape[0], h.tolist(), cnt, shrink), dtype=np.int64)


def fill_levels(s: list, h: list, cnt: int, shrink: float) -> list[int]:
    """Counts ``k [M]`` (``sum k = cnt``) of ``cnt`` identical elements with weights ``h [M] > 0``
    onto trains at levels ``s [M]`` maximising ``min_m (s_m + k_m h_m)``: one instance of
    :func:`marl_irs.assignment.counts.fill_class`, step by step (its water level, ceilings,
    single elements to the first worst train, rounding leftover). ``s``, ``h``: lists of the
    dtype's scalars (Python floats for float64, ``np.float32``), so every operation rounds as
    torch's does; ``shrink`` is ``1 - 16 eps``."""
    m = len(h)
    base = max(cnt - m, 0)
    if any(s):  # the water level: the lowest over prefixes of the trains sorted by level
        num = den = 0.0 * h[0]
        lev = math.inf
        for j in sorted(range(m), key=s.__getitem__):  # stable, as torch's sort at these sizes
            inv = 1.0 / h[j]
            num = num + s[j] * inv
            den = den + inv
            lev = min(lev, (base + num) / den)
    else:  # empty trains: the full prefix's (count_split's) level
        lev = base / sum(1.0 / x for x in h)
    k = []
    for sj, x in zip(s, h):
        q = (lev - sj) / x
        k.append(min(math.ceil(q * shrink), cnt) if q > 0.0 and q != math.inf else 0)
    total = sum(k)
    lv = [sj + kj * x for sj, kj, x in zip(s, k, h)]
    for _ in range(m):
        if total >= cnt:
            break
        i = lv.index(min(lv))  # the first worst train
        k[i] += 1
        lv[i] = s[i] + k[i] * h[i]
        total += 1
    if total < cnt:  # float rounding or trains without weight: the rest to the worst train
        k[lv.index(min(lv))] += cnt - total
    elif total > cnt:  # an overshoot from the largest count
        k[k.index(max(k))] -= total - cnt
    return k


#: class_swaps_np's candidates per (u, a), candidate-major, and torch's index of each among
#: _swap_round's 11 (0, 1, 2: x = floor, floor + 1, x_max at y = 0; 3, 4, 6: the same at
#: y = y_max; 9, 10: y = floor, floor + 1 at x = x_max). Torch's 5, 7, 8 move nothing to the
#: worst train (x = 0): their level is at most s_b, so they never pass the acceptance test.
_INF = np.inf
_FORCE = np.array([[0, 0, _INF, 0, 0, _INF, _INF, _INF], [-_INF] * 3 + [_INF] * 3 + [0, 0]])
_OFF = np.array([[0.0, 1, 0, 0, 1, 0, 0, 0], [0.0, 0, 0, 0, 0, 0, 0, 1]])  # floor + 1 columns
_COLB = np.array([0.0, 0, 0, 1, 1, 0, 0, 0])  # the x edge at y = y_max


def _levels(kk: np.ndarray, h: np.ndarray) -> np.ndarray:
    """``(kk * h).sum(0)`` in the order torch sums ``[1, G, M]`` over ``G`` on the CPU:
    sequential up to 4 classes, else its cascade sum (4 interleaved partial sums, the
    leftover rows into the first, then the partials in order)."""
    p = kk * h
    g = p.shape[0]
    if g > 4:
        q = g // 4
        acc = np.add.reduce(p[: 4 * q].reshape(q, 4, -1), axis=0)  # sequential over q
        p = [acc[0], *p[4 * q :], *acc[1:]]
    s = p[0]
    for x in p[1:]:
        s = s + x
    return s


def class_swaps_np(kk: np.ndarray, h: np.ndarray, rounds: int) -> np.ndarray:
    """:func:`marl_irs.assignment.counts.class_swaps` for one instance: counts ``kk [G, M]``
    improved by trades between the worst train ``b`` and each other train ``a`` for class
    weights ``h [G, M] > 0``, at most ``rounds`` rounds; a new float array.

    As torch's ``_swap_round``: ``x`` of class ``u`` from ``a`` to ``b`` and ``y`` of the class
    ``v*(a)`` on ``b`` with the largest ``h_va / h_vb`` back, the same candidates evaluated with
    the same operations in ``h``'s dtype, the first best in torch's (candidate, u, a) order,
    made when its level exceeds ``s_b (1 + 4 eps)``; stops at the first round without one."""
    (g, m), dt = h.shape, h.dtype
    kk = kk.astype(dt)
    if m < 2 or rounds <= 0:
        return kk
    grow = dt.type(1.0 + 4.0 * float(np.finfo(dt).eps))
    # per column: +inf pins x (row 0) / y (row 1) to its upper end after clipping, -inf to 0
    force4 = np.broadcast_to(_FORCE.astype(dt)[:, :, None, None], (2, 8, g, m))
    off4 = _OFF.astype(dt)[:, :, None, None]
    colb2 = _COLB.astype(dt)[:, None]
    ar_g, ar_m = np.arange(g)[:, None], np.arange(m)
    su_all = h[None] + h.T[:, :, None]  # [b, G, M]: h_ua + h_ub
    num, z = np.empty((2, 2, 8, g, m), dt)
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):  # inf as torch's
        for _ in range(rounds):
            if not _swap_round(kk, h, (force4, off4, colb2, ar_g, ar_m, su_all, num, z), grow):
                break
    return kk


def _swap_round(kk: np.ndarray, h: np.ndarray, ws: tuple, grow: np.floating) -> bool:
    """One round of :func:`class_swaps_np` on ``kk`` in place (``ws``: its work arrays);
    whether it made a trade."""
    force4, off4, colb2, ar_g, ar_m, su_all, num, z = ws
    g, m = h.shape
    s = _levels(kk, h)
    b = int(s.argmin())
    sb = s[b]
    hb, kb = h[:, b], kk[:, b]
    eff = h / hb[:, None]
    eff[kb <= 0] = -1.0
    vs = eff.argmax(0)  # [M] v*(a), the first best class
    hva, hvb = h[vs, ar_m], hb[vs]
    ymax = np.where(eff[vs, ar_m] > 0, kb[vs], 0.0).astype(h.dtype, copy=False)
    su = su_all[b]
    sv = hva + hvb  # [M]
    diff = s - sb
    # x edges: (diff + y (h_va + h_vb)) / (h_ua + h_ub); y edges: (x_max (..) - diff) / (..)
    t0 = colb2 * (ymax * sv)
    t0 += diff
    np.add(t0[:, None, :], force4[0], out=num[0])
    t1 = kk * su
    t1 -= diff
    np.add(t1, force4[1], out=num[1])
    np.divide(num[0], su, out=z[0])
    np.divide(num[1], sv, out=z[1])
    np.floor(z, out=z)
    z += off4
    np.maximum(z, 0.0, out=z)
    np.minimum(z[0], kk, out=z[0])
    np.minimum(z[1], ymax, out=z[1])
    x, y = z[0], z[1]
    f1 = s - x * h
    f1 += y * hva
    f2 = x * hb[:, None]
    f2 += sb
    f2 -= y * hvb
    lo = np.minimum(f1, f2)
    lo[:, :, b] = -np.inf
    lo[3:, ar_g == vs] = -np.inf  # u == v* with y > 0
    i = int(lo.argmax())
    if not lo.flat[i] > sb * grow:
        return False
    r = i % (g * m)
    u, a = divmod(r, m)
    xi, yi, v = x.flat[i], y.flat[i], int(vs[a])
    kk[u, a] -= xi
    kk[u, b] += xi
    kk[v, b] -= yi
    kk[v, a] += yi
    return True


def class_counts_np(h: np.ndarray, cnt) -> np.ndarray:
    """Counts ``kk [G, M]`` (int64, row ``g`` sums to ``cnt[g]``) of ``G`` classes of alike
    elements with class weights ``h [G, M] > 0`` (float32 or float64): one instance of
    :func:`marl_irs.assignment.counts.class_counts` (default rounds): :func:`fill_levels` class
    by class onto the levels before, then :func:`class_swaps_np` (``G > 1``)."""
    (g, m), dt = h.shape, h.dtype
    shrink = 1.0 - 16.0 * float(np.finfo(dt).eps)
    rows = h.tolist() if dt == np.float64 else list(h)  # scalars that round as torch does
    acc = [0.0 * rows[0][0]] * m
    ks = []
    for j in range(g):
        hj = rows[j] if dt == np.float64 else list(rows[j])
        k = fill_levels(acc, hj, int(cnt[j]), shrink)
        acc = [x + kj * y for x, kj, y in zip(acc, k, hj)]
        ks.append(k)
    kk = np.array(ks, dtype=dt)
    if g > 1:
        kk = class_swaps_np(kk, h, CLASS_SWAP_ROUNDS * g * m)
    return kk.astype(np.int64)
