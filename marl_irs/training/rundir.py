"""Run directories that never collide or mix.

A new run claims its directory by creating ``config.json`` exclusively (``O_EXCL``): a second
run started into the same directory, at the same moment or later, is refused with
:class:`RunDirInUse` unless ``overwrite=true`` (which first deletes the old run's results).
A resumed run continues in its own directory (its results are its own).

:func:`register_resolvers` adds the OmegaConf resolvers ``configs/sac.yaml`` uses for
``hydra.run.dir`` (a new run: ``outputs/<date>/<time to the microsecond>``; ``resume=<run>``:
that run's directory, unless ``resume_to_new_dir=true``) and ``hydra.output_subdir`` (a
resume records Hydra's files in ``.hydra/resume-<time>``, leaving the original ones).
"""

from __future__ import annotations

import errno
import os
import shutil
from datetime import datetime
from pathlib import Path
from typing import Any

from marl_irs.config.validate import ConfigError

#: what a run writes into its directory (Hydra's ``.hydra/`` and job log are not results)
RESULTS = (
    "config.json",
    "config.yaml",
    "summary.json",
    "policy.pt",
    "checkpoints",
    "figures",
    "logs",
    "tensorboard",
    "wandb",
)
CLAIM = "config.json"


class RunDirInUse(ConfigError):
    """The run directory already holds another run's results."""


def results_in(run_dir: Path) -> list[str]:
    """The names of :data:`RESULTS` present in ``run_dir``."""
    return [name for name in RESULTS if (Path(run_dir) / name).exists()]


def claim_run_dir(run_dir: Path, config_json: str, *, overwrite: bool) -> None:
    """Make ``run_dir`` this new run's: create it and write ``config.json`` exclusively.

    Raises :class:`RunDirInUse` if another run's results are there (or another run claims it
    at the same moment), unless ``overwrite`` (then those results are deleted first).
    """
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    found = results_in(run_dir)
    if found and overwrite:
        for name in found:
            p = run_dir / name
            shutil.rmtree(p) if p.is_dir() else p.unlink()
        found = []
    if not found:
        try:
            fd = os.open(run_dir / CLAIM, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        except FileExistsError:
            found = [CLAIM]
        else:
            with os.fdopen(fd, "w") as fh:
                fh.write(config_json)
            return
    raise RunDirInUse(
        f"run directory {run_dir} already holds another run's results ({', '.join(found)}): "
        f"start in a new directory, continue that run with resume={run_dir}, or pass "
        "overwrite=true to delete its results and start again"
    )


def write_text_atomic(path: Path, text: str) -> None:
    """Replace ``path`` by ``text`` (temporary file + rename: never half written)."""
    tmp = path.with_name(path.name + ".tmp")
    try:
        tmp.write_text(text)
        os.replace(tmp, path)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        if e.errno == errno.ENOSPC:
            raise OSError(e.errno, f"could not write {path}: no space left on device") from None
        raise


def _resuming_here(resume: Any, to_new_dir: Any) -> bool:
    return isinstance(resume, (str, Path)) and bool(str(resume)) and to_new_dir is not True


def hydra_run_dir(resume: Any, to_new_dir: Any, default: str) -> str:
    """``hydra.run.dir``: the resumed run's directory, or ``default`` (a new run)."""
    if _resuming_here(resume, to_new_dir):
        from marl_irs.training.checkpoint import run_dir_of

        try:
            return str(run_dir_of(str(resume)))
        except FileNotFoundError:  # the run itself reports it, naming resume
            return default
    return default


def hydra_output_subdir(resume: Any, to_new_dir: Any) -> str:
    """``hydra.output_subdir``: ``.hydra``, or ``.hydra/resume-<time>`` for a resume in place."""
    if _resuming_here(resume, to_new_dir):
        return f".hydra/resume-{datetime.now():%Y-%m-%d_%H-%M-%S-%f}"
    return ".hydra"


def register_resolvers() -> None:
    """Register ``marl_irs_run_dir`` and ``marl_irs_output_subdir`` with OmegaConf (once)."""
    from omegaconf import OmegaConf

    if not OmegaConf.has_resolver("marl_irs_run_dir"):
        OmegaConf.register_new_resolver("marl_irs_run_dir", hydra_run_dir)
    if not OmegaConf.has_resolver("marl_irs_output_subdir"):
        OmegaConf.register_new_resolver(
            "marl_irs_output_subdir", hydra_output_subdir, use_cache=True
        )
