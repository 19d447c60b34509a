"""The paper's evaluation in one command (fig. 7-10, the methods table, beyond the paper).

    python eval/paper.py                                 # train 5 seeds (default config), evaluate
    python eval/paper.py 'policy=[outputs/a,outputs/b]'  # evaluate trained runs of train/sac.py
    python eval/paper.py policy=outputs/a                # (a comma-separated string works quoted)
    python eval/paper.py policy=latest                   # the newest run under outputs/
    python eval/paper.py preset=quick                    # <= 5 min: tiny training, short horizon
    python eval/paper.py seeds=3 scenario.seeds=3 beyond.enabled=false
    python eval/paper.py readings_only=true              # only the paper's other readings (random-
                                                         # phase OU-RI, squares, SNR-offset figure):
                                                         # no training, ~3 min on 2 cores

Options: eval/configs/paper.yaml. Writes into the Hydra run directory (outputs/paper/<date>/<time>):
figures/, paper_eval.json (all per-slot data), marl_eval.json, results_paper.md, wandb/ (offline);
with publish=true (default) also docs/figures/paper_*.png and docs/results_paper.md; the readings
stage writes readings_eval.json and results_paper_readings.md (published to docs/ likewise).
Library code: marl_irs.evaluation.paper.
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

log = logging.getLogger("eval.paper")


@hydra.main(config_path="configs", config_name="paper", version_base="1.3")
def main(cfg: DictConfig) -> dict:
    from marl_irs.evaluation.paper import run

    opts = OmegaConf.to_container(cfg, resolve=True)
    hc = HydraConfig.get()
    out = Path(hc.runtime.output_dir)
    hyd = [o for o in hc.overrides.hydra if o.startswith("hydra.run.dir")]
    command = " ".join(["python eval/paper.py", *hc.overrides.task, *hyd])
    data = run(opts, out, command)
    lo = data.get("learned_over_oracle") or {}
    report = "results_paper_readings.md" if opts.get("readings_only") else "results_paper.md"
    log.info(
        "wrote %s (learned/oracle on the paper scenario: %s)",
        out / report,
        f"{lo['paper']['mean']:.3f}" if lo else "n/a",
    )
    return {"out": str(out)}


if __name__ == "__main__":
    sys.exit(main())
