"""Phase design and rates of an assignment (thin wrappers over :mod:`marl_irs.channel`)."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import Tensor

from marl_irs.channel import ChannelParams, element_phases, train_rates


def phases(
    bs: Tensor,
    uavs: Tensor,
    trains: Tensor,
    train_of: Any,
    params: ChannelParams | None = None,
    bits: int | None = None,
) -> Tensor:
    """Element phases ``[..., U*N]`` (float64, radians) co-phasing each element's train.

    Continuous for ``bits=None``, else quantised to ``2^bits`` levels
    (:func:`marl_irs.channel.element_phases`).
    """
    return element_phases(bs, uavs, trains, _as_index(train_of, bs), params, bits)


def rates(
    bs: Tensor,
    uavs: Tensor,
    trains: Tensor,
    train_of: Any,
    params: ChannelParams | None = None,
    model: str = "additive",
    phase_bits: int | None = None,
) -> Tensor:
    """Train rates ``R_m`` (bit/s, ``[..., M]``) of an assignment under either rate model,
    with the phases of :func:`phases` (:func:`marl_irs.channel.train_rates`)."""
    return train_rates(bs, uavs, trains, _as_index(train_of, bs), params, model, phase_bits)


def _as_index(train_of: Any, like: Tensor) -> Tensor:
    if isinstance(train_of, Tensor):
        return train_of.to(like.device).long()
    return torch.as_tensor(np.asarray(train_of), dtype=torch.long, device=like.device)
