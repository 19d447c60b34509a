"""The batched ``fast`` method: the class-count solution for every instance, the refinement
for those far from their bound, and the closed form for identical elements."""

from __future__ import annotations

import time

import numpy as np
import torch
from torch import Tensor

from marl_irs.assignment.base import OPT_RTOL, Assignment
from marl_irs.assignment.classes import fast_counts
from marl_irs.assignment.counts import blocks_to_trains, count_split
from marl_irs.assignment.refine import FAST_REFINE_GAP, fast_refine

#: ``fast`` works on chunks of this many instances (cache-sized working set).
FAST_CHUNK = 8192


def _fast_identical(h: Tensor, n: int) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """``fast`` for ``n`` identical elements per instance with weights ``h [B, M]`` (weights
    that are an expanded view over the elements, as the far-field channel returns): the count
    split :func:`count_split` is the optimum, its value the bound, with no per-element pass."""
    k = count_split(h.clamp_min(torch.finfo(h.dtype).tiny), n)
    served = k * h
    zmin = served.amin(-1)
    # min_m k_m h_m is the optimum in exact arithmetic; the products are rounded once
    bound = zmin * (1.0 + 2.0 * torch.finfo(h.dtype).eps)
    return blocks_to_trains(k.long().unsqueeze(1), n), zmin, bound, served


def _fast_chunk(wb: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """``fast`` on one chunk ``[B, N, M]``: train_of ``[B, N]``, objective, bound, served.

    Every instance first gets the class-count solution (:func:`fast_counts`, a few batched
    passes). Instances whose classes are clean (one IRS per class: the solution is within the
    elements' weight spread of the class-level solution, which the bound's looseness hides)
    keep it; the others it leaves more than ``FAST_REFINE_GAP`` below their bound (random
    weights, classes the segmentation cannot separate) go on to :func:`fast_refine`.
    """
    t, zmin, bound, served, clean = fast_counts(wb)
    weak = torch.nonzero((zmin < bound * (1.0 - FAST_REFINE_GAP)) & ~clean).squeeze(1)
    if weak.numel():
        tw, zw, bw, sw = fast_refine(wb.index_select(0, weak), t.index_select(0, weak))
        better = zw > zmin[weak]
        keep = weak[better]
        t[keep] = tw[better]
        zmin[keep] = zw[better]
        served[keep] = sw[better]
        bound[weak] = torch.maximum(torch.minimum(bound[weak], bw), zmin[weak])
    return t, zmin, bound, served


def solve_fast(w, is_torch, batched, t0) -> Assignment:
    """``solve(w, "fast")`` on checked weights, in chunks of ``FAST_CHUNK`` instances."""
    wt = w if is_torch else torch.from_numpy(np.asarray(w, dtype=np.float64))
    wb = wt if batched else wt.unsqueeze(0)
    with torch.no_grad():
        if (
            wb.shape[1] > 1 and wb.stride(1) == 0
        ):  # identical elements (an expanded view: far field)
            parts = [_fast_identical(wb[:, 0], wb.shape[1])]
        else:
            wb = wb.contiguous()
            parts = [_fast_chunk(wb[i : i + FAST_CHUNK]) for i in range(0, wb.shape[0], FAST_CHUNK)]
        if len(parts) == 1:
            t, zmin, bound, served = parts[0]
        else:
            t, zmin, bound, served = (torch.cat(x) for x in zip(*parts))
    opt = zmin >= bound * (1.0 - OPT_RTOL)
    wall = time.perf_counter() - t0
    if not batched:
        t, zmin, bound, opt, served = t[0], zmin[0], bound[0], opt[0], served[0]
    if not is_torch:
        t, zmin, bound, opt, served = (x.numpy() for x in (t, zmin, bound, opt, served))
        if not batched:
            zmin, bound, opt = float(zmin), float(bound), bool(opt)
    return Assignment(t, zmin, bound, opt, wall, "fast", "heuristic", served)
