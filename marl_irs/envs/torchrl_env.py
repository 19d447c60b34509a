"""TorchRL front-end: :class:`IRSUAVBatchedEnv`, ``B`` environments of one
:class:`marl_irs.sim.Simulator` as an ``EnvBase`` with ``batch_size=[B]``.

Keys (``B`` environments, ``U`` agents, ``M`` trains) are those that
``PettingZooWrapper(IRSUAVParallelEnv(...), categorical_actions=False, use_mask=False)``
produces, so one training script runs on either; the group sub-tensordict has
``batch_size=(B, U)``:

=======================================  ================  =========================================
key                                      shape             meaning
=======================================  ================  =========================================
``("uav", "action")``                    ``[B, U, 3]``     ``(dx, dy, dz)``, bounded ``[-1, 1]``
``("uav", "observation")``               ``[B, U, D]``     :meth:`Simulator.obs_layout`
``("uav", "reward")``                    ``[B, U, 1]``     the shared reward, per agent
``("uav", "done" | "terminated" |        ``[B, U, 1]``     per agent (all equal)
"truncated")``
``"done"``, ``"terminated"``,            ``[B, 1]``        per environment
``"truncated"``
``("uav", "info", "rates")``             ``[B, U, M]``     train rates ``R_m`` (bit/s)
``("uav", "info", "min_rate")``          ``[B, U]``        ``R̄(k)`` (bit/s)
``("uav", "info", "elements_per_train")``  ``[B, U, M]``   the agent's elements serving each train
``"state"``                              ``[B, S]``        global state (centralised critics;
                                                           the wrapper's ``return_state=True``)
``"min_rate"``, ``"rates"``              ``[B, 1]``,       root copies of the infos, for collectors
                                         ``[B, M]``
=======================================  ================  =========================================

Episodes end at the horizon (``truncated``) or earlier (``terminated``, the ``paper`` reward);
TorchRL does not reset by itself: ``step_and_maybe_reset`` (collectors) and ``rollout`` reset the
environments that are done. An environment that terminated before the horizon may be stepped
along with the others (its outputs are then meaningless, as TorchRL's partial steps allow), but
stepping one that reached the horizon without resetting it raises a ``RuntimeError``: no
environment runs past its horizon.

Partial resets: ``_reset`` honours ``"_reset"`` (``[B, 1]``) and ``("uav", "_reset")``
(``[B, U, 1]``); only those environments get new scenarios (sampled in one batched call).
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from marl_irs.config import EnvConfig, build_config, check_number
from marl_irs.envs.keys import GROUP, agent_names
from marl_irs.sim import Simulator, StepOutput

__all__ = ["IRSUAVBatchedEnv"]


class IRSUAVBatchedEnv(EnvBase):
    """``num_envs`` UAV-IRS environments stepped together (TorchRL ``EnvBase``).

    Args:
        num_envs: ``B`` (alias ``batch_size``, an int or a 1-tuple).
        n_uav, n_train, config, **overrides: the scenario, as for
            :class:`marl_irs.envs.IRSUAVParallelEnv` (``assignment`` defaults to ``fast``).
        device: of the simulator and all tensors.
        seed: initial seed. ``set_seed(s)`` reseeds and resets (as ``PettingZooWrapper`` does),
            so ``set_seed(s); reset()`` gives the same episode as on the wrapped ParallelEnv.
        dtype: simulator float type (observations, rewards and infos are float32 at the output).
    """

    _batch_locked = True

    def __init__(
        self,
        num_envs: int | None = None,
        n_uav: int | None = None,
        n_train: int | None = None,
        config: EnvConfig | dict | None = None,
        *,
        device: torch.device | str = "cpu",
        seed: int | None = None,
        dtype: torch.dtype = torch.float32,
        batch_size: int | tuple[int, ...] | torch.Size | None = None,
        record_paths: bool = False,
        **overrides: Any,
    ) -> None:
        if batch_size is not None:
            bs = tuple(batch_size) if not isinstance(batch_size, int) else (batch_size,)
            if len(bs) != 1:
                raise ValueError(f"batch_size must be one-dimensional, got {bs}")
            if num_envs is not None and num_envs != bs[0]:
                raise ValueError(f"num_envs = {num_envs} and batch_size = {bs} disagree")
            num_envs = bs[0]
        num_envs = 1 if num_envs is None else check_number("num_envs", num_envs, lo=1, integer=True)
        cfg = build_config(config, n_uav=n_uav, n_train=n_train, **overrides)
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.cfg = cfg
        self.sim = Simulator(
            cfg, num_envs, device=device, dtype=dtype, seed=seed, record_paths=record_paths
        )
        self.n_agents = cfg.n_uav
        #: TorchRL's multi-agent convention: group -> its agents (``PettingZooWrapper``'s map)
        self.group_map = {GROUP: agent_names(cfg.n_uav)}
        self.horizon = cfg.horizon
        self._make_specs()

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        b, u, m = self.batch_size[0], self.n_agents, self.cfg.n_train
        dev = self.device
        f32 = torch.float32

        def unb(*shape: int) -> Unbounded:
            return Unbounded(shape=(b, *shape), dtype=f32, device=dev)

        def flag(*shape: int) -> Categorical:
            return Categorical(n=2, shape=(b, *shape), dtype=torch.bool, device=dev)

        self.action_spec = Composite(
            {
                GROUP: Composite(
                    {"action": Bounded(-1.0, 1.0, shape=(b, u, 3), dtype=f32, device=dev)},
                    shape=(b, u),
                )
            },
            shape=(b,),
        )
        info = Composite(
            {"rates": unb(u, m), "min_rate": unb(u), "elements_per_train": unb(u, m)}, shape=(b, u)
        )
        self.observation_spec = Composite(
            {
                GROUP: Composite(
                    {"observation": unb(u, self.sim.obs_dim), "info": info}, shape=(b, u)
                ),
                "state": unb(self.sim.state_dim),
                "min_rate": unb(1),
                "rates": unb(m),
            },
            shape=(b,),
        )
        self.reward_spec = Composite(
            {GROUP: Composite({"reward": unb(u, 1)}, shape=(b, u))}, shape=(b,)
        )
        self.done_spec = Composite(
            {
                "done": flag(1),
                "terminated": flag(1),
                "truncated": flag(1),
                GROUP: Composite(
                    {"done": flag(u, 1), "terminated": flag(u, 1), "truncated": flag(u, 1)},
                    shape=(b, u),
                ),
            },
            shape=(b,),
        )

    # ------------------------------------------------------------------ helpers
    def _observations(self, obs: torch.Tensor) -> dict[str, torch.Tensor]:
        sim = self.sim
        b, u = self.batch_size[0], self.n_agents
        f32 = torch.float32
        rates = sim.rates_bps.to(f32)
        min_rate = sim.min_rate_bps.to(f32)
        # per-agent copies are materialised (not stride-0 views) so consumers may write in place
        info = TensorDict(
            {
                "rates": rates.unsqueeze(1).expand(b, u, rates.shape[-1]).contiguous(),
                "min_rate": min_rate.unsqueeze(1).expand(b, u).contiguous(),
                "elements_per_train": sim.elements_per_train().to(f32),
            },
            batch_size=(b, u),
            device=self.device,
        )
        return {
            "obs": obs.to(f32),
            "info": info,
            "state": sim.global_state().to(f32),
            "min_rate": min_rate.unsqueeze(-1),
            "rates": rates,
        }

    def _output(
        self,
        obs: torch.Tensor,
        reward: torch.Tensor | None,
        terminated: torch.Tensor,
        truncated: torch.Tensor,
    ) -> TensorDict:
        b, u = self.batch_size[0], self.n_agents
        o = self._observations(obs)
        done = terminated | truncated
        group = {
            "observation": o["obs"],
            "info": o["info"],
            "done": done.view(b, 1, 1).expand(b, u, 1).contiguous(),
            "terminated": terminated.view(b, 1, 1).expand(b, u, 1).contiguous(),
            "truncated": truncated.view(b, 1, 1).expand(b, u, 1).contiguous(),
        }
        if reward is not None:
            group["reward"] = reward.to(torch.float32).view(b, 1, 1).expand(b, u, 1).contiguous()
        return TensorDict(
            {
                GROUP: TensorDict(group, batch_size=(b, u), device=self.device),
                "state": o["state"],
                "min_rate": o["min_rate"],
                "rates": o["rates"],
                "done": done.view(b, 1),
                "terminated": terminated.view(b, 1),
                "truncated": truncated.view(b, 1),
            },
            batch_size=(b,),
            device=self.device,
        )

    # ------------------------------------------------------------------ EnvBase API
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        mask = None
        if tensordict is not None:
            r = tensordict.get("_reset", None)
            rg = tensordict.get((GROUP, "_reset"), None)
            if r is not None:
                mask = r.reshape(self.batch_size[0], -1).any(-1)
            if rg is not None:
                g = rg.reshape(self.batch_size[0], -1).any(-1)
                mask = g if mask is None else mask | g
        obs = self.sim.reset(mask=mask)
        done = self.sim.done
        return self._output(obs, None, done.clone(), torch.zeros_like(done))

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get((GROUP, "action"))
        past = self.sim.t >= self.horizon
        if bool(past.any()):
            self._past_horizon(past)
        out: StepOutput = self.sim.step(action)
        self.last_step = out
        return self._output(out.obs, out.reward, out.terminated, out.truncated)

    def _past_horizon(self, past: torch.Tensor) -> None:
        envs = past.nonzero().flatten().tolist()
        shown = envs[:8] + (["..."] if len(envs) > 8 else [])
        raise RuntimeError(
            f"step() on {len(envs)} environment(s) {shown} that reached the horizon "
            f"({self.horizon} slots) and were truncated: reset them first (reset() with "
            '"_reset" for those, or step_and_maybe_reset / rollout, which do it)'
        )

    def _set_seed(self, seed: int | None) -> None:
        # like PettingZooWrapper (which calls ``env.reset(seed=seed)``): reseed and reset, so
        # ``set_seed(s); reset()`` yields the same episodes on both front-ends; the simulator
        # refuses a seed that is not a non-negative integer
        if seed is not None:
            self.sim.reset(seed=seed)
