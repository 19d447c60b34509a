"""Checks across the sections of a :class:`~marl_irs.training.config.TrainConfig` (a value
that is valid alone but not with another section's), each a :class:`ConfigError` naming both
keys. Called by ``TrainConfig.__post_init__`` after every section validated itself."""

from __future__ import annotations

from typing import Any

from marl_irs.config.validate import ConfigError

__all__ = ["check_combinations"]


def check_combinations(cfg: Any) -> None:
    """Refuse combinations of ``cfg``'s sections that cannot run together."""
    backend = cfg.env_runtime.backend
    if cfg.device != "cpu" and backend != "batched":
        raise ConfigError(
            f"device = {cfg.device!r} needs env.backend = batched (the pettingzoo backend"
            " steps on the CPU); use device=cpu with env.backend=pettingzoo"
        )
    if cfg.network.arch == "set" and cfg.env.observation != "relative":
        raise ConfigError(
            "network.arch = 'set' needs env.observation = 'relative' (the token layout a "
            f"set network splits), got env.observation = {cfg.env.observation!r}"
        )
    if cfg.optim.action_l2_levels is not None and (
        cfg.env.action_base != "greedy" or backend != "batched"
    ):
        raise ConfigError(
            "optim.action_l2_levels needs env.action_base = 'greedy' and env.backend ="
            f" 'batched', got {cfg.env.action_base!r} and {backend!r}"
        )
    if cfg.seed == cfg.eval.scenario_seed:
        raise ConfigError(
            f"eval.scenario_seed = {cfg.eval.scenario_seed} must differ from"
            f" seed = {cfg.seed}: the held-out layouts would be drawn from the training"
            " stream's generator"
        )
