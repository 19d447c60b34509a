"""The one-step lookahead (greedy) move, written once for the greedy controller and for the
greedy reward scale (``reward_scale_of = "greedy"``).

Per UAV, in index order (the previous UAVs' choices fixed, the later ones hovering), the move
among ``{-1, 0, 1}^3`` (norm-clipped to ``v_max dt``, 27 candidates, hover first; ``levels =
L`` odd > 3: ``L`` evenly spaced values of ``[-1, 1]`` per axis, ``L^3`` candidates) that
maximises the next slot's reward ``R̄(k+1) / scale - penalties`` under the known train
schedule (eq. 13's R̄ with the band and separation penalties of :mod:`marl_irs.sim.rules`).
Ties go to hovering / the first candidate.
"""

from __future__ import annotations

import itertools
import math

import torch
from torch import Tensor

from marl_irs.config import EnvConfig
from marl_irs.geometry import move_uavs, pairwise_distance
from marl_irs.scenario import Scenario
from marl_irs.sim.slot import slot_rates

__all__ = ["check_levels", "greedy_directions", "greedy_mean_rate", "greedy_moves"]


def check_levels(levels: int) -> int:
    """``levels`` if it is a move set's values per axis (an odd integer >= 3), else a
    ``ValueError`` naming the allowed values."""
    if isinstance(levels, bool) or not isinstance(levels, int) or levels < 3 or levels % 2 == 0:
        raise ValueError(f"levels = {levels!r}: an odd integer >= 3 (3: {{-1, 0, 1}} per axis)")
    return levels


def greedy_directions(dtype: torch.dtype, device: torch.device | str, levels: int = 3) -> Tensor:
    """The candidate actions ``[L^3, 3]``, hovering first: ``{-1, 0, 1}^3`` (``levels = 3``, 27)
    or ``levels`` (odd, >= 3) evenly spaced values of ``[-1, 1]`` per axis."""
    half = check_levels(levels) // 2
    axis = [k / half for k in range(-half, half + 1)]
    d = [(0.0, 0.0, 0.0)] + [v for v in itertools.product(axis, repeat=3) if any(v)]
    return torch.tensor(d, dtype=dtype, device=device)


def greedy_moves(
    cfg: EnvConfig,
    bs_m: Tensor,
    uav_m: Tensor,
    tpos_next_m: Tensor,
    scale_bps: Tensor,
    method: str | None = None,
    levels: int = 3,
    scores: bool = False,
) -> tuple[Tensor, ...]:
    """The greedy actions ``[B, U, 3]`` (module docstring) of UAVs at ``uav_m [B, U, 3]``
    (metres) with the base stations ``bs_m [B, 3]``, the trains' next-slot positions
    ``tpos_next_m [B, M, 3]`` and reward scales ``scale_bps [B]``; and the next slot's train
    rates ``[B, M]`` (bit/s) of the chosen moves. ``method``: the assignment (default
    ``cfg.assignment``; CP-SAT stages run with seed 0); ``levels``: the candidates per axis
    (:func:`greedy_directions`). ``scores``: also every candidate's score ``[B, U, A]`` (UAV
    ``k``'s with the UAVs before it at their chosen moves and those after it hovering)."""
    ucfg = cfg.uav
    cand = greedy_directions(uav_m.dtype, uav_m.device, levels)  # [A, 3]
    a_n = cand.shape[0]
    b, u = uav_m.shape[0], uav_m.shape[1]
    # candidates flattened into the batch ([B * A, ...]): the batched slot's fast paths take
    # one batch dimension (sim.slot.fast_product_slot), ~3x faster than [B, A] broadcasts
    bs = bs_m.unsqueeze(1).expand(b, a_n, 3).reshape(b * a_n, 3)
    tpos = tpos_next_m.unsqueeze(1).expand(b, a_n, *tpos_next_m.shape[1:])
    tpos = tpos.reshape(b * a_n, *tpos_next_m.shape[1:])
    chosen = torch.zeros(b, u, 3, dtype=uav_m.dtype, device=uav_m.device)
    method = method or cfg.assignment
    rows = torch.arange(b, device=uav_m.device)
    rates_next = None
    all_scores = torch.empty(b, u, a_n, dtype=uav_m.dtype, device=uav_m.device)
    for k in range(u):
        act = chosen.unsqueeze(1).expand(b, a_n, u, 3).clone()
        act[:, :, k] = cand
        new_m, _, left = move_uavs(
            uav_m.unsqueeze(1), act, ucfg.v_max_mps, cfg.dt_s, ucfg.l_min_m, ucfg.l_max_m
        )
        flat_m = new_m.reshape(b * a_n, u, 3)
        rates_bps = slot_rates(cfg, bs, flat_m, tpos, method=method, seed=0)[0].reshape(b, a_n, -1)
        score = rates_bps.amin(-1) / scale_bps.unsqueeze(1) - ucfg.band_penalty * left.sum(-1)
        if u > 1 and ucfg.separation != "none":
            viol = (pairwise_distance(new_m) < ucfg.min_separation_m).sum((-1, -2)) // 2
            if ucfg.separation == "penalty":
                score = score - ucfg.separation_penalty * viol
            else:
                score = torch.where(viol > 0, torch.full_like(score, -math.inf), score)
        all_scores[:, k] = score
        best = score.argmax(-1)  # [B]
        chosen[:, k] = cand[best]
        rates_next = rates_bps[rows, best]
    assert rates_next is not None  # u >= 1
    return (chosen, rates_next, all_scores) if scores else (chosen, rates_next)


def greedy_mean_rate(
    cfg: EnvConfig, sc: Scenario, scale_bps: Tensor, floor: float = 1e-12
) -> Tensor:
    """``[B]``: the mean ``R̄(k)``, ``k = 1..horizon``, of the greedy UAVs (:func:`greedy_moves`,
    ``fast`` assignment, scores divided by ``scale_bps [B]``) flown from the scenario's start
    ``sc.uav_start_m`` while its trains run their schedule; floored at ``floor * bandwidth``."""
    b, h = sc.bs_m.shape[0], cfg.horizon
    tr = sc.trains
    uav = sc.uav_start_m
    ucfg = cfg.uav
    total = torch.zeros(b, dtype=torch.float64, device=sc.bs_m.device)
    for k in range(1, h + 1):
        tpos, _ = tr.advanced(k * cfg.dt_s).positions()
        act, rates = greedy_moves(cfg, sc.bs_m, uav, tpos, scale_bps, method="fast")
        uav, _, _ = move_uavs(uav, act, ucfg.v_max_mps, cfg.dt_s, ucfg.l_min_m, ucfg.l_max_m)
        total += rates.amin(-1).double()
    return (total / h).clamp_min(floor * cfg.channel.bandwidth_hz)
