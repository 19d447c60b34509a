"""Training environments: the batched TorchRL env (default) or the wrapped PettingZoo env.

Both give the same keys (group ``"uav"``: observation, action, reward, done, terminated,
truncated), so ``train/sac.py`` does not care which one it runs on.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase, RewardScaling, SerialEnv, TransformedEnv

from marl_irs.training.config import TrainConfig


def _pettingzoo_env(cfg: TrainConfig, seed: int) -> EnvBase:
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper

    from marl_irs.envs import IRSUAVParallelEnv

    return PettingZooWrapper(
        IRSUAVParallelEnv(config=cfg.env, seed=seed), categorical_actions=False, use_mask=False, seed=seed
    )


def make_env(cfg: TrainConfig, seed: int) -> EnvBase:
    """The training env of ``cfg.backend`` with ``cfg.num_envs`` environments, seeded."""
    if cfg.backend == "batched":
        from marl_irs.envs import IRSUAVBatchedEnv

        env = IRSUAVBatchedEnv(num_envs=cfg.num_envs, config=cfg.env, seed=seed)
    elif cfg.num_envs == 1:
        env = _pettingzoo_env(cfg, seed)
    else:
        env = SerialEnv(cfg.num_envs, lambda: _pettingzoo_env(cfg, seed))
    env.set_seed(seed)
    if cfg.optim.reward_scale != 1.0:
        env = TransformedEnv(env, RewardScaling(loc=0.0, scale=cfg.optim.reward_scale, in_keys=[("uav", "reward")]))
    return env


def observation_dim(env: EnvBase) -> int:
    """Per-agent observation size of the ``("uav", "observation")`` entry."""
    return int(env.observation_spec["uav", "observation"].shape[-1])


def _simulators(env: EnvBase) -> list:
    if isinstance(env, TransformedEnv):
        return _simulators(env.base_env)
    if hasattr(env, "sim"):
        return [env.sim]
    if isinstance(env, SerialEnv):
        env.start()
        return [s for e in env._envs for s in _simulators(e)]
    base = getattr(env, "_env", None)  # PettingZooWrapper -> IRSUAVParallelEnv
    if base is not None and hasattr(base, "sim"):
        return [base.sim]
    raise TypeError(f"cannot find the simulator inside {type(env).__name__}")


def env_rng_state(env: EnvBase) -> list[torch.Tensor]:
    """The random-number states of every simulator inside ``env`` (for checkpoints)."""
    return [s.generator.get_state() for s in _simulators(env)]


def set_env_rng_state(env: EnvBase, states: list[torch.Tensor]) -> None:
    sims = _simulators(env)
    if len(sims) != len(states):
        raise ValueError(f"checkpoint holds {len(states)} env RNG states, this env has {len(sims)} simulators")
    for s, st in zip(sims, states):
        s.generator.set_state(st)


def min_rate_of(data: TensorDictBase) -> torch.Tensor:
    """R̄(k) (bit/s) of collected transitions, from either backend's keys."""
    nxt = data.get("next")
    if "min_rate" in nxt.keys():
        return nxt.get("min_rate")
    return nxt.get(("uav", "info", "min_rate"))
