"""Benchmark of the eq. 9 assignment solvers (issue 3): reproduces the paper's fig. 7(b)
(solve time against the number of reflecting elements) and goes past it.

Side by side in one run, on the same instances:

* ``exact``       marl_irs.assignment.solve(w) (proven optimal, rel_gap=0);
* ``exact_1e-4``, ``exact_1e-3``  the same with a certified relative gap;
* ``fast``        the batched heuristic, called on one instance;
* ``cpsat_plain`` a plain per-element CP-SAT model (booleans, ceil-scaled weights);
* ``gekko``       GEKKO + APOPT (``GEKKO(remote=False)``, the paper's tool), time-capped.

Instances: paper geometry (BS (550, 350, 0), one UAV uniform in x in [0, 1100],
y in [0, 700], z in [50, 350], trains at x in [-2000, 3500], y in {0, -10}; 0.01 m elements,
additive rates) and i.i.d. uniform random weights; N in {16, ..., 10000}, M in {4, 16}.
Also the batched ``fast`` throughput (instances/s) at N = 100, M = 4 and its gap to the optimum.

Then, in the same run, the several-UAV section (``--multi`` alone; issue 13,
``eval/bench_assignment_multi.py``): U UAVs x 100 or 1024 elements x M trains, ``exact``,
``fast`` and plain CP-SAT side by side with the one-UAV reference row.

Outputs: ``docs/figures/assignment_bench.csv`` (one row per instance and method),
``docs/figures/assignment_fast.csv`` (throughput), ``docs/figures/assignment_time_vs_n.png``,
``docs/figures/assignment_multi.csv`` (several UAVs, one row per table row) and
``assignment_multi_instances.csv`` (one row per instance and method; ``_quick`` suffixes for
``--quick``) and a markdown summary on stdout (pasted into docs/results_assignment.md).

    python eval/bench_assignment.py --quick     # a few minutes (GEKKO at N = 16 only)
    python eval/bench_assignment.py             # full (~15-20 min on 2 cores, + the multi part)
    python eval/bench_assignment.py --multi     # only the several-UAV section
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench_assignment_common import (  # noqa: E402, F401 (paper_weights: tests use it here)
    BS,
    cpsat_plain,
    fmt_t,
    gekko_apopt,
    paper_positions,
    paper_weights,
    random_weights,
    timed,
    write_csv,
)

from marl_irs import assignment as A  # noqa: E402
from marl_irs.channel import ChannelParams, element_weights  # noqa: E402

NS = (16, 36, 64, 100, 400, 1600, 10000)
MS = (4, 16)


def run_instances(args, rows: list[dict]) -> None:
    quick = args.quick
    for kind in ("paper", "random"):
        for m in MS:
            for n in NS:
                if m > n or (quick and n == 1600):
                    continue
                if kind == "random" and n > (400 if not quick else 36):
                    continue
                if kind == "paper":
                    k_inst = 2 if quick else (12 if n <= 400 else 6)
                else:
                    k_inst = 1 if quick else 2
                for seed in range(k_inst):
                    w = paper_weights(n, m, seed) if kind == "paper" else random_weights(n, m, seed)
                    bench_one(args, rows, kind, n, m, seed, w)
                    print(f"  {kind} N={n} M={m} #{seed} done", file=sys.stderr, flush=True)


def bench_one(args, rows, kind, n, m, seed, w) -> None:
    quick = args.quick
    tl_exact = 0.3 if quick else (5.0 if kind == "random" else 10.0)
    res = {}
    rep = 5 if n <= 400 else 1
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", A.AssignmentNotProvenWarning)
        for name, gap in (("exact", 0.0), ("exact_1e-4", 1e-4), ("exact_1e-3", 1e-3)):
            r, dt = timed(lambda gap=gap: A.solve(w, rel_gap=gap, time_limit_s=tl_exact), rep)
            res[name] = (r.train_of, r.objective, r.bound, r.optimal, r.status, dt)
        r, dt = timed(lambda: A.solve(w, "fast"), rep)
        res["fast"] = (r.train_of, r.objective, r.bound, r.optimal, r.status, dt)
    if n * m <= (1600 if quick else 25600) and seed < 4:
        t, ub, dt, _ = cpsat_plain(w, 0.5 if quick else 5.0)
        obj = float(A.objective_of(w, t)) if t is not None else math.nan
        proven = t is not None and obj >= ub * (1 - 1e-6)
        res["cpsat_plain"] = (t, obj, ub, proven, "optimal" if proven else "limit", dt)
    if (
        args.gekko
        and kind == "paper"
        and m == 4
        and n <= (16 if quick else 100)
        and seed < (1 if quick else 2)
    ):
        t, dt = gekko_apopt(w, 120.0)
        if t is not None:
            res["gekko"] = (t, float(A.objective_of(w, t)), math.nan, False, "local", dt)
    best_bound = min(v[2] for v in res.values() if not math.isnan(v[2]))
    best_obj = max(v[1] for v in res.values() if not math.isnan(v[1]))
    for name, (_, obj, bnd, opt, st, dt) in res.items():
        rows.append(
            dict(
                kind=kind,
                n=n,
                m=m,
                instance=seed,
                method=name,
                time_s=dt,
                objective=obj,
                bound=bnd,
                own_gap=(bnd - obj) / bnd
                if bnd and not math.isnan(bnd) and math.isfinite(bnd)
                else math.nan,
                gap_vs_best_bound=(best_bound - obj) / best_bound if best_bound > 0 else 0.0,
                below_best_found=(best_obj - obj) / best_obj if best_obj > 0 else 0.0,
                proven=bool(opt),
                status=st,
            )
        )


def fast_throughput(args, rows: list[dict]) -> None:
    """Batched fast on paper-geometry weights at N = 100, M = 4 (float32): instances/s, gap."""
    n, m = 100, 4
    b = 20_000 if args.quick else 100_000
    gen = torch.Generator().manual_seed(5)
    uav, trains = paper_positions(b, m, gen)
    p = ChannelParams(nx=10, ny=10)
    w = torch.cat(
        [element_weights(BS, uav[i : i + 5000], trains[i : i + 5000], p) for i in range(0, b, 5000)]
    ).float()
    w = w / w.amax(dim=(1, 2), keepdim=True)  # normalise per instance (float32-safe)
    for threads in (1, 2):
        torch.set_num_threads(threads)
        A.solve(w[:256], "fast")
        walls = []
        for _ in range(3):
            t0 = time.perf_counter()
            r = A.solve(w, "fast")
            walls.append(time.perf_counter() - t0)
        wall = min(walls)
        k = 200 if not args.quick else 60
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", A.AssignmentNotProvenWarning)
            tl = 0.3 if args.quick else 5.0
            ref = np.array(
                [A.solve(w[i].double().numpy(), time_limit_s=tl).objective for i in range(k)]
            )
        fo = r.objective[:k].double().numpy()
        true_gap = 1 - fo / ref
        rows.append(
            dict(
                kind="paper",
                n=n,
                m=m,
                batch=b,
                threads=threads,
                inst_per_s=b / wall,
                wall_s=wall,
                gap_to_opt_median=float(np.median(true_gap)),
                gap_to_opt_max=float(true_gap.max()),
                reported_gap_median=float(r.gap.median()),
                reported_gap_max=float(r.gap.max()),
            )
        )
    torch.set_num_threads(2)
    # random weights: gap to the exact solver's best (bounded) result
    k = 100 if not args.quick else 20
    wr = torch.rand(k, n, m, generator=gen, dtype=torch.float64)
    r = A.solve(wr, "fast")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", A.AssignmentNotProvenWarning)
        ex = [A.solve(wr[i].numpy(), time_limit_s=0.3 if args.quick else 1.0) for i in range(k)]
    best = np.array([e.objective for e in ex])
    bnd = np.array([e.bound for e in ex])
    fo = r.objective.numpy()
    rows.append(
        dict(
            kind="random",
            n=n,
            m=m,
            batch=k,
            threads=2,
            inst_per_s=math.nan,
            wall_s=r.wall_time_s,
            gap_to_opt_median=float(np.median(1 - fo / best)),
            gap_to_opt_max=float((1 - fo / best).max()),
            reported_gap_median=float(r.gap.median()),
            reported_gap_max=float(r.gap.max()),
            exact_bound_gap_max=float(((bnd - best) / bnd).max()),
        )
    )


# ----------------------------------------------------------------------------------------
def plot(path: Path, rows: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    styles = {
        "exact": ("C0", "o"),
        "exact_1e-4": ("C1", "s"),
        "exact_1e-3": ("C2", "^"),
        "fast": ("C3", "v"),
        "cpsat_plain": ("C4", "x"),
        "gekko": ("k", "*"),
    }
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    for ax, m in zip(axes, MS):
        for kind, ls in (("paper", "-"), ("random", ":")):
            for meth, (c, mk) in styles.items():
                sel = [r for r in rows if r["kind"] == kind and r["m"] == m and r["method"] == meth]
                ns = sorted({r["n"] for r in sel})
                if not ns:
                    continue
                med = [statistics.median(r["time_s"] for r in sel if r["n"] == n) for n in ns]
                ax.plot(ns, med, ls, color=c, marker=mk, label=f"{meth} ({kind})")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("elements N")
        ax.set_title(f"M = {m} trains")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("median solve time [s]")
    handles, labels = {}, []
    for ax in axes:
        for hd, lb in zip(*ax.get_legend_handles_labels()):
            if lb not in handles:
                handles[lb] = hd
                labels.append(lb)
    axes[1].legend([handles[lb] for lb in labels], labels, fontsize=7, ncol=2)
    fig.suptitle("eq. 9 assignment: solve time vs N (fig. 7(b) and beyond; 2-core CPU)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def summary(rows: list[dict], fast_rows: list[dict]) -> str:
    out = []
    out.append(
        "| weights | N | M | method | median time | max time | proven | max certified gap "
        "| max gap to best bound |"
    )
    out.append("|---|---|---|---|---|---|---|---|---|")
    keys = sorted(
        {(r["kind"], r["m"], r["n"], r["method"]) for r in rows},
        key=lambda k: (k[0], k[1], k[2], k[3]),
    )
    for kind, m, n, meth in keys:
        sel = [r for r in rows if (r["kind"], r["m"], r["n"], r["method"]) == (kind, m, n, meth)]
        ts = [r["time_s"] for r in sel]
        og = [r["own_gap"] for r in sel if not math.isnan(r["own_gap"])]
        certified = f"{max(og):.1e}" if og else "-"
        worst = max(r["gap_vs_best_bound"] for r in sel)
        out.append(
            f"| {kind} | {n} | {m} | {meth} | {fmt_t(statistics.median(ts))} | {fmt_t(max(ts))} | "
            f"{sum(r['proven'] for r in sel)}/{len(sel)} | {certified} | {worst:.1e} |"
        )
    out.append("")
    out.append(
        "| fast, batched | N | M | batch | torch threads | instances/s "
        "| gap to optimum (median / max) | reported gap (median / max) |"
    )
    out.append("|---|---|---|---|---|---|---|---|")
    for r in fast_rows:
        ips = "-" if math.isnan(r["inst_per_s"]) else f"{r['inst_per_s']:.3g}"
        out.append(
            f"| {r['kind']} | {r['n']} | {r['m']} | {r['batch']} | {r['threads']} | {ips} | "
            f"{r['gap_to_opt_median']:.1e} / {r['gap_to_opt_max']:.1e} | "
            f"{r['reported_gap_median']:.1e} / {r['reported_gap_max']:.1e} |"
        )
    return "\n".join(out)


def targets(rows: list[dict]) -> str:
    def med(kind, n, m, meth):
        v = [
            r["time_s"]
            for r in rows
            if (r["kind"], r["n"], r["m"], r["method"]) == (kind, n, m, meth)
        ]
        return statistics.median(v) if v else math.nan

    e0, e4 = med("paper", 100, 4, "exact"), med("paper", 100, 4, "exact_1e-4")
    cp, gk = med("paper", 100, 4, "cpsat_plain"), med("paper", 100, 4, "gekko")
    big = [
        r["time_s"]
        for r in rows
        if (r["kind"], r["n"], r["m"], r["method"]) == ("paper", 10000, 16, "exact_1e-3")
    ]
    big_ok = [
        r["status"] in ("optimal", "gap")
        for r in rows
        if (r["kind"], r["n"], r["m"], r["method"]) == ("paper", 10000, 16, "exact_1e-3")
    ]
    gekko = fmt_t(gk) if not math.isnan(gk) else "n/a"
    big_med = fmt_t(statistics.median(big)) if big else "n/a"
    big_max = fmt_t(max(big)) if big else "n/a"
    lines = [
        f"N=100 M=4 exact rel_gap=0: median {fmt_t(e0)}; plain CP-SAT {fmt_t(cp)}; "
        f"ratio {cp / e0:.0f}x",
        f"N=100 M=4 exact rel_gap=1e-4: median {fmt_t(e4)}; GEKKO {gekko}"
        + ("" if math.isnan(gk) else f"; ratio {gk / e4:.0f}x"),
        f"N=10000 M=16 exact rel_gap=1e-3: median {big_med}, max {big_max}, "
        f"gap reached {sum(big_ok)}/{len(big_ok)}",
    ]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--quick", action="store_true", help="sub-minute run (fewer instances and sizes)"
    )
    ap.add_argument("--no-gekko", dest="gekko", action="store_false", help="skip GEKKO/APOPT")
    ap.add_argument("--out", default=str(ROOT / "docs" / "figures"), help="output folder")
    ap.add_argument(
        "--multi",
        action="store_true",
        help="only the several-UAV section (issue 13; the full and the quick run include it)",
    )
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(2)
    t0 = time.perf_counter()
    tag = "_quick" if args.quick else ""
    rows: list[dict] = []
    fast_rows: list[dict] = []
    if not args.multi:
        run_instances(args, rows)
        fast_throughput(args, fast_rows)
        write_csv(out / f"assignment_bench{tag}.csv", rows)
        write_csv(out / f"assignment_fast{tag}.csv", fast_rows)
        plot(out / f"assignment_time_vs_n{tag}.png", rows)
    from bench_assignment_multi import multi_section

    multi = multi_section(args.quick, out, tag)
    cpu = platform.processor() or platform.machine()
    flags = ("--quick " if args.quick else "") + ("--multi " if args.multi else "")
    print(
        f"# bench_assignment {flags}on {cpu}, "
        f"{os.cpu_count()} cores, torch {torch.__version__}, {time.strftime('%Y-%m-%d')}, "
        f"{time.perf_counter() - t0:.0f} s"
    )
    if not args.multi:
        print(summary(rows, fast_rows))
        print()
        print(targets(rows))
        print()
    print("## Several UAVs (issue 13): paper-like weights, UAVs at independent random positions\n")
    print(multi)


if __name__ == "__main__":
    main()
