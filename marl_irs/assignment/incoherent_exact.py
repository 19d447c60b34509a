"""The ``exact`` method of :mod:`.incoherent` (numpy, one instance): element moves and swaps,
the count model and the element model on CP-SAT (docs/model.md, "Combining across UAVs").

Train ``m`` receives ``P_m = sum_u S_um^2`` (``S_um``: UAV ``u``'s amplitude sum for ``m``).

* count model: ``max Z`` s.t. ``sum_u Q_um[c_um] >= Z``, ``sum_m c_um = N``, ``c`` integer, with
  the table ``Q_um[c] = ceil(s hi_um(c)^2)``, ``hi_um(c)`` the sum of the ``c`` largest
  amplitudes of ``u`` to ``m``: every assignment with counts ``c`` has ``S_um <= hi_um(c_um)``,
  so CP-SAT's proven bound is valid; its counts are realised (each train takes the elements it
  values most relative to the others) and polished; they lose at most the gap between ``hi`` and
  the sum of the ``c`` smallest amplitudes;
* element model (small instances): booleans, ``S_um`` on ceil-scaled integers and ``S_um^2`` by
  ``add_multiplication_equality``; its proven bound is valid and its solution exact up to the
  integer resolution (~1e-8 relative).

Both cap amplitudes and sums at the known bound (which leaves the optimum as it is: a UAV
that alone gives a train the bound's power lifts it past the optimum) and run by
:func:`.cpsat.deterministic_params`.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from marl_irs.assignment.base import BOUND_SLACK, OPT_RTOL
from marl_irs.assignment.cpsat import deterministic_params
from marl_irs.assignment.multiclass import realize_class_counts

#: the element model of ``exact`` runs for at most this many (element, train) pairs
INCOHERENT_ELEMENT_MAX_PAIRS = 512
_SCALE = float(2**40)  # count model: the power bound maps to this integer


def _powers(w: np.ndarray, t: np.ndarray, uav: np.ndarray) -> np.ndarray:
    """The amplitude sums ``S [U, M]`` of ``train_of = t`` (``uav``: each element's UAV)."""
    s = np.zeros((int(uav[-1]) + 1, w.shape[1]))
    np.add.at(s, (uav, t), w[np.arange(w.shape[0]), t])
    return s


def polish(w: np.ndarray, t: np.ndarray, n_uav: int, max_iter: int) -> np.ndarray:
    """Element moves and swaps (numpy) that lift the weakest train ``b`` while the other train
    of the pair stays above it (the sorted powers rise lexicographically), ``max_iter`` at most."""
    un, m = w.shape
    uav, t = np.arange(un) // (un // n_uav), t.copy()
    s = _powers(w, t, uav)
    for _ in range(max_iter):
        p = (s * s).sum(0)
        b = int(np.argmin(p))
        j, i = np.flatnonzero(t != b), np.flatnonzero(t == b)
        if not j.size:
            break
        a, uj = t[j], uav[j]  # moves: j from its train a to b
        val = np.minimum(
            p[a] - w[j, a] * (2.0 * s[uj, a] - w[j, a]),
            p[b] + w[j, b] * (2.0 * s[uj, b] + w[j, b]),
        )
        k, swap = int(np.argmax(val)), None
        best = val[k]
        if i.size:  # swaps: i (UAV v, on b) to a, j (UAV u, on a) to b
            vi, ai, ux = uav[i][:, None], a[None, :], uj[None, :]
            wib, wia, wjb, wja = w[i, b][:, None], w[i[:, None], ai], w[j, b], w[j, a]
            sub, sua, svb, sva = s[ux, b], s[ux, ai], s[vi, b], s[vi, ai]
            same = vi == ux
            d_b = np.where(
                same, (sub + wjb - wib) ** 2, (svb - wib) ** 2 - svb**2 + (sub + wjb) ** 2
            )
            d_a = np.where(
                same, (sua - wja + wia) ** 2, (sva + wia) ** 2 - sva**2 + (sua - wja) ** 2
            )
            sv = np.minimum(p[b] + d_b - sub**2, p[ai] + d_a - sua**2)
            q = int(np.argmax(sv))
            if sv.flat[q] > best:
                best, swap = sv.flat[q], divmod(q, j.size)
        if not best > p[b] * (1.0 + 1e-12):
            break
        moves = [(j[k], b)] if swap is None else [(i[swap[0]], a[swap[1]]), (j[swap[1]], b)]
        for e, to in moves:
            s[uav[e], t[e]] -= w[e, t[e]]
            s[uav[e], to] += w[e, to]
            t[e] = to
    return t


def _solve_cp(
    model: Any, rel_gap: float, work: float, time_left_s: float, seed: int | None
) -> tuple[Any, str]:
    """Run CP-SAT on ``model`` (:func:`.cpsat.deterministic_params`); (solver, status name)."""
    from ortools.sat.python import cp_model

    solver = cp_model.CpSolver()
    deterministic_params(solver.parameters, work, time_left_s, rel_gap, seed)
    return solver, solver.status_name(solver.solve(model))


_Stage = tuple[np.ndarray | None, float, str]


def _count_stage(
    w: np.ndarray, n_uav: int, t: np.ndarray, lb: float, ub: float, *cp: Any
) -> _Stage:
    """The count model: ``max Z`` s.t. ``sum_u Q_um[c_um] >= Z``, ``sum_m c_um = N``, with
    ``Q_um[c] = ceil(s min(hi_um(c)^2, ub^2))``, ``hi_um(c)`` the sum of UAV ``u``'s ``c`` largest
    amplitudes to ``m`` (capping at the bound leaves the optimum as it is). Returns CP-SAT's
    counts realised (or ``None``), a valid amplitude bound (``inf`` if none) and the status."""
    from ortools.sat.python import cp_model

    un, m = w.shape
    n = un // n_uav
    hi = np.cumsum(-np.sort(-w.reshape(n_uav, n, m), axis=1), axis=1)
    hi = np.concatenate([np.zeros((n_uav, 1, m)), hi], 1)  # [U, N + 1, M]
    s = _SCALE / (ub * ub)
    q = np.ceil(np.minimum(hi * hi, ub * ub) * s * (1.0 + BOUND_SLACK)).astype(np.int64)
    k0 = np.zeros((n_uav, m), dtype=np.int64)
    np.add.at(k0, (np.arange(un) // n, t), 1)
    model = cp_model.CpModel()
    cs = [[model.new_int_var(0, n, "") for _ in range(m)] for _ in range(n_uav)]
    zmax = int(q[:, n, :].sum(0).min())
    z0 = min(int(lb * lb * s * (1.0 - 1e-9)), zmax)  # below the start's value: feasible
    z = model.new_int_var(z0, zmax, "Z")
    for u in range(n_uav):
        model.add(sum(cs[u]) == n)
        for j in range(m):
            model.add_hint(cs[u][j], int(k0[u, j]))
    for j in range(m):
        qv = [model.new_int_var(0, int(q[u, n, j]), "") for u in range(n_uav)]
        for u in range(n_uav):
            model.add_element(cs[u][j], [int(x) for x in q[u, :, j]], qv[u])
        model.add(sum(qv) >= z)
    model.maximize(z)
    solver, name = _solve_cp(model, *cp)  # power gap: ~half in amplitude
    if name not in ("OPTIMAL", "FEASIBLE"):
        return None, math.inf, name
    kv = np.array([[solver.value(cs[u][j]) for j in range(m)] for u in range(n_uav)])
    tc = realize_class_counts(w, np.arange(n_uav + 1) * n, kv)
    return tc, math.sqrt(solver.best_objective_bound / s * (1.0 + BOUND_SLACK)), name


def _element_stage(
    w: np.ndarray, n_uav: int, t: np.ndarray, lb: float, ub: float, *cp: Any
) -> _Stage:
    """The element model on ceil-scaled integers, amplitudes and sums capped at ``ub`` (which
    leaves the optimum unchanged), ``S^2`` by ``add_multiplication_equality``: (assignment or
    ``None``, a valid amplitude bound, status)."""
    from ortools.sat.python import cp_model

    un, m = w.shape
    n = un // n_uav
    cap = math.isqrt((2**59) // n_uav) - 1  # CP-SAT's integer range holds sum_u (cap + 1)^2
    s = cap / ub
    wi = (np.floor(np.minimum(w, ub) * s) + 1).astype(np.int64)  # > s a
    model = cp_model.CpModel()
    x = [[model.new_bool_var("") for _ in range(m)] for _ in range(un)]
    for e in range(un):
        model.add_exactly_one(x[e])
        for j in range(m):
            model.add_hint(x[e][j], int(t[e] == j))
    zmax = n_uav * (cap + 1) ** 2
    z = model.new_int_var(min(int((lb * s) ** 2 * (1.0 - 1e-9)), zmax), zmax, "Z")  # feasible
    for j in range(m):
        sq = []
        for u in range(n_uav):
            el = range(u * n, (u + 1) * n)
            su = model.new_int_var(0, int(wi[u * n : (u + 1) * n, j].sum()), "")
            model.add(su == sum(int(wi[e, j]) * x[e][j] for e in el))
            cu, qu = model.new_int_var(0, cap + 1, ""), model.new_int_var(0, (cap + 1) ** 2, "")
            model.add_min_equality(cu, [su, cap + 1])
            model.add_multiplication_equality(qu, [cu, cu])
            sq.append(qu)
        model.add(sum(sq) >= z)
    model.maximize(z)
    solver, name = _solve_cp(model, 0.1 * cp[0], *cp[1:])
    if name not in ("OPTIMAL", "FEASIBLE"):
        return None, math.inf, name
    tc = np.array([[solver.value(x[e][j]) for j in range(m)] for e in range(un)]).argmax(1)
    return tc, math.sqrt(solver.best_objective_bound) / s * (1.0 + BOUND_SLACK), name


def exact_one(
    w: np.ndarray,
    n_uav: int,
    t: np.ndarray,
    ub: float,
    rel_gap: float,
    work: float,
    limit_s: float,
    seed: int | None,
) -> tuple[np.ndarray, float, str, dict]:
    """``exact`` on one instance ``w [U*N, M]`` (float64) from the ``fast`` solution ``t`` and
    its valid amplitude bound ``ub``: the polish, then the count model and (at most
    :data:`INCOHERENT_ELEMENT_MAX_PAIRS` pairs) the element model while the gap is open, each
    CP-SAT stage under ``work`` deterministic seconds (``limit_s``: wall clock, ``inf`` for
    none). Returns (train_of, bound, status, info); the objective is the caller's to compute.
    The stages see ``w / ub`` (the assignment does not change with the scale)."""
    deadline = time.perf_counter() + limit_s
    unit = ub if ub > 0 else 1.0
    w, ub = w / unit, ub / unit
    un, m = w.shape
    uav = np.arange(un) // (un // n_uav)
    tol = max(rel_gap, OPT_RTOL)
    t = polish(w, t, n_uav, 40 * m)
    lb, info, states = float(np.sqrt((_powers(w, t, uav) ** 2).sum(0).min())), {}, []
    info["stage"] = "fast"
    for stage, fn in (("counts", _count_stage), ("elements", _element_stage)):
        if lb >= ub * (1.0 - tol) or time.perf_counter() >= deadline:
            break
        if stage == "elements" and w.size > INCOHERENT_ELEMENT_MAX_PAIRS:
            break
        left_s = deadline - time.perf_counter()
        tc, bound, st = fn(w, n_uav, t, lb, ub, rel_gap, work, left_s, seed)
        info["stage"], info[f"{stage}_status"] = stage, st
        states.append(st)
        ub = min(ub, bound)
        if tc is not None:
            tc = polish(w, tc, n_uav, 40 * m)
            zc = float(np.sqrt((_powers(w, tc, uav) ** 2).sum(0).min()))
            if zc > lb:
                t, lb = tc, zc
    ub = max(ub, lb)
    if lb >= ub * (1.0 - OPT_RTOL):
        status = "optimal"
    elif lb >= ub * (1.0 - rel_gap):
        status = "gap"
    elif time.perf_counter() >= deadline:
        status = "time_limit"
    elif any(st in ("FEASIBLE", "UNKNOWN") for st in states):
        status = "work_limit" if limit_s == math.inf else "time_limit"
    else:
        status = "incomplete"
    return t, ub * unit * (1.0 + BOUND_SLACK), status, info
