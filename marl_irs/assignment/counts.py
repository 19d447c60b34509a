"""Integer counts per train for classes of identical elements (batched torch): the
water-filling split, its unit steps, trades between classes and the realisation of the counts
as contiguous blocks of elements."""

from __future__ import annotations

import math

import torch
from torch import Tensor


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
    """Improve class counts ``kk [B, G, M]`` (float, integral) for class weights ``h [B, G, M]``.

    Each round, the worst train ``b`` of an instance and one other train ``a`` trade: ``x``
    elements of class ``u`` go from ``a`` to ``b`` and ``y`` of class ``v`` from ``b`` to ``a``
    (``y = 0``: a plain move). For every ``(u, v, a)`` the pair's lower level
    ``min(s_a - x h_ua + y h_va, s_b + x h_ub - y h_vb)`` is maximised over the box of available
    counts (at a corner, or where the two levels meet on an edge; the meeting point rounded both
    ways), and the best trade is made if it lifts that level above ``s_b``. The other trains are
    untouched, so the sorted train levels rise lexicographically: the sequential class fill's
    mis-splits (a UAV spread over trains another UAV serves better) are undone by trades the
    element-wise moves cannot make. At most ``rounds`` rounds; stops when no instance improves.
    """
    b, g, m = kk.shape
    dt, dev = h.dtype, h.device
    tiny = torch.finfo(dt).tiny
    ar = torch.arange(b, device=dev)
    other = ~torch.eye(m, dtype=torch.bool, device=dev)
    same_class = torch.eye(g, dtype=torch.bool, device=dev).view(1, g, g, 1, 1)
    kk = kk.clone()  # the caller's counts stay as they are
    for _ in range(rounds):
        s = (kk * h).sum(1)  # [B, M] train levels
        sb, jb = s.min(-1)
        # axes [B, u, v, a]: x of class u from a to b, y of class v from b to a
        col = jb.view(b, 1, 1).expand(b, g, 1)  # each class's entry for train b
        hb = h.gather(2, col)
        hua, hub = h.view(b, g, 1, m), hb.view(b, g, 1, 1)
        hva, hvb = h.view(b, 1, g, m), hb.view(b, 1, g, 1)
        xmax = kk.view(b, g, 1, m).expand(b, g, g, m)
        ymax = kk.gather(2, col).view(b, 1, g, 1).expand(b, g, g, m)
        sa = s.view(b, 1, 1, m)
        sbv = sb.view(b, 1, 1, 1)
        # levels meet: sa - x hua + y hva = sbv + x hub - y hvb
        diff = sa - sbv
        cx, cy = [], []
        for yfix in (torch.zeros_like(ymax), ymax):  # edges y = 0 and y = ymax: solve for x
            xs = (diff + yfix * (hva + hvb)) / (hua + hub).clamp_min(tiny)
            fx = torch.floor(xs)
            for xr in (fx, fx + 1.0, torch.zeros_like(xs), xmax):
                cx.append(torch.minimum(xr.clamp_min(0.0), xmax))
                cy.append(yfix)
        for xfix in (torch.zeros_like(xmax), xmax):  # edges x = 0 and x = xmax: solve for y
            ys = (xfix * (hua + hub) - diff) / (hva + hvb).clamp_min(tiny)
            fy = torch.floor(ys)
            for yr in (fy, fy + 1.0):
                cx.append(xfix)
                cy.append(torch.minimum(yr.clamp_min(0.0), ymax))
        x = torch.stack(cx, -1)  # [B, u, v, a, C]
        y = torch.stack(cy, -1)
        lo = torch.minimum(
            sa.unsqueeze(-1) - x * hua.unsqueeze(-1) + y * hva.unsqueeze(-1),
            sbv.unsqueeze(-1) + x * hub.unsqueeze(-1) - y * hvb.unsqueeze(-1),
        )
        bad = (x + y <= 0) | ~other[jb].view(b, 1, 1, m, 1)  # nothing traded, or a == b
        same = same_class & (y > 0)  # u == v trades cancel
        lo = lo.masked_fill(bad | same, -math.inf)
        val, idx = lo.reshape(b, -1).max(-1)
        ok = val > sb * (1.0 + 4.0 * torch.finfo(dt).eps)
        if not bool(ok.any()):
            break
        xs_, ys_ = (
            x.reshape(b, -1).gather(1, idx.unsqueeze(1)).squeeze(1),
            y.reshape(b, -1).gather(1, idx.unsqueeze(1)).squeeze(1),
        )
        c = x.shape[-1]
        flat = torch.div(idx, c, rounding_mode="floor")  # over (u, v, a)
        a_ = flat % m
        v_ = torch.div(flat, m, rounding_mode="floor") % g
        u_ = torch.div(flat, m * g, rounding_mode="floor")
        xs_ = torch.where(ok, xs_, torch.zeros_like(xs_))
        ys_ = torch.where(ok, ys_, torch.zeros_like(ys_))
        kk[ar, u_, a_] -= xs_
        kk[ar, u_, jb] += xs_
        kk[ar, v_, jb] -= ys_
        kk[ar, v_, a_] += ys_
    return kk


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
