"""TorchRL loggers for training runs: wandb (offline by default), CSV, TensorBoard or none.

wandb never needs the network: ``mode=offline`` writes ``<run>/wandb/offline-run-*`` that
``wandb sync`` uploads later; if wandb cannot be imported or started, the run falls back to the
CSV logger with a warning instead of failing.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Any

import numpy as np

from marl_irs.training.config import LoggerConfig

log = logging.getLogger(__name__)


def make_logger(
    cfg: LoggerConfig, run_dir: Path, exp_name: str, hparams: dict | None = None
) -> Any | None:
    """A ``torchrl.record.loggers.Logger`` writing under ``run_dir`` (``None`` for
    ``backend=none``)."""
    if cfg.backend == "none":
        return None
    if cfg.backend == "wandb":
        os.environ.setdefault("WANDB_MODE", cfg.mode)
        if cfg.mode != "online":
            os.environ["WANDB_MODE"] = cfg.mode
        os.environ.setdefault("WANDB_SILENT", "true")
        try:
            from torchrl.record.loggers.wandb import WandbLogger

            logger = WandbLogger(
                exp_name=exp_name,
                offline=cfg.mode == "offline",
                save_dir=str(run_dir),
                project=cfg.project,
                log_env_packages=False,
                config=hparams,
            )
            return logger
        except Exception as e:  # wandb missing or failing to start: never fail the run for it
            log.warning("wandb unavailable (%s); logging to CSV in %s instead", e, run_dir)
    if cfg.backend == "tensorboard":
        try:
            from torchrl.record.loggers.tensorboard import TensorboardLogger

            return TensorboardLogger(exp_name=exp_name, log_dir=str(run_dir / "tensorboard"))
        except Exception as e:
            log.warning("tensorboard unavailable (%s); logging to CSV in %s instead", e, run_dir)
    from torchrl.record.loggers.csv import CSVLogger

    return CSVLogger(exp_name=exp_name, log_dir=str(run_dir / "logs"))


def log_metrics(logger: Any | None, metrics: dict[str, float], step: int) -> None:
    """Log scalar metrics (``None`` logger: nothing)."""
    if logger is None:
        return
    for k, v in metrics.items():
        logger.log_scalar(k, float(v), step=step)


def log_image(logger: Any | None, name: str, image: np.ndarray, step: int) -> None:
    """Log an RGB ``[H, W, 3]`` uint8 image to wandb or TensorBoard (CSV: PNG on disk only)."""
    if logger is None:
        return
    kind = type(logger).__name__
    try:
        if kind == "WandbLogger":
            import wandb

            logger.experiment.log({name: wandb.Image(image), "trainer/step": step})
        elif kind == "TensorboardLogger":
            logger.experiment.add_image(name, image, global_step=step, dataformats="HWC")
    except Exception as e:  # an image must never stop training
        log.warning("could not log image %s: %s", name, e)


def close_logger(logger: Any | None) -> None:
    if logger is None:
        return
    if type(logger).__name__ == "WandbLogger":
        try:
            logger.experiment.finish()
        except Exception as e:  # pragma: no cover
            log.warning("wandb finish failed: %s", e)
    elif hasattr(logger, "experiment") and hasattr(logger.experiment, "flush"):
        logger.experiment.flush()
