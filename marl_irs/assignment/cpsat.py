"""The CP-SAT stage of the ``exact`` method: eq. 9 on the elements (identical rows merged
into integer counts), on ceil-scaled integer weights."""

from __future__ import annotations

import functools
import math
import time

import numpy as np

from marl_irs.assignment.base import BOUND_SLACK

#: CP-SAT integer scale: objective values around 2**40 (rounding error <= N / 2**40 relative).
_CPSAT_SCALE = float(2**40)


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
    wall-clock limit only where ``time_left_s`` is finite; stop at ``relative_gap``."""
    prm.num_workers = 1
    prm.max_deterministic_time = float(work_limit)
    if math.isfinite(time_left_s):
        prm.max_time_in_seconds = max(time_left_s, 1e-3)
    prm.relative_gap_limit = relative_gap
    prm.random_seed = fixed_seed(seed)


def solve_cpsat(
    w: np.ndarray,
    hint: np.ndarray,
    lb: float,
    ub: float,
    rel_gap: float,
    deadline: float,
    seed: int | None,
    work_limit: float,
) -> tuple[np.ndarray | None, float, str]:
    """Maximise the min over trains on ceil-scaled weights; return (assignment, float bound,
    status).

    Weights are capped at ``ub`` (which leaves every assignment's objective unchanged, because
    ``Z <= Z* <= ub``) and scaled by ``s = 2^40 / lb``; ``W = floor(s w) + 1 >= s w``, so for
    every assignment ``Z_int >= s Z`` and CP-SAT's proven bound ``B`` gives ``Z* <= B / s``.

    Run by :func:`deterministic_params` (``deadline`` may be ``inf``).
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
    for j in range(m):
        model.add(
            cp_model.LinearExpr.weighted_sum(
                [y[ci][j] for ci in range(c)], [int(v) for v in wi[:, j]]
            )
            >= z
        )
    model.maximize(z)
    solver = cp_model.CpSolver()
    deterministic_params(
        solver.parameters, work_limit, deadline - time.perf_counter(), max(rel_gap, 0.0), seed
    )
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
