"""Learning curves and final metrics of a training sweep, from its run directories alone.

    python train/sac.py -m seed=0,1,2 env.n_uav=1,2 logger=csv     # a sweep (multirun/...)
    python eval/sweep_report.py multirun/2026-12-16/12-00-00        # -> sweep.md, sweep_curves.png,
                                                                    #    marl_eval.json there

Runs are grouped by their configuration without the seed; intervals are over seeds
(:mod:`marl_irs.evaluation.sweep`).
"""

from __future__ import annotations

import argparse
import logging

from marl_irs.evaluation.sweep import DEFAULT_METRIC, sweep_report

log = logging.getLogger("eval.sweep_report")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sweep_dir", help="a multirun directory, or any folder of run directories")
    ap.add_argument("--metric", default=DEFAULT_METRIC, help="a summary.json eval metric")
    ap.add_argument("--out", default=None, help="output folder (default: the sweep directory)")
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    res = sweep_report(args.sweep_dir, args.metric, args.out)
    log.info("wrote %s", res["markdown"])
    log.info("%s", open(res["markdown"]).read())


if __name__ == "__main__":
    main()
