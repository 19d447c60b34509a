"""Greedy's move set: the one-step lookahead over L values per axis (L^3 moves) against the
greedy controller's 27, on the generalisation study's held-out layouts (issue 14).

    OMP_NUM_THREADS=1 python eval/greedy_levels.py --uavs 2 --trains 4 --levels 3 5 7 \
        --reference outputs/generalise/<run>/generalise.json   # its layouts' reference values

Library code: marl_irs.evaluation.greedy_levels. Prints a markdown table; --out writes it and
the per-layout values (JSON) there.
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

import torch

from marl_irs.evaluation.greedy_levels import add_reference, format_levels, greedy_levels_study

log = logging.getLogger("eval.greedy_levels")


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--uavs", type=int, default=2, help="number of UAVs (default 2)")
    p.add_argument("--trains", type=int, default=4, help="number of trains (default 4)")
    p.add_argument(
        "--levels",
        type=int,
        nargs="+",
        default=[3, 5],
        help="moves per axis, odd >= 3; first = comparison",
    )
    p.add_argument("--layouts", type=int, default=20, help="held-out random layouts (default 20)")
    p.add_argument("--seed", type=int, default=4242, help="their seed (the held-out set's)")
    p.add_argument("--plan", default="fast", help="assignment of the lookahead (default fast)")
    p.add_argument("--rel-gap", type=float, default=1e-3, help="exact scoring's certified gap")
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument(
        "--reference",
        type=Path,
        default=None,
        help="a generalise.json of the same size and held-out set: adds each layout's reference",
    )
    p.add_argument("--out", type=Path, default=None, help="write greedy_levels.{md,json} here")
    a = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    torch.set_num_threads(a.threads)
    study = greedy_levels_study(a.uavs, a.trains, a.levels, a.layouts, a.seed, a.plan, a.rel_gap)
    if a.reference is not None:
        study = add_reference(study, json.loads(a.reference.read_text())["rows"])
    table = format_levels(study)
    log.info("%s", table)
    if a.out is not None:
        a.out.mkdir(parents=True, exist_ok=True)
        (a.out / "greedy_levels.md").write_text(table)
        (a.out / "greedy_levels.json").write_text(json.dumps(study, indent=1))
    return study


if __name__ == "__main__":
    main()
