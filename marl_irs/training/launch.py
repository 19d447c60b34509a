"""Training runs from Hydra overrides, as ``train/sac.py`` takes them, without the script.

:func:`train_composed` runs :func:`marl_irs.training.loop.train` on a composed Hydra config
(what ``train/sac.py`` does); :func:`compose_train_config` composes ``configs/sac.yaml`` with
overrides (``preset=quick``, ``env.n_uav=2``, ...); :func:`train_runs` trains several run
directories, ``jobs`` at a time, each in a fresh ``spawn`` worker process (the same start state
as a ``train/sac.py`` process: bit-identical results), its log lines in ``<run dir>.log``.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import time
from collections.abc import Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from marl_irs.training.rundir import register_resolvers

log = logging.getLogger(__name__)

#: ``configs/`` of the checkout: ``sac.yaml`` and its groups
CONFIG_DIR = Path(__file__).resolve().parents[2] / "configs"
LOG_FORMAT = "[%(asctime)s][%(name)s][%(levelname)s] - %(message)s"  # Hydra's job log format


def help_template(*, _root_: Any) -> str:
    """``hydra.help.template`` of ``configs/sac.yaml`` (the ``marl_irs_help`` resolver): every
    option of the composed config ``_root_`` with its description
    (:func:`marl_irs.training.cli_help.help_text`)."""
    from omegaconf import OmegaConf

    from marl_irs.training.cli_help import help_text

    return help_text(OmegaConf.to_container(_root_, resolve=False), CONFIG_DIR)


def register_help_resolver() -> None:
    """Register ``marl_irs_help`` (:func:`help_template`) with OmegaConf (once)."""
    from omegaconf import OmegaConf

    if not OmegaConf.has_resolver("marl_irs_help"):
        OmegaConf.register_new_resolver("marl_irs_help", help_template)


# configs/sac.yaml's hydra.run.dir / output_subdir / help resolvers, in every process that
# imports the training's entry points (train/sac.py, and the workers of a Hydra launcher, which
# unpickle train_composed before Hydra resolves those keys). Importing this module imports
# neither torch nor the training code (`train/sac.py --help` stays fast).
register_resolvers()
register_help_resolver()


def train_composed(raw: Any, run_dir: Path) -> dict:
    """One training run of the composed Hydra config ``raw`` (``configs/sac.yaml``) into
    ``run_dir``; ``config.yaml`` is ``raw`` as YAML.

    ``resume=<run>`` continues in that run's directory (what ``hydra.run.dir`` resolves to in
    ``train/sac.py``), whatever ``run_dir`` is, unless ``resume_to_new_dir=true``.
    """
    from omegaconf import OmegaConf

    from marl_irs.training.checkpoint import run_dir_of
    from marl_irs.training.config import train_config_from_dict
    from marl_irs.training.loop import train

    cfg = train_config_from_dict(raw)
    if cfg.resume and not cfg.resume_to_new_dir:
        run_dir = run_dir_of(cfg.resume)
    return train(cfg, Path(run_dir), yaml_text=OmegaConf.to_yaml(raw, resolve=True))


def compose_train_config(overrides: Sequence[str]) -> Any:
    """``configs/sac.yaml`` composed with Hydra ``overrides`` (a ``DictConfig``).

    Needs a process without a running Hydra app (Hydra's global state); :func:`train_runs`
    composes in its worker processes.
    """
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(str(CONFIG_DIR), version_base="1.3"):
        return compose("sac", overrides=list(overrides))


def _train_worker(run_dir: str, overrides: list[str]) -> dict:
    """A worker process's job: compose, train, log into ``<run dir>.log``."""
    with open(f"{run_dir}.log", "w") as fh, contextlib.redirect_stdout(fh):
        with contextlib.redirect_stderr(fh):
            logging.basicConfig(stream=fh, level=logging.INFO, format=LOG_FORMAT, force=True)
            log.info("training %s: %s", run_dir, " ".join(overrides))
            return train_composed(compose_train_config(overrides), Path(run_dir))


@contextlib.contextmanager
def _environ(values: dict[str, str]) -> Iterator[None]:
    """Set environment variables while worker processes start (they inherit them)."""
    old = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def train_runs(
    runs: Sequence[tuple[Path, Sequence[str]]], jobs: int = 1, threads: int = 1
) -> list[dict]:
    """Train every ``(run_dir, overrides)`` of ``runs``, ``jobs`` at a time; returns the
    summaries in order.

    Each run is a fresh ``spawn`` process (``WANDB_MODE=offline``, ``OMP_NUM_THREADS=threads``
    unless ``threads`` is 0), so its result does not depend on what ran before in the caller.
    A failed run raises :class:`RuntimeError` with the tail of its log. The callers decide
    which runs to reuse (e.g. finished ones): a run directory given here is trained afresh,
    ``overwrite=true`` deleting what an earlier, unfinished attempt left in it (unless the
    overrides set ``overwrite`` themselves).
    """
    env = {"WANDB_MODE": "offline", "PYTHONUNBUFFERED": "1"}
    if threads:
        env["OMP_NUM_THREADS"] = str(threads)
    ctx = multiprocessing.get_context("spawn")
    n = max(1, min(int(jobs), len(runs)))
    with ProcessPoolExecutor(n, mp_context=ctx, max_tasks_per_child=1) as pool, _environ(env):
        futures = []
        for d, overrides in runs:
            Path(d).parent.mkdir(parents=True, exist_ok=True)
            ov = list(overrides)
            if not any(o.lstrip("+~").startswith("overwrite=") for o in ov):
                ov = ["overwrite=true", *ov]
            futures.append((Path(d), pool.submit(_train_worker, str(d), ov)))
        t0 = time.perf_counter()
        out = []
        for d, fut in futures:
            try:
                out.append(fut.result())
            except Exception as e:  # noqa: BLE001 - re-raised with the run's log
                path = Path(f"{d}.log")
                tail = path.read_text()[-4000:] if path.is_file() else ""
                raise RuntimeError(f"training {d} failed ({e!r}); log {path}:\n{tail}") from e
            log.info("trained %s (%.0f s since the first start)", d, time.perf_counter() - t0)
    return out
