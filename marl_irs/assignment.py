"""Element-to-train assignment: the max-min BILP of the paper's eq. 9 (DESIGN.md §1 step 4).

Given weights ``w[n, m] >= 0`` (element ``n`` serving train ``m``; from
:func:`marl_irs.channel.element_weights`), eq. 9 is

    max Z   s.t.   sum_m i[n, m] = 1  (every element serves one train),
                   Z <= sum_n i[n, m] w[n, m]  for every train m,   i binary.

One entry point, :func:`solve`, with four methods:

``"exact"``
    A proof-producing solver. It sandwiches the optimum ``Z*`` between the true objective of
    the best assignment found (``objective``) and a valid upper bound (``bound``), tightening
    both until they meet (or ``rel_gap`` / the time limit stops it):

    * bounds, all valid for the float weights given: the *counting bound* (train ``m`` needs
      at least ``c_m(Z)`` elements to reach ``Z``, ``c_m`` from its own sorted prefix sums, and
      ``sum_m c_m(Z) <= N``; exact for identical elements, within the element spread for the
      near-identical elements of one IRS), the LP / Lagrangian bound
      ``sum_n max_m lam_m w[n, m]`` (any ``lam`` in the simplex; this one sees conflicts between
      trains), and CP-SAT's proven bound on ceil-scaled integer weights (rescaled);
    * primal: a count-aware greedy and a local search (moves and swaps that raise the worst
      train) that, on IRS weights, usually meets the counting bound and so proves optimality
      with no search at all; otherwise OR-Tools CP-SAT on the elements (identical rows merged
      into integer counts), hinted with the best assignment and given the remaining time.

    ``optimal=True`` means ``objective >= bound * (1 - OPT_RTOL)`` with ``OPT_RTOL = 1e-9``:
    proven optimal for the float weights given, to a relative 1e-9. Every float bound is
    inflated by ``BOUND_SLACK`` (relative 1e-11) to cover floating-point rounding of its sums.

``"fast"``
    Batched torch heuristic (``[B, N, M]`` in, tensors on the same device out) for training
    environments, with a cheap per-instance valid bound (counting bound on per-train maxima,
    a Lagrangian bound), so its gap is known. First the *class-count* solution, with no loop
    over elements: the elements of one IRS have nearly identical weight vectors, so they are
    one class whose optimal counts per train follow from the mean weights in closed form
    (water-filling plus at most ``M`` unit steps; exactly optimal for identical elements,
    within the weight spread otherwise), realised as contiguous blocks. Instances of several
    classes (several UAVs, unstructured weights) that stay far from their bound are refined by a
    sequential greedy over elements, improving moves and price-based (LP-dual) assignments.

``"equal"``
    The paper's OU-SI / static scheme: a fixed equal split, element ``n`` to train
    ``floor(n M / N)`` (contiguous blocks of ``N/M`` elements, sizes differing by at most one).

``"random"``
    The paper's OU-RI scheme: every element to a uniformly random train (seeded).

Phase design and rates go through :mod:`marl_irs.channel` (:func:`phases`, :func:`rates`).
"""

from __future__ import annotations

import heapq
import math
import time
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from torch import Tensor

from marl_irs import channel as _ch

__all__ = [
    "Assignment",
    "AssignmentNotProvenWarning",
    "AssignmentTimeLimitWarning",
    "BOUND_SLACK",
    "DEFAULT_TIME_LIMIT_S",
    "METHODS",
    "OPT_RTOL",
    "count_bound",
    "lagrangian_bound",
    "objective_of",
    "phases",
    "rates",
    "solve",
]

#: ``optimal=True`` iff ``objective >= bound * (1 - OPT_RTOL)``.
OPT_RTOL = 1e-9
#: relative inflation of every float-computed bound (covers the worst-case rounding of sums of
#: up to ~1e5 float64 terms).
BOUND_SLACK = 1e-11
#: time limit of ``method="exact"`` when ``time_limit_s`` is None (seconds, per instance).
DEFAULT_TIME_LIMIT_S = 10.0
METHODS: tuple[str, ...] = ("exact", "fast", "equal", "random")
#: CP-SAT is used on at most this many element-train pairs (after merging identical rows).
CPSAT_MAX_PAIRS = 2_000
#: CP-SAT integer scale: objective values around 2**40 (rounding error <= N / 2**40 relative).
_CPSAT_SCALE = float(2**40)
#: rounds of improving moves after the ``fast`` greedy (each costs a few ``[B, N]`` passes).
FAST_IMPROVE_ROUNDS = 0
#: ``fast`` works on chunks of this many instances (cache-sized working set).
FAST_CHUNK = 8192
#: ``fast`` instances whose class-count (then greedy) gap exceeds this are refined further.
FAST_REFINE_GAP = 5e-3
#: ``fast``: consecutive elements whose total weights differ by less than this (relative) are
#: one class (the elements of one IRS differ by ~1e-3 in the far field; UAVs by far more).
FAST_CLASS_RTOL = 0.05
#: ``fast``: at most this many classes per instance (weights with more go to the refinement).
FAST_MAX_CLASSES = 16
#: ``fast`` with several classes: at most this many class trades per class and train
CLASS_SWAP_ROUNDS = 4
#: ``exact``: from this many elements on, the LP bound comes from :func:`_lp_newton` (smoothed
#: trust-region Newton on the dual) instead of the subgradient steps of :func:`_lp_bound`.
LP_NEWTON_MIN_N = 2_000
#: :func:`_lp_newton` works on groups of consecutive elements (their weights summed) so that at
#: most about this many remain (neighbouring elements of one IRS have nearly equal weights).
LP_NEWTON_GROUPS = 2_500
#: :func:`_lp_newton`: smoothing levels (relative to each element's best score), 2 steps each.
LP_NEWTON_MU = (1e-3, 3e-4, 1e-4, 3e-5, 1e-5, 3e-6)


class AssignmentNotProvenWarning(RuntimeWarning):
    """``method="exact"`` returned before the requested gap was proven (see ``status``)."""


class AssignmentTimeLimitWarning(AssignmentNotProvenWarning):
    """The time limit stopped ``method="exact"`` before the requested gap was proven."""


@dataclass
class Assignment:
    """Result of :func:`solve` (numpy arrays for numpy input, tensors for tensor input).

    Attributes:
        train_of: ``[N]`` / ``[B, N]`` int64, the train each element serves (``i[n, m]`` of
            eq. 9 is ``train_of[n] == m``).
        objective: min over trains of the served weight (``Z`` of eq. 9), float, ``[]``/``[B]``.
        bound: a valid upper bound on the optimum ``Z*`` for the weights given, ``[]``/``[B]``.
        optimal: proven optimal (``objective >= bound (1 - OPT_RTOL)``), bool ``[]``/``[B]``.
        wall_time_s: solver wall time in seconds (whole batch).
        method: the method used.
        status: ``"optimal"``, ``"gap"`` (certified within ``rel_gap``, not proven optimal),
            ``"time_limit"`` (stopped by the limit before the gap was reached),
            ``"incomplete"`` (every stage finished without reaching the gap: an instance too
            large for the CP-SAT stage, see ``CPSAT_MAX_PAIRS``), ``"heuristic"``
            (``fast``: no search, gap as reported) or ``"fixed"`` (``equal``/``random``); for a
            batch, the worst status over its instances.
        served: ``[M]`` / ``[B, M]`` served weight of every train.
        info: solver statistics (e.g. which stage closed the gap, CP-SAT status).
    """

    train_of: Any
    objective: Any
    bound: Any
    optimal: Any
    wall_time_s: float
    method: str
    status: str
    served: Any
    info: dict = field(default_factory=dict)

    @property
    def gap(self) -> Any:
        """Certified relative gap ``(bound - objective) / bound`` (0 where ``bound == 0``)."""
        b, o = self.bound, self.objective
        if isinstance(b, Tensor):
            return torch.where(b > 0, (b - o) / b.clamp_min(torch.finfo(b.dtype).tiny), torch.zeros_like(b))
        b = np.asarray(b, dtype=np.float64)
        o = np.asarray(o, dtype=np.float64)
        with np.errstate(divide="ignore", invalid="ignore"):
            g = np.where(b > 0, (b - o) / np.where(b > 0, b, 1.0), 0.0)
        return g if g.ndim else float(g)


# ----------------------------------------------------------------------------------------
# input handling
# ----------------------------------------------------------------------------------------
def _check_weights(weights: Any, batched_ok: bool) -> tuple[Any, bool, bool]:
    """Validate; return (array or tensor, is_torch, is_batched)."""
    is_torch = isinstance(weights, Tensor)
    if is_torch:
        w = weights.detach()
        if not w.is_floating_point():
            w = w.double()
        shape = tuple(w.shape)
        finite = nonneg = True
        if w.numel():
            # one cheap pass each: a sum of non-negative finite values is finite unless it
            # overflows; only then (or on failure) run the elementwise checks. Elements that
            # share memory (stride 0: far-field weights) are checked once.
            probe = w[..., :1, :] if w.dim() >= 2 and w.stride(-2) == 0 else w
            lo = probe.amin()
            if not (bool(lo >= 0) and bool(torch.isfinite(probe.sum()))):
                finite = bool(torch.isfinite(probe).all())
                nonneg = bool((probe[~torch.isnan(probe)] >= 0).all())
    else:
        try:
            w = np.asarray(weights, dtype=np.float64)
        except (TypeError, ValueError):
            raise TypeError(f"weights must be an array or tensor of numbers, got {type(weights).__name__}") from None
        shape = w.shape
        finite = bool(np.isfinite(w).all())
        nonneg = bool((w[~np.isnan(w)] >= 0).all())
    if len(shape) not in (2, 3) or (len(shape) == 3 and not batched_ok):
        want = "[N, M] or [B, N, M]" if batched_ok else "[N, M]"
        raise ValueError(f"weights must have shape {want}, got {shape}")
    n, m = shape[-2], shape[-1]
    if n < 1 or m < 1:
        raise ValueError(f"weights need at least one element and one train, got shape {shape}")
    if m > n:
        raise ValueError(f"more trains than elements (M = {m} > N = {n}): every train needs an element")
    if not finite:
        raise ValueError("weights contain NaN or inf")
    if not nonneg:
        raise ValueError("weights must be >= 0")
    return w, is_torch, len(shape) == 3


def objective_of(weights: Any, train_of: Any) -> Any:
    """``min_m sum_n 1[train_of[n] = m] w[n, m]`` (``Z`` of eq. 9) for ``[..., N, M]`` weights."""
    if isinstance(weights, Tensor):
        return _ch.served_weight(weights, torch.as_tensor(train_of, device=weights.device)).min(-1).values
    w = np.asarray(weights, dtype=np.float64)
    t = np.asarray(train_of)
    picked = np.take_along_axis(w, t[..., None].astype(np.int64), -1)[..., 0]
    if w.ndim == 2:
        served = np.bincount(t, weights=picked, minlength=w.shape[1])
    else:
        served = np.stack([np.bincount(t[b], weights=picked[b], minlength=w.shape[-1]) for b in range(w.shape[0])])
    return served.min(-1)


def _served(w: np.ndarray, t: np.ndarray) -> np.ndarray:
    return np.bincount(t, weights=w[np.arange(w.shape[0]), t], minlength=w.shape[1])


# ----------------------------------------------------------------------------------------
# bounds (numpy, one instance, float64)
# ----------------------------------------------------------------------------------------
def _prefix_sums(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-train descending order ``[N, M]`` and prefix sums ``P[m, k]`` of the top-k, ``[M, N+1]``."""
    order = np.argsort(-w, axis=0, kind="stable")
    top = np.take_along_axis(w, order, 0)
    pref = np.zeros((w.shape[1], w.shape[0] + 1))
    np.cumsum(top.T, axis=1, out=pref[:, 1:])
    return order, pref


def _count_bound_from_prefix(pref: np.ndarray, n: int) -> tuple[float, np.ndarray]:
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
    _, pref = _prefix_sums(w)
    return _count_bound_from_prefix(pref, w.shape[0])[0] * (1.0 + BOUND_SLACK)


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


def _lp_bound(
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


def _lp_newton(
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
            h_r = hess / ax - (np.outer(grad, a) + np.outer(a, grad)) / ax**2 + 2.0 * f0 * np.outer(a, a) / ax**3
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


def _split_bound(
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


# ----------------------------------------------------------------------------------------
# primal heuristics (numpy, one instance)
# ----------------------------------------------------------------------------------------
def _greedy_pick(w: np.ndarray, order: np.ndarray) -> np.ndarray:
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


def _realize_counts(w: np.ndarray, order: np.ndarray, pref: np.ndarray, z: float, need: np.ndarray) -> np.ndarray:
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


def _local_search(
    w: np.ndarray, t: np.ndarray, target: float, deadline: float, max_iter: int = 100_000, k_swap: int = 48
) -> np.ndarray:
    """Improving moves and swaps for the worst-off train until none is left (or ``target``).

    A move gives element ``a`` of train ``j`` to the worst train ``m0``; a swap also gives an
    element ``b`` of ``m0`` back to ``j``. Accepted when both new sums exceed the old minimum,
    which strictly improves the sorted vector of served weights, so the search terminates.
    Swap candidates are, per partner train, the ``k_swap`` elements of best ratio.
    """
    n, m = w.shape
    t = t.copy()
    served = _served(w, t)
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


# ----------------------------------------------------------------------------------------
# CP-SAT on the element model (identical rows merged)
# ----------------------------------------------------------------------------------------
def _cpsat(
    w: np.ndarray, hint: np.ndarray, lb: float, ub: float, rel_gap: float, deadline: float, seed: int | None
) -> tuple[np.ndarray | None, float, str]:
    """Maximise the min over trains on ceil-scaled weights; return (assignment, float bound, status).

    Weights are capped at ``ub`` (which leaves every assignment's objective unchanged, because
    ``Z <= Z* <= ub``) and scaled by ``s = 2^40 / lb``; ``W = floor(s w) + 1 >= s w``, so for
    every assignment ``Z_int >= s Z`` and CP-SAT's proven bound ``B`` gives ``Z* <= B / s``.
    """
    from ortools.sat.python import cp_model  # first import ~1 s, counted against the deadline

    n, m = w.shape
    if deadline - time.perf_counter() < 2e-3:
        return None, math.inf, "SKIPPED"
    wc = np.minimum(w, ub)
    rows, inv, cnt = np.unique(wc, axis=0, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    s = _CPSAT_SCALE / max(lb, ub * 1e-6, 1e-300)
    wi = (np.floor(rows * s) + 1).astype(np.int64)
    c = rows.shape[0]
    model = cp_model.CpModel()
    # y[c][j]: elements of class c given to train j
    hint_y = np.zeros((c, m), dtype=np.int64)
    np.add.at(hint_y, (inv, hint), 1)
    y = []
    for ci in range(c):
        if cnt[ci] == 1:
            row = [model.new_bool_var("") for _ in range(m)]
            model.add_exactly_one(row)
        else:
            row = [model.new_int_var(0, int(cnt[ci]), "") for _ in range(m)]
            model.add(sum(row) == int(cnt[ci]))
        for j in range(m):
            model.add_hint(row[j], int(hint_y[ci, j]))
        y.append(row)
    zmax = int((wi * cnt[:, None]).sum(0).min())
    hint_served = (wi * hint_y).sum(0)
    zlo = int(hint_served.min())
    z = model.new_int_var(zlo, max(zlo, zmax), "Z")
    for j in range(m):
        model.add(cp_model.LinearExpr.weighted_sum([y[ci][j] for ci in range(c)], [int(v) for v in wi[:, j]]) >= z)
    model.maximize(z)
    solver = cp_model.CpSolver()
    prm = solver.parameters
    prm.max_time_in_seconds = max(deadline - time.perf_counter(), 1e-3)
    prm.num_workers = 2 if c * m > 64 else 1
    prm.relative_gap_limit = max(rel_gap, 0.0)
    if seed is not None:
        prm.random_seed = int(seed) % (2**31)
    st = solver.solve(model)
    name = solver.status_name(st)
    if st not in (cp_model.OPTIMAL, cp_model.FEASIBLE):
        return None, math.inf, name
    yv = np.array([[solver.value(y[ci][j]) for j in range(m)] for ci in range(c)], dtype=np.int64)
    t = np.empty(n, dtype=np.int64)
    for ci in range(c):
        members = np.flatnonzero(inv == ci)
        t[members] = np.repeat(np.arange(m), yv[ci])
    bound = float(solver.best_objective_bound) / s * (1.0 + BOUND_SLACK)
    return t, bound, name


# ----------------------------------------------------------------------------------------
# exact method (one instance)
# ----------------------------------------------------------------------------------------
def _solve_exact_one(
    w: np.ndarray, rel_gap: float, time_limit_s: float, seed: int | None
) -> tuple[np.ndarray, float, float, str, dict]:
    t_start = time.perf_counter()
    deadline = t_start + time_limit_s
    n, m = w.shape
    info: dict = {}
    if m == 1:
        t = np.zeros(n, dtype=np.int64)
        z = float(w[:, 0].sum())
        return t, z, z, "optimal", {"stage": "trivial"}
    tol = max(rel_gap, OPT_RTOL)
    order, pref = _prefix_sums(w)
    zc, need = _count_bound_from_prefix(pref, n)
    ub = zc * (1.0 + BOUND_SLACK)
    info["count_bound"] = ub
    # primal 1: realise the counting bound's counts
    t = _realize_counts(w, order, pref, zc, need)
    served = _served(w, t)
    lb = float(served.min())
    if lb < ub * (1.0 - tol):
        t2 = _greedy_pick(w, order)
        s2 = _served(w, t2)
        if s2.min() > lb:
            t, served, lb = t2, s2, float(s2.min())
    stage = "bounds"
    if lb < ub * (1.0 - tol) and n <= 2000:  # a short local search first: it closes most IRS instances
        t = _local_search(w, t, ub * (1.0 - tol), deadline, max_iter=20 * m)
        served = _served(w, t)
        lb = float(served.min())
        stage = "local_search"
    if lb < ub * (1.0 - tol):
        wt = np.ascontiguousarray(w.T)
        if n >= LP_NEWTON_MIN_N:
            lpb, lam, t_price = _lp_newton(wt, lb / (1.0 - tol))
        else:
            lpb, lam, t_price = _lp_bound(w, served, lb / (1.0 - tol))
        info["lp_bound"] = lpb
        ub = min(ub, lpb)
        if lb < ub * (1.0 - tol):
            # bisection to a tenth of the requested gap (1e-13 for proofs)
            ub = min(ub, _split_bound(w, pref, lam, lb, ub, rtol=max(0.1 * rel_gap, 1e-13), wt=wt))
            info["split_bound"] = ub
        starts = [] if t_price is None else [t_price]
        if lb < ub * (1.0 - tol) and n <= 2000:  # warm start from the batched heuristic
            with torch.no_grad():
                wt = torch.from_numpy(w).unsqueeze(-1)  # [N, M, 1]
                tf, _, _ = _fast_batched(wt, 4 * m, start=_fast_price(wt)[0])
            starts.append(tf[:, 0].numpy())
        for ts in starts:
            ss = _served(w, ts)
            if ss.min() > lb:
                t, served, lb = ts, ss, float(ss.min())
    if lb < ub * (1.0 - tol):
        t = _local_search(w, t, ub * (1.0 - tol), deadline)
        served = _served(w, t)
        lb = float(served.min())
        stage = "local_search"
    if lb < ub * (1.0 - tol) and time.perf_counter() < deadline:
        n_rows = np.unique(np.minimum(w, ub), axis=0).shape[0]
        if n_rows * m <= CPSAT_MAX_PAIRS and ub > 0:
            tc, bc, st = _cpsat(w, t, lb, ub, rel_gap, deadline, seed)
            info["cpsat_status"] = st
            stage = "cpsat"
            if tc is not None:
                zc2 = float(_served(w, tc).min())
                if zc2 > lb:
                    t, lb = tc, zc2
                ub = min(ub, bc)
    ub = max(ub, lb)
    info["stage"] = stage
    if lb >= ub * (1.0 - OPT_RTOL):
        status = "optimal"
    elif lb >= ub * (1.0 - rel_gap):
        status = "gap"
    elif time.perf_counter() >= deadline or info.get("cpsat_status") in ("FEASIBLE", "UNKNOWN", "SKIPPED"):
        status = "time_limit"  # CP-SAT got all the remaining time
    else:
        status = "incomplete"  # every stage ran to its end (too large for CP-SAT)
    return t, lb, ub, status, info


# ----------------------------------------------------------------------------------------
# fast method (batched torch)
# ----------------------------------------------------------------------------------------
def _count_split(h: Tensor, n: int) -> Tensor:
    """Integer counts ``k [..., M]`` with ``sum_m k_m = n`` maximising ``min_m k_m h_m`` for
    ``n`` identical elements with weights ``h [..., M] > 0``: :func:`_fill_class` from empty
    trains, whose water level is then ``(n - M)^+ / sum_m 1/h_m``."""
    lead = h.shape[:-1]
    h2 = h.reshape(-1, h.shape[-1])
    ht = h2.T.contiguous()  # [M, B]
    c = torch.full((1, ht.shape[1]), float(n), dtype=h.dtype, device=h.device)
    lev = (c - ht.shape[0]).clamp_min(0.0) / (1.0 / ht).sum(0, keepdim=True)
    return _water_counts(torch.zeros_like(ht), ht, c, lev).T.reshape(*lead, h.shape[-1])


def _first_extreme(v: Tensor, largest: bool) -> Tensor:
    """Index ``[1, B]`` of the first minimum (or maximum) over the leading dimension of
    ``v [M, B]``: ``v.argmin(0, keepdim=True)``, by reductions that run elementwise over the
    batch (torch's arg-reductions over a short dimension cost ~100x more)."""
    m = v.shape[0]
    best = v.amax(0, keepdim=True) if largest else v.amin(0, keepdim=True)
    rank = torch.arange(m, 0, -1, device=v.device).view(m, 1)  # M .. 1: the first hit ranks highest
    return (m - ((v == best) * rank).amax(0, keepdim=True)).clamp_max(m - 1)


def _water_counts(s: Tensor, h: Tensor, c: Tensor, lev: Tensor) -> Tensor:
    """Counts ``[M, B]`` of a class of ``c [1, B]`` identical elements with weights ``h [M, B]``
    onto trains at levels ``s [M, B]``, from the water level ``lev [1, B]`` of
    :func:`_fill_class`: ``k_m = ceil((lev - s_m)^+ / h_m)`` (which no optimum undercuts), then
    the remaining ``<= M`` elements one at a time to the worst train, then any rounding
    leftover to the worst train (an overshoot from the largest count). Train-major, so that
    every reduction over the trains is elementwise over the batch."""
    m = h.shape[0]
    eps = torch.finfo(h.dtype).eps
    x = torch.nan_to_num(((lev - s) / h).clamp_min(0.0), nan=0.0, posinf=0.0)
    k = torch.minimum(torch.ceil(x * (1.0 - 16.0 * eps)), c)
    for _ in range(m):
        left = c - k.sum(0, keepdim=True)
        k.scatter_add_(0, _first_extreme(s + k * h, False), (left > 0).to(k.dtype))
    # float rounding (or trains without weight) can leave the sum off by a little: the rest to
    # the worst train, an overshoot from the largest count
    diff = c - k.sum(0, keepdim=True)
    k.scatter_add_(0, _first_extreme(s + k * h, False), diff.clamp_min(0.0))
    k.scatter_add_(0, _first_extreme(k, True), diff.clamp_max(0.0))
    return k


def _bound_finish(bound: Tensor, pos: Tensor, served_min: Tensor, n: int, m: int) -> Tensor:
    """Inflate a float-computed bound for rounding, 0 where some train has no weight, and never
    below the objective reached (``served_min``, which is itself valid: it is attained)."""
    bound = bound * (1.0 + 4.0 * (n + m) * torch.finfo(bound.dtype).eps)
    bound = torch.where(pos, bound, torch.zeros_like(bound))
    return torch.maximum(bound, served_min)


def _fast_bound(wt: Tensor, served_min: Tensor) -> Tensor:
    """Per-instance valid bound ``[B]`` for ``wt = [N, M, B]``: the min of the counting bound on
    per-train maxima ``h_m`` (:func:`_count_split` of ``h``: the optimum if every element had
    the per-train maxima), the Lagrangian bound with ``lam ~ 1/h`` and ``min_m sum_n w``;
    inflated for the dtype's rounding."""
    n, m, b = wt.shape
    h = wt.amax(0)  # [M, B]
    pos = (h > 0).all(0)
    hs = torch.where(h > 0, h, torch.ones_like(h))
    inv_h = 1.0 / hs
    cnt = (_count_split(hs.T, n) * hs.T).amin(-1)
    lam = inv_h / inv_h.sum(0)
    acc = wt[:, 0] * lam[0]
    for j in range(1, m):
        acc = torch.maximum(acc, wt[:, j] * lam[j])
    lag = acc.sum(0)
    tot = wt.sum(0).amin(0)
    return _bound_finish(torch.minimum(torch.minimum(cnt, lag), tot), pos, served_min, n, m)


def _extremes_over_elements(w: Tensor) -> tuple[Tensor, Tensor]:
    """``(w.amax(1), w.amin(1))`` for ``[B, N, M]``: by pairwise halving on large inputs (a
    reduction over the middle dimension is several times slower on CPU than elementwise ops)."""
    if w.numel() < 1 << 16:
        return w.amax(1), w.amin(1)
    out = []
    for op in (torch.maximum, torch.minimum):
        x = w
        while x.shape[1] > 1:
            h = x.shape[1] // 2
            y = op(x[:, :h], x[:, h : 2 * h])
            x = torch.cat([y, x[:, 2 * h :]], 1) if x.shape[1] % 2 else y
        out.append(x[:, 0])
    return out[0], out[1]


def _fill_class(served: Tensor, h: Tensor, cnt: Tensor) -> Tensor:
    """Integer counts ``k [B, M]`` (``sum_m k_m = cnt``) of one class of ``cnt [B]`` identical
    elements with weights ``h [B, M] > 0`` that maximise ``min_m (served_m + k_m h_m)``.

    With the trains' starting levels ``served`` (all 0 for :func:`_count_split`): the water level
    ``L`` that ``cnt - M`` elements reach (``L = min_j L_j`` over the trains sorted by
    ``served``, ``L_j`` solving ``sum_{i <= j} (L - served_i) / h_i = cnt - M``) is feasible
    with ``k_m = ceil((L - served_m)^+ / h_m)``, which no optimum undercuts; the remaining
    ``<= M`` elements then go one at a time to the worst train (optimal for this max-min):
    :func:`_water_counts`.
    """
    m = h.shape[-1]
    order = served.argsort(-1)
    s_sorted = served.gather(-1, order)
    inv = (1.0 / h).gather(-1, order)
    c = cnt.unsqueeze(-1).to(h.dtype)
    lev = (((c - m).clamp_min(0.0) + (s_sorted * inv).cumsum(-1)) / inv.cumsum(-1)).amin(-1, keepdim=True)
    return _water_counts(served.T.contiguous(), h.T.contiguous(), c.T, lev.T).T


def _class_swaps(kk: Tensor, h: Tensor, rounds: int) -> Tensor:
    """Improve class counts ``kk [B, G, M]`` (float, integral) for class weights ``h [B, G, M]``.

    Each round, the worst train ``b`` of an instance and one other train ``a`` trade: ``x``
    elements of class ``u`` go from ``a`` to ``b`` and ``y`` of class ``v`` from ``b`` to ``a``
    (``y = 0``: a plain move). For every ``(u, v, a)`` the pair's lower level
    ``min(s_a - x h_ua + y h_va, s_b + x h_ub - y h_vb)`` is maximised over the box of available
    counts (at a corner, or where the two levels meet on an edge; the meeting point rounded both
    ways), and the best trade is made if it lifts that level above ``s_b``. The other trains are
    untouched, so the sorted train levels rise lexicographically: the sequential class fill's
    mis-splits (a UAV spread over trains another UAV serves better) are undone by trades the
    element-wise moves cannot make. At most ``rounds`` rounds; stops when no instance improves.
    """
    b, g, m = kk.shape
    dt, dev = h.dtype, h.device
    tiny = torch.finfo(dt).tiny
    ar = torch.arange(b, device=dev)
    other = ~torch.eye(m, dtype=torch.bool, device=dev)
    same_class = torch.eye(g, dtype=torch.bool, device=dev).view(1, g, g, 1, 1)
    kk = kk.clone()  # the caller's counts stay as they are
    for _ in range(rounds):
        s = (kk * h).sum(1)  # [B, M] train levels
        sb, jb = s.min(-1)
        # axes [B, u, v, a]: x of class u from a to b, y of class v from b to a
        col = jb.view(b, 1, 1).expand(b, g, 1)  # each class's entry for train b
        hb = h.gather(2, col)
        hua, hub = h.view(b, g, 1, m), hb.view(b, g, 1, 1)
        hva, hvb = h.view(b, 1, g, m), hb.view(b, 1, g, 1)
        xmax = kk.view(b, g, 1, m).expand(b, g, g, m)
        ymax = kk.gather(2, col).view(b, 1, g, 1).expand(b, g, g, m)
        sa = s.view(b, 1, 1, m)
        sbv = sb.view(b, 1, 1, 1)
        # levels meet: sa - x hua + y hva = sbv + x hub - y hvb
        diff = sa - sbv
        cx, cy = [], []
        for yfix in (torch.zeros_like(ymax), ymax):  # edges y = 0 and y = ymax: solve for x
            xs = (diff + yfix * (hva + hvb)) / (hua + hub).clamp_min(tiny)
            fx = torch.floor(xs)
            for xr in (fx, fx + 1.0, torch.zeros_like(xs), xmax):
                cx.append(torch.minimum(xr.clamp_min(0.0), xmax))
                cy.append(yfix)
        for xfix in (torch.zeros_like(xmax), xmax):  # edges x = 0 and x = xmax: solve for y
            ys = (xfix * (hua + hub) - diff) / (hva + hvb).clamp_min(tiny)
            fy = torch.floor(ys)
            for yr in (fy, fy + 1.0):
                cx.append(xfix)
                cy.append(torch.minimum(yr.clamp_min(0.0), ymax))
        x = torch.stack(cx, -1)  # [B, u, v, a, C]
        y = torch.stack(cy, -1)
        lo = torch.minimum(sa.unsqueeze(-1) - x * hua.unsqueeze(-1) + y * hva.unsqueeze(-1),
                           sbv.unsqueeze(-1) + x * hub.unsqueeze(-1) - y * hvb.unsqueeze(-1))
        bad = (x + y <= 0) | ~other[jb].view(b, 1, 1, m, 1)  # nothing traded, or a == b
        same = same_class & (y > 0)  # u == v trades cancel
        lo = lo.masked_fill(bad | same, -math.inf)
        val, idx = lo.reshape(b, -1).max(-1)
        ok = val > sb * (1.0 + 4.0 * torch.finfo(dt).eps)
        if not bool(ok.any()):
            break
        xs_, ys_ = x.reshape(b, -1).gather(1, idx.unsqueeze(1)).squeeze(1), y.reshape(b, -1).gather(1, idx.unsqueeze(1)).squeeze(1)
        c = x.shape[-1]
        flat = torch.div(idx, c, rounding_mode="floor")  # over (u, v, a)
        a_ = flat % m
        v_ = torch.div(flat, m, rounding_mode="floor") % g
        u_ = torch.div(flat, m * g, rounding_mode="floor")
        xs_ = torch.where(ok, xs_, torch.zeros_like(xs_))
        ys_ = torch.where(ok, ys_, torch.zeros_like(ys_))
        kk[ar, u_, a_] -= xs_
        kk[ar, u_, jb] += xs_
        kk[ar, v_, jb] -= ys_
        kk[ar, v_, a_] += ys_
    return kk


def _blocks_to_trains(kk: Tensor, n: int) -> Tensor:
    """``train_of [B, N]`` from counts ``kk [B, G, M]`` realised as contiguous blocks: class
    ``g`` (elements in index order after classes ``< g``) gives its first ``kk[g, 0]`` elements
    to train 0, the next ``kk[g, 1]`` to train 1, ... A cumulative sum of +1 markers at the
    block ends (and a reset to train 0 at each class start), so no per-element loop or gather."""
    b, g, m = kk.shape
    # int64 throughout: torch's cumsum of narrower integers into int64 is ~4x slower
    marks = torch.zeros(b, n + 1, dtype=torch.int64, device=kk.device)
    if m > 1:
        size = kk.sum(-1)  # [B, G]
        start = size.cumsum(-1) - size
        ends = (start.unsqueeze(-1) + kk[..., :-1].cumsum(-1)).reshape(b, -1)
        marks.scatter_add_(1, ends, torch.ones_like(ends))
        if g > 1:
            st = start[:, 1:]
            marks.scatter_add_(1, st, torch.full_like(st, -(m - 1)))
    return marks[:, :n].cumsum(1)


def _one_class(hmax: Tensor, hmin: Tensor) -> Tensor:
    """``[B]``: every train's weights over an instance's elements (maxima and minima ``[B, M]``)
    lie within ``FAST_CLASS_RTOL`` of each other, so its elements are one class."""
    return (hmax <= hmin * (1.0 + FAST_CLASS_RTOL)).all(-1)


def _fast_counts(w: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
    """The class-count solution for ``w = [B, N, M]``, with no loop over elements.

    The elements of one IRS carry nearly identical weight vectors (far field). An instance
    whose weights for every train lie within ``FAST_CLASS_RTOL`` (relative) of each other is
    one class; otherwise consecutive elements whose totals ``sum_m w[n, m]`` differ by less
    than that form a class (one per UAV in the simulator's element order; at most
    ``FAST_MAX_CLASSES``, the rest merged into the last). Class by class, the counts per
    train maximise the worst train with the class's mean weights (:func:`_fill_class`, exact
    for one class of identical elements), and each class's counts become contiguous index
    blocks (:func:`_blocks_to_trains`).

    Returns ``train_of [B, N]``, objective ``[B]``, a valid bound ``[B]`` (counting bound on
    the per-train maxima, ``min_m sum_n w``), served ``[B, M]`` and whether each instance is
    one class ``[B]``. The gap is within the spread of the weights inside a class, so it is
    small exactly where the class model holds; :func:`_fast_chunk` refines the other
    instances.
    """
    b, n, m = w.shape
    dt, dev = w.dtype, w.device
    tiny = torch.finfo(dt).tiny
    hmax, hmin = _extremes_over_elements(w)
    one_class = _one_class(hmax, hmin)  # every element alike: one IRS
    g = 1
    if not bool(one_class.all()):
        rs = (w.reshape(b * n, m) @ torch.ones(m, 1, dtype=dt, device=dev)).view(b, n)  # sum_m w
        jump = (rs[:, 1:] - rs[:, :-1]).abs() > FAST_CLASS_RTOL * torch.maximum(rs[:, 1:], rs[:, :-1])
        seg = torch.zeros(b, n, dtype=torch.long, device=dev)
        seg[:, 1:] = jump.cumsum(-1).clamp_max(FAST_MAX_CLASSES - 1)
        seg[one_class] = 0
        g = int(seg[:, -1].max()) + 1
    if g == 1:
        csum = w.sum(1).unsqueeze(1)  # [B, 1, M]
        ccnt = torch.full((b, 1), float(n), dtype=dt, device=dev)
    else:
        csum = torch.zeros(b, g, m, dtype=dt, device=dev).scatter_add_(1, seg.unsqueeze(-1).expand(b, n, m), w)
        ccnt = torch.zeros(b, g, dtype=dt, device=dev).scatter_add_(1, seg, torch.ones(b, n, dtype=dt, device=dev))
    hmean = (csum / ccnt.clamp_min(1.0).unsqueeze(-1)).clamp_min(tiny)
    acc = torch.zeros(b, m, dtype=dt, device=dev)
    ks = []
    for j in range(g):
        k = _fill_class(acc, hmean[:, j], ccnt[:, j])
        acc = acc + k * hmean[:, j]
        ks.append(k)
    kk = torch.stack(ks, 1)  # [B, G, M], each class's row sums to its size
    if g > 1:
        kk = _class_swaps(kk, hmean, CLASS_SWAP_ROUNDS * g * m)
    kk = kk.long()
    t = _blocks_to_trains(kk, n)
    own = w.gather(2, t.unsqueeze(-1)).squeeze(-1)
    served = torch.zeros(b, m, dtype=dt, device=dev).scatter_add_(1, t, own)
    zmin = served.amin(-1)
    pos = (hmax > 0).all(-1)
    hs = torch.where(hmax > 0, hmax, torch.ones_like(hmax))
    cnt = (_count_split(hs, n) * hs).amin(-1)
    tot = csum.sum(1).amin(-1)
    bound = _bound_finish(torch.minimum(cnt, tot), pos, zmin, n, m)
    return t, zmin, bound, served, one_class


def _unblock(x: Tensor, rows: int) -> Tensor:
    """``[Kb, M, Kc] -> [rows, M]``: the channel's rows-innermost blocks back to rows."""
    kb, m, kc = x.shape
    return x.movedim(-1, 1).reshape(kb * kc, m)[:rows]


def _fast_factored(f: _ch.WeightFactors) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """``fast`` for instances of one IRS each (one UAV) from the weights' product form
    ``w = x * head`` (:func:`marl_irs.channel.additive_weight_factors`), without forming
    ``[K, N, M]``: what :func:`_fast_counts` computes for a one-class instance.

    The class test is :func:`_fast_counts`'s, skipped where the channel's deviation bound
    certifies it (``max/min <= e^(2 dev)``; the paper's geometry always), else computed on
    ``fl(x_max * head)`` and ``fl(x_min * head)``, which equal the extremes of the multiplied-out
    weights since rounding is monotone. The mean weights ``head * sum_n x / N`` give the
    counts (:func:`_count_split`), realised as the same contiguous blocks
    (:func:`_blocks_to_trains`). A train's served weight is ``head`` times the sum of ``x``
    over its block, the difference of two prefix sums: within a row of the array by one small
    matmul with a triangular matrix, across rows in float64.

    Returns ``train_of [K, N]``, served ``[K, M]`` (the same as the multiplied-out weights' to
    float rounding), the counts per train ``[K, M]`` (float, integral) and whether each
    instance is one class ``[K]``; the others must be solved
    on the weights themselves (:func:`_solve_fast_unchecked`).
    """
    x, head, dev, rows = f
    kb, nx, ny, m, kc = x.shape
    n = nx * ny
    dt, device = x.dtype, x.device
    f64 = torch.float32 if device.type == "mps" else torch.float64  # as the channel's small part
    certain = 2.0 * dev.amax(-1) <= math.log1p(FAST_CLASS_RTOL) - 1e-4  # rounding of x: ~1e-6
    if bool(certain.all()):
        one_class = certain
    else:
        xv = x.view(kb, n, m, kc)
        hmax = _unblock((xv.amax(1) * head.view(kb, m, kc)), rows)
        hmin = _unblock((xv.amin(1) * head.view(kb, m, kc)), rows)
        one_class = _one_class(hmax, hmin)
    tri = torch.ones(ny, ny, dtype=dt, device=device).tril_()
    # inclusive prefix sums along each row of the array: cinc[.., i, j, ..] = sum_{j' <= j} x
    cinc = torch.matmul(tri, x.view(kb * nx, ny, m * kc)).view(kb, n, m, kc)
    row_sum = cinc.view(kb, nx, ny, m, kc)[:, :, -1].to(f64)  # [Kb, Nx, M, Kc]
    row_cum = row_sum.cumsum(1)
    before = row_cum - row_sum  # sum of the rows before row i
    h64 = head.view(kb, m, kc).to(f64)
    hmean = _unblock(row_cum[:, -1] * h64 / n, rows).to(dt).clamp_min(torch.finfo(dt).tiny)
    k = _count_split(hmean, n)  # [K, M]
    train_of = _blocks_to_trains(k.long().unsqueeze(1), n)
    # served_m = head_m (P_m(end_m) - P_m(start_m)), P_m(p) = sum_{n < p} x[n, m]
    kl = _ch.block_rows(k, kc).contiguous()  # [Kb, M, Kc]
    end = kl.cumsum(1)
    pts = torch.stack([end - kl, end], 1)  # [Kb, 2, M, Kc]: each train's block [start, end)
    last = (pts - 1.0).clamp_min(0.0).long()  # the block's last element before the point
    pref = before.gather(1, torch.div(last, ny, rounding_mode="floor")) + cinc.gather(1, last).to(f64)
    pref = torch.where(pts > 0, pref, torch.zeros_like(pref))
    served = _unblock((pref[:, 1] - pref[:, 0]) * h64, rows).to(dt)
    return train_of, served, k, one_class


def _fast_batched(wt: Tensor, improve_rounds: int = 0, start: Tensor | None = None) -> tuple[Tensor, Tensor, Tensor]:
    """Greedy for ``wt = [N, M, B]``: elements in index order, each to the currently worst-off
    train (vectorised over the batch; or the assignment ``start [N, B]``), then
    ``improve_rounds`` rounds of improving moves (the element whose transfer to the worst
    train raises it most while its donor stays above).

    Returns ``train_of [N, B]``, objective ``[B]``, served ``[M, B]``.
    """
    n, m, b = wt.shape
    dev = wt.device
    if start is None:
        served = torch.zeros(m, b, dtype=wt.dtype, device=dev)
        # argmin over the short train dim through integer keys: served >= 0, so its bit
        # pattern orders like the value; the train index replaces the lowest bits (a tie-break
        # within a few ulps, the served sums themselves stay exact)
        ibits = torch.int32 if wt.dtype == torch.float32 else torch.int64
        nbits = max(1, (m - 1).bit_length())
        low = (1 << nbits) - 1
        jcol = torch.arange(m, device=dev, dtype=ibits).view(m, 1)
        use_keys = wt.dtype in (torch.float32, torch.float64)
        idxs = []
        for e in range(n):
            if use_keys:
                key = (served.view(ibits) & ~low) | jcol
                idx = (key.amin(0, keepdim=True) & low).long()
            else:
                idx = served.min(0, keepdim=True).indices
            served.scatter_add_(0, idx, wt[e].gather(0, idx))
            idxs.append(idx)
        t = torch.cat(idxs, 0)  # [N, B]
        own = wt.gather(1, t.unsqueeze(1)).squeeze(1)
    else:
        t = start.clone()
        own = wt.gather(1, t.unsqueeze(1)).squeeze(1)
        served = torch.zeros(m, b, dtype=wt.dtype, device=dev).scatter_add_(0, t, own)
    ar = torch.arange(b, device=dev)
    for _ in range(improve_rounds):
        zmin, m0 = served.min(0)
        to0 = wt.gather(1, m0.view(1, 1, b).expand(n, 1, b)).squeeze(1)  # [N, B]
        val = torch.minimum(served.gather(0, t) - own, zmin + to0)
        val = val.masked_fill(t == m0, -math.inf)
        best, a = val.max(0)
        ok = best > zmin
        if not bool(ok.any()):
            break
        ja = t[a, ar]
        okf = ok.to(wt.dtype)
        served[ja, ar] -= okf * wt[a, ja, ar]
        new_own = wt[a, m0, ar]
        served[m0, ar] += okf * new_own
        t[a, ar] = torch.where(ok, m0, ja)
        own[a, ar] = torch.where(ok, new_own, own[a, ar])
    zmin = served.amin(0)
    return t, zmin, served


def _fast_price(wt: Tensor, iters: int = 30) -> tuple[Tensor, Tensor, Tensor]:
    """Price-based assignments for ``wt = [N, M, B]``: ``n -> argmax_m lam_m w[n, m]`` with
    multiplicative updates of ``lam`` towards balanced trains (the LP dual). Good where the
    weights differ between elements (random weights, several UAVs); returns the best assignment
    ``[N, B]``, its objective ``[B]`` and the best Lagrangian bound ``[B]`` seen (valid)."""
    n, m, b = wt.shape
    h = wt.amax(0).clamp_min(torch.finfo(wt.dtype).tiny)
    lam = 1.0 / h
    lam = lam / lam.sum(0)
    best_z = torch.full((b,), -1.0, dtype=wt.dtype, device=wt.device)
    best_t = torch.zeros(n, b, dtype=torch.long, device=wt.device)
    bound = torch.full((b,), math.inf, dtype=wt.dtype, device=wt.device)
    eta = 0.3
    rev = torch.arange(m, 0, -1, device=wt.device, dtype=wt.dtype).view(1, m, 1)
    for _ in range(iters):
        sc = wt * lam.unsqueeze(0)
        # argmax over the short train dim via amax (torch's max-with-indices over a middle
        # dim is slow on CPU): the first index attaining the max
        val = sc.amax(1, keepdim=True)
        arg = (m - ((sc >= val) * rev).amax(1)).long()
        val = val.squeeze(1)
        bound = torch.minimum(bound, val.sum(0))
        own = wt.gather(1, arg.unsqueeze(1)).squeeze(1)
        served = torch.zeros(m, b, dtype=wt.dtype, device=wt.device).scatter_add_(0, arg, own)
        z = served.amin(0)
        better = z > best_z
        best_z = torch.where(better, z, best_z)
        best_t = torch.where(better.unsqueeze(0), arg, best_t)
        dev = served - served.mean(0)
        lam = lam * torch.exp(-eta * dev / dev.abs().amax(0).clamp_min(torch.finfo(wt.dtype).tiny))
        lam = lam / lam.sum(0)
        eta *= 0.9
    bound = bound * (1.0 + 4.0 * (n + m) * torch.finfo(wt.dtype).eps)
    return best_t, best_z, bound


# ----------------------------------------------------------------------------------------
# public API
# ----------------------------------------------------------------------------------------
def solve(
    weights: Any,
    method: str = "exact",
    *,
    rel_gap: float = 0.0,
    time_limit_s: float | None = None,
    seed: int | None = None,
) -> Assignment:
    """Assign every element to one train, maximising the minimum served weight (eq. 9).

    Args:
        weights: ``[N, M]`` (or ``[B, N, M]``) array or tensor, finite and ``>= 0``, from
            :func:`marl_irs.channel.element_weights` (either rate model). ``M <= N``.
        method: ``"exact"``, ``"fast"``, ``"equal"`` or ``"random"`` (module docstring).
        rel_gap: ``exact`` stops once ``objective >= bound (1 - rel_gap)`` is certified
            (``0``: proven optimal to ``OPT_RTOL``). Ignored by the other methods.
        time_limit_s: ``exact`` only: wall-clock limit per instance (default
            :data:`DEFAULT_TIME_LIMIT_S`). The primal heuristic always finishes (it is
            polynomial); the search stops at the limit and returns the best assignment with
            ``optimal=False``, ``status="time_limit"`` and an
            :class:`AssignmentTimeLimitWarning`. Instances too large for CP-SAT may end
            earlier, unproven: ``status="incomplete"``, :class:`AssignmentNotProvenWarning`.
        seed: ``random``: the generator seed; ``exact``: CP-SAT's random seed.

    Returns:
        :class:`Assignment` with numpy fields for numpy input and tensors (on the input's
        device) for tensor input; ``[B]``-shaped objective/bound/optimal for a batch.

    Raises:
        ValueError: bad shape, ``M > N``, NaN/inf or negative weights, unknown method,
            negative ``rel_gap`` or non-positive ``time_limit_s``.
    """
    if method not in METHODS:
        raise ValueError(f"method = {method!r} is not allowed: choose one of {list(METHODS)}")
    if isinstance(rel_gap, bool) or not isinstance(rel_gap, (int, float)) or not (0.0 <= rel_gap < 1.0):
        raise ValueError(f"rel_gap = {rel_gap!r} must be a number in [0, 1)")
    if time_limit_s is not None and (
        isinstance(time_limit_s, bool)
        or not isinstance(time_limit_s, (int, float))
        or not (time_limit_s > 0)
        or not math.isfinite(time_limit_s)
    ):
        raise ValueError(f"time_limit_s = {time_limit_s!r} must be a positive finite number or None")
    w, is_torch, batched = _check_weights(weights, batched_ok=True)
    t0 = time.perf_counter()
    if method == "fast":
        return _solve_fast(w, is_torch, batched, t0)
    if method in ("equal", "random"):
        return _solve_fixed(w, method, is_torch, batched, seed, t0)
    return _solve_exact(w, is_torch, batched, rel_gap, time_limit_s, seed, t0)


_STATUS_RANK = {"optimal": 0, "gap": 1, "heuristic": 2, "fixed": 2, "incomplete": 3, "time_limit": 4}


def _to_numpy64(w: Any) -> np.ndarray:
    return w.detach().cpu().double().numpy() if isinstance(w, Tensor) else np.asarray(w, dtype=np.float64)


def _solve_exact(w, is_torch, batched, rel_gap, time_limit_s, seed, t0) -> Assignment:
    limit = DEFAULT_TIME_LIMIT_S if time_limit_s is None else float(time_limit_s)
    w64 = _to_numpy64(w)
    ws = w64 if batched else w64[None]
    bsz, n, m = ws.shape
    ts = np.empty((bsz, n), dtype=np.int64)
    obj = np.empty(bsz)
    bnd = np.empty(bsz)
    statuses, infos = [], []
    for i in range(bsz):
        t, lb, ub, st, info = _solve_exact_one(ws[i], rel_gap, limit, seed)
        ts[i], obj[i], bnd[i] = t, lb, ub
        statuses.append(st)
        infos.append(info)
    served = np.stack([_served(ws[i], ts[i]) for i in range(bsz)])
    opt = obj >= bnd * (1.0 - OPT_RTOL)
    status = max(statuses, key=_STATUS_RANK.__getitem__)
    if "time_limit" in statuses:
        k = statuses.count("time_limit")
        warnings.warn(
            f"assignment.solve(method='exact'): time limit {limit:g} s reached on {k} of {bsz} "
            f"instance(s) before rel_gap={rel_gap:g} was proven; returning the best assignment "
            "found with optimal=False and its bound",
            AssignmentTimeLimitWarning,
            stacklevel=3,
        )
    elif "incomplete" in statuses:
        k = statuses.count("incomplete")
        warnings.warn(
            f"assignment.solve(method='exact'): rel_gap={rel_gap:g} not proven on {k} of {bsz} "
            "instance(s) (too large for the CP-SAT stage); returning the best assignment found "
            "with optimal=False and its bound (see .gap)",
            AssignmentNotProvenWarning,
            stacklevel=3,
        )
    wall = time.perf_counter() - t0
    info = infos[0] if not batched else {"instances": infos}
    return _pack(ts, obj, bnd, opt, served, wall, "exact", status, info, w, is_torch, batched)


def _fast_identical(h: Tensor, n: int) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """``fast`` for ``n`` identical elements per instance with weights ``h [B, M]`` (weights
    that are an expanded view over the elements, as the far-field channel returns): the count
    split :func:`_count_split` is the optimum, its value the bound, with no per-element pass."""
    k = _count_split(h.clamp_min(torch.finfo(h.dtype).tiny), n)
    served = k * h
    zmin = served.amin(-1)
    # min_m k_m h_m is the optimum in exact arithmetic; the products are rounded once
    bound = zmin * (1.0 + 2.0 * torch.finfo(h.dtype).eps)
    return _blocks_to_trains(k.long().unsqueeze(1), n), zmin, bound, served


def _fast_chunk(wb: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """``fast`` on one chunk ``[B, N, M]``: train_of ``[B, N]``, objective, bound, served.

    Every instance first gets the class-count solution (:func:`_fast_counts`, a few batched
    passes). Instances of one class (one IRS: the solution is within the elements' weight
    spread of the optimum, which the bound's looseness hides) keep it; instances of several
    classes it leaves more than ``FAST_REFINE_GAP`` below their bound (several UAVs, random
    weights) go on to :func:`_fast_refine`.
    """
    t, zmin, bound, served, one_class = _fast_counts(wb)
    weak = torch.nonzero((zmin < bound * (1.0 - FAST_REFINE_GAP)) & ~one_class).squeeze(1)
    if weak.numel():
        tw, zw, bw, sw = _fast_refine(wb.index_select(0, weak), t.index_select(0, weak))
        better = zw > zmin[weak]
        keep = weak[better]
        t[keep] = tw[better]
        zmin[keep] = zw[better]
        served[keep] = sw[better]
        bound[weak] = torch.maximum(torch.minimum(bound[weak], bw), zmin[weak])
    return t, zmin, bound, served


def _fast_refine(wb: Tensor, start: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Better assignments for ``wb [B, N, M]`` whose class-count solution ``start [B, N]`` is
    far from its bound, cheapest first: ``start`` followed by improving moves
    (:func:`_fast_batched`) and the Lagrangian bound; where that is still ``FAST_REFINE_GAP``
    off, price-based (LP-dual) assignments with moves and their bound; where even that is off,
    the sequential greedy over elements (the slow stage: one step per element). The best
    assignment seen is kept."""
    bsz, n, m = wb.shape
    wnmb = wb.reshape(bsz, n * m).T.contiguous().view(n, m, bsz)  # [N, M, B]: batch innermost
    t, zmin, served = _fast_batched(wnmb, 4 * m, start=start.T.contiguous())
    bound = _fast_bound(wnmb, zmin)

    def keep(tc: Tensor, zc: Tensor, sc: Tensor, rows: Tensor) -> None:
        nonlocal t, zmin, served
        better = torch.zeros_like(zmin, dtype=torch.bool)
        better[rows] = zc > zmin[rows]
        full_t, full_z, full_s = t.clone(), zmin.clone(), served.clone()
        full_t[:, rows], full_z[rows], full_s[:, rows] = tc, zc, sc
        t = torch.where(better.unsqueeze(0), full_t, t)
        zmin = torch.where(better, full_z, zmin)
        served = torch.where(better.unsqueeze(0), full_s, served)

    hard = torch.nonzero(zmin < bound * (1.0 - FAST_REFINE_GAP)).squeeze(1)
    if hard.numel():
        sub = wnmb.index_select(2, hard)
        tp, _, bp = _fast_price(sub)
        bound[hard] = torch.minimum(bound[hard], bp)
        keep(*_fast_batched(sub, 4 * m, start=tp), hard)
        hard = hard[zmin[hard] < bound[hard] * (1.0 - FAST_REFINE_GAP)]
    if hard.numel():
        keep(*_fast_batched(wnmb.index_select(2, hard), FAST_IMPROVE_ROUNDS), hard)
    return t.T, zmin, torch.maximum(bound, zmin), served.T


def _solve_fast_unchecked(weights: Tensor) -> Assignment:
    """``solve(weights, "fast")`` for a floating ``[N, M]`` / ``[B, N, M]`` tensor known to be
    finite and ``>= 0`` (the channel's output: :func:`marl_irs.sim.assign`), without the two
    validating passes over it (~0.6 ms of the ~10 ms at ``B = 4096``). Same result."""
    if weights.dim() not in (2, 3) or weights.shape[-1] > weights.shape[-2]:
        return solve(weights, "fast")  # let solve() explain what is wrong
    return _solve_fast(weights.detach(), True, weights.dim() == 3, time.perf_counter())


def _solve_fast(w, is_torch, batched, t0) -> Assignment:
    wt = w if is_torch else torch.from_numpy(np.asarray(w, dtype=np.float64))
    wb = wt if batched else wt.unsqueeze(0)
    with torch.no_grad():
        if wb.shape[1] > 1 and wb.stride(1) == 0:  # identical elements (an expanded view: far field)
            parts = [_fast_identical(wb[:, 0], wb.shape[1])]
        else:
            wb = wb.contiguous()
            parts = [_fast_chunk(wb[i : i + FAST_CHUNK]) for i in range(0, wb.shape[0], FAST_CHUNK)]
        if len(parts) == 1:
            t, zmin, bound, served = parts[0]
        else:
            t, zmin, bound, served = (torch.cat(x) for x in zip(*parts))
    opt = zmin >= bound * (1.0 - OPT_RTOL)
    wall = time.perf_counter() - t0
    if not batched:
        t, zmin, bound, opt, served = t[0], zmin[0], bound[0], opt[0], served[0]
    if not is_torch:
        t, zmin, bound, opt, served = (x.numpy() for x in (t, zmin, bound, opt, served))
        if not batched:
            zmin, bound, opt = float(zmin), float(bound), bool(opt)
    return Assignment(t, zmin, bound, opt, wall, "fast", "heuristic", served)


def _solve_fixed(w, method, is_torch, batched, seed, t0) -> Assignment:
    shape = tuple(w.shape)
    n, m = shape[-2], shape[-1]
    lead = shape[:-2]
    if method == "equal":
        base = (np.arange(n) * m) // n
        t = np.broadcast_to(base, lead + (n,)).copy()
    else:
        rng = np.random.default_rng(seed)
        t = rng.integers(0, m, size=lead + (n,))
    t = t.astype(np.int64)
    if is_torch:
        tt = torch.from_numpy(t).to(w.device)
        served = _ch.served_weight(w, tt)
        zmin = served.amin(-1)
        bound = torch.full_like(zmin, math.nan)
        opt = torch.zeros_like(zmin, dtype=torch.bool)
        return Assignment(tt, zmin, bound, opt, time.perf_counter() - t0, method, "fixed", served)
    w64 = np.asarray(w, dtype=np.float64)
    ws = w64 if batched else w64[None]
    tb = t if batched else t[None]
    served = np.stack([_served(ws[i], tb[i]) for i in range(ws.shape[0])])
    zmin = served.min(-1)
    if not batched:
        served, zmin = served[0], float(zmin[0])
    bound = np.full_like(np.asarray(zmin, dtype=np.float64), np.nan)
    bound = bound if batched else float("nan")
    opt = np.zeros_like(np.asarray(zmin), dtype=bool) if batched else False
    return Assignment(t, zmin, bound, opt, time.perf_counter() - t0, method, "fixed", served)


def _pack(ts, obj, bnd, opt, served, wall, method, status, info, w, is_torch, batched) -> Assignment:
    if is_torch:
        dev, dt = w.device, w.dtype
        ts_, obj_, bnd_ = torch.from_numpy(ts).to(dev), torch.from_numpy(obj).to(dev, dt), torch.from_numpy(bnd).to(dev, dt)
        opt_, served_ = torch.from_numpy(opt).to(dev), torch.from_numpy(served).to(dev, dt)
        if not batched:
            ts_, obj_, bnd_, opt_, served_ = ts_[0], obj_[0], bnd_[0], opt_[0], served_[0]
        return Assignment(ts_, obj_, bnd_, opt_, wall, method, status, served_, info)
    if not batched:
        return Assignment(ts[0], float(obj[0]), float(bnd[0]), bool(opt[0]), wall, method, status, served[0], info)
    return Assignment(ts, obj, bnd, opt, wall, method, status, served, info)


# ----------------------------------------------------------------------------------------
# phase design and rates (thin wrappers over marl_irs.channel)
# ----------------------------------------------------------------------------------------
def phases(
    bs: Tensor,
    uavs: Tensor,
    trains: Tensor,
    train_of: Any,
    params: _ch.ChannelParams | None = None,
    bits: int | None = None,
) -> Tensor:
    """Element phases ``[..., U*N]`` (float64, radians) co-phasing each element's train.

    Continuous for ``bits=None``, else quantised to ``2^bits`` levels
    (:func:`marl_irs.channel.element_phases`).
    """
    return _ch.element_phases(bs, uavs, trains, _as_index(train_of, bs), params, bits)


def rates(
    bs: Tensor,
    uavs: Tensor,
    trains: Tensor,
    train_of: Any,
    params: _ch.ChannelParams | None = None,
    model: str = "additive",
    phase_bits: int | None = None,
) -> Tensor:
    """Train rates ``R_m`` (bit/s, ``[..., M]``) of an assignment under either rate model,
    with the phases of :func:`phases` (:func:`marl_irs.channel.train_rates`)."""
    return _ch.train_rates(bs, uavs, trains, _as_index(train_of, bs), params, model, phase_bits)


def _as_index(train_of: Any, like: Tensor) -> Tensor:
    if isinstance(train_of, Tensor):
        return train_of.to(like.device).long()
    return torch.as_tensor(np.asarray(train_of), dtype=torch.long, device=like.device)
