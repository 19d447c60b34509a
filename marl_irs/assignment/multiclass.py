"""The class stage of the ``exact`` method for several classes of alike elements (several
UAV-IRSs, numpy, one instance): class detection, the class-count model solved by CP-SAT with a
valid upper model of every class's sorted weights, and the realisation of its counts.

Within one IRS the elements' weights to a train are nearly equal (they differ by the
near-field spread ``docs/model.md`` bounds); across IRSs they differ by orders of magnitude.
The decision that matters is how many elements of each class serve each train, ``k[g, m]``.
For any assignment, the weight class ``g`` gives train ``m`` is at most ``P_gm(k[g, m])``, the
sum of the class's ``k`` largest weights for ``m``; ``P_gm`` is concave, so it lies below each
of its tangents ``P_gm(a) + (k - a) d_gm(a)`` (``d`` the ``a``-th largest weight). The class
model ``max Z`` s.t. ``sum_g (P_gm(a) + (k_gm - a) d_gm) >= Z`` (``a`` the warm start's counts),
``sum_m k_gm = |g|``, ``k`` integer, is therefore a relaxation of eq. 9: CP-SAT's proven bound
(on ceil-scaled integers) is a valid upper bound, exact at ``k = a`` and within the weights'
curvature near it. Its counts are realised element by element (each train takes the class
elements it values most relative to the others) and polished by the local search; the loss
of that realisation is bounded by the within-class spread.
"""

from __future__ import annotations

import math

import numpy as np

from marl_irs.assignment.base import BOUND_SLACK
from marl_irs.assignment.class_kernels import realize_kernel
from marl_irs.assignment.class_lp import lp_counts, lp_dive
from marl_irs.assignment.class_search import count_search
from marl_irs.assignment.classes import FAST_CLASS_RTOL
from marl_irs.assignment.counts_np import class_counts_np
from marl_irs.assignment.cpsat import deterministic_params, new_model

#: CP-SAT stops the class model at this share of ``rel_gap`` in the class stage's first and
#: second pass (the rest is left for the realisation's loss against the model): a loose first
#: pass is ~2x faster where the realisation loses little (100 elements per UAV), the second
#: pass, run only when the first left the gap open, keeps room for a larger loss
CPSAT_GAP_SHARES = (0.8, 0.1)
#: the class stage runs for at most this many classes
MAX_CLASSES = 64
#: :func:`proof_segments` splits a class at a step from one element to the next above this
#: (relative) ...
SPLIT_MIN_RTOL = 1e-4
#: ... that is at least this many times every other step of the class ...
SPLIT_DOMINANCE = 3.0
#: ... cutting the class at most this many times (up to 8 UAVs merged into one class) ...
SPLIT_MAX_CUTS = 7
#: ... into parts of at least this many elements (an IRS of up to 8 x 8, whose up to 7 row
#: ends can dominate the steps within its rows, is never cut into its rows; from 9 x 9 on it
#: has more row ends than cuts)
SPLIT_MIN_SIZE = 32
#: integer scale of the class model: the warm-start objective maps to about this value
#: (rounding error per train <= G / scale, relative)
CLASS_MODEL_SCALE = float(2**30)
#: kicks of the count search (:mod:`.class_search`) that gives CP-SAT its hint: 2 per (class,
#: train) pair, at least 25 and at most 200 (~10 ms per start at 8 UAVs x 16 trains, where it
#: cuts the class model's first pass ~20x; fewer on small models, where CP-SAT is fast anyway:
#: 200 kicks made 2 x 100 x 4 1.3-1.6x slower, 25 as fast as without the search; issue 13)
COUNT_SEARCH_KICKS = (2, 25, 200)


def count_search_kicks(g: int, m: int) -> int:
    """Kicks of the count search on a class model of ``g`` classes and ``m`` trains
    (``COUNT_SEARCH_KICKS``: per pair, least, most)."""
    per_pair, least, most = COUNT_SEARCH_KICKS
    return min(max(per_pair * g * m, least), most)


def class_segments(w: np.ndarray) -> np.ndarray:
    """Start index of every class ``[G + 1]`` (with ``N`` appended) of ``w [N, M]``: a new class
    begins where some train's weight jumps by more than ``FAST_CLASS_RTOL`` from one element to
    the next (the rule of :func:`marl_irs.assignment.classes.fast_counts`)."""
    a, b = w[1:], w[:-1]
    jump = (np.abs(a - b) > FAST_CLASS_RTOL * np.maximum(a, b)).any(-1)
    return np.concatenate([[0], np.flatnonzero(jump) + 1, [w.shape[0]]])


def proof_segments(w: np.ndarray) -> np.ndarray:
    """The classes ``exact`` proves with ``[G + 1]``: :func:`class_segments`, each class then
    cut at its ``k`` largest steps from one element to the next, for the least ``k <=
    SPLIT_MAX_CUTS`` whose ``k``-th largest step exceeds ``SPLIT_MIN_RTOL`` and is at least
    ``SPLIT_DOMINANCE`` times every other step of the class, where every part keeps at least
    ``SPLIT_MIN_SIZE`` elements (no cut otherwise), at most ``MAX_CLASSES`` classes in all.

    Why: UAV-IRSs a few metres apart have weights within ``FAST_CLASS_RTOL`` of each other, so
    the ``fast`` rule merges them, and the merged class's spread (the steps between the UAVs)
    leaves every class bound loose; within one IRS the largest steps (the grid's row ends) are
    alike, so no few of them dominate. Any partition of the elements gives valid class
    bounds; this one only makes them tighter."""
    coarse = class_segments(w)
    if coarse.size - 1 > MAX_CLASSES:  # no class structure for the class stage anyway
        return coarse
    a, b = w[1:], w[:-1]
    top = np.maximum(a, b)
    step = np.where(top > 0, np.abs(a - b) / np.where(top > 0, top, 1.0), 0.0).max(-1)
    cuts = [coarse]
    room = MAX_CLASSES - (coarse.size - 1)
    for lo, hi in zip(coarse[:-1], coarse[1:]):
        s = step[lo : hi - 1]
        order = np.argsort(-s, kind="stable")
        desc = np.append(s[order], 0.0)
        for k in range(1, min(SPLIT_MAX_CUTS, room, s.size) + 1):
            if desc[k - 1] > SPLIT_MIN_RTOL and desc[k - 1] >= SPLIT_DOMINANCE * desc[k]:
                at = np.sort(lo + 1 + order[:k])
                if np.diff(np.concatenate([[lo], at, [hi]])).min() >= SPLIT_MIN_SIZE:
                    cuts.append(at)
                    room -= k
                break
    return np.unique(np.concatenate(cuts)).astype(np.int64)


def class_counts_of(starts: np.ndarray, t: np.ndarray, m: int) -> np.ndarray:
    """Counts ``[G, M]``: how many elements of each class ``train_of = t`` gives each train."""
    g = starts.size - 1
    cls = np.repeat(np.arange(g), np.diff(starts))
    out = np.zeros((g, m), dtype=np.int64)
    np.add.at(out, (cls, t), 1)
    return out


def _tangents(
    w: np.ndarray, starts: np.ndarray, k0: np.ndarray, ub: float
) -> tuple[np.ndarray, np.ndarray]:
    """The class model's tangents (module docstring) at the counts ``k0 [G, M]`` on the weights
    capped at ``ub``: offsets ``c [G, M] >= 0`` and slopes ``d [G, M]`` with
    ``P_gm(k) <= c[g, m] + k d[g, m]`` for every count ``k`` (``P_gm``: the sum of class ``g``'s
    ``k`` largest weights for train ``m``)."""
    g, m = k0.shape
    sizes = np.diff(starts)
    w = np.minimum(w, ub)
    tang_c = np.zeros((g, m))
    tang_d = np.zeros((g, m))
    for c in range(g):
        part = -np.sort(-w[starts[c] : starts[c + 1]], axis=0)  # [n_c, M] descending
        pref = np.concatenate([np.zeros((1, m)), np.cumsum(part, 0)], 0)
        a = k0[c]
        d = part[np.minimum(a, sizes[c] - 1), np.arange(m)]
        tang_d[c] = d
        tang_c[c] = np.maximum(pref[a, np.arange(m)] - a * d, 0.0)
    return tang_c, tang_d


def class_lp_bound(w: np.ndarray, starts: np.ndarray, k0: np.ndarray, ub: float) -> float:
    """A valid upper bound on eq. 9's optimum for ``w`` from the LP relaxation of the class model
    (tangents at ``k0``, weights capped at ``ub``), with no search: for any ``lam >= 0`` summing
    to 1, every assignment has ``Z <= sum_m lam_m L_m <= sum_m lam_m C_m + sum_g |g| max_m
    lam_m d[g, m]`` (``L_m <= C_m + sum_g k[g, m] d[g, m]`` the tangent model's level of train
    ``m``, ``C_m = sum_g c[g, m]``). ``lam``: the LP's dual prices (revised simplex,
    :func:`.class_lp.lp_counts`); the bound is that expression evaluated in float64 and
    inflated by ``BOUND_SLACK`` (so valid whatever the simplex's rounding)."""
    tang_c, tang_d = _tangents(w, starts, k0, ub)
    off = tang_c.sum(0)
    sizes = np.diff(starts).astype(np.float64)
    lam = _lp_prices(tang_d, sizes, off)
    bound = float(lam @ off + sizes @ (tang_d * lam).max(1))
    return min(bound * (1.0 + BOUND_SLACK), element_dual_bound(w, lam, ub))


def element_dual_bound(w: np.ndarray, lam: np.ndarray, ub: float) -> float:
    """The LP (Lagrangian) bound of eq. 9 at the prices ``lam [M] >= 0``: every assignment has
    ``Z <= sum_m lam_m L_m / sum_m lam_m <= sum_n max_m lam_m min(w[n, m], ub) / sum_m lam_m``
    element by element (so, unlike the class model, no two trains share an element's weight).
    Capping at a known bound ``ub >= Z*`` leaves ``Z*`` unchanged (see
    :func:`class_bound_cpsat`) and tightens the sum where one element outweighs a train's
    need. Float64, inflated by ``BOUND_SLACK``; ``inf`` for prices that are all zero."""
    tot = float(lam.sum())
    if not tot > 0:
        return math.inf
    return float((np.minimum(w, ub) * (lam / tot)).max(1).sum()) * (1.0 + BOUND_SLACK)


def _halves(idx: np.ndarray, logw: np.ndarray, depth: int, out: list) -> None:
    """Split the elements ``idx`` in two halves along the principal direction of their log
    weights (centred), ``depth`` times (so ``2**depth`` parts); appended to ``out``."""
    if depth == 0 or idx.size < 2:
        out.append(idx)
        return
    x = logw[idx] - logw[idx].mean(0)
    proj = x @ np.linalg.svd(x, full_matrices=False)[2][0]
    o = np.argsort(proj, kind="stable")
    h = idx.size // 2
    _halves(idx[o[:h]], logw, depth - 1, out)
    _halves(idx[o[h:]], logw, depth - 1, out)


def subclasses(w: np.ndarray, starts: np.ndarray, ub: float, depth: int) -> list[np.ndarray]:
    """Each class of ``w [N, M]`` (capped at ``ub``) split into ``2**depth`` sub-classes of alike
    elements, halving along the principal direction of their log weights (:func:`_halves`):
    the element indices of every sub-class, class after class."""
    logw = np.log(np.maximum(np.minimum(w, ub), np.finfo(np.float64).tiny))
    parts: list = []
    for c in range(starts.size - 1):
        _halves(np.arange(starts[c], starts[c + 1]), logw, depth, parts)
    return parts


def subclass_prices(w: np.ndarray, starts: np.ndarray, ub: float, depth: int) -> np.ndarray:
    """Prices ``lam [M]`` (sum 1) for :func:`element_dual_bound`: the dual prices of the LP of
    the class counts (:func:`.class_lp.lp_counts`, no offsets) on the mean weights (capped at
    ``ub``) of each class split into ``2**depth`` sub-classes of alike elements
    (:func:`subclasses`). The bound at these prices is valid whatever they are; the finer the
    sub-classes, the closer it comes to the element LP's optimum (the within-class spread
    is what the class model cannot see)."""
    wc = np.minimum(w, ub)
    parts = subclasses(w, starts, ub, depth)
    h = np.stack([wc[i].mean(0) for i in parts])
    sizes = np.array([i.size for i in parts], dtype=np.float64)
    return _lp_prices(h, sizes, np.zeros(h.shape[1]))


def subclass_start(w: np.ndarray, starts: np.ndarray, ub: float, depth: int) -> np.ndarray:
    """A primal start ``train_of [N]``: the ``fast`` class counts (LP start and trades,
    :func:`.counts_np.class_counts_np`) of the ``2**depth`` sub-classes of every class
    (:func:`subclasses`, on their mean weights capped at ``ub``), realised sub-class by
    sub-class (:func:`realize_class_counts`). Where a class spreads (a large IRS near a train),
    counts per sub-class decide which of its elements serve which train, which the class
    counts leave to the realisation (issue 13: at 4 x 1,024 x 8 this start is what lifts the
    primal to within 1e-3 of the element LP bound)."""
    parts = subclasses(w, starts, ub, depth)
    perm = np.concatenate(parts)
    ws = w[perm]
    sub_starts = np.concatenate([[0], np.cumsum([p.size for p in parts])])
    sizes = np.diff(sub_starts)
    hmean = np.add.reduceat(np.minimum(ws, ub), sub_starts[:-1], axis=0) / sizes[:, None]
    k = class_counts_np(np.maximum(hmean, np.finfo(np.float64).tiny), sizes)
    t = np.empty(w.shape[0], dtype=np.int64)
    t[perm] = realize_class_counts(ws, sub_starts, k)
    return t


def _lp_prices(h: np.ndarray, sizes: np.ndarray, off: np.ndarray) -> np.ndarray:
    """The train rows' dual prices ``lam [M]`` (sum 1) of the class-count LP with weights
    ``h [G, M]``, class sizes ``sizes [G]`` and offsets ``off [M]`` (:func:`.class_lp.lp_counts`,
    on a copy of ``h``: it scales its input in place)."""
    g, m = h.shape
    lam = np.zeros(m)
    lp_counts(
        h.copy(),
        sizes,
        off,
        np.zeros((m + g, m + g)),
        np.zeros(m + g),
        np.zeros(m + g, dtype=np.int64),
        np.zeros((g, m)),
        lam,
    )
    return lam


def class_model_coefficients(
    w: np.ndarray, starts: np.ndarray, k0: np.ndarray, lb: float, ub: float
) -> tuple[np.ndarray, np.ndarray, float] | None:
    """The class model's integer offsets ``ci`` and slopes ``di [G, M]``: its tangents at the
    counts ``k0`` on the weights capped at ``ub`` (:func:`_tangents`), scaled by
    ``s = CLASS_MODEL_SCALE / lb`` (so the objective ``lb`` maps to the scale) and rounded up
    (so that the integer model's bound divided by ``s`` stays valid); with ``s``. ``None``
    where they do not fit CP-SAT's integers (not finite, or ``>= 2**50``)."""
    tang_c, tang_d = _tangents(w, starts, k0, ub)
    s = CLASS_MODEL_SCALE / max(lb, 1e-300)
    ci = np.ceil(tang_c * s).astype(np.int64)
    di = np.ceil(tang_d * s).astype(np.int64)
    if not (np.isfinite(tang_c * s).all() and np.abs(ci).max() < 2**50 and di.max() < 2**50):
        return None
    return ci, di, s


def class_model_value(ci: np.ndarray, di: np.ndarray, k: np.ndarray) -> int:
    """The class model's objective ``min_m sum_g (ci + k di)`` at the counts ``k [G, M]``."""
    return int((ci + di * k).sum(0).min())


def class_model(ci: np.ndarray, di: np.ndarray, sizes: np.ndarray, hint: np.ndarray) -> tuple:
    """The class model (module docstring) as a CP-SAT model on integer offsets ``ci`` and slopes
    ``di [G, M]`` (the tangents scaled and rounded up, so that its bound stays valid) for
    classes of ``sizes [G]`` elements, hinted with the counts ``hint [G, M]``: ``max Z`` s.t.
    ``sum_g (ci[g, m] + di[g, m] k[g, m]) >= Z`` for every train and ``sum_m k[g, m] =
    sizes[g]``. Returns the model and its count variables ``k[g][m]`` (``k`` first, then
    ``Z``, in the model's variable order)."""
    from ortools.sat.python import cp_model

    g, m = di.shape
    model = new_model()
    k = [[model.new_int_var(0, int(sizes[c]), "") for _ in range(m)] for c in range(g)]
    for c in range(g):
        model.add(cp_model.LinearExpr.sum(k[c]) == int(sizes[c]))
    hint_proto = model.model_proto.solution_hint  # what add_hint appends to, all at once
    hint_proto.vars.extend([x.index for row in k for x in row])
    hint_proto.values.extend(np.asarray(hint, dtype=np.int64).reshape(-1).tolist())
    zmax = int((ci + di * sizes[:, None]).sum(0).min())
    z = model.new_int_var(0, max(zmax, 0), "Z")
    for j in range(m):
        row = cp_model.LinearExpr.weighted_sum([k[c][j] for c in range(g)], di[:, j].tolist())
        model.add(row + int(ci[:, j].sum()) >= z)
    model.maximize(z)
    return model, k


def class_count_search(
    ci: np.ndarray, di: np.ndarray, sizes: np.ndarray, k0: np.ndarray, kicks: int, seed: int
) -> tuple[np.ndarray, int]:
    """Counts ``[G, M]`` for the class model on integer offsets ``ci`` and slopes ``di``
    (:func:`class_model_coefficients`) with class sizes ``sizes``: the count search
    (:func:`.class_search.count_search`, ``kicks`` kicks, seeded with ``seed``) from the
    counts ``k0`` and from the LP dive (:func:`.class_lp.lp_dive`), the better of the two
    (the first on a tie); with its model value ``min_m sum_g (ci + k di)``."""
    sz = np.asarray(sizes, np.int64)
    kd = np.zeros(di.shape)
    lp_dive(di.astype(np.float64), sz.astype(np.float64), ci.sum(0).astype(np.float64), kd)
    best, best_z = None, -1
    for start in (np.asarray(k0, np.int64), np.rint(kd).astype(np.int64)):
        kk = start.copy()
        z = int(count_search(kk, ci, di, sz, kicks, seed))
        if z > best_z:
            best, best_z = kk, z
    return best, best_z


def class_bound_cpsat(
    w: np.ndarray,
    starts: np.ndarray,
    k0: np.ndarray,
    lb: float,
    ub: float,
    rel_gap: float,
    work_limit: float,
    time_limit_s: float,
    seed: int | None,
    gap_share: float = CPSAT_GAP_SHARES[-1],
    coefficients: tuple[np.ndarray, np.ndarray, float] | None = None,
) -> tuple[float, np.ndarray | None, str]:
    """The class model (module docstring) by CP-SAT, warm-started at the counts ``k0 [G, M]``
    whose tangents define it, on the weights capped at the known bound ``ub`` (which leaves
    the optimum unchanged: an element worth more than ``ub`` lifts its train past the optimum
    alone, so capping it keeps that train there; and it keeps an element far stronger than
    the others, a UAV next to a train, from giving the tangents a large offset at ``k = 0``).
    Returns a valid upper bound on eq. 9's optimum for ``w``
    (``inf`` if CP-SAT proved nothing), CP-SAT's best counts ``[G, M]`` (or ``None``) and its
    status. CP-SAT stops at ``gap_share * rel_gap``. One worker, a fixed seed and a
    deterministic-time limit (``work_limit``, CP-SAT's ``max_deterministic_time``): the same
    result on every machine unless ``time_limit_s`` (wall clock, ``inf`` for none) stops it
    first. ``exact`` calls it at the counts of its best assignment after the count search
    (:func:`class_count_search`), which start CP-SAT near the model's optimum, and passes the
    model's ``coefficients`` (:func:`class_model_coefficients` of these arguments) it already
    has; ``None``: computed here."""
    from ortools.sat.python import cp_model

    g, m = k0.shape
    if coefficients is None:
        coefficients = class_model_coefficients(w, starts, k0, lb, ub)
    if coefficients is None:
        return math.inf, None, "SKIPPED"
    ci, di, s = coefficients
    model, k = class_model(ci, di, np.diff(starts), k0)
    solver = cp_model.CpSolver()
    share = gap_share * rel_gap
    deterministic_params(solver.parameters, work_limit, time_limit_s, max(share, 0.0), seed)
    st = solver.solve(model)
    name = solver.status_name(st)
    if st not in (cp_model.OPTIMAL, cp_model.FEASIBLE):
        return math.inf, None, name
    kv = np.array([[solver.value(k[c][j]) for j in range(m)] for c in range(g)], dtype=np.int64)
    bound = float(solver.best_objective_bound) / s * (1.0 + BOUND_SLACK)
    return bound, kv, name


def realize_class_counts(w: np.ndarray, starts: np.ndarray, kk: np.ndarray) -> np.ndarray:
    """``train_of [N]`` that gives each train ``kk[g, m]`` elements of class ``g``: within a
    class, trains in increasing order of count take the elements they value most relative to
    the class mean (``w[n, m] / mean_g w[:, m]`` minus the element's mean of that over the
    trains), so that elements good for every train (a stronger BS hop) are shared out."""
    score = np.empty(w.shape)
    for c in range(starts.size - 1):
        wc = w[starts[c] : starts[c + 1]]
        rel = wc / np.maximum(wc.mean(0), 1e-300)
        score[starts[c] : starts[c + 1]] = rel - rel.mean(1, keepdims=True)
    t = np.zeros(w.shape[0], dtype=np.int64)
    realize_kernel(score, np.asarray(starts, np.int64), np.asarray(kk, np.int64), t)  # compiled
    return t
