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
from marl_irs.assignment.exact import DEFAULT_WORK_LIMIT, solve_exact
from marl_irs.assignment.fast import solve_fast
from marl_irs.assignment.fixed import solve_fixed
from marl_irs.channel import served_weight
from marl_irs.config import REL_GAP_RANGE, ConfigError, check_number

#: former default wall-clock limit of ``method="exact"`` (seconds, per instance); since the
#: work limit, ``time_limit_s=None`` means no wall-clock limit (kept for callers that name it)
DEFAULT_TIME_LIMIT_S = 10.0
METHODS: tuple[str, ...] = ("exact", "fast", "equal", "random")
#: headroom below the float maximum for the sum of one instance's weights: every bound and
#: objective is a sum of at most all of them, times ``1 + BOUND_SLACK``, so none can overflow
WEIGHT_SUM_HEADROOM = 2.0**-10


def _max_weight_sum(dtype: Any) -> float:
    """The largest accepted sum of one instance's weights for floating ``dtype``."""
    fmax = torch.finfo(dtype).max if isinstance(dtype, torch.dtype) else np.finfo(dtype).max
    return float(fmax) * WEIGHT_SUM_HEADROOM


def _check_weight_sums(total: float, per_instance: Any, dtype: Any, count: int) -> None:
    """Refuse weights whose sums would overflow: ``total`` is the sum over the whole input (one
    cheap pass); only when it is too large are the ``per_instance`` sums (a callable) read."""
    limit = _max_weight_sum(dtype)
    if total <= limit:
        return
    worst = float(per_instance())
    if not worst <= limit:
        got = "overflow" if math.isinf(worst) else f"sum to {worst:g}"
        raise ValueError(
            f"weights are too large: an instance's {count} weights {got}, "
            f"above {limit:g} (the {dtype} maximum / 1024), so its objective and bound would "
            "overflow; rescale the weights (the assignment does not change with the scale)"
        )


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
            shared = w.dim() >= 2 and w.stride(-2) == 0
            probe = w[..., :1, :] if shared else w
            lo = probe.amin()
            total = probe.sum()
            if not (bool(lo >= 0) and bool(torch.isfinite(total))):
                finite = bool(torch.isfinite(probe).all())
                nonneg = bool((probe[~torch.isnan(probe)] >= 0).all())
            if finite and nonneg and w.dim() in (2, 3):
                rows = w.shape[-2] if shared else 1

                def per_instance() -> float:
                    s = probe.double().sum((-2, -1)) * rows
                    return float(s.max())

                _check_weight_sums(float(total) * rows, per_instance, w.dtype, w.shape[-2:].numel())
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
        if finite and nonneg and w.size and w.ndim in (2, 3):
            with np.errstate(over="ignore"):
                _check_weight_sums(
                    float(w.sum()),
                    lambda: w.sum(axis=(-2, -1)).max(),
                    w.dtype,
                    shape[-2] * shape[-1],
                )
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
    work_limit: float | None = None,
) -> Assignment:
    """Assign every element to one train, maximising the minimum served weight (eq. 9).

    Args:
        weights: ``[N, M]`` (or ``[B, N, M]``) array or tensor, finite and ``>= 0``, from
            :func:`marl_irs.channel.element_weights` (either rate model). ``M <= N``.
        method: ``"exact"``, ``"fast"``, ``"equal"`` or ``"random"`` (module docstring).
        rel_gap: ``exact`` stops once ``objective >= bound (1 - rel_gap)`` is certified
            (``0``: proven optimal to ``OPT_RTOL``). Ignored by the other methods.
        time_limit_s: ``exact`` only: optional wall-clock limit per instance (default
            ``None``: none, so the result does not depend on the machine). The primal
            heuristic always finishes (it is polynomial); the search stops at the limit and
            returns the best assignment with ``optimal=False``, ``status="time_limit"`` and an
            :class:`AssignmentTimeLimitWarning`. Instances too large for CP-SAT may end
            earlier, unproven: ``status="incomplete"``, :class:`AssignmentNotProvenWarning`.
        seed: ``random``: the generator seed; ``exact``: CP-SAT's random seed.
        work_limit: ``exact`` only: deterministic budget of each CP-SAT stage (CP-SAT's
            ``max_deterministic_time``, > 0; default :data:`DEFAULT_WORK_LIMIT`). CP-SAT runs
            one worker with a fixed seed, so a stop at this limit (``status="work_limit"``,
            :class:`AssignmentWorkLimitWarning`) happens on the same instances everywhere.

    Returns:
        :class:`Assignment` with numpy fields for numpy input and tensors (on the input's
        device) for tensor input; ``[B]``-shaped objective/bound/optimal for a batch.

    Raises:
        ValueError: bad shape, ``M > N``, NaN/inf or negative weights, unknown method,
            ``rel_gap`` outside ``[0, 1)`` (the range ``EnvConfig.assignment_rel_gap``
            accepts), non-positive ``time_limit_s`` or ``work_limit``, a negative or
            non-integer ``seed``, or
            weights so large that an instance's sum exceeds the float maximum / 1024 (its
            objective and bound would overflow to inf).
    """
    if method not in METHODS:
        raise ValueError(f"method = {method!r} is not allowed: choose one of {list(METHODS)}")
    try:
        rel_gap = check_number("rel_gap", rel_gap, **REL_GAP_RANGE)
        if time_limit_s is not None:
            time_limit_s = check_number("time_limit_s", time_limit_s, lo=0.0, lo_open=True)
        if seed is not None:
            seed = check_number("seed", seed, lo=0, integer=True)
        if work_limit is not None:
            work_limit = check_number("work_limit", work_limit, lo=0.0, lo_open=True, hi=1e6)
    except ConfigError as e:  # the solver's own errors are ValueErrors, as documented
        raise ValueError(str(e)) from None
    w, is_torch, batched = _check_weights(weights, batched_ok=True)
    t0 = time.perf_counter()
    if method == "fast":
        return solve_fast(w, is_torch, batched, t0)
    if method in ("equal", "random"):
        return solve_fixed(w, method, is_torch, batched, seed, t0)
    limit_s = math.inf if time_limit_s is None else float(time_limit_s)
    work = DEFAULT_WORK_LIMIT if work_limit is None else float(work_limit)
    return solve_exact(w, is_torch, batched, rel_gap, limit_s, seed, t0, work)


def solve_fast_unchecked(weights: Tensor) -> Assignment:
    """``solve(weights, "fast")`` for a floating ``[N, M]`` / ``[B, N, M]`` tensor known to be
    finite and ``>= 0`` (the channel's output: :func:`marl_irs.sim.assign`), without the two
    validating passes over it (~0.6 ms of the ~10 ms at ``B = 4096``). Same result."""
    if weights.dim() not in (2, 3) or weights.shape[-1] > weights.shape[-2]:
        return solve(weights, "fast")  # let solve() explain what is wrong
    return solve_fast(weights.detach(), True, weights.dim() == 3, time.perf_counter())
