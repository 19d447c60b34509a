"""The baseline controllers: static (SU), random and greedy one-step lookahead.

* :class:`RandomController` -- the random policy (uniform actions, its own seed).
* :class:`StaticController` -- the paper's SU: hover midway between the BS and the (first)
  track at 100 m (flies there first if it starts elsewhere, as in random layouts).
* :class:`GreedyController` -- one-step lookahead: the move (27 directions at full speed,
  including hovering) that maximises the next slot's reward.
"""

from __future__ import annotations

import torch
from torch import Tensor

from marl_irs.controllers.base import Controller
from marl_irs.scenario import su_start_m
from marl_irs.sim import Simulator, greedy_moves
from marl_irs.sim.lookahead import check_levels

__all__ = ["GreedyController", "RandomController", "StaticController", "su_positions"]


# ----------------------------------------------------------------------------------------
# static (SU)
# ----------------------------------------------------------------------------------------
def su_positions(sim: Simulator, altitude_m: float = 100.0) -> Tensor:
    """The SU positions ``[B, U, 3]``: midway between each env's BS and the nearest point of its
    first track, at ``altitude_m`` (clamped to the band), UAVs spread along x by
    ``max(2 min_separation, 20 m)`` (:func:`marl_irs.scenario.su_start_m`)."""
    return su_start_m(sim.cfg, sim.bs, sim.trains.vertices[:, 0], altitude_m)


class StaticController(Controller):
    """The paper's SU: hover at :func:`su_positions` (fly there at full speed first)."""

    name = "static"

    def __init__(self, altitude_m: float = 100.0) -> None:
        self.altitude_m = altitude_m

    def act(self, sim: Simulator) -> Tensor:
        step_m = sim.cfg.uav.v_max_mps * sim.cfg.dt_s
        delta_m = su_positions(sim, self.altitude_m) - sim.uav
        dist_m = torch.linalg.vector_norm(delta_m, dim=-1, keepdim=True)
        scale = torch.where(
            dist_m > step_m, step_m / dist_m.clamp_min(1e-12), torch.ones_like(dist_m)
        )
        a = delta_m * scale / step_m
        return torch.where(dist_m < 1e-6, torch.zeros_like(a), a)


# ----------------------------------------------------------------------------------------
# random policy
# ----------------------------------------------------------------------------------------
class RandomController(Controller):
    """The random policy: actions uniform in ``[-1, 1]^3`` per UAV and slot, from its own seed."""

    name = "random"

    def __init__(self, seed: int = 0) -> None:
        self.generator = torch.Generator().manual_seed(int(seed))

    def act(self, sim: Simulator) -> Tensor:
        shape = (sim.batch_size, sim.n_uav, 3)
        a = torch.rand(shape, generator=self.generator, dtype=torch.float64) * 2 - 1
        return a.to(device=sim.device, dtype=sim.dtype)


# ----------------------------------------------------------------------------------------
# greedy one-step lookahead
# ----------------------------------------------------------------------------------------
class GreedyController(Controller):
    """One-step lookahead (:func:`marl_irs.sim.greedy_moves`): per UAV (in index order, the
    previous UAVs' choices fixed, the later ones hovering), the action among ``{-1, 0, 1}^3``
    (norm-clipped to ``v_max dt``) that maximises the next slot's reward
    ``R̄(k+1)/scale - penalties`` under the known schedule, with the simulator's assignment
    method (``method`` overrides it). Ties go to hovering / the first candidate. ``levels``
    (odd, > 3): a finer move set, ``levels`` values of ``[-1, 1]`` per axis
    (:func:`marl_irs.sim.lookahead.greedy_directions`; 5: ``{-1, -0.5, 0, 0.5, 1}^3``). The
    greedy controller of the baselines, the residual base and the reward scale is
    ``levels = 3``."""

    name = "greedy"

    def __init__(self, method: str | None = None, levels: int = 3) -> None:
        self.method = method
        self.levels = check_levels(levels)

    def act(self, sim: Simulator) -> Tensor:
        tpos_m = sim.next_train_positions()  # [B, M, 3]
        return greedy_moves(
            sim.cfg, sim.bs, sim.uav, tpos_m, sim.scale_bps, self.method, self.levels
        )[0]
