"""Train rates ``R_m`` of an assignment (eq. 9; coherent: the co-phased amplitude sum; several
UAVs: their amplitude sums added in phase or in power, docs/model.md "Combining across UAVs")."""

from __future__ import annotations

import math

import torch
from torch import Tensor

from marl_irs.channel.inputs import resolve_for_trains, resolve_params
from marl_irs.channel.phases import element_phases, los_phase
from marl_irs.channel.weights import element_weights
from marl_irs.config import RATE_MODELS, ChannelParams
from marl_irs.config.env import INTER_UAV_MODES


def served_weight(weights: Tensor, train_of: Tensor) -> Tensor:
    """``sum_n 1[train_of[n] = m] * w[n, m]`` for every train: ``[..., N, M] -> [..., M]``.

    This is the quantity the assignment maximises the minimum of (``Z`` of eq. 9): the train
    rates in the additive model, the amplitude sums in the coherent one.
    """
    if train_of.shape != weights.shape[:-1]:
        raise ValueError(
            f"train_of must have shape {tuple(weights.shape[:-1])}, got {tuple(train_of.shape)}"
        )
    idx = train_of.long()
    picked = weights.gather(-1, idx.unsqueeze(-1)).squeeze(-1)
    out = torch.zeros(
        weights.shape[:-2] + weights.shape[-1:], dtype=weights.dtype, device=weights.device
    )
    return out.scatter_add(-1, idx, picked)


def uav_amplitude_sums(weights: Tensor, train_of: Tensor, n_uav: int) -> Tensor:
    """``S[u, m] = sum_{n in u} 1[train_of[n] = m] a[n, m]``: each UAV's served amplitude sum
    ``[..., U, M]`` of weights ``[..., U*N, M]`` (elements numbered UAV by UAV) and an
    assignment ``train_of [..., U*N]`` (:func:`served_weight` per UAV)."""
    un, m = weights.shape[-2:]
    if n_uav < 1 or un % n_uav:
        raise ValueError(f"n_uav = {n_uav} must be >= 1 and divide the {un} elements")
    lead = weights.shape[:-2]
    w = weights.reshape(*lead, n_uav, un // n_uav, m)
    return served_weight(w, train_of.reshape(*train_of.shape[:-1], n_uav, un // n_uav))


def incoherent_amplitude(uav_sums: Tensor) -> Tensor:
    """``sqrt(sum_u S[u, m]^2)`` ``[..., M]`` of amplitude sums ``S [..., U, M] >= 0``: the
    amplitude whose square is the power the UAVs deliver together when their signals add in
    power (no phase synchronisation between them). Scaled by the largest term, so it neither
    overflows nor underflows where ``S`` does not, and has finite gradients at ``S = 0``; one
    UAV: ``S`` itself, exactly."""
    top = uav_sums.amax(-2, keepdim=True)
    pos = top > 0
    ratio = uav_sums / torch.where(pos, top, torch.ones_like(top))
    q = torch.where(pos, (ratio * ratio).sum(-2, keepdim=True), torch.ones_like(top))
    return (top * torch.sqrt(q)).squeeze(-2)


def incoherent_rate(
    uav_sums: Tensor, params: ChannelParams | None = None, n_train: int | None = None
) -> Tensor:
    """``B log2(1 + sum_u S[u, m]^2)`` ``[..., M]`` for per-UAV amplitude sums ``S [..., U, M]``
    (:func:`uav_amplitude_sums`, or the magnitudes of complex sums with quantised phases): the
    UAVs' powers add at the train. :func:`coherent_rate` of :func:`incoherent_amplitude`, so the
    band sharing of ``params.multiuser`` applies as there."""
    m = uav_sums.shape[-1] if n_train is None else n_train
    return coherent_rate(incoherent_amplitude(uav_sums), params, m)


def coherent_rate(
    amplitude_sum: Tensor, params: ChannelParams | None = None, n_train: int | None = None
) -> Tensor:
    """``B log2(1 + S^2)`` for a (magnitude of a) coherent amplitude sum ``S >= 0``.

    The one place a coherent SNR becomes a rate. With ``params.multiuser`` orthogonal the
    ``n_train`` trains (default: ``amplitude_sum.shape[-1]``, one sum per train) share the
    band: ``(B/M) log2(1 + S^2)``, ``S`` the amplitude sum in the train's share (as
    :func:`element_weights` of the same ``params`` gives it: its SNR already carries the
    share's factor ``c`` of :meth:`ChannelParams.band_share`).
    """
    p = resolve_params(params)
    if p.multiuser != "multicast":
        m = amplitude_sum.shape[-1] if n_train is None else n_train
        p = p.for_trains(m)
    tiny = torch.finfo(amplitude_sum.dtype).tiny
    log_snr = 2.0 * torch.log(amplitude_sum.clamp_min(tiny))
    rate = torch.nn.functional.softplus(log_snr) * (p.bandwidth_hz / math.log(2.0))
    return torch.where(amplitude_sum > 0, rate, torch.zeros_like(rate))


def rates_from_weights(
    weights: Tensor, train_of: Tensor, params: ChannelParams | None = None, model: str = "additive"
) -> Tensor:
    """Train rates ``R_m`` in bit/s from weights of :func:`element_weights` and an assignment.

    ``additive`` (eq. 9): ``R_m = sum_n i[n, m] R[n, m]``; ``coherent`` with continuous phases:
    ``R_m = B log2(1 + (sum_n i[n, m] a[n, m])^2)``.
    """
    if model not in RATE_MODELS:
        raise ValueError(f"model = {model!r} is not allowed: choose one of {list(RATE_MODELS)}")
    served = served_weight(weights, train_of)
    return served if model == "additive" else coherent_rate(served, params)


def train_rates(
    bs: Tensor,
    uavs: Tensor,
    trains: Tensor,
    train_of: Tensor,
    params: ChannelParams | None = None,
    model: str = "additive",
    phase_bits: int | None = None,
    inter_uav: str = "coherent",
) -> Tensor:
    """Train rates ``R_m`` (bit/s, ``[..., M]``) of an assignment under either rate model.

    ``additive``: eq. 9. ``coherent``: each element co-phases its train; with ``phase_bits``
    the phases are quantised and ``R_m = B log2(1 + |sum_n i[n,m] a[n,m] e^{j(psi+theta)}|^2)``.
    ``inter_uav="incoherent"`` (coherent model): the sum is taken per UAV and the UAVs' powers
    add, ``R_m = B log2(1 + sum_u |sum_{n in u} ...|^2)`` (:func:`incoherent_rate`).
    """
    if inter_uav not in INTER_UAV_MODES:
        raise ValueError(
            f"inter_uav = {inter_uav!r} is not allowed: choose one of {list(INTER_UAV_MODES)}"
        )
    p = resolve_for_trains(params, trains)
    weights = element_weights(bs, uavs, trains, p, model)
    n_uav = uavs.shape[-2] if inter_uav == "incoherent" and model == "coherent" else 1
    if model == "additive" or (phase_bits is None and n_uav == 1):
        return rates_from_weights(weights, train_of, p, model)
    if phase_bits is None:
        return incoherent_rate(uav_amplitude_sums(weights, train_of, n_uav), p)
    psi = los_phase(bs, uavs, trains, p)  # [..., UN, M]
    theta = element_phases(bs, uavs, trains, train_of, p, phase_bits)  # [..., UN]
    return phased_rates(weights, psi, theta, train_of, p, n_uav=n_uav)


def phased_rates(
    weights: Tensor,
    psi: Tensor,
    theta: Tensor,
    train_of: Tensor,
    params: ChannelParams,
    *,
    n_uav: int = 1,
) -> Tensor:
    """Coherent train rates ``B log2(1 + |sum_n i[n,m] a[n,m] e^{j(psi[n,m] + theta_n)}|^2)``
    (``[..., M]``) of amplitudes ``weights = a [..., N, M]``, LoS phases ``psi [..., N, M]`` and
    element phase shifts ``theta [..., N]`` (all of one batch shape; ``params`` already for the
    trains' share of the band, as :func:`train_rates` resolves it). ``n_uav > 1``: the ``N``
    elements are ``n_uav`` UAVs' (UAV by UAV) whose signals add in power,
    ``B log2(1 + sum_u |sum_{n in u} ...|^2)`` (:func:`incoherent_rate`)."""
    idx = train_of.long().unsqueeze(-1)
    err = (psi.gather(-1, idx).squeeze(-1) + theta).to(weights.dtype)  # residual phase
    amp = weights.gather(-1, idx).squeeze(-1)
    n, m = weights.shape[-2:]
    if n_uav < 1 or n % n_uav:
        raise ValueError(f"n_uav = {n_uav} must be >= 1 and divide the {n} elements")
    slot = idx.squeeze(-1)  # (UAV, train) of every element, UAV-major
    if n_uav > 1:
        slot = slot + torch.arange(n, device=slot.device) // (n // n_uav) * m
    shape = weights.shape[:-2] + (n_uav * m,)
    re = torch.zeros(shape, dtype=amp.dtype, device=amp.device).scatter_add(
        -1, slot, amp * torch.cos(err)
    )
    im = torch.zeros(shape, dtype=amp.dtype, device=amp.device).scatter_add(
        -1, slot, amp * torch.sin(err)
    )
    mag = torch.sqrt(re * re + im * im)
    if n_uav == 1:
        return coherent_rate(mag, params)
    return incoherent_rate(mag.unflatten(-1, (n_uav, m)), params)
