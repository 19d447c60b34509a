"""Trains moving within a slot: stale phases, the slot-averaged rate and its update period.

With phases set for the trains' positions at the last refresh ``t_r`` and the trains at
``x(t)`` (docs/model.md, "Trains moving within a slot"), the coherent rate at ``t`` is

``R_m(t) = B log2(1 + |sum_n i[n,m] a[n,m](t) e^{j(psi[n,m](t) + theta_n(t_r))}|^2)``,
``theta_n(t_r) = -psi[n, m(n)](t_r)`` (quantised with ``phase_bits``),

and the slot's rate is its average ``(1/dt) int_0^dt R_m(t) dt`` with refreshes every
``phase_update_s`` (``EnvConfig.phase_update_s``); the assignment is the slot's (fixed). The
average is the midpoint rule on ``per_update`` sub-steps per refresh period
(:func:`substep_times`). The additive model has no phases: its slot average is the mean of the
instantaneous rates.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import torch
from torch import Tensor

from marl_irs.channel.inputs import resolve_for_trains
from marl_irs.channel.phases import element_phases, los_phase
from marl_irs.channel.rates import phased_rates, rates_from_weights, train_rates
from marl_irs.channel.weights import element_weights
from marl_irs.config import ChannelParams, check_number
from marl_irs.geometry import TrainState

__all__ = [
    "doppler_hz",
    "slot_averaged_rates",
    "stale_phase_rates",
    "substep_times",
    "train_positions_at",
    "update_period_table",
]


def doppler_hz(speed_mps: float, wavelength_m: float) -> float:
    """Maximum Doppler shift ``f_D = v / lambda`` (Hz) of a receiver moving at ``speed_mps``."""
    return speed_mps / wavelength_m


def substep_times(
    dt_s: float, phase_update_s: float | None, per_update: int = 8
) -> tuple[Tensor, Tensor]:
    """Sample times ``t [S]`` and the last refresh time ``t_r [S]`` of each (float64, s).

    The slot ``[0, dt_s)`` is cut into ``P = dt_s / phase_update_s`` refresh periods (one if
    ``None``: phases set at the slot start only), each sampled at the midpoints of
    ``per_update`` equal sub-steps: ``t = j T + (i + 1/2) T / per_update``, ``t_r = j T``,
    ``S = P * per_update``.
    """
    dt_s = check_number("dt_s", dt_s, lo=0.0, lo_open=True)
    per_update = check_number("per_update", per_update, lo=1, hi=1 << 20, integer=True)
    period = dt_s
    if phase_update_s is not None:
        period = check_number("phase_update_s", phase_update_s, lo=0.0, hi=dt_s, lo_open=True)
    n_per = round(dt_s / period)
    if abs(dt_s / period - n_per) > 1e-6:
        raise ValueError(f"phase_update_s = {period!r} must divide dt_s = {dt_s!r}")
    j = torch.arange(n_per, dtype=torch.float64).repeat_interleave(per_update)
    i = torch.arange(per_update, dtype=torch.float64).repeat(n_per)
    t_ref = j * period
    return t_ref + (i + 0.5) * (period / per_update), t_ref


def train_positions_at(trains: TrainState, times: Tensor) -> Tensor:
    """Positions ``[B, S, M, 3]`` of ``trains`` (``[B, M]``) ``times [S]`` seconds later, along
    their tracks (curved ones too) at their speeds."""
    b, m = trains.s_m.shape
    s = times.shape[0]
    t = times.to(trains.s_m.dtype).to(trains.s_m.device)
    arc = trains.s_m.unsqueeze(1) + trains.v_mps.unsqueeze(1) * t[None, :, None]  # [B, S, M]

    def rep(x: Tensor) -> Tensor:
        return x.unsqueeze(1).expand(b, s, *x.shape[1:]).reshape(b * s, *x.shape[1:])

    state = TrainState(
        rep(trains.vertices),
        rep(trains.cum_len),
        rep(trains.track_of),
        arc.reshape(b * s, m),
        rep(trains.v_mps),
    )
    pos, _ = state.positions()
    return pos.reshape(b, s, m, 3)


def stale_phase_rates(
    bs: Tensor,
    uavs: Tensor,
    trains: Tensor,
    train_of: Tensor,
    params: ChannelParams | None = None,
    *,
    phase_trains: Tensor | None = None,
    phase_uavs: Tensor | None = None,
    phase_bits: int | None = None,
    inter_uav: str = "coherent",
) -> Tensor:
    """Coherent train rates ``[..., M]`` at ``bs``, ``uavs``, ``trains`` when every element's
    phase co-phases its train at ``phase_trains`` seen from ``phase_uavs`` (the positions at
    the last refresh; ``None``: the current ones, i.e. :func:`train_rates` co-phased).
    ``inter_uav="incoherent"``: the UAVs' signals add in power (:func:`phased_rates`).

    All inputs share one batch shape ``[...]`` (``bs [..., 3]``, ``uavs [..., U, 3]``,
    ``trains [..., M, 3]``, ``train_of [..., U*N]``); float64 advised (LoS phases of km paths).
    """
    p = resolve_for_trains(params, trains)
    phase_trains = trains if phase_trains is None else phase_trains
    phase_uavs = uavs if phase_uavs is None else phase_uavs
    amp = element_weights(bs, uavs, trains, p, "coherent")
    psi = los_phase(bs, uavs, trains, p)
    theta = element_phases(bs, phase_uavs, phase_trains, train_of, p, phase_bits)
    n_uav = uavs.shape[-2] if inter_uav == "incoherent" else 1
    return phased_rates(amp, psi, theta, train_of, p, n_uav=n_uav)


def slot_averaged_rates(
    bs: Tensor,
    uavs: Tensor,
    trains_sub: Tensor,
    train_of: Tensor,
    params: ChannelParams | None = None,
    *,
    phase_trains_sub: Tensor | None = None,
    model: str = "coherent",
    phase_bits: int | None = None,
    inter_uav: str = "coherent",
) -> Tensor:
    """Slot-averaged train rates ``[..., M]``: the mean over ``S`` sub-steps of the rate of
    trains at ``trains_sub [..., S, M, 3]`` (sample times of :func:`substep_times`) with phases
    set for ``phase_trains_sub [..., S, M, 3]`` (the positions at each sample's last refresh;
    ``None``: refreshed at every sample, full gain).

    ``bs [..., 3]``, ``uavs [..., U, 3]`` (static within the slot) and ``train_of [..., U*N]``
    (the slot's assignment) are shared by the sub-steps. ``model="additive"``: the mean of the
    instantaneous eq. 9 rates (no phases). A static train (``trains_sub`` equal at every
    sub-step) gets exactly its instantaneous rate. ``inter_uav``: how the coherent model
    combines the UAVs (:func:`stale_phase_rates`).
    """
    if trains_sub.dim() < 3 or trains_sub.shape[-1] != 3:
        raise ValueError(
            f"trains_sub must have shape [..., S, M, 3], got {tuple(trains_sub.shape)}"
        )
    batch = trains_sub.shape[:-3]
    s, m = trains_sub.shape[-3], trains_sub.shape[-2]
    full = torch.broadcast_shapes(batch, bs.shape[:-1], uavs.shape[:-2], train_of.shape[:-1])
    bs_s = bs.expand(*full, 3).unsqueeze(-2).expand(*full, s, 3)
    uav_s = uavs.expand(*full, *uavs.shape[-2:]).unsqueeze(-3)
    uav_s = uav_s.expand(*full, s, *uavs.shape[-2:])
    tr_s = trains_sub.expand(*full, s, m, 3)
    to_s = train_of.expand(*full, train_of.shape[-1]).unsqueeze(-2)
    to_s = to_s.expand(*full, s, train_of.shape[-1])
    if model == "additive":
        w = element_weights(bs_s, uav_s, tr_s, params, "additive")
        rates = rates_from_weights(w, to_s, params, "additive")
    elif model == "coherent":
        ph = None if phase_trains_sub is None else phase_trains_sub.expand(*full, s, m, 3)
        rates = stale_phase_rates(
            bs_s,
            uav_s,
            tr_s,
            to_s,
            params,
            phase_trains=ph,
            phase_bits=phase_bits,
            inter_uav=inter_uav,
        )
    else:
        raise ValueError(
            f"model = {model!r} is not allowed: choose one of ['additive', 'coherent']"
        )
    return rates.mean(-2)


def update_period_table(
    bs: Tensor,
    uavs: Tensor,
    trains: TrainState,
    assign: Callable[[Tensor], Tensor],
    params: ChannelParams,
    dt_s: float,
    periods_s: Sequence[float | None],
    *,
    per_update: int = 4,
    max_substep_s: float | None = None,
    phase_bits: int | None = None,
    chunk: int = 256,
) -> list[dict]:
    """Slot-averaged coherent rates against the phase update period, per slot start.

    ``bs [B, 3]``, ``uavs [B, U, 3]`` and ``trains`` (``[B, M]``) give ``B`` slot starts (e.g.
    the slots of one episode); ``assign`` maps coherent weights ``[B, U*N, M]`` to the slot's
    ``train_of [B, U*N]`` (e.g. the max-min solver). Per period ``T`` (``None``: the
    instantaneous rate at the slot start, the default model) one row: ``period_s``,
    ``min_rate_bps`` (mean over the ``B`` slots of ``min_m R_m``), ``mean_rate_bps`` (of
    ``R_m`` over slots and trains), ``substeps``. At least ``per_update`` sub-steps per period,
    more where a sub-step would exceed ``max_substep_s``. Float64; ``chunk`` sub-steps per call.
    """
    pos0, _ = trains.positions()
    train_of = assign(element_weights(bs, uavs, pos0, params, "coherent"))
    rows = []
    for period in periods_s:
        if period is None:
            r = train_rates(bs, uavs, pos0, train_of, params, "coherent", phase_bits)
            n_sub = 1
        else:
            k = per_update
            if max_substep_s is not None:
                k = max(k, math.ceil(period / max_substep_s - 1e-9))
            t, t_ref = substep_times(dt_s, period, k)
            n_sub = t.shape[0]
            total = torch.zeros(pos0.shape[:-1], dtype=pos0.dtype)
            for lo in range(0, n_sub, chunk):
                x = train_positions_at(trains, t[lo : lo + chunk])
                x_ref = train_positions_at(trains, t_ref[lo : lo + chunk])
                part = slot_averaged_rates(
                    bs, uavs, x, train_of, params, phase_trains_sub=x_ref, phase_bits=phase_bits
                )
                total += part * x.shape[1]
            r = total / n_sub
        rows.append(
            {
                "period_s": period,
                "min_rate_bps": float(r.amin(-1).mean()),
                "mean_rate_bps": float(r.mean()),
                "substeps": n_sub,
            }
        )
    return rows
