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
    (``y = 0``: a plain move), ``v`` the class that trades best back to ``a``
    (:func:`_swap_round`). For every ``(u, a)`` the pair's lower level
    ``min(s_a - x h_ua + y h_va, s_b + x h_ub - y h_vb)`` is maximised over the box of available
    counts (at a corner, or where the two levels meet on an edge; the meeting point rounded both
    ways), and the best trade is made if it lifts that level above ``s_b``. The other trains are
    untouched, so the sorted train levels rise lexicographically: the sequential class fill's
    mis-splits (a UAV spread over trains another UAV serves better) are undone by trades the
    element-wise moves cannot make. At most ``rounds`` rounds per instance; an instance that
    does not improve in a round keeps its counts from then on (its next round would be the
    same), so each round runs on the instances still improving only.
    """
    kk = kk.clone()  # the caller's counts stay as they are
    active = torch.arange(kk.shape[0], device=kk.device)
    ka, ha = kk, h
    for _ in range(rounds):
        new, ok = _swap_round(ka, ha)
        if not bool(ok.all()):
            kk[active] = new
            active = active[ok]
            if not active.numel():
                break
            ka, ha = new[ok], h.index_select(0, active)
        else:
            ka = new
    if active.numel():
        kk[active] = ka
    return kk


def _swap_round(kk: Tensor, h: Tensor) -> tuple[Tensor, Tensor]:
    """One round of :func:`class_swaps` on every instance: the new counts and whether each
    instance improved ``[B]``.

    For the worst train ``b`` and every other train ``a``, the class ``v*(a)`` that gives ``a``
    the most per unit ``b`` loses (``max h_va / h_vb`` over the classes on ``b``) is the one
    traded back; every class ``u`` on ``a`` is tried as the one moved to ``b``. Candidates are
    compared in a fixed order (strictly better replaces), so ties resolve the same way on
    every run."""
    b, g, m = kk.shape
    dt, dev = h.dtype, h.device
    tiny = torch.finfo(dt).tiny
    ar = torch.arange(b, device=dev)
    s = (kk * h).sum(1)  # [B, M]
    sb, jb = s.min(-1)
    col = jb.view(b, 1, 1).expand(b, g, 1)
    hb = h.gather(2, col)  # [B, G, 1]: h_ub
    kb = kk.gather(2, col)  # [B, G, 1]: class counts on b
    # v*(a): class on b giving a the most per unit b loses: max h_va / h_vb over kk[v, b] > 0
    eff = (h / hb.clamp_min(tiny)).masked_fill(kb <= 0, -1.0)  # [B, G, M]
    # the first class attaining the maximum (arg-reductions over a short middle dimension are
    # slow on CPU: a rank trick instead)
    emax = eff.amax(1, keepdim=True)
    rank = torch.arange(g, 0, -1, device=dev, dtype=eff.dtype).view(1, g, 1)
    vstar = (g - ((eff == emax) * rank).amax(1, keepdim=True)).long().clamp_max(g - 1)  # [B,1,M]
    hva = h.gather(1, vstar)  # [B, 1, M]
    hvb = hb.squeeze(-1).gather(1, vstar.squeeze(1)).unsqueeze(1)  # [B, 1, M]
    ymax = kb.squeeze(-1).gather(1, vstar.squeeze(1)).unsqueeze(1)  # [B, 1, M]
    ymax = torch.where(eff.gather(1, vstar) > 0, ymax, torch.zeros_like(ymax))
    hua, hub, xmax = h, hb, kk  # [B, G, M], [B, G, 1], [B, G, M]
    sa = s.unsqueeze(1)
    sbv = sb.view(b, 1, 1)
    diff = sa - sbv
    best = torch.full((b,), -math.inf, dtype=dt, device=dev)
    bx = torch.zeros(b, dtype=dt, device=dev)
    by = torch.zeros_like(bx)
    bu = torch.zeros(b, dtype=torch.long, device=dev)
    ba = torch.zeros_like(bu)
    notb = torch.ones(b, m, dtype=torch.bool, device=dev)
    notb[ar, jb] = False
    notb = notb.unsqueeze(1)
    same = torch.arange(g, device=dev).view(1, g, 1) == vstar  # u == v*
    cands = []
    zero = torch.zeros_like(xmax)
    for yfix in (None, ymax):
        yv = zero if yfix is None else yfix.expand_as(xmax)
        xs = (diff + yv * (hva + hvb)) / (hua + hub).clamp_min(tiny)
        fx = torch.floor(xs)
        xr_list = (fx, fx + 1.0, xmax) if yfix is None else (fx, fx + 1.0, zero, xmax)
        for xr in xr_list:
            cands.append((torch.minimum(xr.clamp_min(0.0), xmax), yv))
    for xfix in (zero, xmax):
        ys = (xfix * (hua + hub) - diff) / (hva + hvb).clamp_min(tiny)
        fy = torch.floor(ys)
        for yr in (fy, fy + 1.0):
            cands.append((xfix, torch.minimum(yr.clamp_min(0.0), ymax.expand_as(xmax))))
    for x, y in cands:
        lo = torch.minimum(sa - x * hua + y * hva, sbv + x * hub - y * hvb)
        bad = (x + y <= 0) | ~notb | (same & (y > 0))
        lo = lo.masked_fill(bad, -math.inf).view(b, -1)
        val, idx = lo.max(-1)
        better = val > best
        best = torch.where(better, val, best)
        bx = torch.where(better, x.view(b, -1).gather(1, idx[:, None])[:, 0], bx)
        by = torch.where(better, y.reshape(b, -1).gather(1, idx[:, None])[:, 0], by)
        bu = torch.where(better, idx // m, bu)
        ba = torch.where(better, idx % m, ba)
    ok = best > sb * (1.0 + 4.0 * torch.finfo(dt).eps)
    bx = torch.where(ok, bx, torch.zeros_like(bx))
    by = torch.where(ok, by, torch.zeros_like(by))
    bv = vstar[:, 0].gather(1, ba[:, None])[:, 0]
    kk = kk.clone()
    kk[ar, bu, ba] -= bx
    kk[ar, bu, jb] += bx
    kk[ar, bv, jb] -= by
    kk[ar, bv, ba] += by
    return kk, ok


def class_counts(h: Tensor, cnt: Tensor, rounds_per_pair: int = 4) -> Tensor:
    """Integer counts ``kk [B, G, M]`` (float, integral; row ``g`` sums to ``cnt[:, g]``) of
    ``G`` classes of alike elements (one per UAV-IRS) with class weights ``h [B, G, M] > 0``,
    for the max-min of eq. 9 at class level (``max min_m sum_g kk[g, m] h[g, m]``).

    Class by class in index order, :func:`fill_class` onto the levels the classes before it
    reached (exact for one class), then up to ``rounds_per_pair * G * M`` rounds of
    :func:`class_swaps`. For ``G = 1`` this is :func:`count_split`'s split.
    """
    b, g, m = h.shape
    acc = torch.zeros(b, m, dtype=h.dtype, device=h.device)
    ks = []
    for j in range(g):
        k = fill_class(acc, h[:, j], cnt[:, j])
        acc = acc + k * h[:, j]
        ks.append(k)
    kk = torch.stack(ks, 1)
    return class_swaps(kk, h, rounds_per_pair * g * m) if g > 1 else kk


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
