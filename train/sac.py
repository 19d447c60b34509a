"""Multi-agent Soft Actor-Critic for UAV-IRS trajectories (TorchRL + Hydra).

    python train/sac.py --help                           # every option with its description
    python train/sac.py env=multi --cfg job              # the whole composed configuration
    python train/sac.py env.n_uav=1                      # the paper's case (default)
    python train/sac.py env=multi                        # 4 UAVs, 8 trains
    python train/sac.py env.n_uav=2 env.n_train=4 logger=csv
    python train/sac.py env.backend=pettingzoo           # the wrapped PettingZoo ParallelEnv
    python train/sac.py preset=quick logger=none         # a tiny run (tests)
    python train/sac.py resume=outputs/2026-12-14/12-00-00-123456   # continue a run, in place
    python train/sac.py -m seed=0,1,2 env.n_uav=1,2      # sweep (hydra/launcher=submitit_slurm|ray)

Every option is documented in configs/sac.yaml (``--help`` lists them with their descriptions:
:mod:`marl_irs.training.cli_help`) and validated by ``marl_irs.training.config.TrainConfig``;
importing this script imports no torch (``--help`` is quick). The training itself, which reads
top to bottom (config -> env -> modules -> collector -> replay buffer -> loss -> loop ->
evaluation -> save), is :func:`marl_irs.training.loop.train`; this script only hands it Hydra's
config and run directory.

Exit status: 0 when the run finished or stopped as asked (``stop_after_batches``, or a resumed
run that had already finished); 128 + the signal number (130 for Ctrl-C, 143 for SIGTERM) when
a signal stopped it after a checkpoint; 1 on any error (NaN/inf in the run, a damaged
checkpoint, a bad value, a full disk), with the error's message.
"""

from __future__ import annotations

import signal
import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from marl_irs.training.launch import train_composed
from marl_irs.training.rundir import register_resolvers

register_resolvers()  # hydra.run.dir / output_subdir of configs/sac.yaml


@hydra.main(config_path="../configs", config_name="sac", version_base="1.3")
def main(raw: DictConfig) -> dict:
    summary = train_composed(raw, Path(HydraConfig.get().runtime.output_dir))
    if summary.get("interrupted"):
        sys.exit(128 + int(signal.Signals[summary["interrupted"]]))
    return summary


if __name__ == "__main__":
    main()
