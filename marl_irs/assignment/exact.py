"""The proof-producing ``exact`` method: bounds, primal heuristics and CP-SAT driven until
the objective meets the bound (or ``rel_gap`` / the time limit stops it)."""

from __future__ import annotations

import math
import time
import warnings
from typing import Any

import numpy as np
import torch
from torch import Tensor

from marl_irs.assignment.base import (
    BOUND_SLACK,
    OPT_RTOL,
    Assignment,
    AssignmentNotProvenWarning,
    AssignmentTimeLimitWarning,
    AssignmentWorkLimitWarning,
    StageLimits,
    served_by_train,
)
from marl_irs.assignment.bounds import (
    count_bound_from_prefix,
    lp_bound,
    lp_newton,
    prefix_sums,
    split_bound,
)
from marl_irs.assignment.class_exact import PREFIX_MIN_CLASS_SIZE, prefix_stage, two_class_dp
from marl_irs.assignment.counts_np import class_counts_np
from marl_irs.assignment.cpsat import fixed_seed, solve_cpsat
from marl_irs.assignment.heuristics import greedy_pick, local_search, realize_counts
from marl_irs.assignment.multiclass import (
    CPSAT_GAP_SHARES,
    MAX_CLASSES,
    class_bound_cpsat,
    class_count_search,
    class_counts_of,
    class_lp_bound,
    class_model_coefficients,
    class_model_value,
    count_search_kicks,
    element_dual_bound,
    proof_segments,
    realize_class_counts,
    subclass_prices,
    subclass_start,
)
from marl_irs.assignment.refine import fast_batched, fast_price

#: CP-SAT is used on at most this many element-train pairs (after merging identical rows).
CPSAT_MAX_PAIRS = 2_000
#: ``exact``: from this many elements on, the LP bound comes from :func:`lp_newton` (smoothed
#: trust-region Newton on the dual) instead of the subgradient steps of :func:`lp_bound`.
LP_NEWTON_MIN_N = 2_000
#: the class stage's element-LP bound (:func:`.multiclass.element_dual_bound`) at the prices of
#: each class split into ``2**d`` sub-classes, for ``d`` in turn until it certifies: the class
#: means first (~0.5 ms at 4 x 1,024 x 8), then 4 parts per class (~3 ms)
SUBCLASS_DEPTHS = (0, 2)
#: sub-classes only where the classes have this many elements on average (with fewer, the
#: integrality of the counts, not the spread, is what the LP misses: ~1.5 ms for nothing)
SUBCLASS_MIN_SIZE = 256
#: with classes that large, primal starts from the counts of each class split into ``2**d``
#: sub-classes (:func:`.multiclass.subclass_start`), for ``d`` in turn until one certifies
#: (~3 ms each at 4 x 1,024 x 8, where they close the instances the class counts' realisation
#: leaves 1.1-1.3e-3 below the element LP bound)
SUBCLASS_START_DEPTHS = (1, 2)
#: default deterministic budget of each CP-SAT stage of ``exact`` (CP-SAT deterministic
#: seconds, ``max_deterministic_time``): machine-independent, unlike a wall-clock limit. 20
#: certifies all 16 benchmark instances of 8 UAVs x 100 elements x 16 trains at rel_gap = 1e-3
#: (5 stopped instances 0 and 5 at 1.02e-3 / 1.10e-3), in about the same time
DEFAULT_WORK_LIMIT = 20.0
#: CP-SAT's gap on the class model in the first pass is what the best assignment's objective
#: leaves of ``rel_gap`` below the model's value at its counts (:func:`_gap_share_left`) where
#: that is at least this share; otherwise (and in the second pass) ``CPSAT_GAP_SHARES``
MIN_GAP_SHARE_LEFT = 0.1


def _class_stage(
    w: np.ndarray,
    starts: np.ndarray,
    t: np.ndarray,
    lb: float,
    ub: float,
    lim: StageLimits,
    info: dict,
) -> tuple[np.ndarray, float, float]:
    """Several classes of alike elements (several UAV-IRSs; ``starts [G + 1]``,
    :func:`.multiclass.proof_segments`): the ``fast`` class counts
    (:func:`.counts_np.class_counts_np` on the class means) realised and polished by the local
    search as the warm start, then the class-count model's LP bound and the element LP at
    sub-class prices; with large classes, starts from the counts of sub-classes
    (:func:`.multiclass.subclass_start`). With two classes of at most ``TWO_CLASS_DP_MAX``
    elements in the smaller one, the exact count relaxation (:func:`.class_exact.prefix_stage`,
    a compiled bisection) and the realisation of its counts end the stage (its bound is at
    least as tight as the class model's). Otherwise the class-count model's proven bound
    (:mod:`.multiclass`, CP-SAT) and the realisation of its counts; if that leaves the gap
    open, the model once more with its tangents at the best assignment's counts (both bounds
    are valid: the smaller is kept).
    Returns the best assignment, its objective and the (possibly lowered) bound."""
    n, m = w.shape
    tol, rel_gap, work, deadline, seed = lim.tol, lim.rel_gap, lim.work, lim.deadline, lim.seed
    g = starts.size - 1
    if g < 2 or g > MAX_CLASSES or lb <= 0:
        return t, lb, ub
    info["classes"] = g
    sizes = np.diff(starts)
    hmean = np.add.reduceat(w, starts[:-1], axis=0) / sizes[:, None]
    k_fast = class_counts_np(np.maximum(hmean, np.finfo(np.float64).tiny), sizes)

    def polish(tc: np.ndarray, target: float) -> None:
        nonlocal t, lb
        tc = local_search(w, tc, target, deadline, max_iter=400 * m)
        z = float(served_by_train(w, tc).min())
        if z > lb:
            t, lb = tc, z

    polish(realize_class_counts(w, starts, k_fast), ub * (1.0 - tol))
    if two_class_dp(starts) and lb < ub * (1.0 - tol):  # the exact count relaxation at once
        t, lb, ub = prefix_stage(w, starts, t, lb, ub, lim, info)
        info["class_status"] = "DP"
        return t, lb, ub
    large = n >= SUBCLASS_MIN_SIZE * g  # the within-class spread matters: sub-classes
    for rnd in range(2):
        if lb >= ub * (1.0 - tol):
            break
        k0 = class_counts_of(starts, t, m)
        # the class model's LP bound first (valid, ~10 µs): it certifies where the class
        # model is nearly integral (large classes); CP-SAT otherwise
        blp = class_lp_bound(w, starts, k0, ub)
        if rnd == 0:  # the element LP at sub-class prices: the within-class spread
            for depth in SUBCLASS_DEPTHS:
                cap = min(ub, blp)
                if lb >= cap * (1.0 - tol) or (depth and not large):
                    break
                blp = min(blp, element_dual_bound(w, subclass_prices(w, starts, cap, depth), cap))
        info["class_lp_bound"] = min(blp, info.get("class_lp_bound", math.inf))
        ub = min(ub, blp)
        if rnd == 0 and large:  # starts from sub-class counts
            for depth in SUBCLASS_START_DEPTHS:
                if lb >= ub * (1.0 - tol):
                    break
                polish(subclass_start(w, starts, ub, depth), ub * (1.0 - tol))
        if lb >= ub * (1.0 - tol):
            info["class_status"] = "LP"
            break
        # the count search (:mod:`.class_search`) on the class model at the best counts: its
        # counts, realised and polished, are the new best assignment, whose counts the model
        # CP-SAT gets has its tangents at (tight there); how much of rel_gap their objective
        # leaves below that model's value there is how far CP-SAT must close its gap
        share = CPSAT_GAP_SHARES[rnd]
        coefficients = class_model_coefficients(w, starts, k0, lb, ub)
        if coefficients is not None:
            ci, di, _ = coefficients
            kicks = count_search_kicks(g, m)
            k_search, z_search = class_count_search(ci, di, sizes, k0, kicks, fixed_seed(seed))
            lb_start = lb
            if z_search > class_model_value(ci, di, k0):  # better counts than the start's
                polish(realize_class_counts(w, starts, k_search), ub * (1.0 - tol))
            if lb >= ub * (1.0 - tol):
                info["class_status"] = "search"
                break
            k_best = class_counts_of(starts, t, m)
            if lb != lb_start or (k_best != k0).any():  # CP-SAT's model: at the best counts
                k0 = k_best
                coefficients = class_model_coefficients(w, starts, k0, lb, ub)
        if coefficients is not None and rnd == 0:
            ci, di, s = coefficients
            left = _gap_share_left(lb, s, class_model_value(ci, di, k0), tol, rel_gap)
            share = left if left >= MIN_GAP_SHARE_LEFT else share
        left_s = deadline - time.perf_counter()
        bc, kc, st = class_bound_cpsat(
            w, starts, k0, lb, ub, rel_gap, work, left_s, seed, share, coefficients
        )
        info["class_status"] = st
        info["class_bound"] = min(bc, info.get("class_bound", math.inf))
        ub = min(ub, bc)
        if kc is not None and lb < ub * (1.0 - tol) and rnd == 0:
            polish(realize_class_counts(w, starts, kc), ub * (1.0 - tol))
        if st not in ("OPTIMAL", "FEASIBLE"):
            break
    return t, lb, ub


def _gap_share_left(lb: float, s: float, z_hint: float, tol: float, rel_gap: float) -> float:
    """The share of ``rel_gap`` CP-SAT may leave open on the class model (scale ``s``) whose
    hint, of model value ``z_hint``, is the counts of an assignment of objective ``lb``: its
    bound need only certify ``lb`` (``<= lb / (1 - tol)``), which is ``lb s / ((1 - tol)
    z_hint) - 1`` above the hint, less 2 % for the integer rounding (0 where that is not
    positive, or ``rel_gap`` is 0)."""
    if not (rel_gap > 0 and z_hint > 0):
        return 0.0
    left = lb * s / ((1.0 - tol) * z_hint) - 1.0
    return max(0.98 * left / rel_gap, 0.0)


def _solve_exact_one(
    w: np.ndarray, rel_gap: float, time_limit_s: float, seed: int | None, work: float
) -> tuple[np.ndarray, float, float, str, dict]:
    t_start = time.perf_counter()
    deadline = t_start + time_limit_s  # inf: no wall-clock limit (deterministic)
    n, m = w.shape
    info: dict = {}
    if m == 1:
        t = np.zeros(n, dtype=np.int64)
        z = float(w[:, 0].sum())
        return t, z, z, "optimal", {"stage": "trivial"}
    tol = max(rel_gap, OPT_RTOL)
    lim = StageLimits(tol, rel_gap, work, deadline, seed)
    order, pref = prefix_sums(w)
    zc, need = count_bound_from_prefix(pref, n)
    ub = zc * (1.0 + BOUND_SLACK)
    info["count_bound"] = ub
    # primal 1: realise the counting bound's counts
    t = realize_counts(w, order, pref, zc, need)
    served = served_by_train(w, t)
    lb = float(served.min())
    if lb < ub * (1.0 - tol):
        t2 = greedy_pick(w, order)
        s2 = served_by_train(w, t2)
        if s2.min() > lb:
            t, served, lb = t2, s2, float(s2.min())
    stage = "bounds"
    segments = None  # the classes of alike elements, found once for the class and CP-SAT stages
    if lb < ub * (1.0 - tol):
        segments = proof_segments(w)
        t, lb, ub = _class_stage(w, segments, t, lb, ub, lim, info)
        served = served_by_train(w, t)
        if "classes" in info:
            stage = "classes"
    if (
        lb < ub * (1.0 - tol) and n <= 2000
    ):  # a short local search first: it closes most IRS instances
        t = local_search(w, t, ub * (1.0 - tol), deadline, max_iter=20 * m)
        served = served_by_train(w, t)
        lb = float(served.min())
        stage = "local_search"
    if lb < ub * (1.0 - tol):
        wt = np.ascontiguousarray(w.T)
        if n >= LP_NEWTON_MIN_N:
            lpb, lam, t_price = lp_newton(wt, lb / (1.0 - tol))
        else:
            lpb, lam, t_price = lp_bound(w, served, lb / (1.0 - tol))
        info["lp_bound"] = lpb
        ub = min(ub, lpb)
        if lb < ub * (1.0 - tol):
            # bisection to a tenth of the requested gap (1e-13 for proofs)
            ub = min(ub, split_bound(w, pref, lam, lb, ub, rtol=max(0.1 * rel_gap, 1e-13), wt=wt))
            info["split_bound"] = ub
        starts = [] if t_price is None else [t_price]
        if lb < ub * (1.0 - tol) and n <= 2000:  # warm start from the batched heuristic
            with torch.no_grad():
                wt = torch.from_numpy(w).unsqueeze(-1)  # [N, M, 1]
                tf, _, _ = fast_batched(wt, 4 * m, start=fast_price(wt)[0])
            starts.append(tf[:, 0].numpy())
        for ts in starts:
            ss = served_by_train(w, ts)
            if ss.min() > lb:
                t, served, lb = ts, ss, float(ss.min())
    if lb < ub * (1.0 - tol):
        t = local_search(w, t, ub * (1.0 - tol), deadline)
        served = served_by_train(w, t)
        lb = float(served.min())
        stage = "local_search"
    if lb < ub * (1.0 - tol) and time.perf_counter() < deadline and ub > 0:
        g = 0 if segments is None else segments.size - 1
        if not 2 <= g <= MAX_CLASSES:
            segments, g = None, 0  # else: the class counts in CP-SAT's model
        if g and n >= PREFIX_MIN_CLASS_SIZE * g and "prefix_bound" not in info and lb > 0:
            # alike elements, and the class stage has not run it (two classes): the exact
            # count relaxation (a model of G x M counts, whatever N) and its counts realised
            t, lb, ub = prefix_stage(w, segments, t, lb, ub, lim, info)
            stage = "prefix"
        if lb < ub * (1.0 - tol) and _rows(w, ub) * m <= CPSAT_MAX_PAIRS:
            tc, bc, st = solve_cpsat(w, t, lb, ub, rel_gap, deadline, seed, work, segments)
            info["cpsat_status"] = st
            stage = "cpsat"
            if tc is not None:
                zc2 = float(served_by_train(w, tc).min())
                if zc2 > lb:
                    t, lb = tc, zc2
                ub = min(ub, bc)
    ub = max(ub, lb)
    info["stage"] = stage
    if lb >= ub * (1.0 - OPT_RTOL):
        status = "optimal"
    elif lb >= ub * (1.0 - rel_gap):
        status = "gap"
    elif time.perf_counter() >= deadline:
        status = "time_limit"  # the wall-clock limit stopped a stage
    elif any(info.get(k) in ("FEASIBLE", "UNKNOWN") for k in _CPSAT_STAGES):
        # a CP-SAT stage stopped at a limit: its budget, or (when one is set) the clock, which
        # CP-SAT can stop at a little before the deadline
        status = "work_limit" if deadline == math.inf else "time_limit"
    else:
        status = "incomplete"  # every stage ran to its end (too large for CP-SAT)
    return t, lb, ub, status, info


def _rows(w: np.ndarray, ub: float) -> int:
    """Distinct rows of ``w`` capped at ``ub``: the element rows of the per-element CP-SAT."""
    return np.unique(np.minimum(w, ub), axis=0).shape[0]


#: the ``info`` keys of the CP-SAT stages' statuses: one stopped at a limit makes the status
#: ``work_limit`` (or ``time_limit``), not ``incomplete``
_CPSAT_STAGES = ("cpsat_status", "class_status", "prefix_status")

_STATUS_RANK = {
    "optimal": 0,
    "gap": 1,
    "heuristic": 2,
    "fixed": 2,
    "incomplete": 3,
    "work_limit": 4,
    "time_limit": 5,
}


def _to_numpy64(w: Any) -> np.ndarray:
    return (
        w.detach().cpu().double().numpy()
        if isinstance(w, Tensor)
        else np.asarray(w, dtype=np.float64)
    )


def solve_exact(
    w, is_torch, batched, rel_gap, limit, seed, t0, work=DEFAULT_WORK_LIMIT
) -> Assignment:
    """``solve(w, "exact")`` on checked weights, instance by instance (``limit`` wall-clock
    seconds each, ``inf`` for none; ``work`` deterministic CP-SAT seconds per stage), warning
    where an instance stopped before ``rel_gap`` was proven."""
    w64 = _to_numpy64(w)
    ws = w64 if batched else w64[None]
    bsz, n, m = ws.shape
    ts = np.empty((bsz, n), dtype=np.int64)
    obj = np.empty(bsz)
    bnd = np.empty(bsz)
    statuses, infos = [], []
    for i in range(bsz):
        t, lb, ub, st, info = _solve_exact_one(ws[i], rel_gap, limit, seed, work)
        ts[i], obj[i], bnd[i] = t, lb, ub
        statuses.append(st)
        infos.append(info)
    served = np.stack([served_by_train(ws[i], ts[i]) for i in range(bsz)])
    opt = obj >= bnd * (1.0 - OPT_RTOL)
    status = max(statuses, key=_STATUS_RANK.__getitem__)
    _warn_unproven(statuses, bsz, rel_gap, limit, work)
    wall = time.perf_counter() - t0
    info = infos[0] if not batched else {"instances": infos}
    return _pack(ts, obj, bnd, opt, served, wall, "exact", status, info, w, is_torch, batched)


def _pack(
    ts, obj, bnd, opt, served, wall, method, status, info, w, is_torch, batched
) -> Assignment:
    if is_torch:
        dev, dt = w.device, w.dtype
        ts_, obj_, bnd_ = (
            torch.from_numpy(ts).to(dev),
            torch.from_numpy(obj).to(dev, dt),
            torch.from_numpy(bnd).to(dev, dt),
        )
        opt_, served_ = torch.from_numpy(opt).to(dev), torch.from_numpy(served).to(dev, dt)
        if not batched:
            ts_, obj_, bnd_, opt_, served_ = ts_[0], obj_[0], bnd_[0], opt_[0], served_[0]
        return Assignment(ts_, obj_, bnd_, opt_, wall, method, status, served_, info)
    if not batched:
        return Assignment(
            ts[0], float(obj[0]), float(bnd[0]), bool(opt[0]), wall, method, status, served[0], info
        )
    return Assignment(ts, obj, bnd, opt, wall, method, status, served, info)


def _warn_unproven(statuses: list, bsz: int, rel_gap: float, limit: float, work: float) -> None:
    """One warning for the instances not certified within ``rel_gap`` (all of them counted,
    ``n_uncertified`` on the warning), of the class of the worst reason."""
    bad = [s for s in statuses if s in ("time_limit", "work_limit", "incomplete")]
    if not bad:
        return
    k = len(bad)
    if "time_limit" in bad:
        cls, why = AssignmentTimeLimitWarning, f"time limit {limit:g} s reached"
    elif "work_limit" in bad:
        cls, why = AssignmentWorkLimitWarning, f"deterministic work limit {work:g} reached"
    else:
        cls, why = AssignmentNotProvenWarning, "every stage finished (too large for CP-SAT)"
    msg = (
        f"assignment.solve(method='exact'): rel_gap={rel_gap:g} not proven on {k} of {bsz} "
        f"instance(s) ({why}); returning the best assignment found with optimal=False and its "
        "bound (see .gap)"
    )
    warning = cls(msg)
    warning.n_uncertified = k
    warnings.warn(warning, stacklevel=4)
