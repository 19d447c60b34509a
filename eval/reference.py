"""The reference planner (marl_irs.controllers.reference) against greedy and the grid DP.

On the paper layout and ``--layouts`` random ones (seeds ``--seed + i``), ``--uavs`` UAVs,
every candidate's ``Σ_k R̄(k)`` scored by a replay with ``--assignment`` (``exact`` = the OI
evaluation), its ratio to greedy and its seconds
(:func:`marl_irs.evaluation.reference_study.reference_study`); docs/results_reference.md.

    OMP_NUM_THREADS=1 python eval/reference.py --layouts 8 --seed 777
    OMP_NUM_THREADS=1 python eval/reference.py --layouts 2 --uavs 2 --no-polish
    OMP_NUM_THREADS=1 python eval/reference.py --layouts 2 --uavs 4 --trains 8 --no-paper \
        --greedy-method fast --no-polish --rel-gap 1e-3
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

import torch

from marl_irs.channel import ChannelParams
from marl_irs.evaluation.reference_study import format_tables, reference_study


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--layouts", type=int, default=8, help="random layouts (default 8)")
    p.add_argument("--seed", type=int, default=777, help="seed of the first random layout")
    p.add_argument("--uavs", type=int, default=1, help="number of UAVs")
    p.add_argument("--trains", type=int, default=None, help="number of trains (default 4)")
    p.add_argument(
        "--greedy-method",
        default=None,
        help="assignment greedy's lookahead plans with (default --assignment; fast: as the"
        " residual action base and eval.greedy_assignment=fast)",
    )
    p.add_argument("--no-paper", action="store_true", help="leave the paper layout out")
    p.add_argument("--assignment", default="exact", help="the evaluation's assignment")
    p.add_argument(
        "--rel-gap",
        type=float,
        default=None,
        help="exact: certified relative gap (default the env config's 1e-4; evaluation: 1e-3)",
    )
    p.add_argument("--no-polish", action="store_true", help="no refinement with --assignment")
    p.add_argument("--no-fine", action="store_true", help="skip the finer grids (1 UAV)")
    p.add_argument("--horizon", type=int, default=None, help="slots (default the config's)")
    p.add_argument("--elements", type=int, default=None, help="elements per side (default 10)")
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--out", type=Path, default=None, help="write the rows as JSON here")
    a = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    torch.set_num_threads(a.threads)
    overrides = {}
    if a.rel_gap is not None:
        overrides["assignment_rel_gap"] = a.rel_gap
    if a.trains is not None:
        overrides["n_train"] = a.trains
    if a.horizon is not None:
        overrides["horizon"] = a.horizon
    if a.elements is not None:
        overrides["channel"] = ChannelParams(nx=a.elements, ny=a.elements)
    rows = reference_study(
        a.layouts,
        a.seed,
        n_uav=a.uavs,
        paper=not a.no_paper,
        assignment=a.assignment,
        fine_grids={} if a.no_fine else None,
        polish=not a.no_polish,
        greedy_method=a.greedy_method,
        **overrides,
    )
    print(format_tables(rows))
    if a.out is not None:
        a.out.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
