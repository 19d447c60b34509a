"""Actions relative to the greedy lookahead (``EnvConfig.action_base = "greedy"``).

A residual action space in the sense of residual policy learning (Silver et al. 2018,
"Residual Policy Learning"; Johannink et al. 2019, "Residual Reinforcement Learning for Robot
Control"): before every slot the simulator computes the greedy lookahead's move ``g [B, U, 3]``
(:func:`marl_irs.sim.greedy_moves` with the ``fast`` assignment, as the greedy controller
and the greedy reward scale do: the one-step best of ``{-1, 0, 1}^3`` under the known train
schedule), appends it to every agent's observation and moves each UAV by

    ``clip(g + RESIDUAL_GAIN * a, -1, 1)``  (then scaled and norm-clipped as any action, C6)

for the agent's action ``a`` in ``[-1, 1]^3`` (``EnvConfig.residual_power`` ``p > 1`` uses
``sign(a) |a|^p`` instead of ``a``: finer corrections near greedy). ``a = 0`` flies greedy;
with the gain 2 every move in ``[-1, 1]^3`` is reachable from every ``g``. The policy learns
where greedy's one-slot horizon is wrong (anticipating the trains, sharing them between UAVs)
and keeps greedy's precision elsewhere. Controllers that choose moves themselves (greedy,
static, the reference) are unaffected: their moves are mapped back by :func:`residual_for`
(exact inverse on ``[-1, 1]^3``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import Tensor

from marl_irs.sim.lookahead import greedy_moves

__all__ = ["RESIDUAL_GAIN", "base_moves", "compose", "residual_for", "with_base"]

#: the residual's scale: ``g + 2 a`` reaches all of ``[-1, 1]^3`` from any ``g``
RESIDUAL_GAIN = 2.0


def base_moves(
    cfg, bs_m: Tensor, uav_m: Tensor, tpos_m: Tensor, scale_bps: Tensor
) -> tuple[Tensor, Tensor]:
    """The greedy move ``g [B, U, 3]`` of UAVs at ``uav_m`` for the next slot (the trains at
    ``tpos_m [B, M, 3]``, their positions then: ``Simulator.next_train_positions``) and the
    values every observation ends with:
    ``g``, and with ``cfg.base_scores`` the ``L^3`` candidates' scores ``s`` relative to the
    best one ``s*``, ``max(-1, (s - s*) / max(|s*|, 0.01))`` (0: as good as ``g``; -1: worse
    by the whole best score or more), ``[B, U, 3 (+ L^3)]``. ``L = cfg.base_levels`` values
    per axis (3: greedy's 27 moves; 5: a finer base of 125)."""
    g, _, score = greedy_moves(
        cfg, bs_m, uav_m, tpos_m, scale_bps, method="fast", levels=cfg.base_levels, scores=True
    )
    if not cfg.base_scores:
        return g, g
    best = score.amax(-1, keepdim=True)
    rel = ((score - best) / best.abs().clamp_min(0.01)).clamp_min(-1.0)
    return g, torch.cat([g, rel.to(g.dtype)], -1)


def compose(base: Tensor, action: Tensor, power: float = 1.0) -> Tensor:
    """The move ``clip(base + RESIDUAL_GAIN * sign(a) |a|^power, -1, 1)`` of residual actions
    ``a`` (NaN counts as 0, values clipped to ``[-1, 1]`` first, as
    :func:`~marl_irs.geometry.move_uavs` does with moves). ``power > 1`` makes small actions
    finer corrections (``power = 3``: ``a = 0.1`` moves ``0.002 v_max dt`` off greedy) and
    keeps every move reachable."""
    a = torch.nan_to_num(action.to(base.dtype), nan=0.0).clamp(-1.0, 1.0)
    if power != 1.0:
        a = a.sign() * a.abs().pow(power)
    return (base + RESIDUAL_GAIN * a).clamp(-1.0, 1.0)


def residual_for(base: Tensor, move: Tensor, power: float = 1.0) -> Tensor:
    """The residual action whose :func:`compose` with ``base`` is ``move`` (clipped to
    ``[-1, 1]^3``, NaN as 0): ``sign(d) |d|^(1/power)`` of ``d = (move - base) /
    RESIDUAL_GAIN``."""
    m = torch.nan_to_num(move.to(base.dtype), nan=0.0).clamp(-1.0, 1.0)
    d = (m - base) / RESIDUAL_GAIN
    if power != 1.0:
        d = d.sign() * d.abs().pow(1.0 / power)
    return d


def with_base(obs: Any, base: Tensor | None) -> Any:
    """The observation ``obs [B, U, D]`` (a tensor, or a numpy array on the one-environment
    path) with the base's values ``base [B, U, E]`` appended (:func:`base_moves`; ``None``:
    ``obs`` unchanged)."""
    if base is None:
        return obs
    if isinstance(obs, np.ndarray):
        return np.concatenate([obs, base.numpy().astype(obs.dtype)], axis=-1)
    return torch.cat([obs, base.to(obs.dtype)], dim=-1)
