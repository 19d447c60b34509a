"""The per-(UAV, train) part of the channel, at each UAV's centre (DESIGN.md §2, eq. 1, 4, 5).

A few values per UAV and train, in float64 (float32 on devices without it): ``log g`` at the
centre, the centre vectors from which :mod:`marl_irs.channel.exact` builds every element's
exponent, and the far-field deviation bound (docs/model.md, "Far-field fast path").
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor

from marl_irs.channel.inputs import check_inputs
from marl_irs.config import ChannelParams

#: log-gain given to blocked links (F = 0): exp(LOG_FLOOR / 2) == 0 in float32 and float64, so
#: both the rates and the amplitudes of blocked links are exactly 0.
LOG_FLOOR = -2000.0


#: log-gain ceiling (g <= e^60 ~ 1e26): only reached at sub-millimetre distances.
LOG_CEIL = 60.0


def _log_dz(dz: Tensor, q: float) -> Tensor:
    """``q log(dz)`` for altitude gaps ``dz``; blocked links (``dz <= 0``, F = 0) get
    :data:`LOG_FLOOR` (finite, so gradients stay finite)."""
    tiny = torch.finfo(dz.dtype).tiny
    val = q * torch.log(dz.clamp_min(tiny))
    return torch.where(dz > 0, val, LOG_FLOOR)


class SmallPart(NamedTuple):
    """The per-(UAV, train) part of the channel, flattened to ``K = prod(batch) * U`` rows.

    Computed in float64 (float32 on devices without it): a few values per UAV and train, so the
    large logarithms never meet float32 and the float32 output stays within ~1e-6 of float64.
    """

    batch: torch.Size  # broadcast batch shape
    n_uav: int
    lc: Tensor  # [K, M] log g at the UAV centre
    dev: Tensor  # [K, M] bound on |log g_n - lc| over the UAV's elements
    vb_x: Tensor  # [K] UAV centre minus BS, x
    vb_y: Tensor  # [K] ... y
    vt_x: Tensor  # [K, M] UAV centre minus train, x
    vt_y: Tensor  # [K, M] ... y
    s_b: Tensor  # [K] |v_b|^2
    s_t: Tensor  # [K, M] |v_t|^2
    c_b: float  # (q + delta_bu) / 2
    c_t: float  # (q + delta_ut) / 2
    log_g_max: float  # upper bound of log g over every element and train
    dev_max: float  # largest dev
    close_t: bool  # some element may be closer than min_dist_m to a train
    close_b: bool  # ... to the BS


def small_part(bs: Tensor, uavs: Tensor, trains: Tensor, p: ChannelParams) -> SmallPart:
    """:class:`SmallPart` of positions ``bs [..., 3]``, ``uavs [..., U, 3]``, ``trains [..., M, 3]``
    (checked), with one host sync for its data-dependent flags."""
    check_inputs(bs, uavs, trains)
    batch = torch.broadcast_shapes(bs.shape[:-1], uavs.shape[:-2], trains.shape[:-2])
    n_uav, n_train = uavs.shape[-2], trains.shape[-2]
    wd = torch.float32 if uavs.device.type == "mps" else torch.float64
    u, b, t = uavs.to(wd), bs.to(wd), trains.to(wd)
    d_bu, d_ut = p.exponents()
    q = p.pattern_exponent
    c_b, c_t = 0.5 * (q + d_bu), 0.5 * (q + d_ut)
    eps = p.min_dist_m
    # coordinate by coordinate: broadcasts over a trailing dimension of 3 cost ~10x more
    (ux, uy, uz), (bx, by, bz), (tx, ty, tz) = u.unbind(-1), b.unbind(-1), t.unbind(-1)

    def to_bs(a_u: Tensor, a_b: Tensor) -> Tensor:  # BS -> UAV centre, [K]
        return (a_u - a_b.unsqueeze(-1)).expand(*batch, n_uav).reshape(-1)

    def to_trains(a_u: Tensor, a_t: Tensor) -> Tensor:  # train -> UAV centre, [K, M]
        return (
            (a_u.unsqueeze(-1) - a_t.unsqueeze(-2))
            .expand(*batch, n_uav, n_train)
            .reshape(-1, n_train)
        )

    vb_x, vb_y, vb_z = to_bs(ux, bx), to_bs(uy, by), to_bs(uz, bz)
    vt_x, vt_y, vt_z = to_trains(ux, tx), to_trains(uy, ty), to_trains(uz, tz)
    s_b = vb_x * vb_x + vb_y * vb_y + vb_z * vb_z
    s_t = vt_x * vt_x + vt_y * vt_y + vt_z * vt_z
    lc = (
        _log_dz(vt_z, q)
        - c_t * torch.log(s_t.clamp_min(eps * eps))
        + (
            _log_dz(vb_z, q) - c_b * torch.log(s_b.clamp_min(eps * eps)) + p.log_gain_constant()
        ).unsqueeze(-1)
    )
    # far-field deviation bound from d_c - r <= d_n <= d_c + r (docs/model.md)
    r = p.array_radius_m
    d_b, d_t = torch.sqrt(s_b), torch.sqrt(s_t)

    def hop_dev(d: Tensor, c: float) -> Tensor:
        lo, mid, hi = (d - r).clamp_min(eps), d.clamp_min(eps), (d + r).clamp_min(eps)
        return (2.0 * c) * torch.log(torch.maximum(mid / lo, hi / mid))

    dev = hop_dev(d_t, c_t) + hop_dev(d_b, c_b).unsqueeze(-1)
    if lc.numel():  # one host sync for every data-dependent branch
        stats = (
            torch.stack(
                [
                    (lc + dev).amax(),
                    dev.amax(),
                    (d_t - r < eps).any().to(wd),
                    (d_b - r < eps).any().to(wd),
                ]
            )
            .detach()
            .tolist()
        )
    else:
        stats = [LOG_FLOOR, 0.0, 0.0, 0.0]
    return SmallPart(
        batch,
        n_uav,
        lc,
        dev,
        vb_x,
        vb_y,
        vt_x,
        vt_y,
        s_b,
        s_t,
        c_b,
        c_t,
        stats[0],
        stats[1],
        bool(stats[2]),
        bool(stats[3]),
    )
