"""Scaling study over UAVs x trains x elements, as a Hydra multirun (one job per point).

    python eval/scaling.py -m preset=small                 # 1-4 UAVs x 4-8 trains, <= 30 min here
    python eval/scaling.py -m                              # 1,2,4,8 UAVs x 4,8,16 trains (hours)
    python eval/scaling.py -m hydra/launcher=submitit_slurm hydra.launcher.partition=<p> \
        hydra.launcher.timeout_min=120
    python eval/scaling.py point.n_uav=2 point.n_train=8   # one point
    python eval/scaling.py aggregate=multirun/scaling/<date>/<time> publish=true

Per point: env-steps/s, assignment time (exact, fast), a SAC training run, Σ_k R̄(k) of the learned
policy and the controllers, training time to a fraction of the best controller (point.json).
The multirun's end aggregates the points into scaling.md / scaling.json / scaling_study.png
(eval/configs/scaling.yaml). Library code: marl_irs.evaluation.scaling.
"""

from __future__ import annotations

import logging
import os
import sys
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("WANDB_MODE", "offline")

import hydra  # noqa: E402
from hydra.core.hydra_config import HydraConfig  # noqa: E402
from omegaconf import DictConfig, OmegaConf  # noqa: E402

log = logging.getLogger("eval.scaling")


@hydra.main(config_path="configs", config_name="scaling", version_base="1.3")
def main(cfg: DictConfig) -> dict:
    from marl_irs.evaluation.scaling import run_point
    from marl_irs.evaluation.scaling_report import aggregate

    opts = OmegaConf.to_container(cfg, resolve=True)
    hc = HydraConfig.get()
    if opts.get("aggregate"):
        command = " ".join(["python eval/scaling.py", *hc.overrides.task])
        block = str(opts.get("publish_block", "scaling"))
        res = aggregate(opts["aggregate"], command, bool(opts.get("publish")), block)
        log.info("aggregated %d points: %s", len(res["rows"]), res["figure"])
        return {"figure": res["figure"]}
    out = Path(hc.runtime.output_dir)
    res = run_point(opts["point"], opts, out)
    log.info(
        "point %s: learned/best %.3f, %.0f env-steps/s",
        opts["point"],
        res["learned_over_best"],
        res["env_steps_per_s"],
    )
    return {"point": opts["point"], "learned_over_best": res["learned_over_best"]}


if __name__ == "__main__":
    sys.exit(main())
