"""A disk cache of the evaluation's costly baselines (the greedy and reference controllers'
rollouts), so that scoring several policies, or one policy at several checkpoints, on the same
held-out layouts plans the references once.

The rollouts depend only on the evaluation's environment and evaluation configs (their layouts
come from ``eval.scenario_seed``) and on the code they run through, so an entry is keyed by the
SHA-256 of ``repr`` of the env config they are flown on
(:func:`~marl_irs.training.evaluation.baseline_env`: a policy's action parametrisation and
observation are not part of it), the evaluation fields of :data:`EVAL_FIELDS` and the ``.py``
files of the ``marl_irs`` package the baselines run through (:func:`source_digest`: every
layer from the config to the controllers, and the evaluation's own modules). A change there
starts a new entry; a change of the trainer, the front-ends or the reports keeps them.
Entries are ``.npz`` files of plain arrays read with ``allow_pickle=False`` plus a JSON
header, never a pickle.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import torch

from marl_irs.controllers import RolloutResult
from marl_irs.training.evaluation import baseline_env

__all__ = ["cache_key", "load_baselines", "save_baselines", "source_digest"]

_PACKAGE = Path(__file__).resolve().parents[1]
_FIELDS = tuple(f.name for f in dataclasses.fields(RolloutResult))
#: controller -> scenario set -> rollout, and controller -> scenario set -> uncertified slots
Baselines = tuple[dict[str, dict[str, RolloutResult]], dict[str, dict[str, int]]]


#: package folders the baselines do not run through (the PettingZoo/TorchRL front-ends, the
#: reports, the trainer), and the trainer's files they do (the Evaluator, its config, this)
_NOT_BASELINE = ("envs", "evaluation", "training")
_BASELINE_TRAINING = ("baseline_cache.py", "config.py", "evaluation.py")


def _runs_baselines(rel: Path) -> bool:
    top = rel.parts[0] if len(rel.parts) > 1 else ""
    return top not in _NOT_BASELINE or (top == "training" and rel.name in _BASELINE_TRAINING)


def source_digest(root: Path = _PACKAGE) -> str:
    """SHA-256 over the paths and contents of the ``.py`` files of the package at ``root``
    that the baselines run through (module docstring)."""
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(root)
        if _runs_baselines(rel):
            h.update(str(rel).encode())
            h.update(path.read_bytes())
    return h.hexdigest()


#: the evaluation settings the baselines' rollouts depend on (not its schedule or figures)
EVAL_FIELDS = (
    "random_scenarios",
    "scenario_seed",
    "assignment",
    "rel_gap",
    "time_limit_s",
    "work_limit",
    "greedy_assignment",
    "reference_starts",
)


def cache_key(cfg) -> str:
    """The entry name of a :class:`~marl_irs.training.config.TrainConfig`'s baselines."""
    ev = {f: getattr(cfg.eval, f) for f in EVAL_FIELDS}
    text = "\n".join([repr(baseline_env(cfg.env)), repr(ev), source_digest()])
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def save_baselines(directory: Path, key: str, baselines: Baselines) -> Path:
    """Write ``baselines`` under ``directory/<key>.npz`` (atomically: a temporary file then
    a rename) and return the path."""
    runs, uncertified = baselines
    directory.mkdir(parents=True, exist_ok=True)
    arrays: dict[str, np.ndarray] = {}
    for name, sets in runs.items():
        for where, r in sets.items():
            for f in _FIELDS:
                arrays[f"{name}/{where}/{f}"] = getattr(r, f).cpu().numpy()
    header = {
        "key": key,
        "runs": {n: sorted(s) for n, s in runs.items()},
        "uncertified": uncertified,
    }
    arrays["header"] = np.array(json.dumps(header))
    path = directory / f"{key}.npz"
    tmp = directory / f".{key}.tmp.npz"
    np.savez(tmp, **arrays)
    tmp.replace(path)
    return path


def load_baselines(directory: Path, key: str) -> Baselines | None:
    """The entry ``key`` of ``directory`` (``None`` if there is none)."""
    path = directory / f"{key}.npz"
    if not path.is_file():
        return None
    with np.load(path, allow_pickle=False) as z:
        header = json.loads(str(z["header"]))
        if header.get("key") != key:
            raise ValueError(f"{path}: the entry's key {header.get('key')!r} is not {key!r}")
        runs: dict[str, dict[str, RolloutResult]] = {}
        for name, sets in header["runs"].items():
            runs[name] = {
                where: RolloutResult(
                    **{f: torch.from_numpy(z[f"{name}/{where}/{f}"].copy()) for f in _FIELDS}
                )
                for where in sets
            }
    uncertified: Mapping = header["uncertified"]
    return runs, {n: {k: int(v) for k, v in c.items()} for n, c in uncertified.items()}
