"""The baseline controllers: static (SU), random and greedy one-step lookahead.

* :class:`RandomController` -- the random policy (uniform actions, its own seed).
* :class:`StaticController` -- the paper's SU: hover midway between the BS and the (first)
  track at 100 m (flies there first if it starts elsewhere, as in random layouts).
* :class:`GreedyController` -- one-step lookahead: the move (27 directions at full speed,
  including hovering) that maximises the next slot's reward.
"""

from __future__ import annotations

import itertools
import math

import torch
from torch import Tensor

from marl_irs.controllers.base import Controller
from marl_irs.geometry import move_uavs, pairwise_distance
from marl_irs.scenario import su_start_m
from marl_irs.sim import Simulator, slot_rates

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
def _directions(dtype: torch.dtype, device) -> Tensor:
    """27 actions ``{-1, 0, 1}^3`` (hover first)."""
    d = [(0, 0, 0)] + [v for v in itertools.product((-1, 0, 1), repeat=3) if v != (0, 0, 0)]
    return torch.tensor(d, dtype=dtype, device=device)


class GreedyController(Controller):
    """One-step lookahead: per UAV (in index order, the previous UAVs' choices fixed, the later
    ones hovering), the action among ``{-1, 0, 1}^3`` (norm-clipped to ``v_max dt``) that
    maximises the next slot's reward ``R̄(k+1)/scale - penalties`` under the known schedule,
    with the simulator's assignment method. Ties go to hovering / the first candidate."""

    name = "greedy"

    def __init__(self, method: str | None = None) -> None:
        self.method = method

    def act(self, sim: Simulator) -> Tensor:
        cfg, ucfg = sim.cfg, sim.cfg.uav
        cand = _directions(sim.dtype, sim.device)  # [A, 3]
        a_n = cand.shape[0]
        b, u = sim.batch_size, sim.n_uav
        s_next_m = sim.trains.advanced(cfg.dt_s).s_m
        tpos_m, _ = sim.train_positions(s_next_m)  # [B, M, 3]
        bs_m = sim.bs.unsqueeze(1).expand(b, a_n, 3)
        tpos_m = tpos_m.unsqueeze(1).expand(b, a_n, *tpos_m.shape[1:])
        chosen = torch.zeros(b, u, 3, dtype=sim.dtype, device=sim.device)
        method = self.method or cfg.assignment
        for k in range(u):
            act = chosen.unsqueeze(1).expand(b, a_n, u, 3).clone()
            act[:, :, k] = cand
            new_m, _, left = move_uavs(
                sim.uav.unsqueeze(1), act, ucfg.v_max_mps, cfg.dt_s, ucfg.l_min_m, ucfg.l_max_m
            )
            rates_bps, _ = slot_rates(cfg, bs_m, new_m, tpos_m, method=method, seed=0)
            score = rates_bps.amin(-1) / sim.scale_bps.unsqueeze(1) - ucfg.band_penalty * left.sum(
                -1
            )
            if u > 1 and ucfg.separation != "none":
                viol = (pairwise_distance(new_m) < ucfg.min_separation_m).sum((-1, -2)) // 2
                if ucfg.separation == "penalty":
                    score = score - ucfg.separation_penalty * viol
                else:
                    score = torch.where(viol > 0, torch.full_like(score, -math.inf), score)
            best = score.argmax(-1)  # [B]
            chosen[:, k] = cand[best]
        return chosen
