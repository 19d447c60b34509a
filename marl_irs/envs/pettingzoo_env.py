"""PettingZoo ``ParallelEnv`` front-end: the :class:`marl_irs.sim.Simulator` with ``B = 1``.

Agents ``uav_0 .. uav_{U-1}`` act simultaneously with ``(dx, dy, dz)`` in ``[-1, 1]^3`` and
share one (cooperative) reward. Observations are float32 vectors (layout:
:meth:`marl_irs.sim.Simulator.obs_layout`), ``state()`` is the global state for centralised
critics. Every agent's ``infos`` hold the per-train rates ``"rates"`` ``[M]`` and
``"min_rate"`` ``R̄(k)`` (bit/s, float32) and ``"elements_per_train"`` ``[M]`` (how many of
that UAV's elements serve each train). When the episode ends (termination or truncation)
``agents`` is emptied, and ``step`` raises until ``reset``. Input is checked as PettingZoo's own
environments do: ``step`` takes a dict with one action (3 real numbers) for every agent, and
names the missing or unknown agent or the bad action; seeds are non-negative integers.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from pettingzoo import AECEnv, ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec

from marl_irs.config import EnvConfig, build_config
from marl_irs.envs.keys import agent_names
from marl_irs.sim import Simulator

__all__ = ["IRSUAVParallelEnv", "env", "parallel_env", "raw_env"]


class IRSUAVParallelEnv(ParallelEnv):
    """UAV-IRS relaying to high-speed trains as a PettingZoo ``ParallelEnv``.

    Args:
        n_uav, n_train: shortcuts for the config fields (``None``: keep the base config's).
        config: base :class:`EnvConfig` (``None`` = the paper's case, 1 UAV and 4 trains).
        render_mode: ``None``, ``"rgb_array"`` (``render()`` returns ``[H, W, 3]`` uint8) or
            ``"human"`` (draws into a matplotlib window).
        seed: initial seed of the simulator (``reset(seed=...)`` reseeds).
        executor: how the simulator runs a slot (:class:`marl_irs.sim.Simulator`): ``"auto"``
            (the numpy single-environment executor, :mod:`marl_irs.sim_np`) or ``"torch"``.
        **overrides: any other :class:`EnvConfig` field, nested ones as dicts
            (``uav={"v_max_mps": 30}``).
    """

    metadata = {
        "render_modes": ["rgb_array", "human"],
        "name": "irs_uav_v0",
        "render_fps": 4,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        n_uav: int | None = None,
        n_train: int | None = None,
        config: EnvConfig | dict | None = None,
        render_mode: str | None = None,
        seed: int | None = None,
        executor: str = "auto",
        **overrides: Any,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode = {render_mode!r} is not allowed: choose one of "
                f"{self.metadata['render_modes']} or None"
            )
        self.cfg = build_config(config, n_uav=n_uav, n_train=n_train, **overrides)
        self.render_mode = render_mode
        self.sim = Simulator(self.cfg, 1, seed=seed, record_paths=True, executor=executor)
        self.possible_agents = agent_names(self.cfg.n_uav)
        self.agents = list(self.possible_agents)
        self._obs_spaces = {
            a: spaces.Box(-np.inf, np.inf, (self.sim.obs_dim,), np.float32)
            for a in self.possible_agents
        }
        self._act_spaces = {
            a: spaces.Box(-1.0, 1.0, (3,), np.float32) for a in self.possible_agents
        }
        self.state_space = spaces.Box(-np.inf, np.inf, (self.sim.state_dim,), np.float32)
        self._agent_set = frozenset(self.possible_agents)
        self._act_shape = (3,) if self.cfg.n_uav == 1 else (self.cfg.n_uav, 3)
        self._figure = None
        self.last_step = None

    # ------------------------------------------------------------------ spaces
    def observation_space(self, agent: str) -> spaces.Box:
        return self._obs_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self._act_spaces[agent]

    # ------------------------------------------------------------------ API
    def _infos(self) -> dict[str, dict[str, np.ndarray]]:
        sim = self.sim
        rates = sim.rates_bps.numpy()[0].astype(np.float32)
        min_rate = np.float32(sim.min_rate_bps.numpy()[0])
        split = sim.elements_per_train_np().astype(np.float32)
        return {
            a: {"rates": rates.copy(), "min_rate": min_rate, "elements_per_train": split[i]}
            for i, a in enumerate(self.possible_agents)
        }

    def _obs(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        arr = obs.astype(np.float32, copy=False)
        return {a: arr[i] for i, a in enumerate(self.possible_agents)}

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        """Start an episode. ``options={"scenario": Scenario}`` replays given initial conditions.

        ``seed``: ``None`` or a non-negative integer (numpy integers too; ``1.5``, ``True`` and
        ``-1`` are refused with a :class:`marl_irs.config.ConfigError`, a ``ValueError``).
        """
        if options is not None and not isinstance(options, dict):
            raise TypeError(f"options must be a dict or None, got {type(options).__name__}")
        scenario = (options or {}).get("scenario")
        obs = self.sim.reset(seed=seed, scenario=scenario)
        self.agents = list(self.possible_agents)
        self.last_step = None
        if self.render_mode == "human":
            self.render()
        return self._obs(obs[0].numpy()), self._infos()

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """One slot with ``actions = {agent: (dx, dy, dz)}`` for every agent in ``agents``.

        Raises:
            RuntimeError: the episode has ended (``agents`` is empty): call :meth:`reset`.
            TypeError: ``actions`` is not a dict.
            ValueError: an agent is missing or unknown, or an action is not 3 real numbers.
        """
        if not self.agents:
            raise RuntimeError(
                "step() after the end of the episode (agents is empty): call reset() first"
            )
        try:
            keys = actions.keys()
        except AttributeError:
            raise TypeError(
                f"actions must be a dict {{agent: action}} over {self.possible_agents}, "
                f"got {type(actions).__name__}"
            ) from None
        if keys != self._agent_set:
            self._bad_agents(keys)
        if len(self.possible_agents) == 1:
            act = np.asarray(actions[self.possible_agents[0]])
        else:
            try:
                act = np.stack([np.asarray(actions[a]) for a in self.possible_agents])
            except ValueError:  # actions of different shapes
                act = None
        if act is None or act.dtype.kind not in "biuf" or act.shape != self._act_shape:
            self._bad_action(actions)
        act = act.astype(np.float32, copy=False).reshape(-1, 3)
        out = self.sim.step_arrays(act)
        self.last_step = out
        agents = self.agents
        obs = self._obs(out.obs)
        r = float(out.reward)
        term = bool(out.terminated)
        trunc = bool(out.truncated)
        infos = self._infos()
        rewards = dict.fromkeys(agents, r)
        terms = dict.fromkeys(agents, term)
        truncs = dict.fromkeys(agents, trunc)
        if term or trunc:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terms, truncs, infos

    def _bad_agents(self, keys: Any) -> None:
        """Raise the error for an action dict whose agents are not those of the episode."""
        have, want = set(keys), self._agent_set
        missing = [a for a in self.possible_agents if a not in have]
        unknown = sorted(map(repr, have - want))
        parts = [f"no action for agent(s) {missing}"] if missing else []
        parts += [f"unknown agent(s) {', '.join(unknown)}"] if unknown else []
        raise ValueError(f"actions: {'; '.join(parts)}: agents are {self.possible_agents}")

    def _bad_action(self, actions: dict[str, Any]) -> None:
        """Raise the error naming the first agent whose action is not 3 real numbers."""
        for a in self.possible_agents:
            try:
                v = np.asarray(actions[a])
                ok = v.dtype.kind in "biuf" and v.shape == (3,)
            except (TypeError, ValueError):
                ok = False
            if not ok:
                raise ValueError(
                    f"actions[{a!r}] = {actions[a]!r}: must be 3 real numbers, shape (3,) "
                    f"(the action space {self._act_spaces[a]})"
                )
        raise ValueError("actions: not one array of 3 real numbers per agent")  # unreachable

    def state(self) -> np.ndarray:
        return self.sim.global_state()[0].to(torch.float32).numpy()

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            return None
        from marl_irs.envs.render import render_frame, show_frame

        frame = render_frame(self.sim, 0)
        if self.render_mode == "rgb_array":
            return frame
        self._figure = show_frame(frame, self._figure, pause_s=1.0 / self.metadata["render_fps"])
        return None

    def close(self) -> None:
        if self._figure is not None:
            import matplotlib.pyplot as plt

            plt.close(self._figure)
            self._figure = None


# ----------------------------------------------------------------------------------------
# PettingZoo's module-level factories (the convention of its own environments)
# ----------------------------------------------------------------------------------------
def parallel_env(**kwargs: Any) -> IRSUAVParallelEnv:
    """The ParallelEnv: ``IRSUAVParallelEnv(**kwargs)``."""
    return IRSUAVParallelEnv(**kwargs)


def raw_env(**kwargs: Any) -> AECEnv:
    """The AEC version (agents act in turn; the slot advances when all have acted):
    :func:`pettingzoo.utils.conversions.parallel_to_aec` of :func:`parallel_env`."""
    return parallel_to_aec(parallel_env(**kwargs))


def env(**kwargs: Any) -> AECEnv:
    """The AEC environment, as PettingZoo's ``env()`` factories give it
    (``parallel_to_aec`` already enforces the call order)."""
    return raw_env(**kwargs)
