"""Load a trained policy from a ``train/sac.py`` run directory with one call, for the run's
scenario or (a ``network.arch = "set"`` policy) for one of another size."""

from __future__ import annotations

import json
from pathlib import Path

import torch
from torchrl.modules import ProbabilisticActor

from marl_irs.config import EnvConfig
from marl_irs.sim.rules import observation_extra, observation_size
from marl_irs.training.config import TrainConfig, train_config_from_dict
from marl_irs.training.modules import make_actor
from marl_irs.training.safe_io import check_finite


def run_config(run_dir: str | Path) -> TrainConfig:
    """The validated :class:`TrainConfig` a run was made with (from its ``config.json``)."""
    path = Path(run_dir) / "config.json"
    if not path.is_file():
        raise FileNotFoundError(f"{run_dir}: not a train/sac.py run directory (no config.json)")
    data = json.loads(path.read_text())
    # runs saved before the config took the YAML's shape kept these two at the top level
    legacy = {k: data.pop(k) for k in ("backend", "num_envs") if k in data}
    if legacy:
        data["env"] = {**data.get("env", {}), **legacy}
    return train_config_from_dict(data)


_READS = "the policy reads the observation it was trained on"
_BASE = "the policy's actions are relative to its base"
_BASE_OBS = f"{_BASE} and it reads the observation it was trained on"
#: the env fields a reloaded policy must share with its run, and why
_MUST_MATCH = (
    ("observation", _READS),
    ("action_base", _BASE),
    ("base_levels", _BASE_OBS),  # the base's move set
    ("base_scores", _BASE_OBS),  # its scores in the observation
)


def load_policy(
    run_dir: str | Path, env: EnvConfig | None = None
) -> tuple[ProbabilisticActor, TrainConfig]:
    """The trained actor of a run (``policy.pt``, loaded with ``weights_only=True``: tensors
    only) and its config; NaN/inf weights raise :class:`~marl_irs.training.safe_io.NonFiniteError`.

    ``env``: the actor is built for that scenario instead of the run's (transfer). A set policy
    (``network.arch = "set"``) has the same parameters for any ``n_uav`` and ``n_train`` and
    runs at every size; ``env.observation``, ``action_base``, ``base_levels`` and
    ``base_scores`` must be the run's, and an MLP policy needs the run's ``n_uav`` and
    ``n_train`` (else a ``ValueError`` before anything is loaded). The returned config is the
    run's.

    Wrap it in :class:`marl_irs.training.evaluation.PolicyController` for deterministic actions on a
    :class:`marl_irs.sim.Simulator`, or call the actor on a TensorDict holding
    ``(GROUP, "observation")`` (:data:`marl_irs.envs.GROUP`).
    """
    cfg = run_config(run_dir)
    target = cfg.env if env is None else env
    for name, why in _MUST_MATCH:
        if getattr(target, name) != getattr(cfg.env, name):
            raise ValueError(
                f"env.{name} = {getattr(target, name)!r} differs from the run's "
                f"{getattr(cfg.env, name)!r}: {why}"
            )
    obs_dim = observation_size(target)
    sizes = (target.n_uav, target.n_train)
    if cfg.network.arch != "set" and sizes != (cfg.env.n_uav, cfg.env.n_train):
        raise ValueError(
            f"{run_dir}: an arch = {cfg.network.arch!r} policy runs only at its run's size "
            f"(n_uav = {cfg.env.n_uav}, n_train = {cfg.env.n_train}); train with "
            "network.arch = 'set' and env.observation = 'relative' to run at other sizes"
        )
    actor = make_actor(obs_dim, target.n_uav, cfg.network, observation_extra(target))
    weights = Path(run_dir) / "policy.pt"
    if not weights.is_file():
        raise FileNotFoundError(f"{run_dir}: no policy.pt (the run has not saved a checkpoint yet)")
    sd = torch.load(weights, map_location="cpu", weights_only=True)
    check_finite(sd, f"{weights}")  # NonFiniteError: a NaN policy is no result
    try:
        actor.load_state_dict(sd)
    except RuntimeError as e:
        raise ValueError(f"{weights} does not fit the run's configuration: {e}") from None
    actor.eval()
    return actor, cfg
