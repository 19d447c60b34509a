"""Train rates ``R_m`` of an assignment (eq. 9; coherent: the co-phased amplitude sum)."""

from __future__ import annotations

import math

import torch
from torch import Tensor

from marl_irs.channel.inputs import resolve_for_trains, resolve_params
from marl_irs.channel.phases import element_phases, los_phase
from marl_irs.channel.weights import element_weights
from marl_irs.config import RATE_MODELS, ChannelParams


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
) -> Tensor:
    """Train rates ``R_m`` (bit/s, ``[..., M]``) of an assignment under either rate model.

    ``additive``: eq. 9. ``coherent``: each element co-phases its train; with ``phase_bits``
    the phases are quantised and ``R_m = B log2(1 + |sum_n i[n,m] a[n,m] e^{j(psi+theta)}|^2)``.
    """
    p = resolve_for_trains(params, trains)
    weights = element_weights(bs, uavs, trains, p, model)
    if model == "additive" or phase_bits is None:
        return rates_from_weights(weights, train_of, p, model)
    psi = los_phase(bs, uavs, trains, p)  # [..., UN, M]
    theta = element_phases(bs, uavs, trains, train_of, p, phase_bits)  # [..., UN]
    return phased_rates(weights, psi, theta, train_of, p)


def phased_rates(
    weights: Tensor, psi: Tensor, theta: Tensor, train_of: Tensor, params: ChannelParams
) -> Tensor:
    """Coherent train rates ``B log2(1 + |sum_n i[n,m] a[n,m] e^{j(psi[n,m] + theta_n)}|^2)``
    (``[..., M]``) of amplitudes ``weights = a [..., N, M]``, LoS phases ``psi [..., N, M]`` and
    element phase shifts ``theta [..., N]`` (all of one batch shape; ``params`` already for the
    trains' share of the band, as :func:`train_rates` resolves it)."""
    idx = train_of.long().unsqueeze(-1)
    err = (psi.gather(-1, idx).squeeze(-1) + theta).to(weights.dtype)  # residual phase
    amp = weights.gather(-1, idx).squeeze(-1)
    m = weights.shape[-1]
    shape = weights.shape[:-2] + (m,)
    re = torch.zeros(shape, dtype=amp.dtype, device=amp.device).scatter_add(
        -1, idx.squeeze(-1), amp * torch.cos(err)
    )
    im = torch.zeros(shape, dtype=amp.dtype, device=amp.device).scatter_add(
        -1, idx.squeeze(-1), amp * torch.sin(err)
    )
    return coherent_rate(torch.sqrt(re * re + im * im), params)
