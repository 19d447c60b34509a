"""Learning that generalises: trained policies on held-out layouts, each layout scored against
its own reference planner and the greedy controller, at the training size and at others.

    python eval/generalise.py                             # train 3 seeds on env=random, evaluate
    python eval/generalise.py 'policy=[outputs/a,outputs/b]'    # evaluate train/sac.py runs
    python eval/generalise.py policy=outputs/a 'sizes=[[2,4],[4,8]]'   # transfer (set policies)
    python eval/generalise.py seeds=1 'train_overrides=["env=random","preset=quick"]' \
        heldout.layouts=2

Options: eval/configs/generalise.yaml. Writes generalise.json and results_generalise.md into
the Hydra run directory (outputs/generalise/<date>/<time>); publish=true also into the
generated block of docs/results_generalise.md (the hand-written sections stay).
Library code: marl_irs.evaluation.generalise.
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

log = logging.getLogger("eval.generalise")


@hydra.main(config_path="configs", config_name="generalise", version_base="1.3")
def main(cfg: DictConfig) -> dict:
    import torch

    from marl_irs.evaluation.generalise import run

    opts = OmegaConf.to_container(cfg, resolve=True)
    torch.set_num_threads(max(1, int(opts.get("threads", 1))))
    hc = HydraConfig.get()
    out = Path(hc.runtime.output_dir)
    command = " ".join(["python eval/generalise.py", *hc.overrides.task])
    data = run(opts, out, command)
    for g in data["table"]:
        log.info(
            "trained at %s, run at %s: held-out learned / reference %.3f (n = %d layouts)",
            g["train_size"],
            g["eval_size"],
            g["heldout_over_seeds"]["mean"],
            g["heldout_over_seeds"]["n"],
        )
    log.info("wrote %s", out / "results_generalise.md")
    return {"out": str(out)}


if __name__ == "__main__":
    sys.exit(main())
