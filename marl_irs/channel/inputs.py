"""Argument handling shared by the channel functions: parameters, position tensors, autograd."""

from __future__ import annotations

import torch
from torch import Tensor

from marl_irs.config import ChannelParams


def resolve_params(params: ChannelParams | None) -> ChannelParams:
    """``params``, or the paper's :class:`ChannelParams` for ``None``."""
    if params is None:
        return ChannelParams()
    if not isinstance(params, ChannelParams):
        raise TypeError(f"params must be a ChannelParams, got {type(params).__name__}")
    return params


def resolve_for_trains(params: ChannelParams | None, trains: Tensor) -> ChannelParams:
    """:func:`resolve_params`, then one train's share of the band for the ``M`` trains of
    ``trains [..., M, 3]`` (:meth:`ChannelParams.for_trains`; ``multicast``: unchanged)."""
    p = resolve_params(params)
    if p.multiuser == "multicast" or not isinstance(trains, Tensor) or trains.dim() < 2:
        return p  # malformed trains: check_inputs names the problem
    return p.for_trains(trains.shape[-2])


def check_inputs(bs: Tensor, uavs: Tensor, trains: Tensor) -> None:
    """Raise unless ``bs [..., 3]``, ``uavs [..., U, 3]`` and ``trains [..., M, 3]`` are
    floating-point tensors of one dtype."""
    for name, t, rank in (("bs", bs, 1), ("uavs", uavs, 2), ("trains", trains, 2)):
        if not isinstance(t, Tensor):
            raise TypeError(f"{name} must be a torch.Tensor, got {type(t).__name__}")
        if t.dim() < rank or t.shape[-1] != 3:
            want = "[..., 3]" if rank == 1 else "[..., K, 3]"
            raise ValueError(f"{name} must have shape {want}, got {tuple(t.shape)}")
        if not t.is_floating_point():
            raise TypeError(f"{name} must be a floating-point tensor, got {t.dtype}")
    if not (bs.dtype == uavs.dtype == trains.dtype):
        raise TypeError(
            f"bs, uavs, trains must share a dtype, got {bs.dtype}, {uavs.dtype}, {trains.dtype}"
        )


def needs_grad(*ts: Tensor) -> bool:
    """Whether autograd records an operation on any of ``ts`` (no in-place fast path then)."""
    return torch.is_grad_enabled() and any(t.requires_grad for t in ts)
