"""Valid upper bounds on the optimum of eq. 9 (numpy, one instance, float64): the counting
bound, the Lagrangian (LP-dual) bound by subgradient steps or by smoothed Newton steps on the
dual, and the split counting + LP bound."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from marl_irs.assignment.base import BOUND_SLACK

#: :func:`lp_newton` works on groups of consecutive elements (their weights summed) so that at
#: most about this many remain (neighbouring elements of one IRS have nearly equal weights).
LP_NEWTON_GROUPS = 2_500
#: :func:`lp_newton`: smoothing levels (relative to each element's best score), 2 steps each.
LP_NEWTON_MU = (1e-3, 3e-4, 1e-4, 3e-5, 1e-5, 3e-6)


def prefix_sums(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-train descending order ``[N, M]`` and prefix sums ``P[m, k]`` of the top-k,
    ``[M, N+1]``."""
    order = np.argsort(-w, axis=0, kind="stable")
    top = np.take_along_axis(w, order, 0)
    pref = np.zeros((w.shape[1], w.shape[0] + 1))
    np.cumsum(top.T, axis=1, out=pref[:, 1:])
    return order, pref


def count_bound_from_prefix(pref: np.ndarray, n: int) -> tuple[float, np.ndarray]:
    """Largest ``Z`` with ``sum_m c_m(Z) <= N``; also the counts ``c_m(Z)``."""
    m = pref.shape[0]
    cand = np.unique(pref[:, 1:])
    cand = cand[cand > 0]

    def need(z: float) -> np.ndarray:
        return np.array([np.searchsorted(pref[j], z, "left") for j in range(m)])

    if cand.size == 0:
        return 0.0, np.zeros(m, dtype=np.int64)
    lo, hi = 0, cand.size - 1
    if need(cand[0]).sum() > n:
        return 0.0, np.zeros(m, dtype=np.int64)
    while lo < hi:
        mid = (lo + hi + 1) // 2
        if need(cand[mid]).sum() <= n:
            lo = mid
        else:
            hi = mid - 1
    z = float(cand[lo])
    return z, need(z)


def count_bound(weights: Any) -> float:
    """Counting bound on the optimum of eq. 9 for ``[N, M]`` weights (valid upper bound).

    To reach ``Z`` train ``m`` needs at least ``c_m(Z)`` elements, the smallest ``k`` whose
    top-``k`` weights for ``m`` sum to ``>= Z``; the element sets are disjoint, so
    ``sum_m c_m(Z) <= N``. The bound is the largest such ``Z`` (inflated by ``BOUND_SLACK``).
    It is exact for identical elements (``far_field`` weights).
    """
    w = np.asarray(weights, dtype=np.float64)
    _, pref = prefix_sums(w)
    return count_bound_from_prefix(pref, w.shape[0])[0] * (1.0 + BOUND_SLACK)


def lagrangian_bound(weights: Any, lam: Any) -> float:
    """LP-dual bound ``sum_n max_m lam_m w[n, m] / sum_m lam_m`` (any ``lam >= 0``, not all 0).

    The Lagrangian of eq. 9's coupling constraints with multipliers ``lam`` (its minimum over
    ``lam`` is the LP relaxation); valid for every ``lam``. Inflated by ``BOUND_SLACK``.
    """
    w = np.asarray(weights, dtype=np.float64)
    lam = np.asarray(lam, dtype=np.float64)
    s = lam.sum()
    if not s > 0 or (lam < 0).any():
        raise ValueError("lam must be >= 0 and not all zero")
    return float((w * (lam / s)).max(1).sum()) * (1.0 + BOUND_SLACK)


def lp_bound(
    w: np.ndarray, served_hint: np.ndarray | None, target: float, iters: int = 40
) -> tuple[float, np.ndarray, np.ndarray | None]:
    """Best Lagrangian bound over multiplicative subgradient steps on ``lam`` (each iterate is a
    valid bound; stops early once the bound drops to ``target``); returns it, its ``lam`` and
    the best-balanced price assignment ``n -> argmax_m lam_m w[n, m]`` met on the way."""
    n, m = w.shape
    h = w.max(0)
    if (h <= 0).any():
        return 0.0, np.full(m, 1.0 / m), None  # a train no element serves: Z* = 0
    best_z, best_t = -1.0, None
    best, best_lam = math.inf, 1.0 / h
    if served_hint is not None and (served_hint > 0).all():
        best, best_lam = lagrangian_bound(w, 1.0 / served_hint), 1.0 / served_hint
    lam = 1.0 / h
    eta = 0.05
    ar = np.arange(n)
    for _ in range(iters):
        lam = lam / lam.sum()
        sc = w * lam
        arg = sc.argmax(1)
        val = float(sc[ar, arg].sum()) * (1.0 + BOUND_SLACK)
        if val < best:
            best, best_lam = val, lam
        if best <= target:
            break
        served = np.bincount(arg, weights=w[ar, arg], minlength=m)
        if served.min() > best_z:
            best_z, best_t = float(served.min()), arg
        dev = served - served.mean()
        lam = lam * np.exp(-eta * dev / max(np.abs(dev).max(), 1e-300))
        eta *= 0.93
    return best, best_lam / best_lam.sum(), best_t


def lp_newton(
    wt: np.ndarray, target: float, levels: tuple[float, ...] = LP_NEWTON_MU, steps: int = 2
) -> tuple[float, np.ndarray, np.ndarray | None]:
    """The Lagrangian (LP) bound for many elements, ``wt = w.T`` ``[M, N]``: minimise the dual
    ``sum_n max_m lam_m w[n, m]`` over the simplex by trust-region Newton steps on its smoothing
    ``sum_n mu_n log sum_m exp(lam_m w[n, m] / mu_n)`` (``mu_n`` a decreasing fraction, the
    ``levels``, of element ``n``'s best score), in float32, on groups of consecutive elements
    (weights summed: at most about ``LP_NEWTON_GROUPS`` groups; a group is one element of the
    aggregated LP, so this only changes which ``lam`` is found). Variables ``x = lam h``
    (``h`` the per-train maxima; ``lam ~ 1/h`` is the start and the optimum is close to it) with
    ``sum x`` fixed, minimising the ratio to ``sum lam``. Every iterate's ``lam`` gives a valid
    bound; the best one is evaluated exactly (float64, all elements, inflated by
    ``BOUND_SLACK``). Stops once it is ``<= target``. Returns the bound, its ``lam`` (sum 1)
    and the price assignment ``n -> argmax_m lam_m w[n, m]``."""
    m, n = wt.shape
    h = wt.max(1)
    if (h <= 0).any():
        return 0.0, np.full(m, 1.0 / m), None
    g = max(1, n // LP_NEWTON_GROUPS)
    wa = wt if g == 1 else np.add.reduceat(wt, np.arange(0, n, g), axis=1)
    v = (wa / h[:, None]).astype(np.float32)
    a = h.min() / h  # sum lam ~ a . x
    one = np.ones(m)

    def exact(x: np.ndarray) -> tuple[float, np.ndarray]:
        lam = x / h
        lam = lam / lam.sum()
        return float((wt * lam[:, None]).max(0).sum()) * (1.0 + BOUND_SLACK), lam

    def smooth(x: np.ndarray, mu_rel: float):
        s = v * x.astype(np.float32)[:, None]
        mx = s.max(0)
        mu = mx * np.float32(mu_rel)
        mu[mu <= 0] = 1.0  # groups without weight (s = 0 there)
        e = np.exp((s - mx) / mu)
        z = e.sum(0)
        return float((mx + mu * np.log(z)).sum(dtype=np.float64)), mu, e, z

    x = one.copy()
    best, best_lam = exact(x)
    best_x = x
    delta = 1e-3
    kkt = np.zeros((m + 1, m + 1))
    kkt[:m, m] = kkt[m, :m] = 1.0
    rhs = np.zeros(m + 1)
    cur = None
    for mu_rel in levels:
        cur = None
        for _ in range(steps):
            if best <= target:
                break
            f0, mu, e, z = cur if cur is not None else smooth(x, mu_rel)
            p = e / z
            q = v * p
            grad = q.sum(1, dtype=np.float64)
            qs = q / np.sqrt(mu)
            hess = np.diag((v * (q / mu)).sum(1, dtype=np.float64)) - (qs @ qs.T).astype(np.float64)
            ax = float(a @ x)
            r0 = f0 / ax
            g_r = (grad - r0 * a) / ax
            h_r = (
                hess / ax
                - (np.outer(grad, a) + np.outer(a, grad)) / ax**2
                + 2.0 * f0 * np.outer(a, a) / ax**3
            )
            h_r = 0.5 * (h_r + h_r.T)
            if not (np.isfinite(g_r).all() and np.isfinite(h_r).all()):
                break
            damp = 0.0
            scale = max(float(np.abs(np.diag(h_r)).max()), 1e-300)
            for _ in range(6):
                kkt[:m, :m] = h_r + damp * np.eye(m)
                rhs[:m] = -g_r
                d = np.linalg.lstsq(kkt, rhs, rcond=None)[0][:m]
                if np.abs(d).max() <= delta:
                    break
                damp = max(10.0 * damp, 1e-3 * scale)
            step = float(np.abs(d).max())
            if not step > 0 or not np.isfinite(step):
                break
            if step > delta:
                d = d * (delta / step)
            x1 = x + d
            if (x1 <= 0).any():
                delta *= 0.3
                continue
            pred = float(g_r @ d + 0.5 * d @ h_r @ d)
            new = smooth(x1, mu_rel)
            rho = (new[0] / float(a @ x1) - r0) / pred if pred < 0 else -1.0
            if rho > 0.1:
                x, cur = x1, new
                b1, lam1 = exact(x)
                if b1 < best:
                    best, best_lam, best_x = b1, lam1, x
                if rho > 0.75:
                    delta *= 2.0
            else:
                delta *= 0.3
    t_price = (wt * (best_x / h)[:, None]).argmax(0)
    return best, best_lam, t_price


def split_bound(
    w: np.ndarray,
    pref: np.ndarray,
    lam: np.ndarray,
    lo: float,
    hi: float,
    rtol: float = 1e-13,
    wt: np.ndarray | None = None,
) -> float:
    """Counting + LP bound: split the trains into "strong" ones ``S`` (few elements each: their
    integrality matters) and "weak" ones ``W`` (many elements: their conflicts matter).

    If every train reaches ``T``, the trains of ``S`` use at least ``K(T) = sum_{m in S} c_m(T)``
    elements, and with ``a_n = max_{j in W} lam_j w[n, j]`` (``sum_W lam = 1``) the weak trains
    satisfy ``T <= sum_{j in W} lam_j S_j <= sum of the N - K(T) largest a_n``. When that fails,
    ``T`` (and every larger value) is infeasible. For each split ``S`` = the ``k`` trains needing
    the fewest elements (``k = 0 .. M-1``), bisect for the least infeasible ``T`` in
    ``[lo, hi]`` to a relative width ``rtol`` (the bound returned is always an infeasible
    ``T``, so valid; ``rtol`` only sets how close to the least one it gets); return the
    smallest (``hi`` if none is below it).
    """
    n, m = w.shape
    wt = np.ascontiguousarray(w.T) if wt is None else wt
    best = hi
    need_hi = np.array([np.searchsorted(pref[j], hi, "left") for j in range(m)])
    by_need = np.argsort(need_hi, kind="stable")
    for k in range(m):
        strong, weak = by_need[:k], by_need[k:]
        lw = lam[weak]
        if not lw.sum() > 0:
            continue
        a = (wt[weak] * (lw / lw.sum())[:, None]).max(0)
        # sum of the n - kk largest a = total - sum of the kk smallest; kk <= kmax on [lo, hi]
        # (c_m grows with T). Float error of either sum <= n eps total: added, so pa stays an
        # upper bound on the exact sum
        kmax = min(int(need_hi[strong].sum()), n)
        small = np.sort(a) if kmax >= n - 1 else np.sort(np.partition(a, kmax)[: kmax + 1])
        csm = np.zeros(small.size + 1)
        np.cumsum(small, out=csm[1:])
        tot = float(a.sum())
        pa_pad = 2.0 * (n + 1) * np.finfo(np.float64).eps * tot

        def infeasible(t: float, strong=strong, csm=csm, tot=tot, pa_pad=pa_pad) -> bool:
            kk = sum(int(np.searchsorted(pref[j], t, "left")) for j in strong)
            if kk > n:
                return True
            if kk >= csm.size:  # beyond kmax (t above hi): use the plain lower estimate
                return False
            return ((tot - csm[kk]) * (1.0 + BOUND_SLACK) + pa_pad) < t

        if not infeasible(best):
            continue
        lo_k, hi_k = lo, best
        if infeasible(lo_k):
            return lo_k  # cannot happen for lo = a feasible objective (kept for safety)
        for _ in range(60):
            mid = 0.5 * (lo_k + hi_k)
            if infeasible(mid):
                hi_k = mid
            else:
                lo_k = mid
            if hi_k - lo_k <= rtol * hi_k:
                break
        best = min(best, hi_k)
    return best
