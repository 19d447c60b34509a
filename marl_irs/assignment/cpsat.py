"""The CP-SAT stage of the ``exact`` method: eq. 9 on the elements (identical rows merged
into integer counts), on ceil-scaled integer weights."""

from __future__ import annotations

import functools
import math
import time

import numpy as np

from marl_irs.assignment.base import BOUND_SLACK, OPT_RTOL

#: CP-SAT integer scale: objective values around 2**40 (rounding error <= N / 2**40 relative).
_CPSAT_SCALE = float(2**40)
#: CP-SAT's presolve on the model with class counts (:func:`solve_cpsat`): one pass (its
#: default is 3) and no probing (its default level is 2). Most of the time was presolve
#: (probing, the element constraints' value encodings): on 32 instances of 2 UAVs x 100 x 4
#: at ``rel_gap = 0`` the median went from ~310-370 ms to ~75-100 ms, the same 30 proven
#: (issue 13, docs/results_assignment.md)
CLASS_COUNTS_PRESOLVE_ITERATIONS = 1
CLASS_COUNTS_PROBING_LEVEL = 0


@functools.cache
def _model_class() -> type:
    from ortools.sat.python import cp_model

    class Model(cp_model.CpModel):
        def _add_pre_pep8_methods(self) -> None:  # the camel-case aliases: not used here
            pass

    return Model


def new_model():
    """An empty CP-SAT model (a ``cp_model.CpModel``) without OR-Tools' pre-PEP 8 aliases: its
    constructor otherwise sets a camel-case copy of every ``add_``/``new_``/``clear_`` method on
    each instance (~0.35 ms, a quarter of building the class model of 4 UAVs x 8 trains). The
    model and what the solver does with it are the same."""
    return _model_class()()


def fixed_seed(seed: int | None) -> int:
    """The seed every deterministic search of ``exact`` uses: ``seed`` (or 0) in ``[0, 2**31)``."""
    return 0 if seed is None else int(seed) % (2**31)


def deterministic_params(
    prm, work_limit: float, time_left_s: float, relative_gap: float, seed: int | None
) -> None:
    """Set CP-SAT parameters ``prm`` for a machine-independent result: one worker, a fixed seed
    (``seed`` or 0) and ``work_limit`` deterministic seconds (``max_deterministic_time``); a
    wall-clock limit only where ``time_left_s`` is finite; stop at ``relative_gap``; without
    the inclusion presolve, whose proofs can be wrong in OR-Tools 9.15."""
    prm.num_workers = 1
    prm.max_deterministic_time = float(work_limit)
    if math.isfinite(time_left_s):
        prm.max_time_in_seconds = max(time_left_s, 1e-3)
    prm.relative_gap_limit = relative_gap
    prm.random_seed = fixed_seed(seed)
    # OR-Tools 9.15's inclusion presolve (ProcessAtMostOneAndLinear) can certify a wrong
    # optimum (google/or-tools#5293): on a 6 x 3 max-min model at the 2^40 scale it proved
    # 0.515 where 0.959 is feasible (tests/test_cpsat_classes.py); off, the proofs are right
    prm.presolve_inclusion_work_limit = 0


def proof_gap(rounding: float) -> float:
    """CP-SAT's relative gap limit that still proves ``optimal`` (``objective >= bound (1 -
    OPT_RTOL)``) where the integer objective ``Z_int`` of an assignment exceeds ``s Z`` by at
    most ``rounding`` of the bound ``B`` (``n`` elements, one rounding each, and ``B >= s lb``:
    ``rounding = n / (s lb)``, ~``n / 2^40``): a gap ``g`` leaves ``Z >= B (1 - g - rounding) /
    s``; ``g`` is 0.9 of what that allows, less ``BOUND_SLACK``, and 0 where nothing is left
    (from ~1,000 elements on: prove it exactly)."""
    return max(0.9 * (OPT_RTOL - rounding) - BOUND_SLACK, 0.0)


def solve_cpsat(
    w: np.ndarray,
    hint: np.ndarray,
    lb: float,
    ub: float,
    rel_gap: float,
    deadline: float,
    seed: int | None,
    work_limit: float,
    starts: np.ndarray | None = None,
) -> tuple[np.ndarray | None, float, str]:
    """Maximise the min over trains on ceil-scaled weights; return (assignment, float bound,
    status).

    Weights are capped at ``ub`` (which leaves every assignment's objective unchanged, because
    ``Z <= Z* <= ub``) and scaled by ``s = 2^40 / lb``; ``W = floor(s w) + 1 >= s w``, so for
    every assignment ``Z_int >= s Z`` and CP-SAT's proven bound ``B`` gives ``Z* <= B / s``.

    With classes of alike elements (``starts [G + 1]``, :func:`.multiclass.proof_segments`,
    ``G >= 2``) the model also has the class counts: per class ``g`` of at least two elements
    and train ``m`` the count ``k_gm`` and the weight ``S_gm`` the class gives the train, with
    ``S_gm <= P_gm(k_gm)`` (``P_gm``: the sum of the class's ``k`` largest integer weights for
    ``m``, an element constraint; :func:`_add_class_counts`), redundant for the integer
    problem but what lets CP-SAT prove it: its search then decides the counts with the class
    model's bound, and only the near-ties within the counts element by element (issue 13:
    2 UAVs x 100 x 4 at ``rel_gap = 0``).

    Run by :func:`deterministic_params` (``deadline`` may be ``inf``); with the class counts
    and ``rel_gap = 0`` it stops at :func:`proof_gap` (``optimal`` needs no more), after a
    shorter presolve (``CLASS_COUNTS_PRESOLVE_ITERATIONS``, ``CLASS_COUNTS_PROBING_LEVEL``).
    """
    from ortools.sat.python import cp_model  # first import ~1 s, counted against the deadline

    n, m = w.shape
    if deadline - time.perf_counter() < 2e-3:
        return None, math.inf, "SKIPPED"
    wc = np.minimum(w, ub)
    g = 0 if starts is None else starts.size - 1
    if g >= 2:  # identical rows merged within each class only
        cls = np.repeat(np.arange(g), np.diff(starts)).astype(np.float64)
        key = np.column_stack([cls, wc])
        rows, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
        row_cls, rows = rows[:, 0].astype(np.int64), rows[:, 1:]
    else:
        rows, inv, cnt = np.unique(wc, axis=0, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    s = _CPSAT_SCALE / max(lb, ub * 1e-6, 1e-300)
    wi = (np.floor(rows * s) + 1).astype(np.int64)
    c = rows.shape[0]
    model = new_model()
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
    if g >= 2:
        _add_class_counts(model, y, wi, cnt, row_cls, hint_y, z)
    else:
        for j in range(m):
            model.add(
                cp_model.LinearExpr.weighted_sum(
                    [y[ci][j] for ci in range(c)], [int(v) for v in wi[:, j]]
                )
                >= z
            )
    model.maximize(z)
    solver = cp_model.CpSolver()
    gap = rel_gap if rel_gap > 0 or g < 2 else proof_gap(n / (s * max(lb, 1e-300)))
    deterministic_params(solver.parameters, work_limit, deadline - time.perf_counter(), gap, seed)
    if g >= 2:
        solver.parameters.max_presolve_iterations = CLASS_COUNTS_PRESOLVE_ITERATIONS
        solver.parameters.cp_model_probing_level = CLASS_COUNTS_PROBING_LEVEL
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


def _add_class_counts(
    model,
    y: list,
    wi: np.ndarray,
    cnt: np.ndarray,
    row_cls: np.ndarray,
    hint_y: np.ndarray,
    z,
) -> None:
    """Train ``m``'s constraint ``sum_g S_gm >= Z`` of :func:`solve_cpsat` with the class
    counts: ``S_gm = sum_{rows r of g} W[r, m] y[r][m]``, and for a class of at least two
    elements ``k_gm = sum_r y[r][m]`` and ``S_gm <= P_gm(k_gm)`` (the sum of the ``k_gm``
    largest of the class's integer weights ``W`` for ``m``, which every ``k_gm`` of its elements
    respect: valid for every assignment). ``y``: the model's count variables per merged row
    ``r`` (``cnt[r]`` elements, class ``row_cls[r]``), hinted with ``hint_y``."""
    from ortools.sat.python import cp_model

    m = wi.shape[1]
    rows_of = [np.flatnonzero(row_cls == gi) for gi in range(int(row_cls.max()) + 1)]
    for j in range(m):
        parts = []
        for members in rows_of:
            yv = [y[r][j] for r in members]
            coef = [int(wi[r, j]) for r in members]
            size = int(cnt[members].sum())
            if size < 2:
                parts.append(cp_model.LinearExpr.weighted_sum(yv, coef))
                continue
            top = np.repeat(wi[members, j], cnt[members])
            prefix = np.concatenate([[0], np.cumsum(np.sort(top)[::-1])]).astype(np.int64)
            k = model.new_int_var(0, size, "")
            model.add(k == sum(yv))
            model.add_hint(k, int(hint_y[members, j].sum()))
            s_gm = model.new_int_var(0, int(prefix[-1]), "")
            model.add(s_gm == cp_model.LinearExpr.weighted_sum(yv, coef))
            p = model.new_int_var(0, int(prefix[-1]), "")
            model.add_element(k, [int(v) for v in prefix], p)
            model.add(s_gm <= p)
            parts.append(s_gm)
        model.add(sum(parts) >= z)
