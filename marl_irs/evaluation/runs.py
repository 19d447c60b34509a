"""The trained policies an evaluation needs: finished ``train/sac.py`` runs, given or trained
here through :func:`marl_irs.training.launch.train_runs` (in worker processes, never by running
the script)."""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from pathlib import Path

from marl_irs.evaluation.logs import read_summary
from marl_irs.evaluation.machine import ROOT

log = logging.getLogger(__name__)


def is_finished(run_dir: Path) -> bool:
    """Whether ``run_dir`` holds a finished run: ``policy.pt`` and a ``summary.json`` that says
    ``finished`` (a run cut off by a signal or ``stop_after_batches`` writes both, unfinished)."""
    if not ((run_dir / "summary.json").is_file() and (run_dir / "policy.pt").is_file()):
        return False
    try:
        return bool(read_summary(run_dir).get("finished"))
    except (OSError, ValueError):
        return False


def is_interrupted(run_dir: Path) -> bool:
    """Whether ``run_dir`` holds an unfinished run with a checkpoint to continue from."""
    run_dir = Path(run_dir)
    return (
        not is_finished(run_dir)
        and (run_dir / "config.json").is_file()
        and any((run_dir / "checkpoints").glob("*"))
    )


def resume_overrides(run_dir: Path) -> list[str]:
    """The overrides that continue ``run_dir`` exactly from its newest checkpoint, if it was
    cut off (:func:`is_interrupted`), else none."""
    if not is_interrupted(run_dir):
        return []
    log.info("continuing the interrupted training %s from its newest checkpoint", run_dir)
    return [f"resume={run_dir}", "overwrite=false"]


def train_policies(
    run_dirs: Sequence[Path],
    seeds: Sequence[int],
    overrides: Sequence[str],
    threads: int,
    jobs: int = 1,
) -> list[Path]:
    """Train (``logger=csv``) every seed whose run directory has no finished run yet (one cut
    off continues from its newest checkpoint), ``jobs`` at a time; returns the run directories.
    Each run's log lines go to ``<run dir>.log``."""
    todo = []
    for d, k in zip(run_dirs, seeds):
        d = Path(d)
        if is_finished(d):
            log.info("reusing the finished training run %s", d)
            continue
        base = [f"seed={k}", "logger=csv", "logger.progress=false", f"threads={threads}"]
        todo.append((d, [*base, *overrides, *resume_overrides(d)]))
    if todo:
        from marl_irs.training.launch import train_runs

        train_runs(todo, jobs=jobs, threads=threads)
    return [Path(d) for d in run_dirs]


def latest_run(root: Path | None = None) -> Path:
    """The newest finished ``train/sac.py`` run under ``outputs/`` (e.g. the one ``make train``
    just wrote): ``policy=latest``."""
    root = root or ROOT / "outputs"
    runs = [p.parent for p in root.glob("*/*/summary.json") if (p.parent / "policy.pt").is_file()]
    if not runs:
        raise FileNotFoundError(
            f"no finished train/sac.py run under {root} (run `make train` first)"
        )
    return max(runs, key=lambda p: (p / "summary.json").stat().st_mtime)


def policy_runs(opts: Mapping, out: Path, threads: int) -> tuple[list[Path], bool]:
    """The run directories of ``opts["policy"]`` (``latest``, one or a list of directories),
    or of ``seeds`` trainings made here; and whether they were trained here."""
    policy = opts.get("policy")
    if policy == "latest":
        return [latest_run()], False
    if policy:
        items = policy if isinstance(policy, (list, tuple)) else str(policy).split(",")
        return [Path(str(p).strip()) for p in items if str(p).strip()], False
    n = int(opts.get("seeds", 5))
    tdir = Path(opts.get("train_dir") or out)
    run_dirs = [tdir / f"train_seed{k}" for k in range(n)]
    overrides = list(opts.get("train_overrides") or [])
    train_policies(run_dirs, list(range(n)), overrides, threads, int(opts.get("train_jobs", 1)))
    return run_dirs, True


def load_policies(run_dirs: Sequence[Path]) -> tuple[list, list]:
    """The actors and training configs of ``run_dirs``, which must share one env config."""
    from marl_irs.training import load_policy

    actors, cfgs = [], []
    for d in run_dirs:
        a, c = load_policy(d)
        actors.append(a)
        cfgs.append(c)
    base = cfgs[0].env
    for d, c in zip(run_dirs, cfgs):
        if c.env != base:
            raise ValueError(
                f"{d} was trained on another env config than {run_dirs[0]}: "
                "evaluate them separately"
            )
    return actors, cfgs


def training_info(run_dirs: Sequence[Path]) -> list[dict]:
    """Seed, frames, wall time and updates of each run (from its ``summary.json``)."""
    info = []
    for d in run_dirs:
        try:
            s = read_summary(d)
        except FileNotFoundError:
            info.append({"run": str(d)})
            continue
        keys = ("seed", "frames", "wall_time_s", "updates")
        info.append({"run": str(d), **{k: s.get(k) for k in keys}})
    return info
