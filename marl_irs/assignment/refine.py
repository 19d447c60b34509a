"""The ``fast`` method's refinement of instances far from their bound (batched torch): the
sequential greedy over elements with improving moves, price-based (LP-dual) assignments and
their Lagrangian bounds."""

from __future__ import annotations

import math

import torch
from torch import Tensor

from marl_irs.assignment.classes import bound_finish
from marl_irs.assignment.counts import count_split

#: ``fast`` instances whose class-count (then greedy) gap exceeds this are refined further.
FAST_REFINE_GAP = 5e-3


def _fast_bound(wt: Tensor, served_min: Tensor) -> Tensor:
    """Per-instance valid bound ``[B]`` for ``wt = [N, M, B]``: the min of the counting bound on
    per-train maxima ``h_m`` (:func:`count_split` of ``h``: the optimum if every element had
    the per-train maxima), the Lagrangian bound with ``lam ~ 1/h`` and ``min_m sum_n w``;
    inflated for the dtype's rounding."""
    n, m, b = wt.shape
    h = wt.amax(0)  # [M, B]
    pos = (h > 0).all(0)
    hs = torch.where(h > 0, h, torch.ones_like(h))
    inv_h = 1.0 / hs
    cnt = (count_split(hs.T, n) * hs.T).amin(-1)
    lam = inv_h / inv_h.sum(0)
    acc = wt[:, 0] * lam[0]
    for j in range(1, m):
        acc = torch.maximum(acc, wt[:, j] * lam[j])
    lag = acc.sum(0)
    tot = wt.sum(0).amin(0)
    return bound_finish(torch.minimum(torch.minimum(cnt, lag), tot), pos, served_min, n, m)


def fast_batched(
    wt: Tensor, improve_rounds: int = 0, start: Tensor | None = None
) -> tuple[Tensor, Tensor, Tensor]:
    """Greedy for ``wt = [N, M, B]``: elements in index order, each to the currently worst-off
    train (vectorised over the batch; or the assignment ``start [N, B]``), then
    ``improve_rounds`` rounds of improving moves (the element whose transfer to the worst
    train raises it most while its donor stays above).

    Returns ``train_of [N, B]``, objective ``[B]``, served ``[M, B]``.
    """
    n, m, b = wt.shape
    dev = wt.device
    if start is None:
        served = torch.zeros(m, b, dtype=wt.dtype, device=dev)
        # argmin over the short train dim through integer keys: served >= 0, so its bit
        # pattern orders like the value; the train index replaces the lowest bits (a tie-break
        # within a few ulps, the served sums themselves stay exact)
        ibits = torch.int32 if wt.dtype == torch.float32 else torch.int64
        nbits = max(1, (m - 1).bit_length())
        low = (1 << nbits) - 1
        jcol = torch.arange(m, device=dev, dtype=ibits).view(m, 1)
        use_keys = wt.dtype in (torch.float32, torch.float64)
        idxs = []
        for e in range(n):
            if use_keys:
                key = (served.view(ibits) & ~low) | jcol
                idx = (key.amin(0, keepdim=True) & low).long()
            else:
                idx = served.min(0, keepdim=True).indices
            served.scatter_add_(0, idx, wt[e].gather(0, idx))
            idxs.append(idx)
        t = torch.cat(idxs, 0)  # [N, B]
        own = wt.gather(1, t.unsqueeze(1)).squeeze(1)
    else:
        t = start.clone()
        own = wt.gather(1, t.unsqueeze(1)).squeeze(1)
        served = torch.zeros(m, b, dtype=wt.dtype, device=dev).scatter_add_(0, t, own)
    ar = torch.arange(b, device=dev)
    for _ in range(improve_rounds):
        zmin, m0 = served.min(0)
        to0 = wt.gather(1, m0.view(1, 1, b).expand(n, 1, b)).squeeze(1)  # [N, B]
        val = torch.minimum(served.gather(0, t) - own, zmin + to0)
        val = val.masked_fill(t == m0, -math.inf)
        best, a = val.max(0)
        ok = best > zmin
        if not bool(ok.any()):
            break
        ja = t[a, ar]
        okf = ok.to(wt.dtype)
        served[ja, ar] -= okf * wt[a, ja, ar]
        new_own = wt[a, m0, ar]
        served[m0, ar] += okf * new_own
        t[a, ar] = torch.where(ok, m0, ja)
        own[a, ar] = torch.where(ok, new_own, own[a, ar])
    zmin = served.amin(0)
    return t, zmin, served


def fast_price(wt: Tensor, iters: int = 30) -> tuple[Tensor, Tensor, Tensor]:
    """Price-based assignments for ``wt = [N, M, B]``: ``n -> argmax_m lam_m w[n, m]`` with
    multiplicative updates of ``lam`` towards balanced trains (the LP dual). Good where the
    weights differ between elements (random weights, several UAVs); returns the best assignment
    ``[N, B]``, its objective ``[B]`` and the best Lagrangian bound ``[B]`` seen (valid)."""
    n, m, b = wt.shape
    h = wt.amax(0).clamp_min(torch.finfo(wt.dtype).tiny)
    lam = 1.0 / h
    lam = lam / lam.sum(0)
    best_z = torch.full((b,), -1.0, dtype=wt.dtype, device=wt.device)
    best_t = torch.zeros(n, b, dtype=torch.long, device=wt.device)
    bound = torch.full((b,), math.inf, dtype=wt.dtype, device=wt.device)
    eta = 0.3
    rev = torch.arange(m, 0, -1, device=wt.device, dtype=wt.dtype).view(1, m, 1)
    for _ in range(iters):
        sc = wt * lam.unsqueeze(0)
        # argmax over the short train dim via amax (torch's max-with-indices over a middle
        # dim is slow on CPU): the first index attaining the max
        val = sc.amax(1, keepdim=True)
        arg = (m - ((sc >= val) * rev).amax(1)).long()
        val = val.squeeze(1)
        bound = torch.minimum(bound, val.sum(0))
        own = wt.gather(1, arg.unsqueeze(1)).squeeze(1)
        served = torch.zeros(m, b, dtype=wt.dtype, device=wt.device).scatter_add_(0, arg, own)
        z = served.amin(0)
        better = z > best_z
        best_z = torch.where(better, z, best_z)
        best_t = torch.where(better.unsqueeze(0), arg, best_t)
        dev = served - served.mean(0)
        lam = lam * torch.exp(-eta * dev / dev.abs().amax(0).clamp_min(torch.finfo(wt.dtype).tiny))
        lam = lam / lam.sum(0)
        eta *= 0.9
    bound = bound * (1.0 + 4.0 * (n + m) * torch.finfo(wt.dtype).eps)
    return best_t, best_z, bound


def fast_refine(wb: Tensor, start: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Better assignments for ``wb [B, N, M]`` whose class-count solution ``start [B, N]`` is
    far from its bound, cheapest first: ``start`` followed by improving moves
    (:func:`fast_batched`) and the Lagrangian bound; where that is still ``FAST_REFINE_GAP``
    off, price-based (LP-dual) assignments with moves and their bound; where even that is off,
    the sequential greedy over elements (the slow stage: one step per element). The best
    assignment seen is kept."""
    bsz, n, m = wb.shape
    wnmb = wb.reshape(bsz, n * m).T.contiguous().view(n, m, bsz)  # [N, M, B]: batch innermost
    t, zmin, served = fast_batched(wnmb, 4 * m, start=start.T.contiguous())
    bound = _fast_bound(wnmb, zmin)

    def keep(tc: Tensor, zc: Tensor, sc: Tensor, rows: Tensor) -> None:
        nonlocal t, zmin, served
        better = torch.zeros_like(zmin, dtype=torch.bool)
        better[rows] = zc > zmin[rows]
        full_t, full_z, full_s = t.clone(), zmin.clone(), served.clone()
        full_t[:, rows], full_z[rows], full_s[:, rows] = tc, zc, sc
        t = torch.where(better.unsqueeze(0), full_t, t)
        zmin = torch.where(better, full_z, zmin)
        served = torch.where(better.unsqueeze(0), full_s, served)

    hard = torch.nonzero(zmin < bound * (1.0 - FAST_REFINE_GAP)).squeeze(1)
    if hard.numel():
        sub = wnmb.index_select(2, hard)
        tp, _, bp = fast_price(sub)
        bound[hard] = torch.minimum(bound[hard], bp)
        keep(*fast_batched(sub, 4 * m, start=tp), hard)
        hard = hard[zmin[hard] < bound[hard] * (1.0 - FAST_REFINE_GAP)]
    if hard.numel():
        keep(*fast_batched(wnmb.index_select(2, hard)), hard)
    return t.T, zmin, torch.maximum(bound, zmin), served.T
