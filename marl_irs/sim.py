"""The simulator core: batched torch state and step, shared by every front-end.

One :class:`Simulator` holds ``B`` independent scenarios (base station, ``U`` UAV-IRS, ``M``
trains) as tensors and advances all of them per call. The PettingZoo front-end is the
simulator with ``B = 1``; the TorchRL front-end wraps it with ``batch_size=[B]``; the
controllers read its state. Physics is not written here: it is called from
:mod:`marl_irs.geometry` (train motion, UAV kinematics C6/C7), :mod:`marl_irs.channel`
(weights and rates) and :mod:`marl_irs.assignment` (element-to-train assignment).

Slot ``k = 1 .. horizon`` (DESIGN.md §1), in this order:

1. the trains advance ``dt`` along their tracks (:meth:`TrainState.advanced`);
2. each UAV applies its action ``(dx, dy, dz)`` in ``[-1, 1]^3`` scaled by ``v_max dt``,
   displacement norm clipped to ``v_max dt`` (C6), altitude clamped into the band (C7)
   (:func:`marl_irs.geometry.move_uavs`); then the separation rule (``hard``: moves that
   would bring two UAVs closer than ``min_separation_m`` are cancelled);
3. the channel weights ``w[b, n, m]`` of all UAVs' elements (:func:`channel_weights`);
4. the joint assignment of all elements (``cfg.assignment``);
5. the train rates ``R_m(k)`` and ``R̄(k) = min_m R_m(k)``;
6. the shared reward and the termination / truncation flags.

Rewards (``cfg.reward``; docs/reward.md explains the choice):

* ``minrate`` (default): ``R̄(k)/scale - band_penalty * #UAVs whose action pushed them out of
  the band - separation_penalty * #pairs closer than min_separation_m`` (``penalty`` mode).
  The return is ``sum_k R̄(k)/scale`` minus penalties, so maximising it maximises the
  objective ``sum_k R̄(k)``. Never terminates; episodes end by truncation at the horizon.
* ``paper`` (eq. 15): ``-1`` and terminate if a UAV's action left the altitude band; else
  ``0`` and terminate if ``R̄(k) < R̄(k-1)`` or ``R̄(k) < R0``; else ``(R̄(k) - R̄(k-1))/scale``
  (``0`` if equal). ``R̄(0)`` is computed at reset at the initial positions. Set
  ``reward_scale_bps=1`` for the growth in bit/s.

``scale`` is ``cfg.reward_scale_bps`` or, if ``None``, :func:`reward_scale` (mean R̄ of the
static SU UAV over one episode of this config's paper layout).

Observation of agent ``u`` (``[B, U, obs_dim]``, float, O(1); :meth:`Simulator.obs_layout`)::

    own position (3) | BS (3) | trains x, y (2M) | trains vx, vy (2M) |
    other UAVs in index order (3(U-1)) | t / horizon (1) | log(1 + R̄(k) / scale) (1)

positions ``(p - area_centre) / L`` with ``L`` the larger half-extent of ``area_m`` (x, y),
altitudes mapped to ``[-1, 1]`` over the band, velocities divided by ``max(train speed, 1)``.
The global state for centralised critics is all UAVs (3U) followed by the shared part.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from marl_irs.assignment import _fast_factored, _solve_fast_unchecked, solve
from marl_irs.channel import additive_weight_factors, coherent_rate, element_weights, train_rates
from marl_irs.config import EnvConfig
from marl_irs.geometry import (
    TrackSegments,
    TrainState,
    move_uavs,
    pairwise_distance,
    point_on_segments,
    track_segments,
)
from marl_irs.scenario import Scenario, make_scenarios, paper_scenario
from marl_irs.sim_np import StepArrays

__all__ = [
    "EXECUTORS",
    "Simulator",
    "StepArrays",
    "StepOutput",
    "assign",
    "channel_weights",
    "reward_scale",
    "slot_rates",
]


#: how :class:`Simulator` runs a slot (its ``executor`` argument)
EXECUTORS: tuple[str, ...] = ("auto", "torch", "numpy")


# ----------------------------------------------------------------------------------------
# one slot's physics: channel -> assignment -> rates (the single code path)
# ----------------------------------------------------------------------------------------
def channel_weights(cfg: EnvConfig, bs: Tensor, uavs: Tensor, trains: Tensor) -> Tensor:
    """Assignment weights ``[..., U*N, M]`` of ``cfg``'s channel and rate model
    (:func:`marl_irs.channel.element_weights`)."""
    return element_weights(bs, uavs, trains, cfg.channel, cfg.rate_model)


def assign(
    weights: Tensor,
    method: str,
    *,
    rel_gap: float = 0.0,
    seed: int | None = None,
    time_limit_s: float | None = None,
    return_served: bool = False,
) -> Tensor | tuple[Tensor, Tensor]:
    """``train_of [..., N]`` (long) from :func:`marl_irs.assignment.solve` for weights
    ``[..., N, M]`` (batch dimensions flattened into one batched call); with ``return_served``
    also the served weight ``[..., M]`` of every train (``Assignment.served``)."""
    n, m = weights.shape[-2:]
    batch = weights.shape[:-2]
    flat = weights if len(batch) <= 1 else weights.reshape(-1, n, m)
    if method == "fast" and flat.is_floating_point():  # channel weights: finite and >= 0
        a = _solve_fast_unchecked(flat)
    else:
        if method == "exact":
            kw = {"rel_gap": rel_gap, "time_limit_s": time_limit_s}
        else:
            kw = {"seed": seed} if method == "random" else {}
        a = solve(flat, method, **kw)
    train_of = a.train_of.reshape(*batch, n)
    if return_served:
        return train_of, a.served.reshape(*batch, m)
    return train_of


def slot_rates(
    cfg: EnvConfig,
    bs: Tensor,
    uavs: Tensor,
    trains: Tensor,
    *,
    method: str | None = None,
    seed: int | None = None,
) -> tuple[Tensor, Tensor]:
    """Train rates ``[..., M]`` (bit/s) and the assignment ``train_of [..., U*N]`` of one slot.

    The rates are :func:`marl_irs.channel.rates_from_weights` of the assignment: the served
    weight ``sum_n 1[train_of[n] = m] w[n, m]`` (which the solver returns) for the additive
    model, :func:`~marl_irs.channel.coherent_rate` of it for the coherent one, and
    :func:`~marl_irs.channel.train_rates` with quantised phases if ``cfg.phase_bits`` is set.

    Args:
        bs ``[..., 3]``, uavs ``[..., U, 3]``, trains ``[..., M, 3]`` (broadcastable batches).
        method: assignment method (default ``cfg.assignment``).
        seed: seed of the ``random`` assignment.
    """
    rates, train_of, _ = _slot(cfg, bs, uavs, trains, method, seed)
    return rates, train_of


def _slot(
    cfg: EnvConfig, bs: Tensor, uavs: Tensor, trains: Tensor, method: str | None, seed: int | None
) -> tuple[Tensor, Tensor, Tensor | None]:
    """:func:`slot_rates`, with each UAV's elements per train ``[B, U, M]`` (long) where the
    assignment hands them over (the one-UAV ``fast`` slot), else ``None``."""
    method = method or cfg.assignment
    if method == "fast" and cfg.rate_model == "additive" and cfg.phase_bits is None:
        out = _fast_one_uav(cfg, bs, uavs, trains)
        if out is not None:
            return out
    w = channel_weights(cfg, bs, uavs, trains)
    train_of, served = assign(
        w, method, rel_gap=cfg.assignment_rel_gap, seed=seed, time_limit_s=cfg.assignment_time_limit_s, return_served=True
    )
    if cfg.rate_model == "coherent" and cfg.phase_bits is not None:
        rates = train_rates(bs, uavs, trains, train_of, cfg.channel, "coherent", cfg.phase_bits)
    elif cfg.rate_model == "coherent":
        rates = coherent_rate(served, cfg.channel)
    else:
        rates = served
    return rates, train_of, None


def _fast_one_uav(cfg: EnvConfig, bs: Tensor, uavs: Tensor, trains: Tensor) -> tuple[Tensor, Tensor, Tensor] | None:
    """:func:`slot_rates` of one UAV per environment with the ``fast`` assignment and the
    additive model, from the weights' product form (the batched training default): the
    channel's per-element factor is reduced where it is computed
    (:func:`marl_irs.channel.additive_weight_factors`, :func:`marl_irs.assignment._fast_factored`),
    so the ``[B, N, M]`` weights are never written out and read back. The same rates and
    assignment as ``solve(channel_weights(...), "fast")`` to float rounding (tests/test_sim.py);
    instances that are not one class (a UAV very close to a train) are solved on their
    weights. ``None`` where this does not apply (several UAVs, broadcast batches, the far-field
    channel, small batches, gradients): :func:`slot_rates` then takes the general path.
    Returns the rates ``[B, M]``, ``train_of [B, N]`` and the elements per train ``[B, 1, M]``.
    """
    if uavs.dim() != 3 or uavs.shape[1] != 1 or bs.dim() != 2 or trains.dim() != 3:
        return None
    if not (bs.shape[0] == uavs.shape[0] == trains.shape[0]):
        return None
    f = additive_weight_factors(bs, uavs, trains, cfg.channel)
    if f is None:
        return None
    train_of, served, counts, one_class = _fast_factored(f)  # done with f.x before any channel call
    counts = counts.long().unsqueeze(1)
    if not bool(one_class.all()):
        rows = torch.nonzero(~one_class).squeeze(1)
        a = _solve_fast_unchecked(channel_weights(cfg, bs[rows], uavs[rows], trains[rows]))
        train_of[rows] = a.train_of
        served[rows] = a.served
        counts[rows] = _elements_per_train(a.train_of, 1, counts.shape[-1])
    return served, train_of, counts


def _elements_per_train(train_of: Tensor, n_uav: int, n_train: int) -> Tensor:
    """``[B, U, M]`` long: how many of each UAV's elements ``train_of [B, U*N]`` gives each train."""
    to = train_of.reshape(train_of.shape[0], n_uav, -1)
    return torch.zeros(to.shape[0], n_uav, n_train, dtype=torch.long, device=to.device).scatter_add_(-1, to, torch.ones_like(to))


@functools.lru_cache(maxsize=64)
def _paper_template(cfg: EnvConfig, dtype: torch.dtype, device: str) -> Scenario:
    """The paper scenario of ``cfg`` (B = 1), computed once per process (its schedule search
    takes ~0.1 s). Never mutated: callers expand or clone it."""
    return paper_scenario(cfg, 1, dtype, device)


@functools.lru_cache(maxsize=64)
def reward_scale(cfg: EnvConfig) -> float:
    """The rate (bit/s) that normalises R̄ in the rewards.

    ``cfg.reward_scale_bps`` if set; else the mean R̄(k), k = 1..horizon, of the static SU UAV
    (the default start of the paper layout) on this config's paper layout with the ``fast``
    assignment, floored at ``1e-9 * bandwidth`` (so it is never 0). Computed once per config.
    """
    if cfg.reward_scale_bps is not None:
        return float(cfg.reward_scale_bps)
    c = dataclasses.replace(cfg, layout="paper", uav=dataclasses.replace(cfg.uav, start_m=None))
    sc = _paper_template(c, torch.float64, "cpu")
    tr = sc.trains
    ks = torch.arange(1, c.horizon + 1, dtype=torch.float64)
    total = 0.0
    for chunk in ks.split(2048):
        n = chunk.shape[0]
        s = tr.s_m + tr.v_mps * (chunk[:, None] * c.dt_s)  # [n, M]
        t = TrainState(
            tr.vertices.expand(n, -1, -1, -1), tr.cum_len.expand(n, -1, -1), tr.track_of.expand(n, -1), s,
            tr.v_mps.expand(n, -1),
        )
        pos, _ = t.positions()
        rates, _ = slot_rates(c, sc.bs_m.expand(n, 3), sc.uav_start_m.expand(n, -1, -1), pos, method="fast")
        total += float(rates.amin(-1).sum())
    mean = total / c.horizon
    return max(mean, 1e-9 * c.channel.bandwidth_hz)


# ----------------------------------------------------------------------------------------
# the simulator
# ----------------------------------------------------------------------------------------
@dataclass
class StepOutput:
    """What one :meth:`Simulator.step` returns (all batched over ``B``).

    Attributes:
        obs: ``[B, U, obs_dim]`` observations after the step.
        reward: ``[B]`` shared (cooperative) reward.
        terminated: ``[B]`` bool, a terminal state of the MDP (paper reward's terminations).
        truncated: ``[B]`` bool, the horizon was reached (and the slot did not terminate).
        rates: ``[B, M]`` train rates ``R_m(k)`` in bit/s.
        min_rate: ``[B]`` ``R̄(k) = min_m R_m(k)`` in bit/s.
        train_of: ``[B, U*N]`` long, the train each element serves.
        left_band: ``[B, U]`` bool, the action pushed the UAV out of the altitude band (clamped).
        separation_violations: ``[B]`` long, UAV pairs closer than ``min_separation_m``.
        penalty: ``[B]`` the penalties included in ``reward`` (reward units, ``>= 0``).
    """

    obs: Tensor
    reward: Tensor
    terminated: Tensor
    truncated: Tensor
    rates: Tensor
    min_rate: Tensor
    train_of: Tensor
    left_band: Tensor
    separation_violations: Tensor
    penalty: Tensor

    @property
    def done(self) -> Tensor:
        return self.terminated | self.truncated


def _count_violations(uavs: Tensor, dmin: float) -> Tensor:
    """Pairs of UAVs closer than ``dmin``: ``[..., U, 3] -> [...]`` long."""
    d = pairwise_distance(uavs)
    return (d < dmin).sum((-1, -2)) // 2


def _hard_separation(old: Tensor, new: Tensor, dmin: float) -> Tensor:
    """Cancel the moves (back to ``old``) of UAVs that would end closer than ``dmin`` to another.

    Repeated until no moved UAV violates (at most ``U`` rounds); pairs that were already
    too close and did not move stay as they are.
    """
    n_uav = old.shape[-2]
    moved = torch.ones(old.shape[:-1], dtype=torch.bool, device=old.device)
    for _ in range(n_uav):  # each round cancels >= 1 more move or changes nothing (no host sync)
        pos = torch.where(moved.unsqueeze(-1), new, old)
        close = pairwise_distance(pos) < dmin
        cancel = (close & (moved.unsqueeze(-1) | moved.unsqueeze(-2))).any(-1) & moved
        moved = moved & ~cancel
    return torch.where(moved.unsqueeze(-1), new, old)


class Simulator:
    """``B`` scenarios of one :class:`EnvConfig`, stepped together.

    Args:
        cfg: the scenario configuration.
        batch_size: number of environments ``B``.
        device, dtype: of all state tensors (float32 default).
        seed: seed of the simulator's ``torch.Generator`` (random layouts, random assignment);
            ``None``: a nondeterministic seed. :meth:`reset` with ``seed`` reseeds it.
        record_paths: keep ``path [B, horizon+1, U, 3]`` (UAV positions per slot, for rendering).
        executor: ``"torch"`` (the batched core), ``"numpy"`` (the single-environment executor
            :mod:`marl_irs.sim_np`: ``B = 1`` on the CPU, ~10x fewer dispatches per slot, the
            same results to float rounding) or ``"auto"`` (numpy where it applies, else torch).

    State (read freely, replace only through :meth:`reset` / :meth:`step`): ``bs [B,3]``,
    ``uav [B,U,3]``, ``trains`` (:class:`TrainState`), ``t [B]`` (slots done), ``min_rate [B]``
    (R̄ of the last slot; R̄(0) after reset), ``rates [B,M]``, ``train_of [B,U*N]``,
    ``scale [B]`` (reward scale, bit/s), ``done [B]``, ``episode [B]`` (resets so far, so
    planners can tell a new episode).
    """

    def __init__(
        self,
        cfg: EnvConfig,
        batch_size: int,
        *,
        device: torch.device | str = "cpu",
        dtype: torch.dtype = torch.float32,
        seed: int | None = None,
        record_paths: bool = False,
        executor: str = "auto",
    ) -> None:
        if not isinstance(cfg, EnvConfig):
            raise TypeError(f"cfg must be an EnvConfig, got {type(cfg).__name__}")
        if int(batch_size) < 1:
            raise ValueError(f"batch_size = {batch_size} must be >= 1")
        self.cfg = cfg
        self.batch_size = int(batch_size)
        self.device = torch.device(device)
        self.dtype = dtype
        self.n_uav = cfg.n_uav
        self.n_train = cfg.n_train
        self.n_elements = cfg.n_elements
        self.horizon = cfg.horizon
        self.record_paths = record_paths
        self.generator = torch.Generator()
        if seed is None:
            self.generator.seed()
        else:
            self.generator.manual_seed(int(seed))
        self.reward_scale_bps = reward_scale(cfg)

        # observation normalisation constants
        x0, x1, y0, y1 = cfg.area_m
        half = max(0.5 * (x1 - x0), 0.5 * (y1 - y0))
        lo, hi = cfg.uav.l_min_m, cfg.uav.l_max_m
        kw = {"dtype": dtype, "device": self.device}
        self._centre = torch.tensor([0.5 * (x0 + x1), 0.5 * (y0 + y1), 0.5 * (lo + hi)], **kw)
        self._inv = torch.tensor([1.0 / half, 1.0 / half, 2.0 / (hi - lo)], **kw)
        self._inv_v = 1.0 / max(cfg.train.speed_mps, 1.0)
        u = self.n_uav
        self._others = torch.tensor([[j for j in range(u) if j != i] for i in range(u)], dtype=torch.long, device=self.device)
        self.obs_dim = 3 + 3 + 4 * self.n_train + 3 * (u - 1) + 2
        self.state_dim = 3 * u + 3 + 4 * self.n_train + 2
        self._paper = _paper_template(cfg, dtype, str(self.device)) if cfg.layout == "paper" else None
        self._arange = torch.arange(self.batch_size, device=self.device)
        if executor not in EXECUTORS:
            raise ValueError(f"executor = {executor!r} is not allowed: choose one of {list(EXECUTORS)}")
        from marl_irs import sim_np

        why = sim_np.supports(self)
        if executor == "numpy" and why is not None:
            raise ValueError(f"executor = 'numpy' cannot run this simulator: {why}; use 'torch' or 'auto'")
        self.executor = "numpy" if executor == "numpy" or (executor == "auto" and why is None) else "torch"
        self._np = sim_np.SingleEnvExecutor(self) if self.executor == "numpy" else None
        self._paper_start: tuple | None = None
        self.reset()

    # ------------------------------------------------------------------ scenarios / reset
    def sample_scenarios(self, n: int) -> Scenario:
        """``n`` initial conditions of ``cfg.layout`` (random ones from the simulator's generator)."""
        if self._paper is not None:
            p = self._paper
            t = p.trains
            trains = TrainState(
                t.vertices.expand(n, -1, -1, -1), t.cum_len.expand(n, -1, -1), t.track_of.expand(n, -1),
                t.s_m.expand(n, -1), t.v_mps.expand(n, -1),
            )
            return Scenario(p.bs_m.expand(n, -1), p.uav_start_m.expand(n, -1, -1), trains)
        return make_scenarios(self.cfg, n, self.generator, self.dtype, self.device)

    def reset(self, mask: Tensor | None = None, seed: int | None = None, scenario: Scenario | None = None) -> Tensor:
        """Start new episodes in the environments of ``mask`` (``[B]`` bool; ``None`` = all).

        Args:
            mask: environments to reset; the others keep their state.
            seed: reseed the generator first (reproducible random layouts).
            scenario: initial conditions to use instead of sampling (batch = number reset).

        Returns:
            the observation ``[B, U, obs_dim]`` of all environments.
        """
        if seed is not None:
            self.generator.manual_seed(int(seed))
        full = mask is None or bool(torch.as_tensor(mask).all())
        if full:
            idx = None
            n = self.batch_size
        else:
            mask = torch.as_tensor(mask, dtype=torch.bool, device=self.device).reshape(self.batch_size)
            idx = mask.nonzero().squeeze(-1)
            n = int(idx.numel())
            if n == 0:
                return self.observation()
        # the paper layout starts every episode alike: one environment keeps its first slot
        cached = self._np is not None and scenario is None and self._paper is not None and self.cfg.assignment != "random"
        if cached and self._paper_start is not None:
            sc, seg, pos0, tan0, rates0, train_of0 = self._paper_start
            counts0 = None  # the numpy executor: counted from train_of
        else:
            sc = scenario if scenario is not None else self.sample_scenarios(n)
            if sc.batch_size != n:
                raise ValueError(f"scenario has batch {sc.batch_size}, {n} environments are being reset")
            from marl_irs.scenario import scenario_to

            sc = scenario_to(sc, self.dtype, self.device)
            seg = track_segments(*_gather_tracks(sc.trains))
            pos0, tan0 = point_on_segments(seg, sc.trains.s_m)
            rates0, train_of0, counts0 = self._slot_rates(sc.bs_m, sc.uav_start_m, pos0)
            if cached:  # never written in place: B = 1 resets replace these tensors
                self._paper_start = (sc, seg, pos0, tan0, rates0, train_of0)
        if full:
            self.bs = sc.bs_m.clone()
            self.uav = sc.uav_start_m.clone()
            self.trains = TrainState(*(getattr(sc.trains, f.name).clone() for f in dataclasses.fields(TrainState)))
            self._seg = seg
            self._tpos, self._tvel = pos0, tan0 * sc.trains.v_mps.unsqueeze(-1)
            self.t = torch.zeros(self.batch_size, dtype=torch.long, device=self.device)
            self.rates = rates0
            self.min_rate = rates0.amin(-1)
            self.train_of = train_of0
            self._counts = counts0
            self.scale = torch.full((self.batch_size,), self.reward_scale_bps, dtype=self.dtype, device=self.device)
            self.done = torch.zeros(self.batch_size, dtype=torch.bool, device=self.device)
            self.episode = getattr(self, "episode", torch.full((self.batch_size,), -1, dtype=torch.long, device=self.device)) + 1
            if self.record_paths:
                self.path = torch.zeros(self.batch_size, self.horizon + 1, self.n_uav, 3, dtype=self.dtype, device=self.device)
                self.path[:, 0] = self.uav
        else:
            self.bs[idx] = sc.bs_m
            self.uav[idx] = sc.uav_start_m
            tr = self.trains
            sv = sc.trains
            p_have, p_new = tr.vertices.shape[-2], sv.vertices.shape[-2]
            if p_new != p_have:
                raise ValueError(f"scenario tracks have {p_new} vertices, the simulator's have {p_have}")
            tr.vertices[idx] = sv.vertices
            tr.cum_len[idx] = sv.cum_len
            tr.track_of[idx] = sv.track_of
            tr.s_m[idx] = sv.s_m
            tr.v_mps[idx] = sv.v_mps
            self._seg.index_put_(idx, seg)
            self._tpos = self._tpos.index_put((idx,), pos0)
            self._tvel = self._tvel.index_put((idx,), tan0 * sv.v_mps.unsqueeze(-1))
            self.t[idx] = 0
            self.rates[idx] = rates0
            self.min_rate[idx] = rates0.amin(-1)
            self.train_of[idx] = train_of0
            if self._counts is not None and counts0 is not None:
                self._counts[idx] = counts0
            else:
                self._counts = None
            self.done[idx] = False
            self.episode[idx] += 1
            if self.record_paths:
                self.path[idx] = 0.0
                self.path[idx, 0] = sc.uav_start_m
        return self.observation()

    def _slot_rates(self, bs: Tensor, uavs: Tensor, tpos: Tensor) -> tuple[Tensor, Tensor, Tensor | None]:
        """:func:`slot_rates` of this config (by the numpy executor for one environment), with
        the elements per train where the assignment gives them (:func:`_slot`)."""
        if self._np is None:
            return _slot(self.cfg, bs, uavs, tpos, None, self._assign_seed())
        rates, train_of = self._np.slot_rates(bs[0].numpy(), uavs[0].numpy(), tpos[0].numpy(), self._assign_seed())
        return torch.from_numpy(rates[None]), torch.from_numpy(train_of[None]), None

    def _assign_seed(self) -> int | None:
        if self.cfg.assignment != "random":
            return None
        return int(torch.randint(0, 2**31 - 1, (1,), generator=self.generator))

    # ------------------------------------------------------------------ step
    def train_kinematics(self) -> tuple[Tensor, Tensor]:
        """Train positions ``[B, M, 3]`` and velocities ``[B, M, 3]`` now."""
        return self._tpos, self._tvel

    def train_positions(self, s_m: Tensor) -> tuple[Tensor, Tensor]:
        """Positions and velocities ``[..., B, M, 3]`` of the trains at arc lengths ``s_m``
        (``[..., B, M]``) on their tracks: the known schedule, e.g.
        ``sim.train_positions(sim.trains.advanced(k * dt).s_m)``."""
        seg = self._seg
        if s_m.dim() > 2:
            lead = s_m.shape[:-2]
            seg = TrackSegments(*(x.expand(*lead, *x.shape).contiguous() for x in (seg.start, seg.tangent, seg.s0, seg.cum_len, seg.first, seg.last)))
        pos, tan = point_on_segments(seg, s_m)
        return pos, tan * self.trains.v_mps.unsqueeze(-1)

    def _update_trains(self) -> None:
        pos, tan = point_on_segments(self._seg, self.trains.s_m)
        self._tpos, self._tvel = pos, tan * self.trains.v_mps.unsqueeze(-1)

    def step(self, action: Tensor) -> StepOutput:
        """Advance every environment one slot with UAV actions ``[B, U, 3]`` (any real values;
        clipped to ``[-1, 1]``, NaN = 0)."""
        if self._np is not None:
            return self._np.step(action).to_torch()
        cfg, ucfg = self.cfg, self.cfg.uav
        b, u = self.batch_size, self.n_uav
        action = torch.as_tensor(action, device=self.device).to(self.dtype).reshape(b, u, 3)
        # 1. trains
        self.trains = self.trains.advanced(cfg.dt_s)
        self._update_trains()
        tpos = self._tpos
        # 2. UAVs (C6, C7) and separation
        old = self.uav
        new, _, left = move_uavs(old, action, ucfg.v_max_mps, cfg.dt_s, ucfg.l_min_m, ucfg.l_max_m)
        penalty = ucfg.band_penalty * left.sum(-1).to(self.dtype)
        if u > 1 and ucfg.separation != "none":
            if ucfg.separation == "hard":
                new = _hard_separation(old, new, ucfg.min_separation_m)
            n_viol = _count_violations(new, ucfg.min_separation_m)
            if ucfg.separation == "penalty":
                penalty = penalty + ucfg.separation_penalty * n_viol.to(self.dtype)
        else:
            n_viol = torch.zeros(b, dtype=torch.long, device=self.device)
        self.uav = new
        # 3-5. channel, assignment, rates
        rates, train_of, self._counts = self._slot_rates(self.bs, new, tpos)
        min_rate = rates.amin(-1)
        # 6. reward and flags
        if cfg.reward == "minrate":
            reward = min_rate / self.scale - penalty
            terminated = torch.zeros(b, dtype=torch.bool, device=self.device)
        else:
            prev = self.min_rate
            out = left.any(-1)
            fell = (min_rate < prev) | (min_rate < cfg.r0_bps)
            grew = torch.where(min_rate > prev, (min_rate - prev) / self.scale, torch.zeros_like(min_rate))
            reward = torch.where(out, torch.full_like(min_rate, -1.0), torch.where(fell, torch.zeros_like(min_rate), grew))
            if u > 1 and ucfg.separation == "penalty":
                sep = ucfg.separation_penalty * n_viol.to(self.dtype)
                reward = reward - sep
                penalty = sep + torch.where(out, torch.ones_like(min_rate), torch.zeros_like(min_rate))
            else:
                penalty = torch.where(out, torch.ones_like(min_rate), torch.zeros_like(min_rate))
            terminated = out | fell
        self.t = self.t + 1
        truncated = (self.t >= self.horizon) & ~terminated
        self.done = self.done | terminated | truncated
        self.rates, self.min_rate, self.train_of = rates, min_rate, train_of
        if self.record_paths:
            self.path[self._arange, self.t.clamp_max(self.horizon)] = new
        return StepOutput(
            obs=self.observation(), reward=reward, terminated=terminated, truncated=truncated,
            rates=rates, min_rate=min_rate, train_of=train_of, left_band=left,
            separation_violations=n_viol, penalty=penalty,
        )

    def step_arrays(self, action: Tensor | np.ndarray) -> StepArrays:
        """:meth:`step` for ``B = 1`` with numpy outputs and no batch dimension (what the
        PettingZoo front-end needs: by the numpy executor no torch tensor is made for it)."""
        if self.batch_size != 1:
            raise ValueError(f"step_arrays runs one environment, this simulator has batch_size = {self.batch_size}")
        if self._np is not None:
            return self._np.step(action)
        out = self.step(torch.as_tensor(np.asarray(action)).reshape(1, self.n_uav, 3))
        return StepArrays(*(getattr(out, f.name)[0].numpy() for f in dataclasses.fields(StepOutput)))

    def elements_per_train_np(self) -> np.ndarray:
        """``[U, M]`` int64 of environment 0: :meth:`elements_per_train` in numpy."""
        u, m = self.n_uav, self.n_train
        to = self.train_of.numpy()[0]
        if u == 1:
            return np.bincount(to, minlength=m)[None]
        return np.bincount((to.reshape(u, -1) + m * np.arange(u)[:, None]).reshape(-1), minlength=u * m).reshape(u, m)

    # ------------------------------------------------------------------ observations
    def _shared(self) -> tuple[Tensor, Tensor]:
        """Normalised UAV positions ``[B, U, 3]`` and the part common to all agents ``[B, S]``."""
        b = self.batch_size
        tpos, tvel = self.train_kinematics()
        own = (self.uav - self._centre) * self._inv
        bs = (self.bs - self._centre) * self._inv
        tr = ((tpos[..., :2] - self._centre[:2]) * self._inv[:2]).reshape(b, -1)
        tv = (tvel[..., :2] * self._inv_v).reshape(b, -1)
        tail = torch.stack([self.t.to(self.dtype) / self.horizon, torch.log1p(self.min_rate / self.scale)], -1)
        return own, torch.cat([bs, tr, tv], -1), tail

    def observation(self) -> Tensor:
        """``[B, U, obs_dim]``: see the module docstring and :meth:`obs_layout`."""
        if self._np is not None:
            return torch.from_numpy(self._np.observation_now()[None])
        own, shared, tail = self._shared()
        b, u = self.batch_size, self.n_uav
        parts = [own, shared.unsqueeze(1).expand(b, u, shared.shape[-1])]
        if u > 1:
            parts.append(own[:, self._others].reshape(b, u, 3 * (u - 1)))
        parts.append(tail.unsqueeze(1).expand(b, u, 2))
        return torch.cat(parts, -1)

    def global_state(self) -> Tensor:
        """``[B, state_dim]``: all UAVs (3U), BS, trains, velocities, t/horizon, log(1 + R̄/scale)."""
        own, shared, tail = self._shared()
        return torch.cat([own.reshape(self.batch_size, -1), shared, tail], -1)

    def obs_layout(self) -> dict[str, slice]:
        """Slices of the per-agent observation vector."""
        m, u = self.n_train, self.n_uav
        names = [("own_position", 3), ("bs", 3), ("train_xy", 2 * m), ("train_vxy", 2 * m),
                 ("other_uavs", 3 * (u - 1)), ("time", 1), ("min_rate", 1)]
        out, i = {}, 0
        for name, k in names:
            out[name] = slice(i, i + k)
            i += k
        return out

    def elements_per_train(self) -> Tensor:
        """``[B, U, M]`` long: how many of each UAV's elements serve each train now."""
        if self._np is None and self._counts is not None:  # the assignment's own counts
            return self._counts.clone()
        return _elements_per_train(self.train_of, self.n_uav, self.n_train)


def _gather_tracks(trains: TrainState) -> tuple[Tensor, Tensor]:
    """Each train's own polyline ``[B, M, P, 3]`` and arc lengths ``[B, M, P]``."""
    b, m = trains.track_of.shape
    p = trains.vertices.shape[-2]
    verts = trains.vertices.gather(1, trains.track_of[..., None, None].expand(b, m, p, 3))
    cl = trains.cum_len.gather(1, trains.track_of[..., None].expand(b, m, p))
    return verts, cl
