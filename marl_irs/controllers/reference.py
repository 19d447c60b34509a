"""The reference planner for ``U`` UAVs: the best of the grid DP / iterated best response, a
continuous refinement of its path and the greedy lookahead, each scored by a replay.

* :func:`plan_strong_dp` -- the *strengthened DP* (``U = 1``): the grid DP of
  :func:`~marl_irs.controllers.plan_oracle`, then :func:`refine_path`.
* :func:`plan_reference` -- the reference: for one UAV the best of the strengthened DP and the
  greedy trajectory; for several, iterated best response (each UAV's grid DP with the others'
  trajectories fixed, until no UAV improves) from several starts (hovering, the SU
  trajectory, the greedy one), the best of those and greedy refined by :func:`refine_path`.
* :class:`ReferenceController` -- follows :func:`plan_reference`'s trajectory.

Every candidate is scored as evaluation scores: :func:`replay_value` flies its positions
through a copy of the environment (a one-environment :class:`~marl_irs.sim.Simulator` with the
simulator's own config, so its assignment method) and sums ``R̄(k)``; the reference is the
best replayed candidate, so it is never below greedy (greedy is a candidate) and its value is
what a rollout of its positions gives.

What it is: a *strong reference*, not a bound. For ``U = 1`` the grid DP is optimal over grid
paths only (a finer grid or a continuous path can beat it); for ``U > 1`` best response finds
a joint trajectory no single UAV's grid DP can improve (a Nash point of the grid game), not
the joint optimum. No valid upper bound of ``sum_k R̄(k)`` over continuous trajectories is
computed here (docs/model.md, "Reference planner").
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, field

import torch
from torch import Tensor

from marl_irs.config import EnvConfig
from marl_irs.controllers.base import Controller
from marl_irs.controllers.baselines import GreedyController, StaticController
from marl_irs.controllers.oracle import OracleController, future_trains, plan_oracle
from marl_irs.controllers.rollout import rollout
from marl_irs.geometry import pairwise_distance
from marl_irs.scenario import Scenario
from marl_irs.sim import Simulator, slot_rates

__all__ = [
    "ReferenceController",
    "ReferencePlan",
    "feasible_path",
    "plan_reference",
    "plan_strong_dp",
    "refine_path",
    "replay_value",
]

_TOL = 1e-9  # relative slack of the speed test (float64 rounding of a full-speed step)
#: refinement scales: v_max dt / 2 ... v_max dt / 64 (27.5 ... 0.86 m in the paper case)
DEFAULT_SCALES = (1 / 2, 1 / 4, 1 / 8, 1 / 16, 1 / 32, 1 / 64)
#: scales of the last refinement with the evaluation's assignment (``polish``)
POLISH_SCALES = (1 / 8, 1 / 32, 1 / 128)


@dataclass
class ReferencePlan:
    """The reference trajectory of one environment.

    Attributes:
        positions: ``[K+1, U, 3]`` float64 positions at slots ``t0 .. t0+K``.
        min_rate: ``[K]`` ``R̄(k)`` (bit/s) of its replay (:func:`replay_value`).
        value: ``sum_k R̄(k)`` (bit/s) of its replay.
        t0: the slot it starts at; episode: the simulator's episode id.
        source: the winning candidate (``"dp"``, ``"dp+refine"``, ``"br:su+refine"``,
            ``"greedy"``, ...).
        candidates: replayed ``sum_k R̄(k)`` of every candidate, in the order tried.
        seconds: wall time of making each candidate (informational; nothing depends on it).
    """

    positions: Tensor
    min_rate: Tensor
    value: float
    t0: int
    episode: int
    source: str
    candidates: dict[str, float] = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)


class _Follow(Controller):
    """Flies to ``positions[t + 1]`` (``[K+1, U, 3]``) at slot ``t`` of a fresh copy."""

    def __init__(self, positions: Tensor) -> None:
        self.positions = positions

    def act(self, sim: Simulator) -> Tensor:
        k = min(int(sim.t[0]) + 1, self.positions.shape[0] - 1)
        step_m = sim.cfg.uav.v_max_mps * sim.cfg.dt_s
        target_m = self.positions[k].to(device=sim.device, dtype=sim.dtype)
        return ((target_m - sim.uav[0]) / step_m).unsqueeze(0)


def _copy(sim: Simulator, b: int) -> Simulator:
    """A one-environment simulator in env ``b``'s current state (slot counter at 0)."""
    copy = Simulator(sim.cfg, 1, device=sim.device, dtype=sim.dtype, seed=0)
    idx = torch.tensor([b], device=sim.device)
    copy.reset(scenario=Scenario(sim.bs, sim.uav, sim.trains).index(idx))
    return copy


def _fly(sim: Simulator, b: int, controller: Controller) -> tuple[Tensor, Tensor, float]:
    """Positions ``[K+1, U, 3]``, ``R̄ [K]`` and ``sum_k R̄(k)`` of ``controller`` on a copy of
    env ``b`` from its current slot to the horizon."""
    k_n = sim.horizon - int(sim.t[b])
    if k_n <= 0:
        return sim.uav[b].double().cpu()[None], torch.zeros(0, dtype=torch.float64), 0.0
    res = rollout(_copy(sim, b), controller, reset=False, max_steps=k_n)
    rbar_bps = torch.where(res.alive[:, 0], res.min_rate_bps[:, 0], 0.0)
    return res.positions[:, 0].double().cpu(), rbar_bps, float(res.objective[0])


def replay_value(sim: Simulator, b: int, positions: Tensor) -> tuple[float, Tensor]:
    """``(sum_k R̄(k), R̄ [K])`` of flying ``positions [K+1, U, 3]`` through a copy of env
    ``b`` (its config, hence its assignment method): the evaluation's score of the path."""
    _, rbar_bps, value = _fly(sim, b, _Follow(positions))
    return value, rbar_bps


def feasible_path(cfg: EnvConfig, positions: Tensor) -> Tensor:
    """``positions [K+1, U, 3]`` (float64) made to satisfy C6/C7 slot by slot: each step's
    norm clipped to ``v_max dt`` from the previous (corrected) position, the altitude clamped
    into the band (as :func:`marl_irs.geometry.move_uavs` does); row 0 is kept."""
    ucfg = cfg.uav
    step_m = ucfg.v_max_mps * cfg.dt_s
    out = positions.double().clone()
    for k in range(1, out.shape[0]):
        d = out[k] - out[k - 1]
        norm = torch.linalg.vector_norm(d, dim=-1, keepdim=True)
        out[k] = out[k - 1] + d * (step_m / norm.clamp_min(step_m))
        out[k, :, 2] = out[k, :, 2].clamp(ucfg.l_min_m, ucfg.l_max_m)
    return out


def _lattice(half_width: int) -> Tensor:
    """Offsets ``{-w..w}^3`` as ``[C, 3]`` float64, the zero offset first."""
    r = range(-half_width, half_width + 1)
    offs = [(0, 0, 0)] + [o for o in itertools.product(r, r, r) if o != (0, 0, 0)]
    return torch.tensor(offs, dtype=torch.float64)


def _tube_dp(
    reward: Tensor, cand_m: Tensor, start_m: Tensor, step_m: float
) -> tuple[float, Tensor]:
    """Best path through per-slot candidates ``cand_m [K, C, 3]`` with rewards ``[K, C]``
    (``-inf`` forbidden), steps ``<= step_m`` and slot 0 at ``start_m [3]``. Returns
    ``(value, choice [K])``."""
    k_n = reward.shape[0]
    lim = step_m * (1 + _TOL)
    value = reward[-1]
    args = []
    for k in range(k_n - 2, -1, -1):
        d_m = torch.cdist(cand_m[k], cand_m[k + 1], compute_mode="donot_use_mm_for_euclid_dist")
        ok = d_m <= lim  # [C, C]
        best, arg = torch.where(ok, value[None], -math.inf).max(-1)
        args.append(arg)
        value = reward[k] + best
    args.reverse()
    first = torch.linalg.vector_norm(cand_m[0] - start_m, dim=-1) <= lim
    v0, c0 = torch.where(first, value, -math.inf).max(-1)
    choice = [int(c0)]
    for k in range(k_n - 1):
        choice.append(int(args[k][choice[-1]]))
    return float(v0), torch.tensor(choice, dtype=torch.long)


def refine_path(
    sim: Simulator,
    b: int,
    positions: Tensor,
    *,
    method: str | None = None,
    scales: tuple[float, ...] = DEFAULT_SCALES,
    half_width: int = 2,
    max_iters: int = 4,
    chunk: int = 8192,
) -> tuple[Tensor, list[float]]:
    """Continuous refinement of a joint trajectory ``[K+1, U, 3]`` of env ``b``.

    UAV by UAV (the others fixed) and scale by scale (``h = scale * v_max dt``): every slot's
    position may move by an offset ``h (i, j, l)``, ``|i|, |j|, |l| <= half_width``; ``R̄(k)``
    of every candidate (``slot_rates`` with ``method``, default the simulator's assignment,
    the known train schedule) and an exact DP over the candidates (steps ``<= v_max dt`` to
    both neighbours, C6; altitudes in the band, C7; no new separation violation where the
    config separates UAVs) give the best path in this tube. The current path is in the tube,
    so ``sum_k R̄(k)`` never falls; a scale is repeated (up to ``max_iters``) while it rises.
    ``R̄(k)`` depends on the positions of slot ``k`` only, which makes the DP exact.

    Returns the refined positions (float64; row 0 unchanged) and the objective after the
    start and after every accepted tube DP.
    """
    cfg, ucfg = sim.cfg, sim.cfg.uav
    method = method or cfg.assignment
    step_m = ucfg.v_max_mps * cfg.dt_s
    traj_m = feasible_path(cfg, positions)
    k_n, u_n = traj_m.shape[0] - 1, traj_m.shape[1]
    if k_n <= 0:
        return traj_m, [0.0]
    trains_m = future_trains(sim, b, k_n)  # [K, M, 3]
    off = _lattice(half_width)
    c_n = off.shape[0]
    separate = u_n > 1 and ucfg.separation != "none"

    def rewards(cand_m: Tensor, u: int) -> Tensor:
        """``R̄ [K, C]`` with UAV ``u`` at ``cand_m [K, C, 3]``, the others on ``traj_m``."""
        uavs_m = traj_m[1:, None].expand(k_n, c_n, u_n, 3).clone()
        uavs_m[:, :, u] = cand_m
        flat_m = uavs_m.reshape(k_n * c_n, u_n, 3).to(sim.dtype)
        tr_m = trains_m[:, None].expand(k_n, c_n, *trains_m.shape[1:]).reshape(k_n * c_n, -1, 3)
        out = []
        for lo in range(0, k_n * c_n, chunk):
            n = min(chunk, k_n * c_n - lo)
            rates_bps, _ = slot_rates(
                cfg,
                sim.bs[b].expand(n, 3),
                flat_m[lo : lo + n],
                tr_m[lo : lo + n],
                method=method,
                seed=0,
            )
            out.append(rates_bps.amin(-1).double().cpu())
        r = torch.cat(out).reshape(k_n, c_n)
        z = cand_m[..., 2]
        ok = (z >= ucfg.l_min_m - 1e-9) & (z <= ucfg.l_max_m + 1e-9)
        if separate:
            close = pairwise_distance(uavs_m)[:, :, u] < ucfg.min_separation_m  # [K, C, U]
            ok &= ~close.any(-1)
        ok[:, 0] = True  # the current path stays allowed
        return torch.where(ok, r, -math.inf)

    history: list[float] = []
    for u in range(u_n):
        for scale in scales:
            h_m = float(scale) * step_m
            for _ in range(max_iters):
                cand_m = traj_m[1:, u, None, :] + h_m * off[None]  # [K, C, 3]
                r = rewards(cand_m, u)
                current = float(r[:, 0].sum())
                if not history:
                    history.append(current)
                value, choice = _tube_dp(r, cand_m, traj_m[0, u], step_m)
                if not value > current + 1e-12 * max(abs(current), 1e-300):
                    break
                traj_m[1:, u] = cand_m[torch.arange(k_n), choice]
                history.append(value)
    return traj_m, history


def _best(
    sim: Simulator, b: int, cands: dict[str, Tensor], scored: dict[str, tuple[float, Tensor]]
) -> str:
    """Replay every unscored candidate; the name of the best (first on ties)."""
    for name, pos in cands.items():
        if name not in scored:
            scored[name] = replay_value(sim, b, pos)
    order = list(cands)
    return max(order, key=lambda n: (scored[n][0], -order.index(n)))


class _Stages:
    """Candidates of one plan (in the order made), their replays and seconds per stage."""

    def __init__(self, sim: Simulator, b: int) -> None:
        self.sim, self.b = sim, b
        self.cands: dict[str, Tensor] = {}
        self.scored: dict[str, tuple[float, Tensor]] = {}
        self.seconds: dict[str, float] = {}

    def add(self, name: str, make) -> Tensor:
        t0 = time.perf_counter()
        self.cands[name] = make()
        self.seconds[name] = time.perf_counter() - t0
        return self.cands[name]

    def refine(self, name: str, dp_method: str, refine_kw: dict | None, polish: bool) -> None:
        """``name+refine`` (:func:`refine_path` with ``dp_method``'s R̄ unless ``refine_kw``
        says otherwise) and, with ``polish``, ``name+refine+polish`` (a last refinement at
        :data:`POLISH_SCALES` with the evaluation's assignment, if that is another method)."""
        kw = {"method": dp_method, **(refine_kw or {})}
        sim, b = self.sim, self.b
        pos = self.add(f"{name}+refine", lambda: refine_path(sim, b, self.cands[name], **kw)[0])
        if polish and kw["method"] != sim.cfg.assignment:
            kw = {**kw, "method": sim.cfg.assignment, "scales": POLISH_SCALES}
            self.add(f"{name}+refine+polish", lambda: refine_path(sim, b, pos, **kw)[0])

    def plan(self) -> ReferencePlan:
        sim, b = self.sim, self.b
        best = _best(sim, b, self.cands, self.scored)
        values = {n: self.scored[n][0] for n in self.cands}
        when = (int(sim.t[b]), int(sim.episode[b]))
        rbar_bps = self.scored[best][1]
        return ReferencePlan(
            self.cands[best], rbar_bps, values[best], *when, best, values, self.seconds
        )


def plan_strong_dp(
    sim: Simulator,
    b: int = 0,
    *,
    grid_kw: dict | None = None,
    dp_method: str = "fast",
    refine: bool = True,
    refine_kw: dict | None = None,
    polish: bool = True,
    rounds: int = 10,
) -> ReferencePlan:
    """The strengthened DP of env ``b``: the grid DP (:func:`plan_oracle` with ``grid_kw``,
    its per-cell ``R̄`` by ``dp_method``), with ``refine`` its :func:`refine_path` (``R̄``
    by ``dp_method`` unless ``refine_kw`` sets ``method``) and with ``polish`` a last
    refinement with the evaluation's assignment; the best of these by :func:`replay_value`.
    For several UAVs the DP is coordinate ascent from hovering (``rounds``)."""
    st = _Stages(sim, b)
    oracle_kw = {"grid_kw": grid_kw, "method": dp_method, "rounds": rounds}
    st.add("dp", lambda: plan_oracle(sim, b, **oracle_kw).positions)
    if refine:
        st.refine("dp", dp_method, refine_kw, polish)
    return st.plan()


def plan_reference(
    sim: Simulator,
    b: int = 0,
    *,
    grid_kw: dict | None = None,
    dp_method: str = "fast",
    refine: bool = True,
    refine_kw: dict | None = None,
    polish: bool = True,
    rounds: int = 10,
    starts: tuple[str, ...] = ("hover", "su", "greedy"),
    greedy_method: str | None = None,
) -> ReferencePlan:
    """The reference trajectory of env ``b`` from its current slot (module docstring).

    ``U = 1``: :func:`plan_strong_dp` (same arguments), unless the greedy trajectory's replay
    beats it. ``U > 1``: iterated best response (:func:`plan_oracle` with ``init_m``, up to
    ``rounds`` rounds, stopping when no UAV's DP improves) from each of ``starts``
    (``"hover"``, ``"su"``: :class:`StaticController`'s trajectory, ``"greedy"``:
    :class:`GreedyController`'s); the best of these and greedy is refined (as in
    :func:`plan_strong_dp`). Every candidate is scored by :func:`replay_value`; the result is
    the best (the earlier on ties). Deterministic for a given simulator state.
    ``greedy_method``: the assignment the greedy candidate plans its lookahead with (None: the
    simulator's); it is scored, as every candidate, with the simulator's.
    """
    unknown = sorted(set(starts) - {"hover", "su", "greedy"})
    if unknown or not starts:
        raise ValueError(f"starts = {starts!r}: choose a non-empty subset of hover, su, greedy")
    t0 = time.perf_counter()
    greedy_m, greedy_rbar, greedy_value = _fly(sim, b, GreedyController(greedy_method))
    greedy_s = time.perf_counter() - t0
    if sim.n_uav == 1:
        kw = {"refine": refine, "refine_kw": refine_kw, "polish": polish}
        plan = plan_strong_dp(sim, b, grid_kw=grid_kw, dp_method=dp_method, **kw)
        plan.candidates["greedy"], plan.seconds["greedy"] = greedy_value, greedy_s
        if greedy_value > plan.value:  # the strengthened DP is the reference unless beaten
            plan.positions, plan.min_rate = greedy_m, greedy_rbar
            plan.value, plan.source = greedy_value, "greedy"
        return plan
    st = _Stages(sim, b)
    init = {"hover": None, "greedy": greedy_m}
    if "su" in starts:
        init["su"] = _fly(sim, b, StaticController())[0]
    oracle_kw = {"grid_kw": grid_kw, "method": dp_method, "rounds": rounds}
    for s in starts:
        st.add(f"br:{s}", lambda s=s: plan_oracle(sim, b, init_m=init[s], **oracle_kw).positions)
    st.cands["greedy"], st.seconds["greedy"] = greedy_m, greedy_s
    st.scored["greedy"] = (greedy_value, greedy_rbar)
    if refine:
        st.refine(_best(sim, b, st.cands, st.scored), dp_method, refine_kw, polish)
    return st.plan()


class ReferenceController(OracleController):
    """Follows :func:`plan_reference`'s trajectory (replanned for every new episode).

    Keyword arguments go to :func:`plan_reference`."""

    name = "reference"

    def plan(self, sim: Simulator, b: int) -> ReferencePlan:
        """Env ``b``'s plan, replanned when its episode changed or it went back in time."""
        plan = self.plans.get(b)
        if plan is None or plan.episode != int(sim.episode[b]) or int(sim.t[b]) < plan.t0:
            plan = plan_reference(sim, b, **self.plan_kw)
            self.plans[b] = plan
        return plan
