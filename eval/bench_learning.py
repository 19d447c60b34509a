"""Learning benchmark: the learned policy's Σ_k R̄(k) on the paper scenario over training time,
against the DP oracle, for ``env.n_uav=1`` and several seeds (issue 5).

    python eval/bench_learning.py                    # 3 seeds, default config, one after another
    python eval/bench_learning.py --seeds 0 1 2 --jobs 2 --extra collector.total_frames=300000
    python eval/bench_learning.py --runs outputs/a outputs/b   # only summarise existing runs

Each seed is a `train/sac.py` training with `logger=csv` (run in a worker process by
`marl_irs.training.launch.train_runs`); the evaluation curve comes from its CSV logs
(`eval/paper/policy/sum_min_rate_bps` against `eval/wall_s`). Writes
`docs/figures/learning_curve.png` and `docs/results_learning.md` (table + the command).
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import sys
from pathlib import Path

import numpy as np

from marl_irs.evaluation.logs import read_scalar
from marl_irs.training.launch import train_runs

ROOT = Path(__file__).resolve().parents[1]


def train_seeds(
    seeds: list[int], out: Path, extra: list[str], threads: int, jobs: int
) -> list[Path]:
    """One 1-UAV training per seed (``out/seed<k>``), ``jobs`` at a time."""
    runs = [
        (
            out / f"seed{s}",
            [
                "env.n_uav=1",
                f"seed={s}",
                "logger=csv",
                "logger.progress=false",
                f"threads={threads}",
                *extra,
            ],
        )
        for s in seeds
    ]
    train_runs(runs, jobs=jobs, threads=threads)
    return [d for d, _ in runs]


def curves(run: Path) -> dict[str, np.ndarray]:
    frames, policy = read_scalar(run, "eval/paper/policy/sum_min_rate_bps")
    _, wall = read_scalar(run, "eval/wall_s")
    _, oracle = read_scalar(run, "eval/paper/oracle/sum_min_rate_bps")
    _, static = read_scalar(run, "eval/paper/static/sum_min_rate_bps")
    _, rnd = read_scalar(run, "eval/paper/random/sum_min_rate_bps")
    return {
        "frames": frames,
        "wall_s": wall,
        "policy": policy,
        "oracle": oracle,
        "static": static,
        "random": rnd,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--jobs", type=int, default=1, help="trainings in parallel")
    ap.add_argument("--threads", type=int, default=1, help="torch threads per training")
    ap.add_argument("--out", type=Path, default=ROOT / "outputs" / "bench_learning")
    ap.add_argument(
        "--runs", type=Path, nargs="*", help="summarise these run directories instead of training"
    )
    ap.add_argument("--extra", nargs="*", default=[], help="extra Hydra overrides for train/sac.py")
    ap.add_argument("--doc", type=Path, default=ROOT / "docs" / "results_learning.md")
    ap.add_argument("--figure", type=Path, default=ROOT / "docs" / "figures" / "learning_curve.png")
    args = ap.parse_args()

    if args.runs:
        runs = list(args.runs)
    else:
        runs = train_seeds(args.seeds, args.out, args.extra, args.threads, args.jobs)
    data = [curves(r) for r in runs]
    summaries = [json.loads((r / "summary.json").read_text()) for r in runs]

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = min(len(d["policy"]) for d in data)
    wall = np.stack([d["wall_s"][:n] for d in data]) / 60.0
    pol = np.stack([d["policy"][:n] for d in data])
    oracle = float(np.mean([d["oracle"][-1] for d in data]))
    static = float(np.mean([d["static"][-1] for d in data]))
    rnd = float(np.mean([d["random"][-1] for d in data]))
    frac = pol / oracle
    fig, ax = plt.subplots(figsize=(6.5, 4))
    for i in range(len(data)):
        ax.plot(wall[i], pol[i], color="C0", alpha=0.35, lw=1)
    ax.plot(wall.mean(0), pol.mean(0), color="C0", lw=2, label=f"SAC (mean of {len(data)} seeds)")
    ax.fill_between(
        wall.mean(0), pol.min(0), pol.max(0), color="C0", alpha=0.15, label="min-max over seeds"
    )
    ax.axhline(oracle, color="C2", ls="--", label="DP oracle")
    ax.axhline(0.95 * oracle, color="C2", ls=":", label="95 % of oracle")
    ax.axhline(static, color="C1", ls="--", label="static (SU)")
    ax.axhline(rnd, color="C3", ls="--", label="random policy")
    ax.set_xlabel("training wall time [min]")
    ax.set_ylabel("Σ_k R̄(k) on the paper scenario [bit/s]")
    ax.legend(fontsize=8)
    fig.tight_layout()
    args.figure.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.figure, dpi=110)

    final = frac[:, -1]
    best_t = [
        float(w[np.argmax(f >= 0.95)]) if (f >= 0.95).any() else None for w, f in zip(wall, frac)
    ]
    cmd = "python eval/bench_learning.py " + " ".join(sys.argv[1:])
    lines = [
        "## Learning benchmark (issue 5)",
        "",
        f"Command: `{cmd.strip()}`  ",
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, torch threads per run "
        f"{args.threads}, {args.jobs} run(s) at a time; 1-minute load average at the end "
        f"{os.getloadavg()[0]:.1f}; "
        f"date {dt.date.today().isoformat()}. Wall time is each run's own training wall time "
        "(`eval/wall_s`), evaluations included.",
        "",
        "![learning curve](figures/learning_curve.png)",
        "",
        "| seed | final Σ R̄ [bit/s] | fraction of oracle | minutes to 95 % | frames | wall [min] |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for s, f, t in zip(summaries, final, best_t):
        lines.append(
            f"| {s['seed']} | {s['eval']['eval/paper/policy/sum_min_rate_bps']:.4g} | {f:.3f} | "
            f"{'not reached' if t is None else f'{t:.1f}'} | {s['frames']} | "
            f"{s['wall_time_s'] / 60:.1f} |"
        )
    lines += [
        "",
        f"Oracle {oracle:.4g}, static (SU) {static:.4g}, random policy {rnd:.4g} bit/s. "
        f"Mean final fraction of the oracle {final.mean():.3f} (min {final.min():.3f}, "
        f"max {final.max():.3f}).",
        "",
    ]
    args.doc.write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
