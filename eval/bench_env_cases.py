"""The several-UAV rows of ``eval/bench_env.py`` (issue 13): for every (UAVs, trains) the
batched TorchRL env at each batch size and the PettingZoo ParallelEnv raw loop, ``fast``
assignment, exact channel, 1 torch thread, random actions, all in one run (so that the one-UAV
row is the reference of the same machine phase).

    python eval/bench_env.py --uavs-matrix            # only these rows
    python eval/bench_env.py --uavs-matrix --quick    # B = 256 only
"""

from __future__ import annotations

import torch
from bench_env import bench_batched, bench_parallel

#: (UAVs, trains) of the rows; the configuration is ``build_config(n_uav=U, n_train=M)``
UAV_MATRIX: tuple[tuple[int, int], ...] = ((1, 4), (2, 4), (4, 8), (8, 16))
#: issue 13's targets, (U, M, B) -> env-steps/s (B = 1: the ParallelEnv, steps/s)
UAV_TARGETS: dict[tuple[int, int, int], float] = {
    (2, 4, 4096): 100_000,
    (4, 8, 4096): 30_000,
    (8, 16, 4096): 5_000,
    (2, 4, 1): 3_000,
    (4, 8, 1): 2_000,
}
#: a case stops after this many times ``min_s`` of timed windows (slow multi-UAV steps)
MAX_S_PER_MIN_S = 3.0


def uav_matrix(
    cases: tuple[tuple[int, int], ...],
    sizes: tuple[int, ...],
    min_s: float,
    max_steps: int = 10**6,
) -> list[dict]:
    """``fast`` rows for every ``(U, M)`` of ``cases``: the batched env at every ``B`` of
    ``sizes``, then the ParallelEnv raw loop (``B = 1``), on 1 torch thread (the caller's
    thread count is restored). A case slower than ``MAX_S_PER_MIN_S * min_s`` per step gets one
    warm-up call and one timed window."""
    for u, m in cases:
        if not (isinstance(u, int) and isinstance(m, int) and u >= 1 and m >= 1):
            raise ValueError(f"cases: (UAVs, trains) = {(u, m)} must be integers >= 1")
    if not sizes or min(sizes) < 1:
        raise ValueError(f"sizes = {sizes} must be batch sizes >= 1")
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    max_s = MAX_S_PER_MIN_S * min_s
    rows = []
    try:
        for u, m in cases:
            for b in sizes:
                rows.append(bench_batched(b, u, "fast", False, min_s, max_steps, m, max_s))
            rows.append(bench_parallel(u, "fast", False, min_s, max_steps, n_train=m, max_s=max_s))
    finally:
        torch.set_num_threads(threads)
    return rows


def uav_matrix_table(rows: list[dict]) -> str:
    """The rows of :func:`uav_matrix` as a markdown table (median window, best window, and the
    issue-13 target where there is one, judged on the median)."""
    out = [
        "| UAVs x trains | front-end | B | executor | ms/step | env-steps/s (median) "
        "| best window | steps timed | target (issue 13) |",
        "|---|---|---:|---|---:|---:|---:|---:|---|",
    ]
    for r in rows:
        tgt = UAV_TARGETS.get((r["U"], r["M"], r["B"]))
        met = (
            "-"
            if tgt is None
            else f">= {tgt:,.0f}: " + ("met" if r["env_steps_per_s"] >= tgt else "NOT met")
        )
        out.append(
            f"| {r['U']} x {r['M']} | {r['front_end']} | {r['B']} | {r['executor']} "
            f"| {r['ms_per_step']:.3f} | {r['env_steps_per_s']:,.0f} "
            f"| {r['best_env_steps_per_s']:,.0f} | {r['steps_timed']} | {met} |"
        )
    return "\n".join(out)
