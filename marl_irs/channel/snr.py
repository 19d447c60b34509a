"""Per-element log SNR ``log g[n, m]`` (eq. 1, 4, 5) and the far-field error bound."""

from __future__ import annotations

from torch import Tensor

from marl_irs.channel.centre import LOG_CEIL, LOG_FLOOR, small_part
from marl_irs.channel.exact import exact_exponent, far_to_logical, to_logical
from marl_irs.channel.inputs import needs_grad, resolve_for_trains, resolve_params
from marl_irs.config import ChannelParams


def log_element_snr(
    bs: Tensor, uavs: Tensor, trains: Tensor, params: ChannelParams | None = None
) -> Tensor:
    """Natural log of the per-element received SNR ``g[n, m]`` (eq. 1, 4, 5; DESIGN.md §2).

    ``log g = log C + q log dz_b - (q + delta_bu)/2 log d_b^2``
    ``+ q log dz_t - (q + delta_ut)/2 log d_t^2``
    with ``cos(theta) = dz / d`` (eq. 1, ``F = cos^q``), ``beta(d) = rho0 (d/d0)^-delta`` (eq. 4)
    and ``C`` from :meth:`ChannelParams.log_gain_constant` (Tang: ``delta = 2`` on both hops).

    Args:
        bs: base-station position ``[..., 3]`` (metres).
        uavs: UAV positions ``[..., U, 3]``.
        trains: train positions ``[..., M, 3]``.
        params: channel constants; ``None`` = the paper's.

    Returns:
        ``[..., U*N, M]``, elements numbered UAV by UAV, ``n = i * ny + j`` within a UAV.
        Entries are in ``[LOG_FLOOR, LOG_CEIL]``. With ``params.multiuser`` orthogonal it is the
        SNR in the train's share of the band (:meth:`ChannelParams.for_trains`).
    """
    p = resolve_for_trains(params, trains)
    sm = small_part(bs, uavs, trains, p)
    dtype = uavs.dtype
    if p.far_field:
        return far_to_logical(sm.lc.clamp(LOG_FLOOR, LOG_CEIL).to(dtype), sm, p.n_elements)
    e, _, layout = exact_exponent(sm, p, 1.0, 0.0, dtype, not needs_grad(bs, uavs, trains))
    return to_logical(e.clamp(LOG_FLOOR, LOG_CEIL), layout, sm, p.n_elements)


def far_field_log_error_bound(
    bs: Tensor, uavs: Tensor, trains: Tensor, params: ChannelParams | None = None
) -> Tensor:
    """Bound ``[..., U, M]`` (float64) on ``|log g[n, m] - log g_centre[u, m]|`` over the
    elements ``n`` of UAV ``u``: the error of the far-field fast path in ``log g``.

    ``(q + delta_bu) log(d_b / (d_b - r)) + (q + delta_ut) log(d_t / (d_t - r))``, ``r`` the
    array's half-diagonal (:attr:`ChannelParams.array_radius_m`), ``d`` the centre distances
    (docs/model.md, "Far-field fast path").
    """
    p = resolve_params(params)
    sm = small_part(bs, uavs, trains, p)
    return sm.dev.reshape(*sm.batch, sm.n_uav, sm.lc.shape[-1])
