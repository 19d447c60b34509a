"""Why ``exact`` is slow at 8 UAVs x 100 elements x 16 trains (issue 13): the class-count model's
primal against its bound.

``exact``'s class stage hands CP-SAT the class-count model (``assignment.multiclass``: integer
counts ``k[g, m]``, tangents at the best assignment's counts, weights capped at the bound)
warm-started at those counts, and asks for the share of ``rel_gap`` that assignment leaves.
Since issue 13's count search (``assignment.class_search``) the best assignment at that call is
the search's counts realised, no longer the ``fast`` warm start. This probe records that model
at its first CP-SAT call (it wraps ``assignment.exact.class_bound_cpsat``; the solver itself is
unchanged) and, per instance of ``bench_assignment_common.multi_weights``, measures:

* ``own``: CP-SAT as ``exact`` runs it (the call's counts as the hint): wall time, status,
  the number of improving solutions it went through and its last objective;
* ``opt``: the model solved to a relative gap of ``OPT_GAP`` (a larger deterministic budget,
  ``OPT_WORK``): its best counts, their value, and the objective of those counts realised element
  by element and polished (``realize_class_counts`` + ``local_search``, as the class stage does);
* ``hinted``: CP-SAT as ``exact`` runs it, but hinted with the ``opt`` counts: how long the proof
  takes once the primal is (near-)optimal.

Values are relative to the best objective at the call (``lb``), so ``class_opt = 2e-3`` means
the model's optimum is 0.2 % above the assignment the class stage started CP-SAT from.

    OMP_NUM_THREADS=1 python eval/class_primal_probe.py                 # 8 x 100 x 16, 16 inst.
    OMP_NUM_THREADS=1 python eval/class_primal_probe.py --uavs 4 --trains 8 --instances 4
"""

from __future__ import annotations

import argparse
import csv
import math
import statistics
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_assignment_common import multi_weights  # noqa: E402

import marl_irs.assignment.exact as exact_mod  # noqa: E402
from marl_irs.assignment import solve  # noqa: E402
from marl_irs.assignment.base import served_by_train  # noqa: E402
from marl_irs.assignment.cpsat import deterministic_params  # noqa: E402
from marl_irs.assignment.heuristics import local_search  # noqa: E402
from marl_irs.assignment.multiclass import (  # noqa: E402
    CLASS_MODEL_SCALE,
    class_model,
    class_model_coefficients,
    realize_class_counts,
)

#: the relative gap and deterministic budget (CP-SAT seconds) of the ``opt`` solve
OPT_GAP = 1e-5
OPT_WORK = 30.0
#: the budget of the ``own`` and ``hinted`` solves: ``exact``'s default
WORK = exact_mod.DEFAULT_WORK_LIMIT


def record_first_class_model(w: np.ndarray, rel_gap: float) -> tuple[dict | None, object]:
    """``solve(w, "exact", rel_gap=rel_gap)`` with ``class_bound_cpsat`` wrapped: the model's
    arguments at its first call (``None`` if the class stage did not call CP-SAT) and the
    assignment."""
    calls: list[dict] = []
    inner = exact_mod.class_bound_cpsat

    def spy(w_, starts, k0, lb, ub, gap, work, left, seed, share, coefficients=None):
        calls.append(dict(starts=starts, k0=k0.copy(), lb=lb, ub=ub, share=share))
        return inner(w_, starts, k0, lb, ub, gap, work, left, seed, share, coefficients)

    exact_mod.class_bound_cpsat = spy
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            a = solve(w, "exact", rel_gap=rel_gap)
    finally:
        exact_mod.class_bound_cpsat = inner
    return (calls[0] if calls else None), a


def class_model_cpsat(
    ci: np.ndarray, di: np.ndarray, sizes: np.ndarray, hint: np.ndarray, gap: float, work: float
) -> dict:
    """The class model of ``class_bound_cpsat`` (``multiclass.class_model``) on the integer
    offsets ``ci`` and slopes ``di`` ``[G, M]`` (one worker, seed 0, ``work`` deterministic
    seconds, stop at ``gap``), hinted with the counts ``hint``: status, wall time, objective
    and bound (integer units), the number of improving solutions and the best counts."""
    from ortools.sat.python import cp_model

    model, k = class_model(ci, di, sizes, hint)

    class Count(cp_model.CpSolverSolutionCallback):
        def __init__(self) -> None:
            super().__init__()
            self.n = 0

        def on_solution_callback(self) -> None:
            self.n += 1

    solver = cp_model.CpSolver()
    deterministic_params(solver.parameters, work, math.inf, gap, 0)
    cb = Count()
    st = solver.solve(model, cb)
    ok = st in (cp_model.OPTIMAL, cp_model.FEASIBLE)
    kv = np.array([[solver.value(x) for x in row] for row in k]) if ok else None
    return dict(
        status=solver.status_name(st),
        time_s=solver.wall_time,
        objective=solver.objective_value if ok else math.nan,
        bound=solver.best_objective_bound,
        solutions=cb.n,
        counts=kv,
    )


def probe(uavs: int, nx: int, m: int, seed: int, rel_gap: float) -> dict | None:
    """One instance (see the module docstring); ``None`` where the class stage did not reach
    CP-SAT."""
    w = multi_weights(uavs, nx, m, seed)
    t0 = time.perf_counter()
    call, a = record_first_class_model(w, rel_gap)
    exact_s = time.perf_counter() - t0
    if call is None:
        return None
    starts, k0, lb, ub = call["starts"], call["k0"], call["lb"], call["ub"]
    sizes = np.diff(starts)
    ci, di, _ = class_model_coefficients(w, starts, k0, lb, ub)
    share = call["share"] * rel_gap
    own = class_model_cpsat(ci, di, sizes, k0, share, WORK)
    opt = class_model_cpsat(ci, di, sizes, k0, OPT_GAP, OPT_WORK)
    t = realize_class_counts(w, starts, opt["counts"])
    t = local_search(w, t, math.inf, math.inf, max_iter=400 * m)
    realised = float(served_by_train(w, t).min())
    hinted = class_model_cpsat(ci, di, sizes, opt["counts"], share, WORK)
    return dict(
        case=f"{uavs} x {nx * nx} x {m}",
        instance=seed,
        exact_s=exact_s,
        exact_status=a.status,
        exact_gap=a.gap,
        exact_objective_rel=a.objective / lb - 1.0,
        own_status=own["status"],
        own_s=own["time_s"],
        own_solutions=own["solutions"],
        own_objective_rel=own["objective"] / CLASS_MODEL_SCALE - 1.0,
        opt_status=opt["status"],
        class_opt_rel=opt["objective"] / CLASS_MODEL_SCALE - 1.0,
        opt_realised_rel=realised / lb - 1.0,
        hinted_status=hinted["status"],
        hinted_s=hinted["time_s"],
        hinted_bound_rel=hinted["bound"] / CLASS_MODEL_SCALE - 1.0,
    )


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--uavs", type=int, default=8, help="UAVs (>= 2)")
    ap.add_argument("--nx", type=int, default=10, help="elements per UAV side (nx x nx)")
    ap.add_argument("--trains", type=int, default=16, help="trains (>= 2)")
    ap.add_argument("--instances", type=int, default=16, help="instances 0 .. n-1")
    ap.add_argument("--rel-gap", type=float, default=1e-3, help="exact's rel_gap, in (0, 1)")
    ap.add_argument("--out", type=Path, default=None, help="CSV of the rows (optional)")
    args = ap.parse_args(argv)
    for name, val, lo in (("uavs", args.uavs, 2), ("nx", args.nx, 1), ("trains", args.trains, 2),
                          ("instances", args.instances, 1)):  # fmt: skip
        if val < lo:
            ap.error(f"--{name} = {val} must be >= {lo}")
    if not 0.0 < args.rel_gap < 1.0:
        ap.error(f"--rel-gap = {args.rel_gap} must lie in (0, 1)")
    rows = []
    for seed in range(args.instances):
        r = probe(args.uavs, args.nx, args.trains, seed, args.rel_gap)
        if r is None:
            print(f"instance {seed}: the class stage did not call CP-SAT", flush=True)
            continue
        rows.append(r)
        print(
            f"instance {seed}: exact {r['exact_s'] * 1e3:.0f} ms {r['exact_status']} "
            f"| own start {r['own_status']} {r['own_s'] * 1e3:.0f} ms, {r['own_solutions']} "
            f"solutions | class optimum +{r['class_opt_rel']:.2e} ({r['opt_status']}), "
            f"realised +{r['opt_realised_rel']:.2e} (exact's +{r['exact_objective_rel']:.2e}) "
            f"| hinted {r['hinted_status']} {r['hinted_s'] * 1e3:.0f} ms",
            flush=True,
        )
    if rows:
        print(
            f"median CP-SAT time: own start {statistics.median(r['own_s'] for r in rows) * 1e3:.0f}"
            f" ms, hinted with the optimal counts "
            f"{statistics.median(r['hinted_s'] for r in rows) * 1e3:.0f} ms ({len(rows)} inst.)"
        )
    if args.out is not None and rows:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        with args.out.open("w", newline="") as f:
            wr = csv.DictWriter(f, fieldnames=list(rows[0]))
            wr.writeheader()
            wr.writerows(rows)


if __name__ == "__main__":
    main()
