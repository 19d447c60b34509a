"""Assignment weights per element and train (eq. 9): rates (additive) or amplitudes (coherent).

:func:`element_weights` is the public contract; :func:`additive_weight_factors` hands out the
same additive weights in product form for consumers that reduce over the elements themselves.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from torch import Tensor

from marl_irs.channel.centre import LOG_CEIL, LOG_FLOOR, SmallPart, small_part
from marl_irs.channel.exact import (
    BATCH_INNER_MIN_ROWS,
    exact_exponent,
    far_to_logical,
    finish_output,
    output_buffer,
    to_logical,
)
from marl_irs.channel.inputs import needs_grad, resolve_for_trains
from marl_irs.config import RATE_MODELS, ChannelParams

#: largest far-field deviation bound (in log g) for which exp(e) is formed as a product
MAX_SPLIT_DEV = 40.0


def _series_terms(log_g_max: float, dtype: torch.dtype, max_terms: int = 4) -> int | None:
    """Terms of ``log(1 + g) = g (1 - g/2 + g^2/3 - ...)`` that reach ``dtype``'s precision
    (relative truncation error ``g^K / (K + 1) <= eps / 4``) for all ``g <= e^log_g_max``;
    ``None`` if more than ``max_terms`` would be needed."""
    tol = torch.finfo(dtype).eps / 4.0
    g = math.exp(min(log_g_max, 0.0))
    for k in range(1, max_terms + 1):
        if g**k / (k + 1) <= tol:
            return k
    return None


def element_weights(
    bs: Tensor,
    uavs: Tensor,
    trains: Tensor,
    params: ChannelParams | None = None,
    model: str = "additive",
) -> Tensor:
    """Assignment weights ``w[..., n, m] >= 0`` for every element (of all UAVs) and train.

    The public contract. ``model="additive"`` (the paper's eq. 9) gives the element rates
    ``R[n, m] = B log2(1 + g[n, m])`` in bit/s; ``model="coherent"`` gives the amplitudes
    ``a[n, m] = sqrt(g[n, m])`` whose in-phase sum sets the train SNR (DESIGN.md §2).
    With ``params.multiuser`` orthogonal, ``B`` and ``g`` are those of a train's share of the
    band (``R[n, m] = (B/M) log2(1 + c g[n, m])``, :meth:`ChannelParams.for_trains`).

    Accuracy: float32 results are within ~1e-6 (relative) of float64 ones. ``log(1 + g)`` is
    evaluated exactly at each UAV's centre and scaled per element when that is exact to the
    dtype's precision (float32 with the paper's values), else by its series when a few terms
    reach the dtype's precision, else as ``softplus(log g)``.

    Args:
        bs: ``[..., 3]``; uavs: ``[..., U, 3]``; trains: ``[..., M, 3]`` (metres, z up).
        params: :class:`ChannelParams` (``None`` = the paper's table 1).
        model: ``"additive"`` or ``"coherent"``.

    Returns:
        ``[..., U*N, M]`` in the dtype of the inputs, finite, differentiable in the positions.
        With ``params.far_field`` and one UAV it is a broadcast view (stride 0 over the
        elements, which share one value; ``clone()`` before writing into it), which
        :func:`marl_irs.assignment.solve` recognises and solves without a per-element pass.
    """
    if model not in RATE_MODELS:
        raise ValueError(f"model = {model!r} is not allowed: choose one of {list(RATE_MODELS)}")
    p = resolve_for_trains(params, trains)
    sm = small_part(bs, uavs, trains, p)
    dtype = uavs.dtype
    to_rate = p.bandwidth_hz / math.log(2.0)
    if p.far_field:
        log_g = sm.lc.clamp(LOG_FLOOR, LOG_CEIL)
        w = (
            torch.nn.functional.softplus(log_g) * to_rate
            if model == "additive"
            else torch.exp(0.5 * log_g)
        )
        return far_to_logical(w.to(dtype), sm, p.n_elements)

    inplace = not needs_grad(bs, uavs, trains)
    log_g_max = sm.log_g_max
    # exp(e - e_centre) * exp(e_centre) needs both factors finite: |e - e_centre| <= dev
    split = sm.dev_max <= MAX_SPLIT_DEV
    n_el = p.n_elements
    centre = None
    if model == "additive":
        terms = _series_terms(log_g_max, dtype)
        if terms is None:  # large SNRs somewhere: softplus(log g) = log(1 + g), overflow-free
            e, _, layout = exact_exponent(sm, p, 1.0, 0.0, dtype, inplace)
            return to_logical(
                torch.nn.functional.softplus(e.clamp(LOG_FLOOR, LOG_CEIL)) * to_rate,
                layout,
                sm,
                n_el,
            )
        scale, shift = 1.0, math.log(to_rate)  # y = (B / ln 2) g
        centre = _linear_centre(sm, p, dtype)
        if centre is not None:
            terms = 1
    else:
        terms, scale, shift = 1, 0.5, 0.0  # a = sqrt(g)
        split = split and log_g_max <= LOG_CEIL
    if not split:  # extreme near field: exponentiate the full exponent, clamped
        e, _, layout = exact_exponent(sm, p, scale, shift, dtype, inplace)
        x, head = torch.exp(e.clamp(max=scale * (LOG_CEIL + shift))), None
    else:
        x, head, layout = exact_exponent(
            sm, p, scale, shift, dtype, inplace, exponentiate=True, centre=centre
        )
    # additive: R = y (1 - c y / 2 + (c y)^2 / 3 - ...) with c = ln 2 / B (terms chosen above)
    c = 1.0 / to_rate
    if inplace:  # the last operation writes the output's final layout directly
        out, phys = output_buffer(x, layout, sm, n_el)
        if terms == 1:
            torch.mul(x, head, out=phys) if head is not None else phys.copy_(x)
        else:
            y = x.mul_(head) if head is not None else x
            if terms == 2:
                torch.addcmul(y, y, y, value=-0.5 * c, out=phys)
            else:
                torch.mul(y, _log1p_poly(y, c, terms), out=phys)
        return finish_output(out, sm, n_el)
    y = x * head if head is not None else x
    if terms == 2:
        y = torch.addcmul(y, y, y, value=-0.5 * c)
    elif terms > 2:
        y = y * _log1p_poly(y, c, terms)
    return to_logical(y, layout, sm, n_el)


def _linear_centre(sm: SmallPart, p: ChannelParams, dtype: torch.dtype) -> Tensor | None:
    """The exact centre rates ``R_c [K, M]`` (bit/s) when the additive weights are
    ``R_n = (g_n / g_c) R_c`` to ``dtype``'s precision across every array, else ``None``.

    ``log(1 + g_c x) = x log(1 + g_c) (1 + O(g_c |x - 1| / 2))`` for ``x = g_n / g_c =
    e^(+-dev)``: linear when that error is below the precision (the paper's values in float32),
    with both factors finite (``dev <= MAX_SPLIT_DEV``) and ``log(1 + g)`` within reach of its
    series (:func:`_series_terms`).
    """
    if _series_terms(sm.log_g_max, dtype) is None or sm.dev_max > MAX_SPLIT_DEV:
        return None
    g_max = math.exp(min(sm.log_g_max, 0.0))
    if 0.5 * g_max * math.expm1(sm.dev_max) > torch.finfo(dtype).eps / 4.0:
        return None
    return torch.nn.functional.softplus(sm.lc) * (p.bandwidth_hz / math.log(2.0))


class WeightFactors(NamedTuple):
    """Additive weights in product form, ``w[k, n, m] = x[k, n, m] * head[k, m]``, in the exact
    channel's internal rows-innermost layout (:func:`additive_weight_factors`).

    ``x`` lives in this thread's scratch buffer: the next channel call on the thread may
    overwrite it, so consume it first.
    """

    x: Tensor  # [Kb, Nx, Ny, M, Kc]: g_n / g_centre of element (i, j) of row k = kb * Kc + kc
    head: Tensor  # [Kb, 1, 1, M, Kc]: the exact centre rate R_c (bit/s)
    dev: Tensor  # [K, M] float64: bound on |log x| over each row's elements
    rows: int  # K = batch * U (the last block padded by repeating row K - 1)


def additive_weight_factors(
    bs: Tensor, uavs: Tensor, trains: Tensor, params: ChannelParams | None = None
) -> WeightFactors | None:
    """The additive :func:`element_weights` as the product ``x * head`` before it is multiplied
    out and transposed to ``[..., U*N, M]``, for consumers that reduce over the elements
    themselves (the simulator's one-UAV ``fast`` slot, :func:`marl_irs.sim.slot_rates`):
    ``fl(x * head)`` is exactly what :func:`element_weights` returns, element by element.

    ``None`` where that form is not what :func:`element_weights` computes: the far-field
    channel, gradients, fewer than :data:`BATCH_INNER_MIN_ROWS` rows, or SNRs at which
    ``log(1 + g)`` is not linear across the array (:func:`_linear_centre`).
    """
    p = resolve_for_trains(params, trains)
    if p.far_field or needs_grad(bs, uavs, trains):
        return None
    sm = small_part(bs, uavs, trains, p)
    if sm.lc.shape[0] < BATCH_INNER_MIN_ROWS:
        return None
    dtype = uavs.dtype
    centre = _linear_centre(sm, p, dtype)
    if centre is None:
        return None
    shift = math.log(p.bandwidth_hz / math.log(2.0))
    x, head, _ = exact_exponent(sm, p, 1.0, shift, dtype, True, exponentiate=True, centre=centre)
    return WeightFactors(x, head, sm.dev, sm.lc.shape[0])


def _log1p_poly(y: Tensor, c: float, terms: int) -> Tensor:
    """``1 - (c y)/2 + (c y)^2/3 - ...`` (``terms`` terms), so that ``y * poly = log(1 + c y) / c``;
    Horner in ``y`` with coefficients ``a_k = (-c)^k / (k + 1)``."""
    poly = torch.mul(y, (-c) ** (terms - 1) / terms)
    for k in range(terms - 2, 0, -1):
        poly = poly.add_((-c) ** k / (k + 1)).mul_(y)
    return poly.add_(1.0)
