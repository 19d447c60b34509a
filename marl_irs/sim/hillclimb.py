"""Algorithm 1 read as a hill-climb per slot (issue 15, item 3): episodes with the trains frozen.

The paper's reward (eq. 13 as printed, eq. 15 by its LaTeX label in these docs) ends an
episode when ``R̄`` stops improving, and its Algorithm 1 nests an inner loop over
``t ∈ T_max`` inside each slot ``k``. Read literally, an episode moves the UAV while the trains
stay where they are at slot ``k``. ``EnvConfig.episode_mode = "hillclimb"`` makes that the
simulator's episode (docs/model.md, "Algorithm 1 as a hill-climb per slot"):

* at reset, a slot ``k`` is drawn uniformly from ``{1, ..., horizon}`` (the slots of the
  objective ``Σ_k R̄(k)``) from the simulator's generator, per environment reset, and the trains
  are put where the episode's schedule has them at slot ``k``:
  ``s_m(k) = s_m(0) + v_m k dt`` (:func:`frozen_scenario`); the UAV starts at the scenario's
  start (the SU point or ``uav.start_m`` on the paper layout), whatever ``k``;
* every step moves the UAVs (C6, C7 and the separation rule as in the default mode) while the
  trains stay at slot ``k`` (:func:`train_step_s` is 0);
* the reward is the paper's (``reward = "paper"`` is required): ``-1`` and terminate if a UAV
  left the band, ``0`` and terminate if ``R̄(t) < R̄(t-1)`` or ``< R0``, else the growth
  ``(R̄(t) - R̄(t-1)) / scale``; ``R̄(0)`` is the rate at the reset positions;
* the episode is truncated after ``hillclimb_steps`` (``T_max``) steps
  (:func:`episode_steps`, the simulator's ``horizon`` in this mode);
* the observation's time entry is the frozen slot, ``k / horizon`` (constant over the
  episode, :func:`observed_slot`), so that a policy trained on these episodes sees the same
  input when it is flown on the moving-train episode at slot ``k``; the observed train
  velocities stay the schedule's.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

from marl_irs.config import EnvConfig
from marl_irs.geometry import TrainState
from marl_irs.scenario import Scenario

__all__ = [
    "draw_slots",
    "episode_steps",
    "frozen_scenario",
    "is_hillclimb",
    "observed_slot",
    "reset_slots",
    "train_step_s",
]


def is_hillclimb(cfg: EnvConfig) -> bool:
    """Whether ``cfg`` runs the hill-climb episodes of this module."""
    return cfg.episode_mode == "hillclimb"


def episode_steps(cfg: EnvConfig) -> int:
    """Steps per episode: ``hillclimb_steps`` (``T_max``) in hill-climb mode, else ``horizon``."""
    return cfg.hillclimb_steps if is_hillclimb(cfg) else cfg.horizon


def train_step_s(cfg: EnvConfig) -> float:
    """How far (in seconds of schedule) the trains advance per step: 0 in hill-climb mode
    (frozen at the reset's slot), else ``dt_s``."""
    return 0.0 if is_hillclimb(cfg) else cfg.dt_s


def draw_slots(cfg: EnvConfig, n: int, generator: torch.Generator) -> Tensor:
    """``n`` slots ``k`` uniform on ``{1, ..., horizon}`` (``[n]`` long, CPU) from
    ``generator``."""
    return torch.randint(1, cfg.horizon + 1, (n,), generator=generator)


def reset_slots(cfg: EnvConfig, n: int, generator: torch.Generator, slot: Any) -> Tensor:
    """The slots of ``n`` environments being reset: ``slot`` (an integer or ``n`` integers in
    ``[1, horizon]``) or, if ``None``, :func:`draw_slots`. A bad ``slot`` raises ``ValueError``
    naming the allowed range."""
    if slot is None:
        return draw_slots(cfg, n, generator)
    k = torch.as_tensor(slot)
    if k.is_floating_point() or k.is_complex() or k.dtype == torch.bool:
        raise ValueError(f"slot must hold integers, got dtype {k.dtype}")
    k = k.to(torch.long).reshape(-1)
    if k.numel() == 1:
        k = k.expand(n)
    if k.numel() != n:
        raise ValueError(f"slot has {k.numel()} entries, {n} environments are being reset")
    if bool((k < 1).any() | (k > cfg.horizon).any()):
        raise ValueError(f"slot = {k.tolist()} is out of range: must be in [1, {cfg.horizon}]")
    return k.clone()


def frozen_scenario(sc: Scenario, slot: Tensor, dt_s: float) -> Scenario:
    """``sc`` with its trains where the schedule has them at ``slot`` (``[B]`` long):
    arc length ``s_m + v_mps * slot * dt_s`` (float64, then ``sc``'s dtype); the base station
    and the UAV start are unchanged."""
    tr = sc.trains
    k_s = slot.to(device=tr.s_m.device, dtype=torch.float64)[:, None] * float(dt_s)
    s_m = (tr.s_m.double() + tr.v_mps.double() * k_s).to(tr.s_m.dtype)
    trains = TrainState(tr.vertices, tr.cum_len, tr.track_of, s_m, tr.v_mps)
    return Scenario(sc.bs_m, sc.uav_start_m, trains)


def observed_slot(t: Any, slot: Tensor | None) -> Any:
    """The slot count the observation shows: ``t`` (slots done) in the default mode
    (``slot is None``), else the frozen slot ``[B]`` in ``t``'s namespace (a numpy view for the
    one-environment executor)."""
    if slot is None:
        return t
    return slot if isinstance(t, Tensor) else slot.numpy()
