"""TorchRL loggers for training runs: wandb (offline by default), CSV, TensorBoard or none.

wandb never needs the network: ``mode=offline`` writes ``<run>/wandb/offline-run-*`` that
``wandb sync`` uploads later; if wandb cannot be imported or started, the run falls back to the
CSV logger with a warning instead of failing.

A wandb run explains a sweep without clicking (:func:`run_identity`): its name is the run's
overrides (``n_uav=2-seed=1``), its ``group`` the configuration without the seed (readable
overrides and a short hash), its tags the scenario (``layout``), ``n_uav``, ``n_train`` and
``backend``, its ``job_type`` ``train``. Every logging step is ONE history row, with ``frames``
(collected env-steps) as the x-axis of every metric (``define_metric``) and the trajectory image
in the same row; :func:`close_logger` logs ``policy.pt``, ``config.yaml`` and ``summary.json`` as
a versioned ``model`` artifact named after the run.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from marl_irs.training.config import LoggerConfig, TrainConfig

log = logging.getLogger(__name__)

#: override keys that change no result: left out of run names and groups
IGNORED = (
    "hydra",
    "logger",
    "resume",
    "resume_to_new_dir",
    "overwrite",
    "stop_after_batches",
    "threads",
    "device",
    "checkpoint",
)
#: the files of a run directory logged as its wandb artifact
ARTIFACT_FILES = ("policy.pt", "config.yaml", "summary.json")


def _flat(d: dict, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def hydra_overrides() -> list[str] | None:
    """The task overrides of the running Hydra job (``None`` outside a Hydra app)."""
    try:
        from hydra.core.hydra_config import HydraConfig

        if HydraConfig.initialized():
            return list(HydraConfig.get().overrides.task)
    except Exception:  # noqa: BLE001 - no Hydra, no overrides
        pass
    return None


def run_identity(cfg: TrainConfig, overrides: Sequence[str] | None = None) -> dict[str, Any]:
    """wandb's ``name``, ``group``, ``tags`` and ``job_type`` of a training run of ``cfg``.

    ``overrides``: the command line's ``key=value`` overrides (``None``: the values of ``cfg``
    that differ from :class:`TrainConfig`'s defaults). Keys are shortened to their last part;
    those of :data:`IGNORED` are left out; the seed comes last in the name and is not in the
    group.
    """
    if overrides is None:
        default, mine = _flat(TrainConfig().to_dict()), _flat(cfg.to_dict())
        overrides = [f"{k}={v}" for k, v in mine.items() if default.get(k) != v]
    parts = []
    for o in overrides:
        key, _, value = o.lstrip("+~").partition("=")
        if key.split(".")[0] in IGNORED or key == "seed":
            continue
        parts.append(f"{key.split('.')[-1]}={value}")
    learning = {k: v for k, v in _flat(cfg.to_dict()).items() if k.split(".")[0] not in IGNORED}
    learning.pop("seed")
    digest = hashlib.sha1(json.dumps(learning, sort_keys=True, default=str).encode()).hexdigest()
    readable = "-".join(parts)[:100] or "default"
    env = cfg.env
    return {
        "name": f"{'-'.join(parts)[:100]}-seed={cfg.seed}".lstrip("-"),
        "group": f"{readable}-{digest[:6]}",
        "tags": [
            f"layout={env.layout}",
            f"n_uav={env.n_uav}",
            f"n_train={env.n_train}",
            f"backend={cfg.env_runtime.backend}",
        ],
        "job_type": "train",
    }


class _Rows:
    """wandb history rows, one per step: values logged at the same step share one row."""

    def __init__(self, run: Any) -> None:
        self.run, self.step, self.row = run, None, {}

    def add(self, values: dict[str, Any], step: int) -> None:
        if self.step is not None and step != self.step:
            self.flush()
        self.step = step
        self.row.update(values)

    def flush(self) -> None:
        if self.row:
            self.run.log({**self.row, "frames": self.step})
        self.row = {}


def make_logger(
    cfg: LoggerConfig,
    run_dir: Path,
    exp_name: str,
    hparams: dict | None = None,
    identity: dict[str, Any] | None = None,
) -> Any | None:
    """A ``torchrl.record.loggers.Logger`` writing under ``run_dir`` (``None`` for
    ``backend=none``). ``identity``: :func:`run_identity`'s wandb name, group, tags and job
    type (``None``: named ``exp_name``)."""
    if cfg.backend == "none":
        return None
    if cfg.backend == "wandb":
        os.environ.setdefault("WANDB_MODE", cfg.mode)
        if cfg.mode != "online":
            os.environ["WANDB_MODE"] = cfg.mode
        os.environ.setdefault("WANDB_SILENT", "true")
        try:
            from torchrl.record.loggers.wandb import WandbLogger

            ident = dict(identity or {"name": exp_name})
            logger = WandbLogger(
                exp_name=ident.pop("name"),
                offline=cfg.mode == "offline",
                save_dir=str(run_dir),
                project=cfg.project,
                log_env_packages=False,
                config=hparams,
                **ident,
            )
            run = logger.experiment
            run.define_metric("frames")
            run.define_metric("*", step_metric="frames")
            logger.rows = _Rows(run)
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


def describe(logger: Any | None, run_dir: Path) -> str:
    """Where a run writes: its directory, the logger and (wandb) its mode, run path and, for an
    offline run, the ``wandb sync`` command that uploads it."""
    where = f"run directory {run_dir}"
    kind = type(logger).__name__
    if logger is None:
        return f"{where}; no logger (summary.json and checkpoints only)"
    if kind != "WandbLogger":
        files = getattr(getattr(logger, "experiment", None), "log_dir", None)
        return f"{where}; {kind} in {files or getattr(logger, 'log_dir', run_dir)}"
    run = logger.experiment
    mode = os.environ.get("WANDB_MODE", "online")
    if getattr(run, "disabled", False) or mode == "disabled":
        return f"{where}; wandb disabled"
    if getattr(run, "offline", mode in ("offline", "dryrun")):
        offline_dir = Path(run.dir).parent
        return f"{where}; wandb offline run {offline_dir} (upload: wandb sync {offline_dir})"
    return f"{where}; wandb online run {run.path} ({run.url})"


def log_metrics(logger: Any | None, metrics: dict[str, float], step: int) -> None:
    """Log scalar metrics at ``step`` frames (``None`` logger: nothing; wandb: one row per
    step)."""
    if logger is None:
        return
    if hasattr(logger, "rows"):
        logger.rows.add({k: float(v) for k, v in metrics.items()}, step)
        return
    for k, v in metrics.items():
        logger.log_scalar(k, float(v), step=step)


def log_image(logger: Any | None, name: str, image: np.ndarray, step: int) -> None:
    """Log an RGB ``[H, W, 3]`` uint8 image to wandb or TensorBoard (CSV: PNG on disk only)."""
    if logger is None:
        return
    kind = type(logger).__name__
    try:
        if hasattr(logger, "rows"):
            import wandb

            logger.rows.add({name: wandb.Image(image)}, step)
        elif kind == "TensorboardLogger":
            logger.experiment.add_image(name, image, global_step=step, dataformats="HWC")
    except Exception as e:  # an image must never stop training
        log.warning("could not log image %s: %s", name, e)


def close_logger(logger: Any | None, run_dir: Path | None = None) -> None:
    """Flush and close; wandb: the last row, then ``run_dir``'s :data:`ARTIFACT_FILES` as a
    ``model`` artifact (a new version of the run's name each time)."""
    if logger is None:
        return
    if type(logger).__name__ == "WandbLogger":
        try:
            if hasattr(logger, "rows"):
                logger.rows.flush()
            if run_dir is not None:
                _log_artifact(logger.experiment, Path(run_dir))
            logger.experiment.finish()
        except Exception as e:  # pragma: no cover
            log.warning("wandb finish failed: %s", e)
    elif hasattr(logger, "experiment") and hasattr(logger.experiment, "flush"):
        logger.experiment.flush()


def _log_artifact(run: Any, run_dir: Path) -> None:
    import wandb

    files = [run_dir / f for f in ARTIFACT_FILES if (run_dir / f).is_file()]
    if not files or getattr(run, "disabled", False):
        return
    name = re.sub(r"[^A-Za-z0-9_.-]", "_", str(run.name or run_dir.name))[:120]
    art = wandb.Artifact(name, type="model", description=f"policy, config, summary of {run_dir}")
    for f in files:
        art.add_file(str(f))
    run.log_artifact(art)
