"""LoS phases of the BS -> element -> train paths and the co-phasing element shifts (eq. 5)."""

from __future__ import annotations

import math

import torch
from torch import Tensor

from marl_irs.channel.inputs import check_inputs, resolve_params
from marl_irs.config import ChannelParams, check_number
from marl_irs.geometry import element_positions


def los_phase(
    bs: Tensor, uavs: Tensor, trains: Tensor, params: ChannelParams | None = None
) -> Tensor:
    """LoS phase ``-2 pi (d_bn + d_nm) / lambda`` of the path BS -> element n -> train m.

    Computed in float64 (path lengths of kilometres at centimetre wavelengths), returned as
    ``[..., U*N, M]`` float64 in ``(-pi, pi]``.
    """
    p = resolve_params(params)
    check_inputs(bs, uavs, trains)
    pos = element_positions(uavs.double(), p)  # [..., UN, 3]
    d_b = torch.linalg.vector_norm(pos - bs.double().unsqueeze(-2), dim=-1)  # [..., UN]
    d_t = torch.linalg.vector_norm(pos.unsqueeze(-2) - trains.double().unsqueeze(-3), dim=-1)
    path = d_b.unsqueeze(-1) + d_t
    cycles = path / p.wavelength_m
    frac = cycles - torch.floor(cycles)  # fractional wavelengths, exact enough in float64
    return torch.remainder(-2.0 * math.pi * frac + math.pi, 2.0 * math.pi) - math.pi


def quantize_phase(phase: Tensor, bits: int | None) -> Tensor:
    """Round phases to the nearest of ``2^bits`` levels ``k 2 pi / 2^bits`` (``None``: as is)."""
    if bits is None:
        return phase
    check_number("phase_bits", bits, lo=1, hi=16, integer=True)
    step = 2.0 * math.pi / (2**bits)
    return torch.round(phase / step) * step


def element_phases(
    bs: Tensor,
    uavs: Tensor,
    trains: Tensor,
    train_of: Tensor,
    params: ChannelParams | None = None,
    bits: int | None = None,
) -> Tensor:
    """Phase shift of each element, co-phasing the train it serves (``[..., U*N]``, float64).

    Element ``n`` serving train ``m`` cancels its LoS phase: ``theta_n = -psi[n, m]``,
    quantised to ``bits`` bits if given (eq. 5's ``Phi``).
    """
    psi = los_phase(bs, uavs, trains, params)
    own = psi.gather(-1, train_of.long().unsqueeze(-1)).squeeze(-1)
    return quantize_phase(torch.remainder(-own, 2.0 * math.pi), bits)
