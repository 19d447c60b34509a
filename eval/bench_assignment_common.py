"""What the assignment benchmarks share (``eval/bench_assignment.py`` and its ``--multi``
section, ``eval/bench_assignment_multi.py``): the paper-like instances, the reference solvers
(plain per-element CP-SAT, GEKKO/APOPT), the timer and the CSV writer.

Instances: the paper's geometry (BS at (550, 350, 0) m; every UAV uniform in x in [0, 1100],
y in [0, 700], z in [50, 350] m, independently; trains at x in [-2000, 3500] m, y in {0, -10} m,
z = 0) through the project's channel, :func:`marl_irs.channel.element_weights` (additive rates
of eq. 9, bit/s), float64.
"""

from __future__ import annotations

import csv
import math
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from marl_irs.channel import ChannelParams, element_weights  # noqa: E402

BS = torch.tensor([550.0, 350.0, 0.0], dtype=torch.float64)


# ----------------------------------------------------------------------------------------
# instances
# ----------------------------------------------------------------------------------------
def paper_positions(
    b: int, m: int, gen: torch.Generator, u: int = 1
) -> tuple[torch.Tensor, torch.Tensor]:
    """``b`` draws of ``u`` UAV positions ``[b, u, 3]`` and ``m`` train positions ``[b, m, 3]``
    (metres, float64), uniform in the paper's band (module docstring). ``u = 1`` draws exactly
    what the single-UAV benchmark always drew for the same generator."""
    uav = torch.stack(
        [
            torch.rand(b, u, generator=gen) * 1100,
            torch.rand(b, u, generator=gen) * 700,
            50 + torch.rand(b, u, generator=gen) * 300,
        ],
        -1,
    ).double()
    xs = -2000 + torch.rand(b, m, generator=gen) * 5500
    ys = torch.where(torch.rand(b, m, generator=gen) < 0.5, 0.0, -10.0)
    trains = torch.stack([xs, ys, torch.zeros(b, m)], -1).double()
    return uav, trains


def paper_weights(n: int, m: int, seed: int, model: str = "additive") -> np.ndarray:
    """One UAV with a square array of ``n`` elements, ``m`` trains: weights ``[n, m]``."""
    nx = int(round(math.sqrt(n)))
    if nx * nx != n:
        raise ValueError(f"n = {n} must be a square number (a square array)")
    uav, trains = paper_positions(1, m, torch.Generator().manual_seed(1000 * n + 10 * m + seed))
    return element_weights(BS, uav[0], trains[0], ChannelParams(nx=nx, ny=nx), model).numpy()


def multi_weights(u: int, nx: int, m: int, seed: int) -> np.ndarray:
    """``u`` UAVs at independent random positions, each an ``nx x nx`` array, ``m`` trains:
    float64 weights ``[u * nx * nx, m]``, elements numbered UAV by UAV."""
    for name, val, lo in (("u", u, 1), ("nx", nx, 1), ("m", m, 1), ("seed", seed, 0)):
        if not isinstance(val, int) or val < lo:
            raise ValueError(f"{name} = {val!r} must be an integer >= {lo}")
    gen = torch.Generator().manual_seed(1_000_003 * u + 10_007 * nx + 101 * m + seed)
    uav, trains = paper_positions(1, m, gen, u=u)
    return element_weights(BS, uav[0], trains[0], ChannelParams(nx=nx, ny=nx)).numpy()


def random_weights(n: int, m: int, seed: int) -> np.ndarray:
    """I.i.d. uniform weights ``[n, m]`` in [0, 1)."""
    return np.random.default_rng(7 * n + m + 100 * seed).random((n, m))


# ----------------------------------------------------------------------------------------
# reference solvers
# ----------------------------------------------------------------------------------------
def cpsat_plain(w: np.ndarray, time_limit_s: float) -> tuple[np.ndarray | None, float, float, str]:
    """Plain per-element CP-SAT: booleans x[n, m], exactly one per element, Z <= sum_n W x.

    Weights are scaled to integers ``W = floor(s w) + 1`` with ``s = 1e9 / Z_eq``, ``Z_eq =
    N / sum_m 1/mean_n w[n, m]`` (the equal-weights LP value, so Z is ~1e9 and the rounding is
    ~1e-7 relative); returns (assignment or None, float upper bound from CP-SAT's proven bound,
    wall time including the model build, CP-SAT's status name: ``"OPTIMAL"`` when it finished
    within ``time_limit_s``, ``"FEASIBLE"`` or ``"UNKNOWN"`` when the limit stopped it).
    """
    from ortools.sat.python import cp_model

    t0 = time.perf_counter()
    n, m = w.shape
    s = 1e9 / max(n / float((1.0 / np.maximum(w.mean(0), 1e-300)).sum()), 1e-300)
    wi = (np.floor(w * s) + 1).astype(np.int64)
    model = cp_model.CpModel()
    x = [[model.new_bool_var("") for _ in range(m)] for _ in range(n)]
    for row in x:
        model.add_exactly_one(row)
    z = model.new_int_var(0, int(wi.sum(0).min()), "Z")
    for j in range(m):
        model.add(
            cp_model.LinearExpr.weighted_sum(
                [x[i][j] for i in range(n)], [int(v) for v in wi[:, j]]
            )
            >= z
        )
    model.maximize(z)
    solver = cp_model.CpSolver()
    solver.parameters.max_time_in_seconds = time_limit_s
    solver.parameters.num_workers = 2
    # without the inclusion presolve, whose optimality proofs can be wrong in OR-Tools 9.15
    # (google/or-tools#5293; marl_irs.assignment.cpsat.deterministic_params)
    solver.parameters.presolve_inclusion_work_limit = 0
    st = solver.solve(model)
    wall = time.perf_counter() - t0
    name = solver.status_name(st)
    if st not in (cp_model.OPTIMAL, cp_model.FEASIBLE):
        return None, math.inf, wall, name
    t = np.array([[solver.value(v) for v in row] for row in x]).argmax(1)
    return t, float(solver.best_objective_bound) / s, wall, name


def gekko_apopt(w: np.ndarray, max_time_s: float) -> tuple[np.ndarray | None, float]:
    """The paper's formulation in GEKKO with APOPT (local MINLP, ``remote=False``).

    Weights are divided by the equal-weights LP value ``N / sum_m 1/mean_n w`` so that Z is of
    order 1 (with ``w / max w`` APOPT stops at Z = 0). Returns (assignment, wall time); the
    caller evaluates the assignment's true objective.
    """
    try:
        from gekko import GEKKO
    except ImportError:
        return None, math.nan
    n, m = w.shape
    wn = w / (n / (1.0 / np.maximum(w.mean(0), 1e-300)).sum())
    t0 = time.perf_counter()
    g = GEKKO(remote=False)
    g.options.SOLVER = 1  # APOPT
    g.options.MAX_TIME = max_time_s
    g.solver_options = ["minlp_maximum_iterations 10000", "minlp_gap_tol 1e-6"]
    x = [[g.Var(value=0, lb=0, ub=1, integer=True) for j in range(m)] for _ in range(n)]
    z = g.Var(value=0.0, lb=0.0)
    for row in x:
        g.Equation(sum(row) == 1)
    for j in range(m):
        g.Equation(z <= sum(float(wn[i, j]) * x[i][j] for i in range(n)))
    g.Maximize(z)
    try:
        g.solve(disp=False)
        t = np.array([[v.value[0] for v in row] for row in x]).argmax(1)
    except Exception:
        t = None
    wall = time.perf_counter() - t0
    g.cleanup()
    return t, wall


# ----------------------------------------------------------------------------------------
# timing and output
# ----------------------------------------------------------------------------------------
def timed(fn: Callable[[], Any], repeats: int) -> tuple[Any, float]:
    """Median wall time over ``repeats`` calls (a single call when the first takes > 50 ms)."""
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
        if times[0] > 0.05:
            break
    return out, statistics.median(times)


def write_csv(path: Path, rows: list[dict]) -> None:
    """One CSV row per dict (the union of their keys as columns; floats to 6 digits)."""
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    with path.open("w", newline="") as f:
        wr = csv.DictWriter(f, fieldnames=keys)
        wr.writeheader()
        for r in rows:
            wr.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})


def fmt_t(s: float) -> str:
    """Seconds as ``"12.34 ms"`` below one second, else ``"1.23 s"``."""
    return f"{s * 1e3:.2f} ms" if s < 1 else f"{s:.2f} s"
