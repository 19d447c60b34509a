"""The exact count relaxation of eq. 9 for several classes of alike elements (several UAV-IRSs)
and the realisation of its counts (issue 13): with two classes ``exact``'s class stage solves
it by the compiled bisection of :mod:`.class_dp` (in place of the class model's CP-SAT), with
more classes by CP-SAT, just before the per-element CP-SAT (:func:`prefix_stage`).

For any assignment, the weight class ``g`` gives train ``m`` is at most ``P_gm(k_gm)``, the sum
of the class's ``k_gm`` largest weights for ``m`` (``k_gm`` the elements of ``g`` the train
gets). So ``max Z`` s.t. ``sum_g P_gm(k_gm) >= Z`` for every train, ``sum_m k_gm = |g|``,
``k`` integer, bounds eq. 9 from above. Unlike the class model of :mod:`.multiclass` (one
tangent of ``P_gm`` per pair, at the warm start's counts) it uses ``P_gm`` itself (on the
prefix sums of ceil-scaled integer weights, as all its tangents, whose LP relaxation is the
concave envelope: :func:`tangent_points`), so its bound is the best any count-level argument
gives: it ignores only that two trains may want the same element. Where the binding trains'
best elements do not collide it is the optimum, and :func:`realize_tight_first` finds an
assignment that meets it: the trains take their ``k_gm`` best free elements of each class,
the tightest train first.
"""

from __future__ import annotations

import math
import time

import numpy as np

from marl_irs.assignment.base import BOUND_SLACK, StageLimits, served_by_train
from marl_irs.assignment.bounds import prefix_sums
from marl_irs.assignment.class_dp import two_class_bound
from marl_irs.assignment.cpsat import deterministic_params, new_model, proof_gap
from marl_irs.assignment.heuristics import local_search
from marl_irs.assignment.multiclass import class_counts_of

#: ``exact`` runs the count relaxation where the classes have at least this many elements on
#: average (with classes of one or two elements, random weights say, it is the whole problem
#: again, and the per-element CP-SAT does that better)
PREFIX_MIN_CLASS_SIZE = 4
#: two classes: the compiled bisection (:mod:`.class_dp`, ``O(M n^2)`` per step in the smaller
#: class's size ``n``) where that class has at most this many elements (~1 ms at 100 elements
#: and 4 trains), else CP-SAT on the count relaxation
TWO_CLASS_DP_MAX = 256
#: the count relaxation models each prefix sum by its tangents (:func:`tangent_points`): all
#: of them for classes of up to this many elements, a linear model whose LP relaxation is the
#: concave envelope itself (CP-SAT's element constraint on the prefix sums, which this
#: replaces, has a weak LP: 4 UAVs x 100 x 8 evaluation slots ran 15-20 deterministic
#: seconds for what the tangents prove in 0.0-0.1) ...
PREFIX_ALL_TANGENTS = 256
#: ... for larger classes those within this many of the hint's count ...
PREFIX_TANGENT_WINDOW = 64
#: ... and every this-many-th
PREFIX_TANGENT_STRIDE = 16
#: CP-SAT's ``linearization_level`` on the count relaxation
PREFIX_LINEARIZATION_LEVEL = 2
#: integer scale of the count relaxation (as the per-element model's, :mod:`.cpsat`): the
#: incumbent maps to 2^40 (rounding <= N / 2^40 relative)
PREFIX_MODEL_SCALE = float(2**40)


def prefix_bound(
    w: np.ndarray,
    starts: np.ndarray,
    k_hint: np.ndarray,
    lb: float,
    ub: float,
    rel_gap: float,
    work_limit: float,
    time_left_s: float,
    seed: int | None,
) -> tuple[float, np.ndarray | None, str]:
    """The count relaxation's proven bound (module docstring) for ``w [N, M]`` with classes
    ``starts [G + 1]`` and an assignment of objective ``lb > 0`` whose counts are ``k_hint
    [G, M]`` (CP-SAT's hint); ``ub >= Z*`` caps the weights (no assignment's objective
    changes). Returns (bound, the counts of the model's best solution, CP-SAT's status); the
    bound is ``inf`` where CP-SAT stopped without one.

    Integer weights ``W = floor(s w) + 1 >= s w`` (``s = 2^40 / max(lb, 1e-6 ub)``), so the
    prefix sums of ``W`` bound those of ``s w`` and CP-SAT's bound ``B`` gives ``Z* <= B / s``
    (inflated by ``BOUND_SLACK``). ``Z`` is searched from ``floor(s lb) - N`` on (every
    assignment of objective at least ``lb`` lies there), which is what makes the proof fast
    where ``lb`` is near the optimum. CP-SAT stops at :func:`.cpsat.proof_gap` for ``rel_gap = 0``,
    ``rel_gap / 2`` otherwise, under :func:`.cpsat.deterministic_params`."""
    from ortools.sat.python import cp_model

    n, m = w.shape
    g = starts.size - 1
    s = PREFIX_MODEL_SCALE / max(lb, ub * 1e-6)  # as solve_cpsat: integer sums stay < 2^63
    wi = np.floor(np.minimum(w, ub) * s).astype(np.int64) + 1
    model = new_model()
    k = [
        [model.new_int_var(0, int(starts[c + 1] - starts[c]), "") for _ in range(m)]
        for c in range(g)
    ]
    for c in range(g):
        model.add(sum(k[c]) == int(starts[c + 1] - starts[c]))
        for j in range(m):
            model.add_hint(k[c][j], int(k_hint[c, j]))
    z_hi = int(wi.sum(0).min())
    z = model.new_int_var(min(int(math.floor(s * lb)) - n, z_hi), z_hi, "Z")
    for j in range(m):
        parts = []
        for c in range(g):
            top = np.sort(wi[starts[c] : starts[c + 1], j])[::-1]
            prefix = np.concatenate([[0], np.cumsum(top)])
            p = model.new_int_var(0, int(prefix[-1]), "")
            for a in tangent_points(top.size, int(k_hint[c, j])):  # p <= P(a) + (k - a) d(a)
                d = int(top[a])
                model.add(p - d * k[c][j] <= int(prefix[a]) - a * d)
            parts.append(p)
        model.add(cp_model.LinearExpr.sum(parts) >= z)
    model.maximize(z)
    solver = cp_model.CpSolver()
    gap = 0.5 * rel_gap if rel_gap > 0 else proof_gap(n / (s * lb))
    deterministic_params(solver.parameters, work_limit, time_left_s, gap, seed)
    # the LP at every node, with cuts: at the default level CP-SAT's search left tiny models
    # (2 classes of 3, 3 trains) at their work limit within 1e-11 of the optimum
    solver.parameters.linearization_level = PREFIX_LINEARIZATION_LEVEL
    st = solver.solve(model)
    name = solver.status_name(st)
    if st not in (cp_model.OPTIMAL, cp_model.FEASIBLE):
        return math.inf, None, name
    counts = np.array([[solver.value(k[c][j]) for j in range(m)] for c in range(g)], np.int64)
    return float(solver.best_objective_bound) / s * (1.0 + BOUND_SLACK), counts, name


def tangent_points(size: int, hint: int) -> np.ndarray:
    """Where the count relaxation takes the tangents of a class's prefix sums ``P`` (``size``
    elements, the hint's count ``hint``): every ``a`` in ``0 .. size - 1`` for classes of up to
    ``PREFIX_ALL_TANGENTS`` elements, else those within ``PREFIX_TANGENT_WINDOW`` of the hint
    and every ``PREFIX_TANGENT_STRIDE``-th, with the last. ``P`` is concave, so each tangent
    ``P(a) + (k - a) (P(a + 1) - P(a))`` lies above it at every integer ``k`` and meets it at
    ``k = a`` and ``a + 1``: the least of all tangents is ``P`` itself, the least of some is a
    valid upper model that is exact where they are."""
    if size <= PREFIX_ALL_TANGENTS:
        return np.arange(size)
    near = np.arange(max(hint - PREFIX_TANGENT_WINDOW, 0), min(hint + PREFIX_TANGENT_WINDOW, size))
    return np.unique(np.concatenate([near, np.arange(0, size, PREFIX_TANGENT_STRIDE), [size - 1]]))


def two_class_dp(starts: np.ndarray) -> bool:
    """Whether the classes ``starts [G + 1]`` get the compiled two-class relaxation: two
    classes of at least ``PREFIX_MIN_CLASS_SIZE`` elements, the smaller of at most
    ``TWO_CLASS_DP_MAX``."""
    sizes = np.diff(starts)
    return sizes.size == 2 and PREFIX_MIN_CLASS_SIZE <= sizes.min() <= TWO_CLASS_DP_MAX


def two_class_prefix_bound(
    w: np.ndarray, starts: np.ndarray, lb: float, ub: float, rtol: float
) -> tuple[float, np.ndarray | None]:
    """:func:`prefix_bound` for two classes (``starts [3]``) by the compiled bisection of
    :func:`.class_dp.two_class_bound` between ``lb`` (an assignment's objective, > 0) and
    ``ub`` (a bound), to ``rtol`` relative, on the weights capped at ``ub``. Returns (the
    bound, inflated by ``BOUND_SLACK``, and the counts ``[2, M]`` of the best split found, or
    ``None`` where ``lb`` was not reachable in float64 after all)."""
    sizes = np.diff(starts)
    order = (0, 1) if sizes[0] <= sizes[1] else (1, 0)  # the smaller class is the budget
    wc = np.minimum(w, ub)
    prefix = [prefix_sums(wc[starts[c] : starts[c + 1]])[1] for c in order]  # [M, |c| + 1]
    # ``lb`` a hair lower: an assignment's objective, summed in another order, may exceed
    # its counts' prefix sums by a rounding
    lo, hi, counts = two_class_bound(
        prefix[0], prefix[1], float(lb) * (1.0 - 1e-12), float(ub), float(rtol)
    )
    bound = float(hi) * (1.0 + BOUND_SLACK)
    counts = counts[list(order)]  # rows back in class order
    if (counts < 0).any() or (counts.sum(1) != sizes).any():
        return bound, None
    return bound, counts


def realize_tight_first(w: np.ndarray, starts: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """``train_of [N]`` giving each train ``counts[g, m]`` elements of class ``g``: trains in
    increasing order of their count bound ``sum_g P_gm(counts[g, m])`` (the tightest first)
    take their ``counts[g, m]`` best elements of each class among those still free. Where the
    binding trains' best elements do not collide, the tightest train reaches its bound."""
    n, m = w.shape
    g = starts.size - 1
    level = np.zeros(m)
    for c in range(g):
        cls = w[starts[c] : starts[c + 1]]
        for j in range(m):
            level[j] += np.sort(cls[:, j])[::-1][: counts[c, j]].sum()
    t = np.full(n, -1, dtype=np.int64)
    for c in range(g):
        free = np.arange(starts[c], starts[c + 1])
        for j in np.argsort(level, kind="stable"):
            take = int(counts[c, j])
            if take == 0:
                continue
            pick = free[np.argsort(-w[free, j], kind="stable")[:take]]
            t[pick] = j
            free = free[t[free] < 0]
    return t


def prefix_stage(
    w: np.ndarray,
    starts: np.ndarray,
    t: np.ndarray,
    lb: float,
    ub: float,
    lim: StageLimits,
    info: dict,
) -> tuple[np.ndarray, float, float]:
    """Several classes (``exact``'s class stage for two, before the per-element CP-SAT for more):
    the exact count relaxation's bound
    (two classes: :func:`two_class_prefix_bound`, to a tenth of ``tol``; more:
    :func:`prefix_bound`, hinted with the best assignment's counts) and the realisation of
    its counts, tightest train first (:func:`realize_tight_first`), polished by the local
    search, all under ``lim``. Returns the best assignment, its objective and the bound."""
    m, tol, deadline = w.shape[1], lim.tol, lim.deadline
    if two_class_dp(starts):  # the compiled bisection (:mod:`.class_dp`)
        bp, kp = two_class_prefix_bound(w, starts, lb, ub, 0.1 * tol)
        st = "DP"
    else:
        k0 = class_counts_of(starts, t, m)
        bp, kp, st = prefix_bound(
            w, starts, k0, lb, ub, lim.rel_gap, lim.work, deadline - time.perf_counter(), lim.seed
        )
    info["prefix_status"] = st
    info["prefix_bound"] = bp
    ub = min(ub, bp)
    if kp is not None and lb < ub * (1.0 - tol):
        tc = local_search(
            w, realize_tight_first(w, starts, kp), ub * (1.0 - tol), deadline, max_iter=400 * m
        )
        z = float(served_by_train(w, tc).min())
        if z > lb:
            t, lb = tc, z
    return t, lb, ub
