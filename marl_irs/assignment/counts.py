"""Integer counts per train for classes of identical elements (batched torch): the
water-filling split, its unit steps, trades between classes and the realisation of the counts
as contiguous blocks of elements."""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from marl_irs.assignment.counts_np import CLASS_SWAP_ROUNDS, class_counts_batch, class_swaps_batch


def count_split(h: Tensor, n: int) -> Tensor:
    """Integer counts ``k [..., M]`` with ``sum_m k_m = n`` maximising ``min_m k_m h_m`` for
    ``n`` identical elements with weights ``h [..., M] > 0``: :func:`fill_class` from empty
    trains, whose water level is then ``(n - M)^+ / sum_m 1/h_m``."""
    lead = h.shape[:-1]
    h2 = h.reshape(-1, h.shape[-1])
    ht = h2.T.contiguous()  # [M, B]
    c = torch.full((1, ht.shape[1]), float(n), dtype=h.dtype, device=h.device)
    lev = (c - ht.shape[0]).clamp_min(0.0) / (1.0 / ht).sum(0, keepdim=True)
    return _water_counts(torch.zeros_like(ht), ht, c, lev).T.reshape(*lead, h.shape[-1])


def first_extreme(v: Tensor, largest: bool) -> Tensor:
    """Index ``[1, B]`` of the first minimum (or maximum) over the leading dimension of
    ``v [M, B]``: ``v.argmin(0, keepdim=True)``, by reductions that run elementwise over the
    batch (torch's arg-reductions over a short dimension cost ~100x more)."""
    m = v.shape[0]
    best = v.amax(0, keepdim=True) if largest else v.amin(0, keepdim=True)
    rank = torch.arange(m, 0, -1, device=v.device).view(m, 1)  # M .. 1: the first hit ranks highest
    return (m - ((v == best) * rank).amax(0, keepdim=True)).clamp_max(m - 1)


def _water_counts(s: Tensor, h: Tensor, c: Tensor, lev: Tensor) -> Tensor:
    """Counts ``[M, B]`` of a class of ``c [1, B]`` identical elements with weights ``h [M, B]``
    onto trains at levels ``s [M, B]``, from the water level ``lev [1, B]`` of
    :func:`fill_class`: ``k_m = ceil((lev - s_m)^+ / h_m)`` (which no optimum undercuts), then
    the remaining ``<= M`` elements one at a time to the worst train, then any rounding
    leftover to the worst train (an overshoot from the largest count). Train-major, so that
    every reduction over the trains is elementwise over the batch."""
    m = h.shape[0]
    eps = torch.finfo(h.dtype).eps
    x = torch.nan_to_num(((lev - s) / h).clamp_min(0.0), nan=0.0, posinf=0.0)
    k = torch.minimum(torch.ceil(x * (1.0 - 16.0 * eps)), c)
    for _ in range(m):
        left = c - k.sum(0, keepdim=True)
        k.scatter_add_(0, first_extreme(s + k * h, False), (left > 0).to(k.dtype))
    # float rounding (or trains without weight) can leave the sum off by a little: the rest to
    # the worst train, an overshoot from the largest count
    diff = c - k.sum(0, keepdim=True)
    k.scatter_add_(0, first_extreme(s + k * h, False), diff.clamp_min(0.0))
    k.scatter_add_(0, first_extreme(k, True), diff.clamp_max(0.0))
    return k


def fill_class(served: Tensor, h: Tensor, cnt: Tensor) -> Tensor:
    """Integer counts ``k [B, M]`` (``sum_m k_m = cnt``) of one class of ``cnt [B]`` identical
    elements with weights ``h [B, M] > 0`` that maximise ``min_m (served_m + k_m h_m)``.

    With the trains' starting levels ``served`` (all 0 for :func:`count_split`): the water level
    ``L`` that ``cnt - M`` elements reach (``L = min_j L_j`` over the trains sorted by
    ``served``, ``L_j`` solving ``sum_{i <= j} (L - served_i) / h_i = cnt - M``) is feasible
    with ``k_m = ceil((L - served_m)^+ / h_m)``, which no optimum undercuts; the remaining
    ``<= M`` elements then go one at a time to the worst train (optimal for this max-min):
    :func:`_water_counts`.
    """
    m = h.shape[-1]
    order = served.argsort(-1)
    s_sorted = served.gather(-1, order)
    inv = (1.0 / h).gather(-1, order)
    c = cnt.unsqueeze(-1).to(h.dtype)
    lev = (((c - m).clamp_min(0.0) + (s_sorted * inv).cumsum(-1)) / inv.cumsum(-1)).amin(
        -1, keepdim=True
    )
    return _water_counts(served.T.contiguous(), h.T.contiguous(), c.T, lev.T).T


def class_swaps(kk: Tensor, h: Tensor, rounds: int) -> Tensor:
    """Improve class counts ``kk [B, G, M]`` (float, integral) for class weights ``h [B, G, M]``
    by at most ``rounds`` trades per instance between the worst train and another one
    (:func:`.counts_np.class_swaps_batch`, the compiled kernel, on the CPU): a new tensor on
    ``kk``'s device in ``h``'s dtype. The trades never lower the worst train."""
    out = class_swaps_batch(_cpu_numpy(kk, h.dtype), _cpu_numpy(h, h.dtype), int(rounds))
    return torch.from_numpy(out).to(h.device)


def _cpu_numpy(x: Tensor, dtype: torch.dtype) -> np.ndarray:
    """``x`` as a numpy array on the CPU in ``dtype`` (a view where it already is one)."""
    return x.detach().to("cpu", dtype).contiguous().numpy()


def class_counts(h: Tensor, cnt: Tensor, rounds_per_pair: int = CLASS_SWAP_ROUNDS) -> Tensor:
    """Integer counts ``kk [B, G, M]`` (``h``'s dtype, integral; row ``g`` sums to
    ``cnt[:, g]``) of ``G`` classes of alike elements (one per UAV-IRS) with class weights
    ``h [B, G, M] > 0``, for the max-min of eq. 9 at class level
    (``max min_m sum_g kk[g, m] h[g, m]``).

    The compiled kernel :func:`.counts_np.class_counts_batch` on numpy views of the tensors
    (copied to the CPU first where they live elsewhere): the LP relaxation's counts rounded
    down, the leftovers water-filled, then up to ``rounds_per_pair * G * M`` class trades. For
    ``G = 1`` this is :func:`count_split`'s split.
    """
    if h.shape[1] == 1:
        k = fill_class(torch.zeros_like(h[:, 0]), h[:, 0], cnt[:, 0])
        return k.unsqueeze(1)
    kk = class_counts_batch(_cpu_numpy(h, h.dtype), _cpu_numpy(cnt, h.dtype), rounds_per_pair)
    return torch.from_numpy(kk).to(h.device)


def blocks_to_trains(kk: Tensor, n: int) -> Tensor:
    """``train_of [B, N]`` from counts ``kk [B, G, M]`` realised as contiguous blocks: class
    ``g`` (elements in index order after classes ``< g``) gives its first ``kk[g, 0]`` elements
    to train 0, the next ``kk[g, 1]`` to train 1, ... A cumulative sum of +1 markers at the
    block ends (and a reset to train 0 at each class start), so no per-element loop or gather."""
    b, g, m = kk.shape
    # int64 throughout: torch's cumsum of narrower integers into int64 is ~4x slower
    marks = torch.zeros(b, n + 1, dtype=torch.int64, device=kk.device)
    if m > 1:
        size = kk.sum(-1)  # [B, G]
        start = size.cumsum(-1) - size
        ends = (start.unsqueeze(-1) + kk[..., :-1].cumsum(-1)).reshape(b, -1)
        marks.scatter_add_(1, ends, torch.ones_like(ends))
        if g > 1:
            st = start[:, 1:]
            marks.scatter_add_(1, st, torch.full_like(st, -(m - 1)))
    return marks[:, :n].cumsum(1)
