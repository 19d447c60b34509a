"""The grid DP oracle and the fixed-altitude baselines: DP over the grid of
:mod:`marl_irs.controllers.grid` with the known train schedule.

* :class:`OracleController` -- the grid optimum (no bound over continuous paths: greedy and
  the refined paths of :mod:`marl_irs.controllers.reference` beat it): dynamic programming
  over a 3-D grid of positions with the known train schedule (:func:`plan_oracle`); for
  several UAVs, coordinate ascent (one UAV's DP at a time, the others' trajectories fixed).
* :class:`FixedAltitudeController` -- the paper's fixed-altitude baselines (fig. 10): climb
  or descend to the altitude at full speed, then the horizontal path that maximises
  ``sum_k R̄(k)`` over a grid at that altitude (the oracle's DP in 2-D).

It is optimal over trajectories on the grid; a finer grid can only raise it. Cost per UAV and
round: one channel call and one batched assignment of ``C`` instances per slot (``C`` = 41 x
26 x 7 = 7,462 cells in the paper case, i.e. 40 x 7,462 weight matrices of 100 x 4), plus
``O(K C n_moves)`` for the DP; see docs/results_env.md for the measured time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch
from torch import Tensor

from marl_irs.config import EnvConfig
from marl_irs.controllers.base import Controller
from marl_irs.controllers.grid import Grid, dp_max_path, make_grid, reachable
from marl_irs.geometry import pairwise_distance
from marl_irs.sim import Simulator, slot_rates

__all__ = [
    "FixedAltitudeController",
    "OracleController",
    "OraclePlan",
    "future_trains",
    "plan_oracle",
]


@dataclass
class OraclePlan:
    """The oracle's trajectory for one environment.

    Attributes:
        positions: ``[K+1, U, 3]`` UAV positions at slots ``t0 .. t0+K``.
        min_rate: ``[K]`` predicted ``R̄(k)`` (bit/s) of slots ``t0+1 ..``.
        value: the DP objective ``sum_k R̄(k)`` (bit/s), minus ``scale * separation_penalty``
            per violating pair and slot for several UAVs in ``penalty`` mode.
        t0: the slot the plan starts at; episode: the simulator's episode id.
        rounds: coordinate-ascent rounds run.
        history: the objective after the initial trajectory and after each UAV's DP.
    """

    positions: Tensor
    min_rate: Tensor
    value: float
    t0: int
    episode: int
    rounds: int = 1
    history: list = field(default_factory=list)


def future_trains(sim: Simulator, b: int, k_n: int) -> Tensor:
    """Train positions ``[K, M, 3]`` of env ``b`` at the next ``K`` slots, advanced exactly as
    :meth:`Simulator.step` does (one ``advanced(dt)`` per slot)."""
    tr = sim.trains
    out = []
    for _ in range(k_n):
        tr = tr.advanced(sim.cfg.dt_s)
        out.append(tr.s_m)
    s_m = torch.stack(out)  # [K, B, M]
    pos_m, _ = sim.train_positions(s_m)
    return pos_m[:, b]


def _slot_table(
    sim: Simulator,
    b: int,
    u: int,
    points_m: Tensor,
    others_m: Tensor,
    trains_m: Tensor,
    mask: Tensor,
    method: str,
    chunk: int,
) -> tuple[Tensor, Tensor]:
    """Per slot and cell ``R̄`` with UAV ``u`` at the cell and the others at
    ``others_m [K, U, 3]`` (only where ``mask [K, C]``; ``-inf`` elsewhere), and the
    separation violations. Returns ``(min_rate [K, C], violations [K, C])``."""
    cfg = sim.cfg
    k_n, c_n = mask.shape
    pts_m = points_m.to(sim.dtype)
    rbar_bps = torch.full((k_n, c_n), -math.inf, dtype=torch.float64)
    viol = torch.zeros(k_n, c_n, dtype=torch.long)
    bs_m = sim.bs[b]
    # (slot, cell) pairs in one flat list, evaluated in chunks of ``chunk`` instances
    ks, cs = mask.nonzero(as_tuple=True)
    for lo in range(0, ks.numel(), chunk):
        k, c = ks[lo : lo + chunk], cs[lo : lo + chunk]
        n = k.numel()
        uavs_m = others_m[k].clone()  # [n, U, 3]
        uavs_m[:, u] = pts_m[c]
        rates_bps, _ = slot_rates(
            cfg, bs_m.expand(n, 3), uavs_m, trains_m[k], method=method, seed=0
        )
        rbar_bps[k, c] = rates_bps.amin(-1).double().cpu()
        if sim.n_uav > 1:
            close = pairwise_distance(uavs_m) < cfg.uav.min_separation_m
            viol[k, c] = (close.sum((-1, -2)) // 2).cpu()
    return rbar_bps, viol


def _transit_and_grid(
    cfg: EnvConfig, start_m: Tensor, altitude_m: float | None, grid_kw: dict, k_n: int
) -> tuple[list[Tensor], Grid]:
    """One UAV's straight vertical transit to ``altitude_m`` (at most ``k_n`` slots at full
    speed; none without a fixed altitude) and the grid it then moves on."""
    if altitude_m is None:
        return [], make_grid(cfg, start_m, **grid_kw)
    reach_m = cfg.uav.v_max_mps * cfg.dt_s
    target_m = min(max(float(altitude_m), cfg.uav.l_min_m), cfg.uav.l_max_m)
    x_m, y_m, z_m = float(start_m[0]), float(start_m[1]), float(start_m[2])
    transit = []
    while abs(z_m - target_m) > 1e-9 and len(transit) < k_n:
        z_m = z_m + max(-reach_m, min(reach_m, target_m - z_m))
        transit.append(torch.tensor([x_m, y_m, z_m], dtype=torch.float64))
    anchor_m = torch.tensor([x_m, y_m, target_m], dtype=torch.float64)
    return transit, make_grid(cfg, anchor_m, **{**grid_kw, "z_levels": (target_m,)})


def plan_oracle(
    sim: Simulator,
    env_index: int = 0,
    *,
    grid_kw: dict | None = None,
    method: str | None = None,
    rounds: int = 3,
    altitude_m: float | None = None,
    chunk: int = 4096,
    init_m: Tensor | None = None,
) -> OraclePlan:
    """Plan environment ``env_index`` of ``sim`` from its current slot to the horizon.

    Args:
        grid_kw: :func:`make_grid` options (``xy_step_m``, ``z_step_m``, ``z_levels``,
            ``margin_m``).
        method: assignment method of the per-cell R̄ (default the simulator's; ``exact`` is
            solved cell by cell and is slow).
        rounds: coordinate-ascent rounds for several UAVs (stops early without improvement).
        altitude_m: fixed-altitude variant: each UAV first climbs/descends to ``altitude_m`` at
            full speed (straight), then moves on the grid at that altitude only.
        init_m: the initial joint trajectory ``[K+1, U, 3]`` of the ascent (row 0: the current
            positions; each step within ``v_max dt`` and the band) instead of hovering at the
            start; a UAV's DP path replaces its row only if it raises the objective. Not
            with ``altitude_m``.
    """
    cfg = sim.cfg
    b = int(env_index)
    method = method or cfg.assignment
    t0 = int(sim.t[b])
    k_n = sim.horizon - t0
    u_n = sim.n_uav
    start_m = sim.uav[b].double()  # [U, 3]
    if k_n <= 0:
        no_slots = torch.zeros(0, dtype=torch.float64)
        return OraclePlan(start_m.unsqueeze(0), no_slots, 0.0, t0, int(sim.episode[b]))
    trains_m = future_trains(sim, b, k_n)
    bs_m = sim.bs[b].expand(k_n, 3)
    penalty_bps = float(sim.scale_bps[b]) * cfg.uav.separation_penalty
    sep_mode = cfg.uav.separation if u_n > 1 else "none"
    grid_kw = dict(grid_kw or {})

    # transit (fixed altitude: the vertical climb/descent) and the grid of each UAV
    transits, grids = zip(
        *(_transit_and_grid(cfg, start_m[u], altitude_m, grid_kw, k_n) for u in range(u_n))
    )

    # initial joint trajectory: transit, then hover where the transit ends (or init_m)
    traj_m = torch.empty(k_n + 1, u_n, 3, dtype=torch.float64)
    traj_m[0] = start_m
    for u in range(u_n):
        pts_m = transits[u] + [grids[u].points[grids[u].start]] * (k_n - len(transits[u]))
        traj_m[1:, u] = torch.stack(pts_m[:k_n])
    if init_m is not None:
        if altitude_m is not None:
            raise ValueError("init_m cannot be combined with altitude_m")
        if tuple(init_m.shape) != (k_n + 1, u_n, 3):
            raise ValueError(f"init_m has shape {list(init_m.shape)}, must be {[k_n + 1, u_n, 3]}")
        traj_m[1:] = init_m[1:].double().cpu()

    def evaluate(tr_m: Tensor) -> tuple[float, Tensor]:
        rates_bps, _ = slot_rates(
            cfg, bs_m, tr_m[1:].to(sim.dtype), trains_m, method=method, seed=0
        )
        rbar_bps = rates_bps.amin(-1).double()
        value = float(rbar_bps.sum())
        if sep_mode == "penalty":
            v = (pairwise_distance(tr_m[1:]) < cfg.uav.min_separation_m).sum((-1, -2)) // 2
            value -= penalty_bps * float(v.sum())
        return value, rbar_bps

    best_value, best_rbar_bps = evaluate(traj_m)
    history = [best_value]
    n_rounds = 0
    for _ in range(max(1, rounds) if u_n > 1 else 1):
        n_rounds += 1
        improved = False
        for u in range(u_n):
            g, transit = grids[u], transits[u]
            kp = len(transit)
            if kp >= k_n:
                continue
            mask = reachable(g, k_n - kp)
            others_m = traj_m[kp + 1 :].to(sim.dtype)
            # slots kp+1 .. K; the grid's start cell is the position at slot kp
            table, viol = _slot_table(
                sim, b, u, g.points, others_m, trains_m[kp:], mask, method, chunk
            )
            if sep_mode == "penalty":
                table = table - penalty_bps * viol.double()
            elif sep_mode == "hard":
                table = table.masked_fill(viol > 0, -math.inf)
            value, cells = dp_max_path(table, g.neighbours, g.start)
            if not math.isfinite(value):
                continue
            cand_m = traj_m.clone()
            if kp:
                cand_m[1 : kp + 1, u] = torch.stack(transit)
            cand_m[kp + 1 :, u] = g.points[cells]
            cand_value, cand_rbar_bps = evaluate(cand_m)
            if cand_value > best_value + 1e-12 * max(1.0, abs(best_value)):
                traj_m, best_value, best_rbar_bps = cand_m, cand_value, cand_rbar_bps
                improved = True
            history.append(best_value)
        if not improved:
            break
    episode = int(sim.episode[b])
    return OraclePlan(traj_m, best_rbar_bps, best_value, t0, episode, n_rounds, history)


class OracleController(Controller):
    """Follows :func:`plan_oracle`'s trajectory (replanned for every new episode).

    Keyword arguments go to :func:`plan_oracle` (``grid_kw``, ``method``, ``rounds``)."""

    name = "oracle"

    def __init__(self, **plan_kw) -> None:
        self.plan_kw = plan_kw
        self.plans: dict[int, OraclePlan] = {}

    def plan(self, sim: Simulator, b: int) -> OraclePlan:
        """Env ``b``'s plan, replanned when its episode changed or it went back in time."""
        plan = self.plans.get(b)
        if plan is None or plan.episode != int(sim.episode[b]) or int(sim.t[b]) < plan.t0:
            plan = plan_oracle(sim, b, **self.plan_kw)
            self.plans[b] = plan
        return plan

    def act(self, sim: Simulator) -> Tensor:
        if getattr(self, "_sim", None) is not sim:  # another simulator: its own plans
            self.plans, self._sim = {}, sim
        step_m = sim.cfg.uav.v_max_mps * sim.cfg.dt_s
        out = torch.zeros(sim.batch_size, sim.n_uav, 3, dtype=sim.dtype, device=sim.device)
        for b in range(sim.batch_size):
            plan = self.plan(sim, b)
            k = int(sim.t[b]) - plan.t0 + 1
            if k >= plan.positions.shape[0]:
                continue
            target_m = plan.positions[k].to(sim.dtype)
            out[b] = (target_m - sim.uav[b]) / step_m
        return out


class FixedAltitudeController(OracleController):
    """The paper's fixed-altitude baseline: climb/descend to ``altitude_m`` at full speed, then
    the horizontal path maximising ``sum_k R̄(k)`` on the oracle's grid at that altitude."""

    name = "fixed_altitude"

    def __init__(self, altitude_m: float = 100.0, **plan_kw) -> None:
        super().__init__(altitude_m=altitude_m, **plan_kw)
        self.altitude_m = altitude_m
