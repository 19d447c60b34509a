"""The controller interface: ``act(sim) -> [B, U, 3]``, callable on every front-end.

A controller maps the state of a :class:`marl_irs.sim.Simulator` to UAV actions ``[B, U, 3]``;
call it with the simulator, an :class:`~marl_irs.envs.IRSUAVParallelEnv` or an
:class:`~marl_irs.envs.IRSUAVBatchedEnv` (``controller(env)``, through :func:`sim_of`).
:class:`ControllerPolicy` makes a controller a TorchRL policy.
"""

from __future__ import annotations

import torch
from torch import Tensor

from marl_irs.sim import Simulator

__all__ = ["Controller", "ControllerPolicy", "sim_of"]


def sim_of(obj) -> Simulator:
    """The :class:`~marl_irs.sim.Simulator` of ``obj``: itself, or an environment's ``.sim``."""
    if isinstance(obj, Simulator):
        return obj
    sim = getattr(obj, "sim", None)
    if isinstance(sim, Simulator):
        return sim
    raise TypeError(f"expected a Simulator or an environment with a .sim, got {type(obj).__name__}")


class Controller:
    """Base class: ``act(sim) -> [B, U, 3]``; ``controller(sim_or_env)`` does the same."""

    name = "controller"
    #: ``act`` returns moves (the default), mapped to the simulator's action space
    #: (:meth:`~marl_irs.sim.Simulator.action_for`: residuals with ``action_base = "greedy"``);
    #: ``False``: ``act`` already returns actions of that space (a learned policy)
    chooses_moves = True

    def act(self, sim: Simulator) -> Tensor:  # pragma: no cover - interface
        raise NotImplementedError

    def __call__(self, target) -> Tensor:
        sim = sim_of(target)
        action = self.act(sim)
        return sim.action_for(action) if self.chooses_moves else action


class ControllerPolicy:
    """A controller as a TorchRL policy for :class:`~marl_irs.envs.IRSUAVBatchedEnv`
    (writes ``("uav", "action")``): ``env.rollout(H, ControllerPolicy(ctrl, env))``."""

    def __init__(self, controller: Controller, env) -> None:
        self.controller = controller
        self.env = env

    def __call__(self, tensordict):
        tensordict.set(("uav", "action"), self.controller(self.env).to(torch.float32))
        return tensordict
