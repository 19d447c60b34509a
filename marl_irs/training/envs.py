"""Training environments: the batched TorchRL env (default) or the wrapped PettingZoo env.

Both give the same keys (group :data:`marl_irs.envs.GROUP`: observation, action, reward, done,
terminated, truncated), so the training loop does not care which one it runs on.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.envs import (
    Compose,
    EnvBase,
    RewardScaling,
    SerialEnv,
    Transform,
    TransformedEnv,
)

from marl_irs.config import ConfigError
from marl_irs.envs import GROUP
from marl_irs.sim import Simulator
from marl_irs.training.config import TrainConfig
from marl_irs.training.imitation import LookaheadTarget


def _pettingzoo_env(cfg: TrainConfig, seed: int) -> EnvBase:
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper

    from marl_irs.envs import IRSUAVParallelEnv

    return PettingZooWrapper(
        IRSUAVParallelEnv(config=cfg.env, seed=seed),
        categorical_actions=False,
        use_mask=False,
        seed=seed,
    )


def resolve_device(name: str) -> torch.device:
    """The torch device of ``TrainConfig.device`` (``auto``: cuda where available); a CUDA
    device that is not there is a :class:`~marl_irs.config.ConfigError` naming ``device``."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    dev = torch.device(name)
    if dev.type == "cuda":
        n = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if (dev.index or 0) >= n:
            raise ConfigError(
                f"device = {name!r}: this machine has {n} CUDA device(s); use device=cpu or auto"
            )
    return dev


def make_env(cfg: TrainConfig, seed: int, device: torch.device | str = "cpu") -> EnvBase:
    """The training env of ``cfg.env_runtime.backend`` with ``num_envs`` environments, seeded;
    the batched one on ``device``; with ``optim.action_l2_levels`` its data also hold the
    penalty's target (:class:`~marl_irs.training.imitation.LookaheadTarget`), with
    ``optim.reward_scale != 1`` its rewards are scaled (``RewardScaling``)."""
    num_envs = cfg.env_runtime.num_envs
    if cfg.env_runtime.backend == "batched":
        from marl_irs.envs import IRSUAVBatchedEnv

        env = IRSUAVBatchedEnv(num_envs=num_envs, config=cfg.env, seed=seed, device=device)
    elif num_envs == 1:
        env = _pettingzoo_env(cfg, seed)
    else:
        env = SerialEnv(num_envs, lambda: _pettingzoo_env(cfg, seed))
    env.set_seed(seed)
    transforms: list[Transform] = []
    if cfg.optim.action_l2_levels is not None:  # batched only (TrainConfig checks it)
        transforms.append(LookaheadTarget(env.sim, cfg.optim.action_l2_levels))
    if cfg.optim.reward_scale != 1.0:
        scale = cfg.optim.reward_scale
        transforms.append(RewardScaling(loc=0.0, scale=scale, in_keys=[(GROUP, "reward")]))
    if transforms:
        env = TransformedEnv(env, Compose(*transforms))
    return env


def observation_dim(env: EnvBase) -> int:
    """Per-agent observation size of the ``(GROUP, "observation")`` entry."""
    return int(env.observation_spec[GROUP, "observation"].shape[-1])


def simulators(env: EnvBase) -> list[Simulator]:
    """The simulators inside a :func:`make_env` env, in worker order.

    Reads the public ``sim`` attribute: :class:`~marl_irs.envs.IRSUAVBatchedEnv` has it,
    ``PettingZooWrapper`` forwards it to the wrapped :class:`~marl_irs.envs.IRSUAVParallelEnv`,
    and a started ``SerialEnv`` forwards it to its workers, returning one per worker.
    """
    base = env.base_env if isinstance(env, TransformedEnv) else env
    if isinstance(base, SerialEnv) and base.is_closed:
        base.start()
    sims = base.sim
    sims = list(sims) if isinstance(sims, (list, tuple)) else [sims]
    if not all(isinstance(s, Simulator) for s in sims):
        raise TypeError(f"cannot find the simulators inside {type(env).__name__}")
    return sims


def env_rng_state(env: EnvBase) -> list[torch.Tensor]:
    """The random-number states of every simulator inside ``env`` (for checkpoints)."""
    return [s.generator.get_state() for s in simulators(env)]


def set_env_rng_state(env: EnvBase, states: list[torch.Tensor]) -> None:
    """Restore the states :func:`env_rng_state` returned (resume)."""
    sims = simulators(env)
    if len(sims) != len(states):
        raise ValueError(
            f"checkpoint holds {len(states)} env RNG states, this env has {len(sims)} simulators"
        )
    for s, st in zip(sims, states):
        s.generator.set_state(st)


def min_rate_of(data: TensorDictBase) -> torch.Tensor:
    """R̄(k) (bit/s) of collected transitions, from either backend's keys."""
    nxt = data.get("next")
    if "min_rate" in nxt.keys():
        return nxt.get("min_rate")
    return nxt.get((GROUP, "info", "min_rate"))
