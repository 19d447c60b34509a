"""Baseline controllers and the oracle upper bound, usable on every front-end.

A controller maps the state of a :class:`marl_irs.sim.Simulator` to UAV actions
``[B, U, 3]``; call it with the simulator, an :class:`~marl_irs.envs.IRSUAVParallelEnv` or an
:class:`~marl_irs.envs.IRSUAVBatchedEnv` (``controller(env)``). :func:`rollout` runs one
episode through any of them and returns the per-slot ``R̄(k)``; :class:`ControllerPolicy`
makes a controller a TorchRL policy (``env.rollout(H, ControllerPolicy(ctrl, env))``).

* :class:`RandomController` -- the random policy (uniform actions, its own seed).
* :class:`StaticController` -- the paper's SU: hover midway between the BS and the (first)
  track at 100 m (flies there first if it starts elsewhere, as in random layouts).
* :class:`GreedyController` -- one-step lookahead: the move (27 directions at full speed,
  including hovering) that maximises the next slot's reward.
* :class:`FixedAltitudeController` -- the paper's fixed-altitude baselines (fig. 10): climb
  or descend to the altitude at full speed, then the horizontal path that maximises
  ``sum_k R̄(k)`` over a grid at that altitude (the oracle's DP in 2-D).
* :class:`OracleController` -- the upper bound: dynamic programming over a 3-D grid of
  positions with the known train schedule (:func:`plan_oracle`); for several UAVs,
  coordinate ascent (one UAV's DP at a time, the others' trajectories fixed).

Oracle resolution and cost (:func:`make_grid`): cells ``start + (i h, j h, l z)`` with
``h = xy_step_m`` (default ``v_max dt / 2`` = 27.5 m), ``z = z_step_m`` (default 50 m,
anchored at the start altitude so the paper's 100/200/300 m are levels) inside ``area_m``
(plus ``margin_m``) and the band; a move may go to any cell within ``v_max dt`` (C6; 13
horizontal moves and 2 vertical ones by default). It is optimal over trajectories on this
grid; a finer grid can only raise it. Cost per UAV and round: one channel call and one batched
assignment of ``C`` instances per slot (``C`` = 41 x 26 x 7 = 7,462 cells in the paper case,
i.e. 40 x 7,462 weight matrices of 100 x 4), plus ``O(K C n_moves)`` for the DP; see
docs/results_env.md for the measured time.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import torch
from torch import Tensor

from marl_irs.config import EnvConfig
from marl_irs.geometry import move_uavs, pairwise_distance
from marl_irs.sim import Simulator, slot_rates

__all__ = [
    "Controller",
    "ControllerPolicy",
    "FixedAltitudeController",
    "GreedyController",
    "Grid",
    "OracleController",
    "OraclePlan",
    "RandomController",
    "RolloutResult",
    "StaticController",
    "make_grid",
    "plan_oracle",
    "rollout",
    "su_positions",
]


def _sim_of(obj) -> Simulator:
    if isinstance(obj, Simulator):
        return obj
    sim = getattr(obj, "sim", None)
    if isinstance(sim, Simulator):
        return sim
    raise TypeError(f"expected a Simulator or an environment with a .sim, got {type(obj).__name__}")


class Controller:
    """Base class: ``act(sim) -> [B, U, 3]``; ``controller(sim_or_env)`` does the same."""

    name = "controller"

    def act(self, sim: Simulator) -> Tensor:  # pragma: no cover - interface
        raise NotImplementedError

    def __call__(self, target) -> Tensor:
        return self.act(_sim_of(target))


# ----------------------------------------------------------------------------------------
# static (SU)
# ----------------------------------------------------------------------------------------
def su_positions(sim: Simulator, altitude_m: float = 100.0) -> Tensor:
    """The SU positions ``[B, U, 3]``: midway between each env's BS and the nearest point of its
    first track, at ``altitude_m`` (clamped to the band), UAVs spread along x by
    ``max(2 min_separation, 20 m)`` (as :func:`marl_irs.scenario.default_uav_start`)."""
    cfg = sim.cfg
    verts = sim.trains.vertices[:, 0]  # [B, P, 3]
    a, b = verts[:, :-1], verts[:, 1:]
    d = b - a
    q = sim.bs.unsqueeze(1)
    t = (((q - a) * d).sum(-1) / (d * d).sum(-1).clamp_min(1e-12)).clamp(0.0, 1.0)
    foot = a + t.unsqueeze(-1) * d
    dist = torch.linalg.vector_norm((foot - q)[..., :2], dim=-1)
    near = foot.gather(1, dist.argmin(-1)[:, None, None].expand(-1, 1, 3)).squeeze(1)  # [B, 3]
    mid = 0.5 * (sim.bs[:, :2] + near[:, :2])
    z = min(max(altitude_m, cfg.uav.l_min_m), cfg.uav.l_max_m)
    gap = max(2.0 * cfg.uav.min_separation_m, 20.0)
    xs = (torch.arange(cfg.n_uav, dtype=sim.dtype, device=sim.device) - (cfg.n_uav - 1) / 2.0) * gap
    out = torch.empty(sim.batch_size, cfg.n_uav, 3, dtype=sim.dtype, device=sim.device)
    out[..., 0] = mid[:, None, 0] + xs
    out[..., 1] = mid[:, None, 1]
    out[..., 2] = z
    return out


class StaticController(Controller):
    """The paper's SU: hover at :func:`su_positions` (fly there at full speed first)."""

    name = "static"

    def __init__(self, altitude_m: float = 100.0) -> None:
        self.altitude_m = altitude_m

    def act(self, sim: Simulator) -> Tensor:
        step = sim.cfg.uav.v_max_mps * sim.cfg.dt_s
        target = su_positions(sim, self.altitude_m)
        d = target - sim.uav
        n = torch.linalg.vector_norm(d, dim=-1, keepdim=True)
        scale = torch.where(n > step, step / n.clamp_min(1e-12), torch.ones_like(n))
        a = d * scale / step
        return torch.where(n < 1e-6, torch.zeros_like(a), a)


# ----------------------------------------------------------------------------------------
# random policy
# ----------------------------------------------------------------------------------------
class RandomController(Controller):
    """The random policy: actions uniform in ``[-1, 1]^3`` per UAV and slot, from its own seed."""

    name = "random"

    def __init__(self, seed: int = 0) -> None:
        self.generator = torch.Generator().manual_seed(int(seed))

    def act(self, sim: Simulator) -> Tensor:
        a = torch.rand(sim.batch_size, sim.n_uav, 3, generator=self.generator, dtype=torch.float64) * 2 - 1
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
        s_next = sim.trains.advanced(cfg.dt_s).s_m
        tpos, _ = sim.train_positions(s_next)  # [B, M, 3]
        chosen = torch.zeros(b, u, 3, dtype=sim.dtype, device=sim.device)
        method = self.method or cfg.assignment
        for k in range(u):
            act = chosen.unsqueeze(1).expand(b, a_n, u, 3).clone()
            act[:, :, k] = cand
            new, _, left = move_uavs(sim.uav.unsqueeze(1), act, ucfg.v_max_mps, cfg.dt_s, ucfg.l_min_m, ucfg.l_max_m)
            rates, _ = slot_rates(
                cfg, sim.bs.unsqueeze(1).expand(b, a_n, 3), new, tpos.unsqueeze(1).expand(b, a_n, *tpos.shape[1:]),
                method=method, seed=0,
            )
            score = rates.amin(-1) / sim.scale.unsqueeze(1) - ucfg.band_penalty * left.sum(-1)
            if u > 1 and ucfg.separation != "none":
                viol = (pairwise_distance(new) < ucfg.min_separation_m).sum((-1, -2)) // 2
                if ucfg.separation == "penalty":
                    score = score - ucfg.separation_penalty * viol
                else:
                    score = torch.where(viol > 0, torch.full_like(score, -math.inf), score)
            best = score.argmax(-1)  # [B]
            chosen[:, k] = cand[best]
        return chosen


# ----------------------------------------------------------------------------------------
# the oracle: dynamic programming over a grid
# ----------------------------------------------------------------------------------------
@dataclass
class Grid:
    """A regular grid of UAV positions and the moves between them.

    Attributes:
        points: ``[C, 3]`` float64 cell positions.
        neighbours: ``[C, n_moves]`` long, the cells reachable in one slot (``-1``: off-grid).
        start: index of the start cell.
        shape: cells along x, y, z.
        xy_step_m, z_step_m: spacing.
    """

    points: Tensor
    neighbours: Tensor
    start: int
    shape: tuple[int, int, int]
    xy_step_m: float
    z_step_m: float


def make_grid(
    cfg: EnvConfig,
    start_m: Tensor,
    *,
    xy_step_m: float | None = None,
    z_step_m: float | None = 50.0,
    z_levels: tuple[float, ...] | None = None,
    margin_m: float = 0.0,
) -> Grid:
    """The oracle's grid anchored at ``start_m`` (``[3]``, a cell).

    x, y: ``start + i * xy_step_m`` inside ``area_m`` widened by ``margin_m`` (and always the
    start); z: ``start_z + l * z_step_m`` inside the band, or only ``z_levels`` (then the start
    altitude must be one of them). Moves: every cell offset of norm ``<= v_max dt``.
    """
    start = [float(v) for v in start_m.reshape(3).tolist()]
    reach = cfg.uav.v_max_mps * cfg.dt_s
    h = reach / 2.0 if xy_step_m is None else float(xy_step_m)
    if h <= 0:
        raise ValueError(f"xy_step_m = {h} must be > 0")
    x0, x1, y0, y1 = cfg.area_m
    x0, x1 = min(x0 - margin_m, start[0]), max(x1 + margin_m, start[0])
    y0, y1 = min(y0 - margin_m, start[1]), max(y1 + margin_m, start[1])
    eps = 1e-9
    ix = torch.arange(-math.floor((start[0] - x0) / h + eps), math.floor((x1 - start[0]) / h + eps) + 1)
    iy = torch.arange(-math.floor((start[1] - y0) / h + eps), math.floor((y1 - start[1]) / h + eps) + 1)
    lo, hi = cfg.uav.l_min_m, cfg.uav.l_max_m
    if z_levels is not None:
        zs = sorted(float(z) for z in z_levels)
        if not any(abs(z - start[2]) < 1e-6 for z in zs):
            raise ValueError(f"start altitude {start[2]} is not one of z_levels {zs}")
        zstep = (zs[1] - zs[0]) if len(zs) > 1 else math.inf
        if len(zs) > 1 and any(abs((zs[i + 1] - zs[i]) - zstep) > 1e-6 for i in range(len(zs) - 1)):
            raise ValueError("z_levels must be evenly spaced")
        z_vals = torch.tensor(zs, dtype=torch.float64)
    else:
        zstep = float(z_step_m) if z_step_m is not None else math.inf
        if not math.isfinite(zstep):
            z_vals = torch.tensor([start[2]], dtype=torch.float64)
        else:
            il = torch.arange(-math.floor((start[2] - lo) / zstep + eps), math.floor((hi - start[2]) / zstep + eps) + 1)
            z_vals = start[2] + il.to(torch.float64) * zstep
    nx, ny, nz = len(ix), len(iy), len(z_vals)
    xs = start[0] + ix.to(torch.float64) * h
    ys = start[1] + iy.to(torch.float64) * h
    gx, gy, gz = torch.meshgrid(xs, ys, z_vals, indexing="ij")
    points = torch.stack([gx.reshape(-1), gy.reshape(-1), gz.reshape(-1)], -1)
    # moves: integer offsets within the reach (C6)
    r = int(math.floor(reach / h + eps))
    rz = int(math.floor(reach / zstep + eps)) if math.isfinite(zstep) else 0
    offs = [
        (di, dj, dl)
        for di in range(-r, r + 1) for dj in range(-r, r + 1) for dl in range(-rz, rz + 1)
        if (di * h) ** 2 + (dj * h) ** 2 + ((dl * zstep) ** 2 if dl else 0.0) <= reach * reach * (1 + 1e-9)
    ]
    off = torch.tensor(offs, dtype=torch.long)  # [n_moves, 3]
    ii, jj, ll = torch.meshgrid(torch.arange(nx), torch.arange(ny), torch.arange(nz), indexing="ij")
    cell = torch.stack([ii.reshape(-1), jj.reshape(-1), ll.reshape(-1)], -1)  # [C, 3]
    tgt = cell[:, None, :] + off[None]  # [C, n_moves, 3]
    dims = torch.tensor([nx, ny, nz])
    ok = ((tgt >= 0) & (tgt < dims)).all(-1)
    lin = (tgt[..., 0] * ny + tgt[..., 1]) * nz + tgt[..., 2]
    neighbours = torch.where(ok, lin, torch.full_like(lin, -1))
    i0 = int((ix == 0).nonzero()[0])
    j0 = int((iy == 0).nonzero()[0])
    l0 = int((z_vals - start[2]).abs().argmin())
    return Grid(points, neighbours, (i0 * ny + j0) * nz + l0, (nx, ny, nz), h, zstep)


def dp_max_path(rewards: Tensor, neighbours: Tensor, start: int) -> tuple[float, Tensor]:
    """Best path over slots ``1..K`` starting from cell ``start`` at slot 0.

    ``rewards [K, C]`` (``-inf`` = forbidden), ``neighbours [C, n_moves]`` (``-1`` = none).
    Maximises ``sum_k rewards[k-1, c_k]`` over paths with ``c_k`` a neighbour of ``c_{k-1}``.
    Returns ``(value, cells [K])``; backward recursion, ``O(K C n_moves)``.
    """
    k_n, c_n = rewards.shape
    nb = torch.where(neighbours < 0, torch.full_like(neighbours, c_n), neighbours)
    pad = torch.tensor([-math.inf], dtype=rewards.dtype)
    value = rewards[-1]
    choice = []
    for k in range(k_n - 2, -1, -1):
        cand = torch.cat([value, pad])[nb]  # [C, n_moves]
        best, arg = cand.max(-1)
        choice.append(arg)
        value = rewards[k] + best
    choice.reverse()  # choice[k]: move from the cell of slot k+1 to slot k+2
    cand = torch.cat([value, pad])[nb[start]]
    v0, a0 = cand.max(-1)
    cells = [int(nb[start, a0])]
    for k in range(k_n - 1):
        c = cells[-1]
        cells.append(int(nb[c, choice[k][c]]))
    return float(v0), torch.tensor(cells, dtype=torch.long)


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
    """

    positions: Tensor
    min_rate: Tensor
    value: float
    t0: int
    episode: int
    rounds: int = 1
    history: list = field(default_factory=list)


def _future_trains(sim: Simulator, b: int, k_n: int) -> Tensor:
    """Train positions ``[K, M, 3]`` of env ``b`` at the next ``K`` slots, advanced exactly as
    :meth:`Simulator.step` does (one ``advanced(dt)`` per slot)."""
    tr = sim.trains
    out = []
    for _ in range(k_n):
        tr = tr.advanced(sim.cfg.dt_s)
        out.append(tr.s_m)
    s = torch.stack(out)  # [K, B, M]
    pos, _ = sim.train_positions(s)
    return pos[:, b]


def reachable(grid: Grid, k_n: int) -> Tensor:
    """``[K, C]`` bool: cells reachable from the start cell in exactly ``k = 1..K`` slots
    (hovering is a move, so the sets grow with ``k``)."""
    c_n = grid.points.shape[0]
    nb = torch.where(grid.neighbours < 0, torch.full_like(grid.neighbours, c_n), grid.neighbours)
    r = torch.zeros(c_n + 1, dtype=torch.bool)
    r[grid.start] = True
    out = []
    for _ in range(k_n):
        r = torch.cat([r[nb].any(-1), torch.zeros(1, dtype=torch.bool)])
        out.append(r[:c_n])
    return torch.stack(out)


def _slot_table(
    sim: Simulator, b: int, u: int, points: Tensor, others: Tensor, trains: Tensor, mask: Tensor, method: str, chunk: int
) -> tuple[Tensor, Tensor]:
    """Per slot and cell ``R̄`` with UAV ``u`` at the cell and the others at ``others [K, U, 3]``
    (only where ``mask [K, C]``; ``-inf`` elsewhere), and the separation violations.
    Returns ``(min_rate [K, C], violations [K, C])``."""
    cfg = sim.cfg
    k_n, c_n = mask.shape
    pts = points.to(sim.dtype)
    rbar = torch.full((k_n, c_n), -math.inf, dtype=torch.float64)
    viol = torch.zeros(k_n, c_n, dtype=torch.long)
    bs = sim.bs[b]
    # (slot, cell) pairs in one flat list, evaluated in chunks of ``chunk`` instances
    ks, cs = mask.nonzero(as_tuple=True)
    for lo in range(0, ks.numel(), chunk):
        k, c = ks[lo : lo + chunk], cs[lo : lo + chunk]
        n = k.numel()
        uavs = others[k].clone()  # [n, U, 3]
        uavs[:, u] = pts[c]
        rates, _ = slot_rates(cfg, bs.expand(n, 3), uavs, trains[k], method=method, seed=0)
        rbar[k, c] = rates.amin(-1).double().cpu()
        if sim.n_uav > 1:
            viol[k, c] = ((pairwise_distance(uavs) < cfg.uav.min_separation_m).sum((-1, -2)) // 2).cpu()
    return rbar, viol


def plan_oracle(
    sim: Simulator,
    env_index: int = 0,
    *,
    grid_kw: dict | None = None,
    method: str | None = None,
    rounds: int = 3,
    altitude_m: float | None = None,
    chunk: int = 4096,
) -> OraclePlan:
    """Plan environment ``env_index`` of ``sim`` from its current slot to the horizon.

    Args:
        grid_kw: :func:`make_grid` options (``xy_step_m``, ``z_step_m``, ``z_levels``, ``margin_m``).
        method: assignment method of the per-cell R̄ (default the simulator's; ``exact`` is
            solved cell by cell and is slow).
        rounds: coordinate-ascent rounds for several UAVs (stops early without improvement).
        altitude_m: fixed-altitude variant: each UAV first climbs/descends to ``altitude_m`` at
            full speed (straight), then moves on the grid at that altitude only.
    """
    cfg = sim.cfg
    b = int(env_index)
    method = method or cfg.assignment
    t0 = int(sim.t[b])
    k_n = sim.horizon - t0
    u_n = sim.n_uav
    reach = cfg.uav.v_max_mps * cfg.dt_s
    start = sim.uav[b].double()  # [U, 3]
    if k_n <= 0:
        return OraclePlan(start.unsqueeze(0), torch.zeros(0, dtype=torch.float64), 0.0, t0, int(sim.episode[b]))
    trains = _future_trains(sim, b, k_n)
    scale = float(sim.scale[b])
    sep_mode = cfg.uav.separation if u_n > 1 else "none"
    grid_kw = dict(grid_kw or {})

    # prefix (fixed altitude: the vertical transit) and the grid of each UAV
    prefixes, grids = [], []
    for u in range(u_n):
        p0 = start[u]
        pre = []
        if altitude_m is not None:
            h = min(max(float(altitude_m), cfg.uav.l_min_m), cfg.uav.l_max_m)
            z = float(p0[2])
            while abs(z - h) > 1e-9 and len(pre) < k_n:
                z = z + max(-reach, min(reach, h - z))
                pre.append(torch.tensor([float(p0[0]), float(p0[1]), z], dtype=torch.float64))
            anchor = torch.tensor([float(p0[0]), float(p0[1]), h], dtype=torch.float64)
            g = make_grid(cfg, anchor, **{**grid_kw, "z_levels": (h,)})
        else:
            g = make_grid(cfg, p0, **grid_kw)
        prefixes.append(pre)
        grids.append(g)

    # initial joint trajectory: prefix, then hover where the prefix ends
    traj = torch.empty(k_n + 1, u_n, 3, dtype=torch.float64)
    traj[0] = start
    for u in range(u_n):
        pts = prefixes[u] + [grids[u].points[grids[u].start]] * (k_n - len(prefixes[u]))
        traj[1:, u] = torch.stack(pts[:k_n])

    def evaluate(tr: Tensor) -> tuple[float, Tensor]:
        rates, _ = slot_rates(cfg, sim.bs[b].expand(k_n, 3), tr[1:].to(sim.dtype), trains, method=method, seed=0)
        rbar = rates.amin(-1).double()
        val = float(rbar.sum())
        if sep_mode == "penalty":
            v = (pairwise_distance(tr[1:]) < cfg.uav.min_separation_m).sum((-1, -2)) // 2
            val -= scale * cfg.uav.separation_penalty * float(v.sum())
        return val, rbar

    best_val, best_rbar = evaluate(traj)
    history = [best_val]
    n_rounds = 0
    for _ in range(max(1, rounds) if u_n > 1 else 1):
        n_rounds += 1
        improved = False
        for u in range(u_n):
            g, pre = grids[u], prefixes[u]
            kp = len(pre)
            if kp >= k_n:
                continue
            mask = reachable(g, k_n - kp)
            rbar, viol = _slot_table(sim, b, u, g.points, traj[kp + 1 :].to(sim.dtype), trains[kp:], mask, method, chunk)
            table = rbar  # slots kp+1 .. K; the grid's start cell is the position at slot kp
            if sep_mode == "penalty":
                table = table - scale * cfg.uav.separation_penalty * viol.double()
            elif sep_mode == "hard":
                table = table.masked_fill(viol > 0, -math.inf)
            val, cells = dp_max_path(table, g.neighbours, g.start)
            if not math.isfinite(val):
                continue
            cand = traj.clone()
            if kp:
                cand[1 : kp + 1, u] = torch.stack(pre)
            cand[kp + 1 :, u] = g.points[cells]
            cand_val, cand_rbar = evaluate(cand)
            if cand_val > best_val + 1e-12 * max(1.0, abs(best_val)):
                traj, best_val, best_rbar = cand, cand_val, cand_rbar
                improved = True
            history.append(best_val)
        if not improved:
            break
    return OraclePlan(traj, best_rbar, best_val, t0, int(sim.episode[b]), n_rounds, history)


class OracleController(Controller):
    """Follows :func:`plan_oracle`'s trajectory (replanned for every new episode).

    Keyword arguments go to :func:`plan_oracle` (``grid_kw``, ``method``, ``rounds``)."""

    name = "oracle"

    def __init__(self, **plan_kw) -> None:
        self.plan_kw = plan_kw
        self.plans: dict[int, OraclePlan] = {}

    def plan(self, sim: Simulator, b: int) -> OraclePlan:
        plan = self.plans.get(b)
        if plan is None or plan.episode != int(sim.episode[b]) or int(sim.t[b]) < plan.t0:
            plan = plan_oracle(sim, b, **self.plan_kw)
            self.plans[b] = plan
        return plan

    def act(self, sim: Simulator) -> Tensor:
        step = sim.cfg.uav.v_max_mps * sim.cfg.dt_s
        out = torch.zeros(sim.batch_size, sim.n_uav, 3, dtype=sim.dtype, device=sim.device)
        for b in range(sim.batch_size):
            plan = self.plan(sim, b)
            k = int(sim.t[b]) - plan.t0 + 1
            if k >= plan.positions.shape[0]:
                continue
            target = plan.positions[k].to(sim.dtype)
            out[b] = (target - sim.uav[b]) / step
        return out


class FixedAltitudeController(OracleController):
    """The paper's fixed-altitude baseline: climb/descend to ``altitude_m`` at full speed, then
    the horizontal path maximising ``sum_k R̄(k)`` on the oracle's grid at that altitude."""

    name = "fixed_altitude"

    def __init__(self, altitude_m: float = 100.0, **plan_kw) -> None:
        super().__init__(altitude_m=altitude_m, **plan_kw)
        self.altitude_m = altitude_m


# ----------------------------------------------------------------------------------------
# rollouts
# ----------------------------------------------------------------------------------------
@dataclass
class RolloutResult:
    """One episode per environment.

    Attributes (``K`` slots run, ``B`` environments):
        min_rate: ``[K, B]`` ``R̄(k)`` in bit/s (``nan`` after an environment's episode ended).
        rates: ``[K, B, M]`` train rates.
        reward: ``[K, B]`` rewards (``nan`` after the end).
        positions: ``[K+1, B, U, 3]`` UAV positions from slot 0.
        alive: ``[K, B]`` the slot belongs to the episode.
    """

    min_rate: Tensor
    rates: Tensor
    reward: Tensor
    positions: Tensor
    alive: Tensor

    @property
    def objective(self) -> Tensor:
        """``sum_k R̄(k)`` per environment (bit/s)."""
        return torch.where(self.alive, self.min_rate, torch.zeros_like(self.min_rate)).sum(0)

    @property
    def episode_return(self) -> Tensor:
        return torch.where(self.alive, self.reward, torch.zeros_like(self.reward)).sum(0)


def rollout(target, controller, *, seed: int | None = None, reset: bool = True, max_steps: int | None = None) -> RolloutResult:
    """Run ``controller`` for one episode on a Simulator, an IRSUAVParallelEnv or an
    IRSUAVBatchedEnv (through that front-end's own API) and record R̄(k) per slot."""
    sim = _sim_of(target)
    max_steps = sim.horizon if max_steps is None else max_steps
    kind = "sim" if isinstance(target, Simulator) else ("pz" if hasattr(target, "possible_agents") else "torchrl")
    td = None
    if reset:
        if kind == "sim":
            sim.reset(seed=seed)
        elif kind == "pz":
            target.reset(seed=seed)
        else:
            if seed is not None:
                target.set_seed(seed)
            td = target.reset()
    if kind == "torchrl" and td is None:
        td = target.reset()
    mins, rates, rewards, alive = [], [], [], []
    pos = [sim.uav.clone()]
    ended = sim.done.clone()
    for _ in range(max_steps):
        if bool(ended.all()):
            break
        action = controller(sim)
        if kind == "sim":
            out = sim.step(action)
            r, mr, rt, done = out.reward, out.min_rate, out.rates, out.done
        elif kind == "pz":
            agents = list(target.agents)
            acts = {a: action[0, i].detach().cpu().numpy() for i, a in enumerate(target.possible_agents) if a in agents}
            _, rew, term, trunc, infos = target.step(acts)
            a0 = agents[0]
            r = torch.tensor([rew[a0]], dtype=torch.float64)
            mr = torch.tensor([float(infos[a0]["min_rate"])], dtype=torch.float64)
            rt = torch.as_tensor(infos[a0]["rates"], dtype=torch.float64).unsqueeze(0)
            done = torch.tensor([term[a0] or trunc[a0]])
        else:
            td.set(("uav", "action"), action.to(torch.float32))
            td = target.step(td)
            nxt = td.get("next")
            r = nxt.get(("uav", "reward"))[:, 0, 0]
            mr = nxt.get(("uav", "info", "min_rate"))[:, 0]
            rt = nxt.get(("uav", "info", "rates"))[:, 0]
            done = nxt.get("done")[:, 0]
            from torchrl.envs.utils import step_mdp

            td = step_mdp(td)
        live = ~ended
        mins.append(torch.where(live, mr.double().cpu(), torch.full_like(mr.double().cpu(), math.nan)))
        rewards.append(torch.where(live, r.double().cpu(), torch.full_like(r.double().cpu(), math.nan)))
        rates.append(rt.double().cpu())
        alive.append(live.cpu())
        pos.append(sim.uav.clone())
        ended = ended | done.to(ended.device)
    return RolloutResult(torch.stack(mins), torch.stack(rates), torch.stack(rewards), torch.stack(pos), torch.stack(alive))


class ControllerPolicy:
    """A controller as a TorchRL policy for :class:`~marl_irs.envs.IRSUAVBatchedEnv`
    (writes ``("uav", "action")``): ``env.rollout(H, ControllerPolicy(ctrl, env))``."""

    def __init__(self, controller: Controller, env) -> None:
        self.controller = controller
        self.env = env

    def __call__(self, tensordict):
        tensordict.set(("uav", "action"), self.controller(self.env).to(torch.float32))
        return tensordict
