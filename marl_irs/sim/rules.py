"""The slot's bookkeeping, written once for both executors: separation, reward, flags and
observation.

Every function here takes arrays of one namespace (``xp``: numpy for the single-environment
executor, torch for batches; :func:`array_api_compat.array_namespace`) with the batch first
(``B``, ``B = 1`` for one environment), and is run by :meth:`marl_irs.sim.Simulator.step` on
either.

Rewards (``cfg.reward``; docs/model.md explains the choice):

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

``cfg.observation = "relative"``: agent ``u`` in its own frame, laid out as fixed-size tokens
(:data:`RELATIVE_TOKENS`) so that a set-structured network can split it for any ``M`` and
``U`` (:mod:`marl_irs.training.set_modules`)::

    own position (3) | BS - own (3) | |BS - own| (1) |                     self  (7)
    per train: train - own (3), vx, vy (2), |train - own| (1)             M x 6
    per other UAV, index order: other - own (3), |other - own| (1)        (U-1) x 4
    1 - t / horizon (1) | log(1 + R̄(k) / scale) (1)                       tail  (2)

differences scaled per axis as the absolute positions are (x, y by ``1/L``, z by
``2/(l_max - l_min)``), distances (metres, 3-D) by ``1/L``, velocities as above. The global
state is the same in both layouts.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import torch
from torch import Tensor

from marl_irs.config import EnvConfig
from marl_irs.geometry import pairwise_distance

__all__ = [
    "RELATIVE_TOKENS",
    "ObservationFrame",
    "StepArrays",
    "StepOutput",
    "count_violations",
    "hard_separation",
    "observation",
    "observation_frame",
    "observation_extra",
    "observation_layout",
    "observation_size",
    "relative_observation",
    "reward_and_flags",
]


@dataclass
class StepOutput:
    """What one :meth:`Simulator.step` returns (all batched over ``B``).

    Attributes:
        obs: ``[B, U, obs_dim]`` observations after the step.
        reward: ``[B]`` shared (cooperative) reward.
        terminated: ``[B]`` bool, a terminal state of the MDP (paper reward's terminations).
        truncated: ``[B]`` bool, the horizon was reached (and the slot did not terminate).
        rates_bps: ``[B, M]`` train rates ``R_m(k)`` in bit/s.
        min_rate_bps: ``[B]`` ``R̄(k) = min_m R_m(k)`` in bit/s.
        train_of: ``[B, U*N]`` long, the train each element serves.
        left_band: ``[B, U]`` bool, the action pushed the UAV out of the altitude band (clamped).
        separation_violations: ``[B]`` long, UAV pairs closer than ``min_separation_m``.
        penalty: ``[B]`` the penalties included in ``reward`` (reward units, ``>= 0``).
    """

    obs: Tensor
    reward: Tensor
    terminated: Tensor
    truncated: Tensor
    rates_bps: Tensor
    min_rate_bps: Tensor
    train_of: Tensor
    left_band: Tensor
    separation_violations: Tensor
    penalty: Tensor

    @property
    def done(self) -> Tensor:
        return self.terminated | self.truncated


class StepArrays(NamedTuple):
    """One slot of one environment in numpy: the fields of :class:`StepOutput` without the
    batch dimension (``reward``, ``min_rate_bps``, ``penalty`` are 0-d arrays)."""

    obs: np.ndarray
    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    rates_bps: np.ndarray
    min_rate_bps: np.ndarray
    train_of: np.ndarray
    left_band: np.ndarray
    separation_violations: np.ndarray
    penalty: np.ndarray

    @property
    def done(self) -> bool:
        return bool(self.terminated) or bool(self.truncated)


def count_violations(uavs: Tensor, dmin: float) -> Tensor:
    """Pairs of UAVs closer than ``dmin``: ``[..., U, 3] -> [...]`` long. On the CPU by numpy on
    a view of the tensor (the distances of :func:`pairwise_distance`, op for op): one
    environment's step would spend ~0.1 ms in torch's dispatch on these few numbers."""
    if uavs.device.type != "cpu" or uavs.requires_grad:
        d = pairwise_distance(uavs)
        return (d < dmin).sum((-1, -2)) // 2
    u = uavs.numpy()
    diff = u[..., :, None, :] - u[..., None, :, :]
    sq = diff[..., 0] * diff[..., 0] + diff[..., 1] * diff[..., 1] + diff[..., 2] * diff[..., 2]
    close = np.sqrt(np.maximum(sq, 1e-12)) < dmin
    n = u.shape[-2]
    close[..., np.arange(n), np.arange(n)] = False  # a UAV and itself
    return torch.from_numpy(np.add.reduce(close, axis=(-1, -2), dtype=np.int64) // 2)


def hard_separation(old: Tensor, new: Tensor, dmin: float) -> Tensor:
    """Cancel the moves (back to ``old``) of UAVs that would end closer than ``dmin`` to
    another.

    Repeated until no moved UAV violates (at most ``U`` rounds); pairs that were already
    too close and did not move stay as they are.
    """
    n_uav = old.shape[-2]
    moved = torch.ones(old.shape[:-1], dtype=torch.bool, device=old.device)
    for _ in range(n_uav):  # each round cancels >= 1 more move or changes nothing (no sync)
        pos = torch.where(moved.unsqueeze(-1), new, old)
        close = pairwise_distance(pos) < dmin
        cancel = (close & (moved.unsqueeze(-1) | moved.unsqueeze(-2))).any(-1) & moved
        moved = moved & ~cancel
    return torch.where(moved.unsqueeze(-1), new, old)


def reward_and_flags(
    xp: Any,
    cfg: EnvConfig,
    min_rate_bps: Any,
    prev_min_rate_bps: Any,
    left_band: Any,
    n_violations: Any,
    scale_bps: Any,
) -> tuple[Any, Any, Any]:
    """``(reward [B], terminated [B], penalty [B])`` of a slot (the module docstring defines
    both rewards).

    Args:
        xp: the array namespace of the inputs.
        min_rate_bps: ``R̄(k) [B]``; prev_min_rate_bps: ``R̄(k-1) [B]``.
        left_band: ``[B, U]`` bool; n_violations: ``[B]`` long (pairs too close).
        scale_bps: ``[B]`` the reward scale.
    """
    ucfg = cfg.uav
    fdt = min_rate_bps.dtype
    sep_penalty = cfg.n_uav > 1 and ucfg.separation == "penalty"
    if cfg.reward == "minrate":
        penalty = ucfg.band_penalty * xp.sum(left_band, axis=-1, dtype=fdt)
        if sep_penalty:
            penalty = penalty + ucfg.separation_penalty * xp.astype(n_violations, fdt)
        reward = min_rate_bps / scale_bps - penalty
        return reward, xp.zeros_like(min_rate_bps, dtype=xp.bool), penalty
    out = left_band.any(-1)
    fell = (min_rate_bps < prev_min_rate_bps) | (min_rate_bps < cfg.r0_bps)
    gain = (min_rate_bps - prev_min_rate_bps) / scale_bps
    grew = xp.where(min_rate_bps > prev_min_rate_bps, gain, 0.0)
    reward = xp.where(out, -1.0, xp.where(fell, 0.0, grew))
    penalty = xp.astype(out, fdt)
    if sep_penalty:
        sep = ucfg.separation_penalty * xp.astype(n_violations, fdt)
        reward = reward - sep
        penalty = sep + penalty
    return reward, out | fell, penalty


@dataclass(frozen=True)
class ObservationFrame:
    """The normalisation of the observation (module docstring),
    in one namespace: ``centre [3]`` and ``inv [3]`` (area centre and inverse half-extents,
    altitude over the band), ``inv_v`` (1 / train speed), ``others [U, U-1]`` (the other UAVs'
    indices of each agent), ``horizon``, the float dtype and ``mode`` (``cfg.observation``)."""

    centre: Any
    inv: Any
    inv_v: float
    others: Any
    horizon: int
    dtype: Any
    mode: str = "absolute"


def observation_frame(cfg: EnvConfig, dtype: torch.dtype, device: torch.device) -> ObservationFrame:
    """The :class:`ObservationFrame` of ``cfg`` in torch (``dtype``, ``device``)."""
    x0, x1, y0, y1 = cfg.area_m
    half = max(0.5 * (x1 - x0), 0.5 * (y1 - y0))
    lo, hi = cfg.uav.l_min_m, cfg.uav.l_max_m
    kw = {"dtype": dtype, "device": device}
    u = cfg.n_uav
    others = [[j for j in range(u) if j != i] for i in range(u)]
    return ObservationFrame(
        centre=torch.tensor([0.5 * (x0 + x1), 0.5 * (y0 + y1), 0.5 * (lo + hi)], **kw),
        inv=torch.tensor([1.0 / half, 1.0 / half, 2.0 / (hi - lo)], **kw),
        inv_v=1.0 / max(cfg.train.speed_mps, 1.0),
        others=torch.tensor(others, dtype=torch.long, device=device),
        horizon=cfg.horizon,
        dtype=dtype,
        mode=cfg.observation,
    )


def shared_parts(
    xp: Any,
    f: ObservationFrame,
    uav: Any,
    bs: Any,
    tpos: Any,
    tvel: Any,
    t: Any,
    min_rate_bps: Any,
    scale_bps: Any,
) -> tuple[Any, Any, Any]:
    """Normalised UAV positions ``[B, U, 3]``, the part common to all agents ``[B, S]``
    (BS, trains x y, trains vx vy) and the tail ``[B, 2]`` (t / horizon, log(1 + R̄ / scale))."""
    b = uav.shape[0]
    own = (uav - f.centre) * f.inv
    bs_n = (bs - f.centre) * f.inv
    tr = ((tpos[..., :2] - f.centre[:2]) * f.inv[:2]).reshape(b, -1)
    tv = (tvel[..., :2] * f.inv_v).reshape(b, -1)
    time = xp.astype(t, f.dtype) / f.horizon
    rate = xp.log1p(min_rate_bps / scale_bps)
    tail = xp.concat([time[:, None], rate[:, None]], axis=-1)
    return own, xp.concat([bs_n, tr, tv], axis=-1), tail


def observation(
    xp: Any,
    f: ObservationFrame,
    uav: Any,
    bs: Any,
    tpos: Any,
    tvel: Any,
    t: Any,
    min_rate_bps: Any,
    scale_bps: Any,
) -> Any:
    """``[B, U, obs_dim]``: own position, the shared part, the other UAVs in index order,
    the tail (:meth:`marl_irs.sim.Simulator.obs_layout`); ``f.mode == "relative"``: the
    tokens of :func:`relative_observation`."""
    if f.mode == "relative":
        return relative_observation(xp, f, uav, bs, tpos, tvel, t, min_rate_bps, scale_bps)
    own, shared, tail = shared_parts(xp, f, uav, bs, tpos, tvel, t, min_rate_bps, scale_bps)
    b, u = uav.shape[0], uav.shape[1]
    if u == 1:  # nothing to broadcast
        return xp.concat([own, shared[:, None, :], tail[:, None, :]], axis=-1)
    others = own[:, f.others].reshape(b, u, 3 * (u - 1))
    shared, tail = (xp.broadcast_to(x[:, None, :], (b, u, x.shape[-1])) for x in (shared, tail))
    return xp.concat([own, shared, others, tail], axis=-1)


class RelativeTokens(NamedTuple):
    """Sizes of the parts of the relative observation (module docstring): the agent's own
    features, one train token, one other-UAV token, the tail."""

    self_dim: int = 7
    train_dim: int = 6
    other_dim: int = 4
    tail_dim: int = 2


#: the token sizes of ``observation = "relative"``
RELATIVE_TOKENS = RelativeTokens()


def observation_layout(cfg: EnvConfig) -> dict[str, slice]:
    """Slices of the per-agent observation vector of ``cfg.observation`` (module docstring);
    the last slice ends at ``obs_dim``. Relative: ``trains`` and ``other_uavs`` hold ``M`` and
    ``U - 1`` tokens of :data:`RELATIVE_TOKENS` sizes, in index order."""
    m, u = cfg.n_train, cfg.n_uav
    if cfg.observation == "relative":
        k = RELATIVE_TOKENS
        names = [
            ("own_position", 3),
            ("bs_relative", 3),
            ("bs_distance", 1),
            ("trains", k.train_dim * m),
            ("other_uavs", k.other_dim * (u - 1)),
            ("time_to_go", 1),
            ("min_rate", 1),
        ]
    else:
        names = [
            ("own_position", 3),
            ("bs", 3),
            ("train_xy", 2 * m),
            ("train_vxy", 2 * m),
            ("other_uavs", 3 * (u - 1)),
            ("time", 1),
            ("min_rate", 1),
        ]
    if observation_extra(cfg):  # the greedy move the action is relative to (sim.residual)
        names.append(("greedy_move", 3))
        if cfg.base_scores:  # and its candidates' relative scores
            names.append(("greedy_scores", observation_extra(cfg) - 3))
    out, i = {}, 0
    for name, n in names:
        out[name] = slice(i, i + n)
        i += n
    return out


def observation_extra(cfg: EnvConfig) -> int:
    """Values after the observation's tail: 3 (the greedy move) with ``action_base =
    "greedy"``, plus ``base_levels^3`` (its candidates' scores: 27 by default) with
    ``base_scores``, else 0."""
    if cfg.action_base != "greedy":
        return 0
    return 3 + (cfg.base_levels**3 if cfg.base_scores else 0)


def observation_size(cfg: EnvConfig) -> int:
    """``obs_dim``, the per-agent observation size of ``cfg`` (:func:`observation_layout`)."""
    return list(observation_layout(cfg).values())[-1].stop


def relative_observation(
    xp: Any,
    f: ObservationFrame,
    uav: Any,
    bs: Any,
    tpos: Any,
    tvel: Any,
    t: Any,
    min_rate_bps: Any,
    scale_bps: Any,
) -> Any:
    """``[B, U, 7 + 6M + 4(U-1) + 2]``: the relative observation (module docstring) of every
    agent, from positions in metres ``uav [B, U, 3]``, ``bs [B, 3]``, ``tpos``, ``tvel``
    ``[B, M, 3]``."""
    b, u, m = uav.shape[0], uav.shape[1], tpos.shape[1]
    k = RELATIVE_TOKENS
    inv_l = f.inv[0]  # 1 / L: distances
    norm = xp.linalg.vector_norm
    own = (uav - f.centre) * f.inv
    to_bs = bs[:, None, :] - uav  # [B, U, 3] m
    parts = [own, to_bs * f.inv, norm(to_bs, axis=-1)[..., None] * inv_l]
    to_tr = tpos[:, None, :, :] - uav[:, :, None, :]  # [B, U, M, 3] m
    vel = xp.broadcast_to(tvel[:, None, :, :2] * f.inv_v, (b, u, m, 2))
    tr_d = norm(to_tr, axis=-1)[..., None] * inv_l
    parts.append(xp.concat([to_tr * f.inv, vel, tr_d], axis=-1).reshape(b, u, k.train_dim * m))
    if u > 1:
        to_o = uav[:, f.others] - uav[:, :, None, :]  # [B, U, U-1, 3] m
        o_d = norm(to_o, axis=-1)[..., None] * inv_l
        parts.append(xp.concat([to_o * f.inv, o_d], axis=-1).reshape(b, u, k.other_dim * (u - 1)))
    to_go = 1.0 - xp.astype(t, f.dtype) / f.horizon
    rate = xp.log1p(min_rate_bps / scale_bps)
    tail = xp.concat([to_go[:, None], rate[:, None]], axis=-1)
    parts.append(xp.broadcast_to(tail[:, None, :], (b, u, 2)))
    return xp.concat(parts, axis=-1)
