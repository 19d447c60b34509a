"""How far ``solve(w, "fast")`` is from ``exact`` with several UAVs (several classes of elements).

Paper layout, random actions from the SU start, batch 64, slots 1..6; every 8th instance of each
slot is solved by ``exact`` (``rel_gap=1e-3``, 0.5 s cap) and the ratio of the objectives is
reported (median and worst):

    python eval/fast_gap_uavs.py             # U = 1, 2, 4
    python eval/fast_gap_uavs.py --uavs 2 3
"""

from __future__ import annotations

import argparse
import statistics
import warnings

import torch

from marl_irs.assignment import solve
from marl_irs.envs import build_config
from marl_irs.sim import Simulator, channel_weights


def fast_over_exact(
    n_uav: int, slots: int = 6, batch: int = 64, every: int = 8, seed: int = 0
) -> list[float]:
    """Ratios ``fast objective / exact objective`` on ``slots * batch / every`` paper states."""
    cfg = build_config(n_uav=n_uav)
    sim = Simulator(cfg, batch, seed=seed, executor="torch")
    g = torch.Generator().manual_seed(seed)
    ratios = []
    for _ in range(slots):
        sim.step(torch.rand(batch, n_uav, 3, generator=g) * 2 - 1)
        tpos, _ = sim.train_kinematics()
        w = channel_weights(cfg, sim.bs, sim.uav, tpos)
        fast = solve(w, "fast")
        for b in range(0, batch, every):
            ex = solve(w[b].double(), "exact", rel_gap=1e-3, time_limit_s=0.5)
            ratios.append(float(fast.objective[b]) / max(float(ex.objective), 1e-300))
    return ratios


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--uavs", type=int, nargs="+", default=[1, 2, 4], help="UAV counts")
    args = ap.parse_args()
    torch.set_num_threads(1)
    warnings.simplefilter("ignore")
    print("| UAVs | instances | fast / exact, median | worst |\n|---:|---:|---:|---:|")
    for u in args.uavs:
        r = fast_over_exact(u)
        print(f"| {u} | {len(r)} | {statistics.median(r):.3f} | {min(r):.3f} |")


if __name__ == "__main__":
    main()
