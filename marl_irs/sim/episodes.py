"""Episode starts of :class:`marl_irs.sim.Simulator`: scenario sampling and (partial) resets.

A mixin holding the reset half of the simulator's state handling; the step half is in
:mod:`marl_irs.sim.core`, which documents the state.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import torch
from torch import Tensor

from marl_irs.config import check_number
from marl_irs.geometry import TrackSegments, TrainState, point_on_segments, track_segments
from marl_irs.scenario import Scenario, make_scenarios, scenario_to
from marl_irs.sim.hillclimb import (
    episode_steps,
    frozen_scenario,
    is_hillclimb,
    observed_slot,
    reset_slots,
    train_step_s,
)
from marl_irs.sim.residual import base_moves, residual_for
from marl_irs.sim.scales import layout_scale

__all__ = ["EpisodeStarts", "check_seed", "episode_steps"]

#: the seeds ``torch.Generator.manual_seed`` takes without wrapping negative ones around
SEED_MAX = 2**64 - 1


def check_seed(seed: Any, name: str = "seed") -> int | None:
    """``None`` or a non-negative integer (numpy integers too; ``1.5``, ``True``, ``-1`` are
    refused with a :class:`ConfigError`, a ``ValueError``), as a Python ``int``."""
    return None if seed is None else check_number(name, seed, lo=0, hi=SEED_MAX, integer=True)


class EpisodeStarts:
    """``sample_scenarios`` and ``reset`` of :class:`marl_irs.sim.Simulator` (which sets the
    attributes these methods read)."""

    def sample_scenarios(self, n: int) -> Scenario:
        """``n`` initial conditions of ``cfg.layout`` (random ones from the generator)."""
        if self._paper is not None:
            p = self._paper
            t = p.trains
            trains = TrainState(
                t.vertices.expand(n, -1, -1, -1),
                t.cum_len.expand(n, -1, -1),
                t.track_of.expand(n, -1),
                t.s_m.expand(n, -1),
                t.v_mps.expand(n, -1),
            )
            return Scenario(p.bs_m.expand(n, -1), p.uav_start_m.expand(n, -1, -1), trains)
        return make_scenarios(self.cfg, n, self.generator, self.dtype, self.device)

    def reset(
        self,
        mask: Tensor | None = None,
        seed: int | None = None,
        scenario: Scenario | None = None,
        slot: Any = None,
    ) -> Tensor:
        """Start new episodes in the environments of ``mask`` (``[B]`` bool; ``None`` = all).

        Args:
            mask: environments to reset; the others keep their state.
            seed: reseed the generator first (reproducible random layouts).
            scenario: initial conditions to use instead of sampling (batch = number reset).
            slot: ``episode_mode="hillclimb"`` only: the slot ``k`` (in ``[1, horizon]``) the
                trains are frozen at, one integer or one per environment reset; ``None`` =
                drawn uniformly from the generator (:mod:`marl_irs.sim.hillclimb`).

        Returns:
            the observation ``[B, U, obs_dim]`` of all environments.
        """
        seed = check_seed(seed)
        hill = is_hillclimb(self.cfg)
        if slot is not None and not hill:
            raise ValueError("reset(slot=...) needs env.episode_mode = 'hillclimb'")
        if seed is not None:
            self.generator.manual_seed(seed)
        self._train_dt_s = train_step_s(self.cfg)  # what the step advances the trains by
        full = mask is None or bool(torch.as_tensor(mask).all())
        if full:
            idx = None
            n = self.batch_size
        else:
            mask = torch.as_tensor(mask, dtype=torch.bool, device=self.device)
            idx = mask.reshape(self.batch_size).nonzero().squeeze(-1)
            n = int(idx.numel())
            if n == 0:
                return self.observation()
        # the paper layout starts every episode alike: one environment keeps its first slot
        cached = (
            self.single is not None
            and scenario is None
            and self._paper is not None
            and self.cfg.assignment != "random"
            and not hill  # hill-climb: a new slot per episode
        )
        if cached and self._paper_start is not None:
            sc, seg, pos0, tan0, rates0, train_of0 = self._paper_start
            counts0 = None  # the numpy executor: counted from train_of
            scale = None
        else:
            sc = scenario if scenario is not None else self.sample_scenarios(n)
            if sc.batch_size != n:
                raise ValueError(
                    f"scenario has batch {sc.batch_size}, {n} environments are being reset"
                )
            sc = scenario_to(sc, self.dtype, self.device)
            scale = self._layout_scales(sc)  # before freezing: over the whole schedule
            if hill:  # the trains where the schedule has them at slot k (frozen there)
                k = reset_slots(self.cfg, n, self.generator, slot).to(self.device)
                sc = frozen_scenario(sc, k, self.cfg.dt_s)
            seg = track_segments(*sc.trains.gathered_tracks())
            pos0, tan0 = point_on_segments(seg, sc.trains.s_m)
            rates0, train_of0, counts0 = self._slot_rates(sc.bs_m, sc.uav_start_m, pos0)
            if cached:  # never written in place: B = 1 resets replace these tensors
                self._paper_start = (sc, seg, pos0, tan0, rates0, train_of0)
        if full:
            self._reset_all(sc, seg, pos0, tan0, rates0, train_of0, counts0)
            if scale is not None:
                self.scale_bps = scale
            self._slot = k if hill else None  # the frozen slot of each environment
        else:
            self._reset_some(idx, sc, seg, pos0, tan0, rates0, train_of0, counts0)
            if scale is not None:
                self.scale_bps[idx] = scale
            if hill:
                self._slot[idx] = k
        self._views = None  # the step's numpy views of the state (one environment)
        self._refresh_base()
        return self.observation()

    def _refresh_base(self) -> None:
        """``base_action [B, U, 3]``: the greedy move of every environment for its next slot
        (``action_base = "greedy"``, :mod:`marl_irs.sim.residual`), else ``None``; and
        ``base_obs``, the values the observation ends with (the move, and with
        ``base_scores`` the candidates' scores)."""
        self.base_action = self.base_obs = None
        if self.cfg.action_base == "greedy":
            self.base_action, self.base_obs = base_moves(
                self.cfg, self.bs, self.uav, self.next_train_positions(), self.scale_bps
            )

    def next_train_positions(self) -> Tensor:
        """Train positions ``[B, M, 3]`` at the start of the next slot (the known schedule: the
        trains advanced by ``dt_s``), where every one-step lookahead plans its move."""
        return self.train_positions(self.trains.advanced(self.cfg.dt_s).s_m)[0]

    def action_for(self, move: Tensor) -> Tensor:
        """The action that makes the moves ``move [B, U, 3]`` (a controller's choice): ``move``
        itself, or with ``action_base = "greedy"`` its residual over the greedy move."""
        if self.base_action is None:
            return move
        move = torch.as_tensor(move, device=self.device)
        return residual_for(self.base_action, move, self.cfg.residual_power)

    def _layout_scales(self, sc: Scenario) -> Tensor | None:
        """``[n]`` reward scales of the layouts being reset with ``reward_scale_of`` =
        ``"layout"`` or ``"greedy"`` (:func:`marl_irs.sim.layout_scale`; the paper layout's
        equals the constant one), else
        ``None`` (the constant ``reward_scale_bps`` of every episode)."""
        cfg = self.cfg
        if cfg.reward_scale_of == "paper" or cfg.reward_scale_bps is not None:
            return None
        if cfg.layout == "paper":
            return None
        return layout_scale(cfg, sc).to(self.dtype)

    @property
    def frozen_slot(self) -> Tensor | None:
        """``[B]`` long: the slot each environment's trains are frozen at
        (``episode_mode="hillclimb"``), else ``None``."""
        return self._slot

    def _obs_t(self, t: Any) -> Any:
        """The slot count the observation shows (:func:`marl_irs.sim.hillclimb.observed_slot`)."""
        return observed_slot(t, self._slot)

    def _reset_all(self, sc, seg, pos0, tan0, rates0, train_of0, counts0) -> None:
        b, kw = self.batch_size, {"device": self.device}
        self.bs = sc.bs_m.clone()
        self.uav = sc.uav_start_m.clone()
        fields = dataclasses.fields(TrainState)
        self.trains = TrainState(*(getattr(sc.trains, f.name).clone() for f in fields))
        self._set_segments(seg)
        self._tpos, self._tvel = pos0, tan0 * sc.trains.v_mps.unsqueeze(-1)
        self.t = torch.zeros(b, dtype=torch.long, **kw)
        self.rates_bps = rates0
        self.min_rate_bps = rates0.amin(-1)
        self.train_of = train_of0
        self._counts = counts0
        self.scale_bps = torch.full((b,), self.reward_scale_bps, dtype=self.dtype, **kw)
        self.done = torch.zeros(b, dtype=torch.bool, **kw)
        first = torch.full((b,), -1, dtype=torch.long, **kw)
        self.episode = getattr(self, "episode", first) + 1
        if self.record_paths:
            shape = (b, self.horizon + 1, self.n_uav, 3)
            self.path = torch.zeros(shape, dtype=self.dtype, **kw)
            self.path[:, 0] = self.uav

    def _reset_some(self, idx, sc, seg, pos0, tan0, rates0, train_of0, counts0) -> None:
        self.bs[idx] = sc.bs_m
        self.uav[idx] = sc.uav_start_m
        tr, sv = self.trains, sc.trains
        p_have, p_new = tr.vertices.shape[-2], sv.vertices.shape[-2]
        if p_new != p_have:
            raise ValueError(
                f"scenario tracks have {p_new} vertices, the simulator's have {p_have}"
            )
        for f in dataclasses.fields(TrainState):
            getattr(tr, f.name)[idx] = getattr(sv, f.name)
        self._seg.index_put_(idx, seg)
        self._tpos = self._tpos.index_put((idx,), pos0)
        self._tvel = self._tvel.index_put((idx,), tan0 * sv.v_mps.unsqueeze(-1))
        self.t[idx] = 0
        self.rates_bps[idx] = rates0
        self.min_rate_bps[idx] = rates0.amin(-1)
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

    def _set_segments(self, seg: TrackSegments) -> None:
        self._seg = seg
        if self.single is not None:  # numpy views, shared with the tensors
            self._seg_np = TrackSegments(
                *(getattr(seg, f.name).numpy() for f in dataclasses.fields(TrackSegments))
            )
