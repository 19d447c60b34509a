"""The ``--multi`` section of ``eval/bench_assignment.py`` (issue 13): the eq. 9 assignment with
several UAVs, side by side with the single-UAV reference row, in one run, on the same instances.

Instances: ``U`` UAVs at independent random positions in the paper's band, each carrying an
``nx x nx`` array, ``M`` trains (:func:`bench_assignment_common.multi_weights`: the project's
channel, float64 ``[U * nx^2, M]``). Per instance and method:

* ``exact`` (``marl_irs.assignment.solve(w, "exact", rel_gap=g)``, no ``time_limit_s``: the
  solver's own default). Certified: ``a.optimal`` for ``g = 0``, ``a.gap <= g`` otherwise, and
  no :class:`AssignmentNotProvenWarning` raised (an instance that warns is not certified);
* ``fast`` (``solve(w, "fast")``; a heuristic, never counted as certified);
* ``cpsat_plain``: the plain per-element CP-SAT model, capped at ``cpsat_limit_s`` (its time
  includes building the model); it *finished* when CP-SAT reports OPTIMAL within the cap.

Per row: median and max solve time, how many instances certified and their statuses, the
objective over the instance's best ``exact`` objective (median and worst), and for ``exact`` the
per-instance speed-up ``t_cpsat / t_exact`` (median) over the instances where plain CP-SAT
finished, or, where it finished on none, the lower bound ``cap / median t_exact``.
"""

from __future__ import annotations

import math
import statistics
import sys
import warnings
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from bench_assignment_common import cpsat_plain, multi_weights, timed, write_csv

from marl_irs import assignment as A


@dataclass(frozen=True)
class MultiCase:
    """``uavs`` UAVs x ``nx * nx`` elements each x ``m`` trains; ``exact`` at each of
    ``rel_gaps``."""

    uavs: int
    nx: int
    m: int
    rel_gaps: tuple[float, ...] = (1e-3,)

    @property
    def n(self) -> int:
        """All elements, ``U * nx^2``."""
        return self.uavs * self.nx * self.nx

    @property
    def label(self) -> str:
        """``"U x N_per_UAV x M"``."""
        return f"{self.uavs} x {self.nx * self.nx} x {self.m}"


#: the rows of issue 13's targets, with the one-UAV reference row first
CASES: tuple[MultiCase, ...] = (
    MultiCase(1, 10, 4, (0.0, 1e-3)),
    MultiCase(2, 10, 4, (0.0, 1e-3)),
    MultiCase(4, 10, 8),
    MultiCase(8, 10, 16),
    MultiCase(4, 32, 8),
)
#: (instances per row, plain CP-SAT cap in seconds) of the full and the quick run
FULL_BUDGET = (16, 10.0)
QUICK_BUDGET = (3, 1.0)
#: issue 13's targets for ``exact``: (case label, rel_gap) -> median time in seconds
TARGET_MEDIAN_S = {
    ("2 x 100 x 4", 0.0): 0.010,
    ("4 x 100 x 8", 1e-3): 0.020,
    ("8 x 100 x 16", 1e-3): 0.100,
    ("4 x 1024 x 8", 1e-3): 0.200,
}
TARGET_SPEEDUP = 50.0


def _exact(w: np.ndarray, gap: float, repeats: int) -> dict:
    """One ``exact`` run (median time over ``repeats`` when fast), with its certification."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", A.AssignmentNotProvenWarning)
        a, dt = timed(lambda: A.solve(w, "exact", rel_gap=gap), repeats)
    warned = any(issubclass(c.category, A.AssignmentNotProvenWarning) for c in caught)
    proven = bool(a.optimal) if gap == 0 else float(a.gap) <= gap
    return _row("exact", gap, dt, a, warned, proven and not warned)


def _row(method: str, gap: float, dt: float, a, warned: bool, certified: bool | None) -> dict:
    """One result row of ``solve``'s result ``a`` (``dt`` seconds)."""
    return dict(
        method=method,
        rel_gap=gap,
        time_s=dt,
        objective=float(a.objective),
        bound=float(a.bound),
        gap=float(a.gap),
        status=str(a.status),
        warned=warned,
        certified=certified,
    )


def run_instance(case: MultiCase, seed: int, cpsat_limit_s: float, repeats: int = 3) -> list[dict]:
    """Every method on instance ``seed`` of ``case``: one row each (see the module docstring)."""
    w = multi_weights(case.uavs, case.nx, case.m, seed)
    out = [_exact(w, g, repeats) for g in case.rel_gaps]
    a, dt = timed(lambda: A.solve(w, "fast"), repeats)
    out.append(_row("fast", math.nan, dt, a, False, None))
    t, ub, dt, st = cpsat_plain(w, cpsat_limit_s)
    obj = float(A.objective_of(w, t)) if t is not None else math.nan
    cp = dict(
        method="cpsat_plain",
        rel_gap=0.0,
        time_s=dt,
        objective=obj,
        bound=ub,
        gap=(ub - obj) / ub if t is not None and ub > 0 else math.nan,
        status=st.lower(),
        warned=False,
        certified=st == "OPTIMAL",
    )
    out.append(cp)
    best = max(r["objective"] for r in out if r["method"] == "exact")
    meta = dict(
        case=case.label,
        uavs=case.uavs,
        elements_per_uav=case.nx * case.nx,
        n=case.n,
        m=case.m,
        instance=seed,
    )
    rows = []
    for r in out:
        rows.append(
            {
                **meta,
                **r,
                "cpsat_limit_s": cpsat_limit_s,
                "over_best_exact": r["objective"] / best if best > 0 else math.nan,
            }
        )
        if r["method"] == "exact":
            sp = cp["time_s"] / r["time_s"] if cp["certified"] else math.nan
            rows[-1]["speedup_vs_cpsat"] = sp
    return rows


def run_cases(
    cases: tuple[MultiCase, ...], instances: int, cpsat_limit_s: float, repeats: int = 3
) -> list[dict]:
    """:func:`run_instance` on instances ``0 .. instances - 1`` of every case."""
    if instances < 1 or not cpsat_limit_s > 0:
        raise ValueError(
            f"instances = {instances} must be >= 1 and cpsat_limit_s = {cpsat_limit_s} > 0"
        )
    rows: list[dict] = []
    for case in cases:
        for seed in range(instances):
            rows += run_instance(case, seed, cpsat_limit_s, repeats)
            print(f"  multi {case.label} #{seed} done", file=sys.stderr, flush=True)
    return rows


def summarise(rows: list[dict]) -> list[dict]:
    """One row per (case, method, rel_gap), in the order first seen."""
    keys: list[tuple] = []
    for r in rows:
        k = (r["case"], r["method"], r["rel_gap"])
        if not any(_same(k, q) for q in keys):
            keys.append(k)
    out = []
    for k in keys:
        sel = [r for r in rows if _same((r["case"], r["method"], r["rel_gap"]), k)]
        ts = [r["time_s"] for r in sel]
        ratios = [r["over_best_exact"] for r in sel if math.isfinite(r["over_best_exact"])]
        cert = [r["certified"] for r in sel if r["certified"] is not None]
        statuses = [r["status"] for r in sel]
        srow = dict(
            case=k[0],
            uavs=sel[0]["uavs"],
            n=sel[0]["n"],
            m=sel[0]["m"],
            method=k[1],
            rel_gap=k[2],
            instances=len(sel),
            median_ms=statistics.median(ts) * 1e3,
            max_ms=max(ts) * 1e3,
            certified=sum(cert) if cert else math.nan,
            statuses=" ".join(f"{s}:{c}" for s, c in sorted(Counter(statuses).items())),
            over_best_exact_median=statistics.median(ratios) if ratios else math.nan,
            over_best_exact_worst=min(ratios) if ratios else math.nan,
            cpsat_finished=math.nan,
            speedup_median=math.nan,
            speedup_lower_bound=math.nan,
        )
        if k[1] == "exact":
            sp = [r["speedup_vs_cpsat"] for r in sel if math.isfinite(r["speedup_vs_cpsat"])]
            srow["cpsat_finished"] = len(sp)
            if sp:
                srow["speedup_median"] = statistics.median(sp)
            else:
                srow["speedup_lower_bound"] = sel[0]["cpsat_limit_s"] / statistics.median(ts)
        out.append(srow)
    return out


def _same(a: tuple, b: tuple) -> bool:
    """Key equality with NaN == NaN (``fast`` has no rel_gap)."""
    return a[:2] == b[:2] and (a[2] == b[2] or (math.isnan(a[2]) and math.isnan(b[2])))


def markdown(summary: list[dict], cpsat_limit_s: float) -> str:
    """The summary as a markdown table, then the issue-13 target lines."""
    out = [
        "| UAVs x elements/UAV x trains | N | method | rel_gap | median time | max time "
        "| certified | status | objective / best exact (median / worst) "
        "| exact speed-up vs plain CP-SAT |",
        "|---|---:|---|---:|---:|---:|---:|---|---:|---:|",
    ]
    for s in summary:
        gap = "-" if math.isnan(s["rel_gap"]) else f"{s['rel_gap']:g}"
        meth = s["method"] + (f" ({cpsat_limit_s:g} s cap)" if s["method"] == "cpsat_plain" else "")
        if s["method"] == "cpsat_plain":
            cert = f"{s['certified']}/{s['instances']} finished"
        elif math.isnan(s["certified"]):
            cert = "-"
        else:
            cert = f"{s['certified']}/{s['instances']}"
        if math.isnan(s["over_best_exact_median"]):
            ratio = "-"
        else:
            ratio = f"{s['over_best_exact_median']:.5f} / {s['over_best_exact_worst']:.5f}"
        out.append(
            f"| {s['case']} | {s['n']} | {meth} | {gap} | {s['median_ms']:.2f} ms "
            f"| {s['max_ms']:.2f} ms | {cert} | {s['statuses']} | {ratio} | {_speedup(s)} |"
        )
    out.append("")
    for s in summary:
        lim = TARGET_MEDIAN_S.get((s["case"], s["rel_gap"])) if s["method"] == "exact" else None
        if lim is None:
            continue
        ok = (
            s["median_ms"] <= lim * 1e3
            and s["certified"] == s["instances"]
            and not s["speedup_median"] < TARGET_SPEEDUP
        )
        out.append(
            f"target {s['case']} exact rel_gap={s['rel_gap']:g}: median {s['median_ms']:.2f} ms "
            f"(target <= {lim * 1e3:g} ms), certified {s['certified']}/{s['instances']} "
            f"(target: all), speed-up {_speedup(s)} (target >= {TARGET_SPEEDUP:g}x where "
            "CP-SAT finished): "
            f"{'met' if ok else 'NOT met'}"
        )
    return "\n".join(out)


def _speedup(s: dict) -> str:
    """The speed-up cell: median over the instances plain CP-SAT finished, or, where it
    finished none, the lower bound ``cap / median t_exact`` (only when exact certified all)."""
    if s["method"] != "exact":
        return "-"
    k = f"{s['cpsat_finished']}/{s['instances']} finished"
    if not math.isnan(s["speedup_median"]):
        x = s["speedup_median"]
        return (f"{x:,.0f}x" if x >= 10 else f"{x:.2g}x") + f" ({k})"
    if s["certified"] == s["instances"]:
        return f"CP-SAT not finished ({k}); >= {s['speedup_lower_bound']:,.0f}x"
    return f"CP-SAT not finished ({k})"


def multi_section(
    quick: bool,
    out: Path,
    tag: str = "",
    cases: tuple[MultiCase, ...] | None = None,
    budget: tuple[int, float] | None = None,
) -> str:
    """Run ``cases`` (``None``: :data:`CASES`) on ``budget`` = (instances per row, plain CP-SAT
    cap in s; ``None``: :data:`QUICK_BUDGET` or :data:`FULL_BUDGET`), write
    ``assignment_multi{tag}.csv`` (the summary rows) and ``assignment_multi_instances{tag}.csv``
    (one row per instance and method) under ``out``; return the markdown."""
    instances, cap = budget or (QUICK_BUDGET if quick else FULL_BUDGET)
    rows = run_cases(cases or CASES, instances, cap)
    summary = summarise(rows)
    write_csv(out / f"assignment_multi{tag}.csv", summary)
    write_csv(out / f"assignment_multi_instances{tag}.csv", rows)
    return markdown(summary, cap)
