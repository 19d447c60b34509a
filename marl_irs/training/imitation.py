"""The finer lookahead's move as the action penalty's target (``optim.action_l2_levels``).

With residual actions (``env.action_base = "greedy"``, :mod:`marl_irs.sim.residual`) the
penalty ``optim.action_l2 = β`` adds ``β · mean ||tanh(loc) - r*||^2`` to the actor loss.
By default ``r* = 0``: the penalty keeps the policy at greedy's move (over ``{-1, 0, 1}^3``)
unless the critics prefer another. With ``action_l2_levels = L`` the target ``r*`` is the
residual, over that same greedy base, of the one-step lookahead's move over ``L`` values per
axis (``L^3`` candidates, :func:`marl_irs.sim.greedy_moves`): a finer planner whose move the
actor learns to produce from the observation alone, as in DQfD / TD3+BC-style regularisation
towards a demonstrator (Hester et al. 2018; Fujimoto & Gu 2021), here a planner evaluated on
every visited state. The policy flies without it: only the training env computes ``r*``
(:class:`LookaheadTarget`), evaluation and the policy's observation are unchanged.

Why: the 27-move greedy's gap to the reference is mostly its coarse move set (5 values per
axis: 1.022x greedy at 2 x 4, docs/results_generalise.md), a gain the critics alone do not
resolve (~2 % of a slot's reward).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torch import Tensor
from torchrl.data import Bounded, Composite
from torchrl.envs import Transform

from marl_irs.envs import GROUP
from marl_irs.sim import Simulator, greedy_moves
from marl_irs.sim.residual import residual_for

__all__ = ["TARGET_KEY", "LookaheadTarget", "lookahead_target"]

#: where the target residual ``[B, U, 3]`` goes in the env's (and the replay buffer's) data
TARGET_KEY = (GROUP, "action_target")


def lookahead_target(sim: Simulator, levels: int) -> Tensor:
    """``[B, U, 3]``: the residual action (over ``sim.base_action``, the greedy move) that flies
    each UAV of ``sim`` to the one-step lookahead's move over ``levels`` values per axis for
    the next slot, planned as the base is (the ``fast`` assignment, the known train schedule,
    ``sim.scale_bps``, UAVs in index order)."""
    if sim.base_action is None:
        raise ValueError("lookahead_target needs env.action_base = 'greedy' (a residual action)")
    cfg = sim.cfg
    move, _ = greedy_moves(
        cfg,
        sim.bs,
        sim.uav,
        sim.next_train_positions(),
        sim.scale_bps,
        method="fast",
        levels=levels,
    )
    return residual_for(sim.base_action, move, cfg.residual_power)


class LookaheadTarget(Transform):
    """Adds :data:`TARGET_KEY` (:func:`lookahead_target` of ``sim``, float32 in ``[-1, 1]``)
    to every reset and step output of the batched env that owns ``sim``."""

    def __init__(self, sim: Simulator, levels: int) -> None:
        super().__init__(in_keys=[], out_keys=[TARGET_KEY])
        self.sim = sim
        self.levels = int(levels)

    def _target(self, td: TensorDictBase) -> TensorDictBase:
        td.set(TARGET_KEY, lookahead_target(self.sim, self.levels).to(torch.float32))
        return td

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self._target(next_tensordict)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase):
        return self._target(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        group = observation_spec[GROUP]
        group["action_target"] = Bounded(
            -1.0, 1.0, shape=(*group.shape, 3), dtype=torch.float32, device=group.device
        )
        return observation_spec
