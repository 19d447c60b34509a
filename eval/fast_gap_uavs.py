"""How far ``solve(w, "fast")`` is from ``exact`` with several UAVs (several classes of elements).

Paper layout with ``U`` UAVs and ``M`` trains (``build_config(n_uav=U, n_train=M)``), random
actions from the start, batch 64, slots 1..6; every 8th instance of each slot (48 states) is
solved by ``exact`` with ``rel_gap=1e-3`` and no ``time_limit_s`` (the solver's own default, so
that the result does not depend on the machine's speed where the solver certifies), and the
ratio ``fast objective / exact objective`` is reported (median and worst), with how many
``exact`` instances were certified (``gap <= 1e-3`` and no ``AssignmentNotProvenWarning``).
Where ``exact`` does not certify, the ratio may exceed 1 (``fast`` found the better assignment).

    python eval/fast_gap_uavs.py                  # U = 2, 4, 8; 4 trains
    python eval/fast_gap_uavs.py --uavs 2 3 --trains 8

Issue 13's target: median >= 0.995, worst >= 0.98 for 2, 4 and 8 UAVs.
"""

from __future__ import annotations

import argparse
import statistics
import time
import warnings
from typing import Any

import torch

from marl_irs.assignment import AssignmentNotProvenWarning, solve
from marl_irs.envs import build_config
from marl_irs.sim import Simulator, channel_weights

#: ``exact``'s certified relative gap
REL_GAP = 1e-3
#: issue 13's target on the ratio: (median, worst)
TARGET = (0.995, 0.98)


def fast_over_exact(
    n_uav: int,
    n_train: int = 4,
    slots: int = 6,
    batch: int = 64,
    every: int = 8,
    seed: int = 0,
    **overrides: Any,
) -> list[dict]:
    """One record per compared state (``slots * ceil(batch / every)`` of them): ``ratio``
    (fast / exact objective), ``certified``, ``status`` and ``exact_s`` (exact's wall time).
    ``overrides`` go to ``build_config`` (e.g. ``channel={"nx": 3, "ny": 3}``)."""
    for name, val in (("n_uav", n_uav), ("n_train", n_train), ("slots", slots)):
        if not isinstance(val, int) or val < 1:
            raise ValueError(f"{name} = {val!r} must be an integer >= 1")
    if not (isinstance(every, int) and 1 <= every <= batch):
        raise ValueError(f"every = {every!r} must be an integer in [1, batch = {batch}]")
    cfg = build_config(n_uav=n_uav, n_train=n_train, **overrides)
    sim = Simulator(cfg, batch, seed=seed, executor="torch")
    g = torch.Generator().manual_seed(seed)
    out = []
    for _ in range(slots):
        sim.step(torch.rand(batch, n_uav, 3, generator=g) * 2 - 1)
        tpos, _ = sim.train_kinematics()
        w = channel_weights(cfg, sim.bs, sim.uav, tpos)
        fast = solve(w, "fast")
        for b in range(0, batch, every):
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always", AssignmentNotProvenWarning)
                t0 = time.perf_counter()
                ex = solve(w[b].double(), "exact", rel_gap=REL_GAP)
                dt = time.perf_counter() - t0
            warned = any(issubclass(c.category, AssignmentNotProvenWarning) for c in caught)
            out.append(
                dict(
                    ratio=float(fast.objective[b]) / max(float(ex.objective), 1e-300),
                    certified=float(ex.gap) <= REL_GAP and not warned,
                    status=str(ex.status),
                    exact_s=dt,
                )
            )
    return out


def table_row(n_uav: int, n_train: int, recs: list[dict]) -> str:
    """One markdown row: ratios, certification and the target verdict (judged only where every
    ``exact`` instance certified: against an uncertified one the ratio means little)."""
    r = [x["ratio"] for x in recs]
    med, worst = statistics.median(r), min(r)
    cert = sum(x["certified"] for x in recs)
    st = sorted({x["status"] for x in recs})
    ms = statistics.median(x["exact_s"] for x in recs) * 1e3
    met = "met" if med >= TARGET[0] and worst >= TARGET[1] else "NOT met"
    if cert < len(recs):
        met = f"not judged ({len(recs) - cert} exact uncertified)"
    return (
        f"| {n_uav} | {n_train} | {len(recs)} | {med:.4f} | {worst:.4f} | {cert}/{len(recs)} "
        f"| {' '.join(st)} | {ms:.2f} | {met} |"
    )


HEADER = (
    "| UAVs | trains | instances | fast / exact, median | worst | exact certified "
    f"(gap <= {REL_GAP:g}) | exact status | exact median ms | target (>= {TARGET[0]:g} / "
    f">= {TARGET[1]:g}) |\n|---:|---:|---:|---:|---:|---:|---|---:|---|"
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--uavs", type=int, nargs="+", default=[2, 4, 8], help="UAV counts")
    ap.add_argument("--trains", type=int, default=4, help="trains M (default 4)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    print(HEADER)
    for u in args.uavs:
        print(table_row(u, args.trains, fast_over_exact(u, args.trains)), flush=True)


if __name__ == "__main__":
    main()
