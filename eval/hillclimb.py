"""Algorithm 1 read as a hill-climb per slot (issue 15, item 3): train SAC on the frozen-train
episodes (``env.episode_mode=hillclimb``), then report (a) the policy flown as a feedback
controller on the moving-train paper episode against the DP oracle and (b) Algorithm 1 literally
(an inner loop of up to T_max steps per slot), beside the default formulation.

    python eval/hillclimb.py                         # train (default budget, ~10 min), evaluate
    python eval/hillclimb.py --default-run outputs/verify_1uav   # also (b) for a default run
    python eval/hillclimb.py --quick --out /tmp/hc   # a run of seconds (tests), not published

Library: :mod:`marl_irs.evaluation.hillclimb`. Writes ``<out>/hillclimb_eval.json`` and the
report into the ``hillclimb`` block of its file (default ``docs/results_hillclimb.md``; ``--quick``:
``<out>/results_hillclimb.md``), keeping the hand-written text around the block.
"""

from __future__ import annotations

import argparse
import logging
import shlex
import sys
from pathlib import Path

from marl_irs.evaluation.docs import update_block
from marl_irs.evaluation.hillclimb import render, run_study

ROOT = Path(__file__).resolve().parents[1]
#: a tiny budget: the quick preset, fast evaluation, a coarse grid
QUICK = ("preset=quick", "eval.assignment=fast", "eval.figure=false", "eval.every_batches=0")
QUICK_GRID = {"xy_step_m": 110.0, "z_step_m": 100.0}


def commit_note() -> str:
    """``commit: working tree at <rev> (+ uncommitted changes)``."""
    from marl_irs.evaluation.machine import code_commit

    return f"commit: working tree at {code_commit()}"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=None, help="T_max (default 20; --quick: 4)")
    ap.add_argument("--out", type=Path, default=ROOT / "outputs" / "hillclimb")
    ap.add_argument("--extra", nargs="*", default=[], help="extra train/sac.py overrides")
    ap.add_argument("--default-run", type=Path, default=None, help="a default-formulation run")
    ap.add_argument("--threads", type=int, default=1, help="torch threads of the training")
    ap.add_argument("--doc", type=Path, default=None, help="where to write the report")
    ap.add_argument("--quick", action="store_true", help="tiny budget (tests); not published")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    steps = args.steps or (4 if args.quick else 20)
    extra = (*QUICK, *args.extra) if args.quick else tuple(args.extra)
    result = run_study(
        args.out,
        steps=steps,
        extra=extra,
        default_run=args.default_run,
        threads=args.threads,
        grid_kw=QUICK_GRID if args.quick else None,
    )
    command = shlex.join(["python", "eval/hillclimb.py", *(sys.argv[1:] if argv is None else argv)])
    doc = args.doc or (
        args.out / "results_hillclimb.md" if args.quick else ROOT / "docs" / "results_hillclimb.md"
    )
    update_block(doc, "hillclimb", render(result, command, commit_note()))  # keeps the rest
    logging.getLogger("hillclimb").info("wrote %s and %s", doc, args.out / "hillclimb_eval.json")


if __name__ == "__main__":
    main()
