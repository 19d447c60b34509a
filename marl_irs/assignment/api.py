"""The entry point :func:`solve` (eq. 9): input checks, dispatch to the methods, and
:func:`objective_of`."""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import torch
from torch import Tensor

from marl_irs.assignment.base import Assignment
from marl_irs.assignment.exact import solve_exact
from marl_irs.assignment.fast import solve_fast
from marl_irs.assignment.fixed import solve_fixed
from marl_irs.channel import served_weight

#: time limit of ``method="exact"`` when ``time_limit_s`` is None (seconds, per instance).
DEFAULT_TIME_LIMIT_S = 10.0
METHODS: tuple[str, ...] = ("exact", "fast", "equal", "random")


def _check_weights(weights: Any, batched_ok: bool) -> tuple[Any, bool, bool]:
    """Validate; return (array or tensor, is_torch, is_batched)."""
    is_torch = isinstance(weights, Tensor)
    if is_torch:
        w = weights.detach()
        if not w.is_floating_point():
            w = w.double()
        shape = tuple(w.shape)
        finite = nonneg = True
        if w.numel():
            # one cheap pass each: a sum of non-negative finite values is finite unless it
            # overflows; only then (or on failure) run the elementwise checks. Elements that
            # share memory (stride 0: far-field weights) are checked once.
            probe = w[..., :1, :] if w.dim() >= 2 and w.stride(-2) == 0 else w
            lo = probe.amin()
            if not (bool(lo >= 0) and bool(torch.isfinite(probe.sum()))):
                finite = bool(torch.isfinite(probe).all())
                nonneg = bool((probe[~torch.isnan(probe)] >= 0).all())
    else:
        try:
            w = np.asarray(weights, dtype=np.float64)
        except (TypeError, ValueError):
            raise TypeError(
                f"weights must be an array or tensor of numbers, got {type(weights).__name__}"
            ) from None
        shape = w.shape
        finite = bool(np.isfinite(w).all())
        nonneg = bool((w[~np.isnan(w)] >= 0).all())
    if len(shape) not in (2, 3) or (len(shape) == 3 and not batched_ok):
        want = "[N, M] or [B, N, M]" if batched_ok else "[N, M]"
        raise ValueError(f"weights must have shape {want}, got {shape}")
    n, m = shape[-2], shape[-1]
    if n < 1 or m < 1:
        raise ValueError(f"weights need at least one element and one train, got shape {shape}")
    if m > n:
        raise ValueError(
            f"more trains than elements (M = {m} > N = {n}): every train needs an element"
        )
    if not finite:
        raise ValueError("weights contain NaN or inf")
    if not nonneg:
        raise ValueError("weights must be >= 0")
    return w, is_torch, len(shape) == 3


def objective_of(weights: Any, train_of: Any) -> Any:
    """``min_m sum_n 1[train_of[n] = m] w[n, m]`` (``Z`` of eq. 9) for ``[..., N, M]`` weights."""
    if isinstance(weights, Tensor):
        return (
            served_weight(weights, torch.as_tensor(train_of, device=weights.device)).min(-1).values
        )
    w = np.asarray(weights, dtype=np.float64)
    t = np.asarray(train_of)
    picked = np.take_along_axis(w, t[..., None].astype(np.int64), -1)[..., 0]
    if w.ndim == 2:
        served = np.bincount(t, weights=picked, minlength=w.shape[1])
    else:
        served = np.stack(
            [np.bincount(t[b], weights=picked[b], minlength=w.shape[-1]) for b in range(w.shape[0])]
        )
    return served.min(-1)


def solve(
    weights: Any,
    method: str = "exact",
    *,
    rel_gap: float = 0.0,
    time_limit_s: float | None = None,
    seed: int | None = None,
) -> Assignment:
    """Assign every element to one train, maximising the minimum served weight (eq. 9).

    Args:
        weights: ``[N, M]`` (or ``[B, N, M]``) array or tensor, finite and ``>= 0``, from
            :func:`marl_irs.channel.element_weights` (either rate model). ``M <= N``.
        method: ``"exact"``, ``"fast"``, ``"equal"`` or ``"random"`` (module docstring).
        rel_gap: ``exact`` stops once ``objective >= bound (1 - rel_gap)`` is certified
            (``0``: proven optimal to ``OPT_RTOL``). Ignored by the other methods.
        time_limit_s: ``exact`` only: wall-clock limit per instance (default
            :data:`DEFAULT_TIME_LIMIT_S`). The primal heuristic always finishes (it is
            polynomial); the search stops at the limit and returns the best assignment with
            ``optimal=False``, ``status="time_limit"`` and an
            :class:`AssignmentTimeLimitWarning`. Instances too large for CP-SAT may end
            earlier, unproven: ``status="incomplete"``, :class:`AssignmentNotProvenWarning`.
        seed: ``random``: the generator seed; ``exact``: CP-SAT's random seed.

    Returns:
        :class:`Assignment` with numpy fields for numpy input and tensors (on the input's
        device) for tensor input; ``[B]``-shaped objective/bound/optimal for a batch.

    Raises:
        ValueError: bad shape, ``M > N``, NaN/inf or negative weights, unknown method,
            negative ``rel_gap`` or non-positive ``time_limit_s``.
    """
    if method not in METHODS:
        raise ValueError(f"method = {method!r} is not allowed: choose one of {list(METHODS)}")
    if (
        isinstance(rel_gap, bool)
        or not isinstance(rel_gap, (int, float))
        or not (0.0 <= rel_gap < 1.0)
    ):
        raise ValueError(f"rel_gap = {rel_gap!r} must be a number in [0, 1)")
    if time_limit_s is not None and (
        isinstance(time_limit_s, bool)
        or not isinstance(time_limit_s, (int, float))
        or not (time_limit_s > 0)
        or not math.isfinite(time_limit_s)
    ):
        raise ValueError(
            f"time_limit_s = {time_limit_s!r} must be a positive finite number or None"
        )
    w, is_torch, batched = _check_weights(weights, batched_ok=True)
    t0 = time.perf_counter()
    if method == "fast":
        return solve_fast(w, is_torch, batched, t0)
    if method in ("equal", "random"):
        return solve_fixed(w, method, is_torch, batched, seed, t0)
    limit_s = DEFAULT_TIME_LIMIT_S if time_limit_s is None else float(time_limit_s)
    return solve_exact(w, is_torch, batched, rel_gap, limit_s, seed, t0)


def solve_fast_unchecked(weights: Tensor) -> Assignment:
    """``solve(weights, "fast")`` for a floating ``[N, M]`` / ``[B, N, M]`` tensor known to be
    finite and ``>= 0`` (the channel's output: :func:`marl_irs.sim.assign`), without the two
    validating passes over it (~0.6 ms of the ~10 ms at ``B = 4096``). Same result."""
    if weights.dim() not in (2, 3) or weights.shape[-1] > weights.shape[-2]:
        return solve(weights, "fast")  # let solve() explain what is wrong
    return solve_fast(weights.detach(), True, weights.dim() == 3, time.perf_counter())
