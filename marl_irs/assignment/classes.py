"""The ``fast`` method's class-count solution (batched torch): the elements of one IRS are
one class, whose counts per train follow from the mean weights in closed form; from the
weights ``[B, N, M]`` or from their product form (one IRS per instance)."""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import Tensor

from marl_irs.assignment.class_sums import block_sums, row_sums
from marl_irs.assignment.counts import blocks_to_trains, class_counts, count_split
from marl_irs.assignment.counts_np import CLASS_SWAP_ROUNDS  # noqa: F401 (re-exported)
from marl_irs.channel import WeightFactors, block_rows

#: ``fast``: consecutive elements whose total weights differ by less than this (relative) are
#: one class (the elements of one IRS differ by ~1e-3 in the far field; UAVs by far more).
FAST_CLASS_RTOL = 0.05
#: ``fast``: at most this many classes per instance (weights with more go to the refinement).
FAST_MAX_CLASSES = 16


def _wide(device: torch.device) -> torch.dtype:
    """The dtype of the exact sums: float64, float32 on MPS (no float64; as the channel's
    small part)."""
    return torch.float32 if device.type == "mps" else torch.float64


def bound_finish(bound: Tensor, pos: Tensor, served_min: Tensor, n: int, m: int) -> Tensor:
    """Inflate a float-computed bound for rounding, 0 where some train has no weight, and never
    below the objective reached (``served_min``, which is itself valid: it is attained)."""
    bound = bound * (1.0 + 4.0 * (n + m) * torch.finfo(bound.dtype).eps)
    bound = torch.where(pos, bound, torch.zeros_like(bound))
    return torch.maximum(bound, served_min)


def _extremes_over_elements(w: Tensor) -> tuple[Tensor, Tensor]:
    """``(w.amax(1), w.amin(1))`` for ``[B, N, M]``: by pairwise halving on large inputs (a
    reduction over the middle dimension is several times slower on CPU than elementwise ops)."""
    if w.numel() < 1 << 16:
        return w.amax(1), w.amin(1)
    out = []
    for op in (torch.maximum, torch.minimum):
        x = w
        while x.shape[1] > 1:
            h = x.shape[1] // 2
            y = op(x[:, :h], x[:, h : 2 * h])
            x = torch.cat([y, x[:, 2 * h :]], 1) if x.shape[1] % 2 else y
        out.append(x[:, 0])
    return out[0], out[1]


def _one_class(hmax: Tensor, hmin: Tensor) -> Tensor:
    """``[B]``: every train's weights over an instance's elements (maxima and minima ``[B, M]``)
    lie within ``FAST_CLASS_RTOL`` of each other, so its elements are one class."""
    return (hmax <= hmin * (1.0 + FAST_CLASS_RTOL)).all(-1)


def class_lagrangian_bound(
    hmax: Tensor, ccnt: Tensor, served: Tensor, pos: Tensor, n: int, m: int
) -> Tensor:
    """Valid bound ``[B]`` on eq. 9 from class maxima ``hmax [B, G, M]`` (every element of
    class ``g`` has ``w[n, m] <= hmax[g, m]``) and class sizes ``ccnt [B, G]``: the Lagrangian
    (LP-dual) bound ``sum_g ccnt_g max_m lam_m hmax[g, m] / sum_m lam_m`` with ``lam = 1 /
    served`` (any ``lam >= 0`` gives a valid bound; this one is near the LP optimum when the
    assignment is near-balanced), inflated for rounding by :func:`bound_finish`."""
    lam = 1.0 / served.clamp_min(torch.finfo(served.dtype).tiny)
    lam = lam / lam.sum(-1, keepdim=True)
    lag = (ccnt * (hmax * lam.unsqueeze(1)).amax(-1)).sum(-1)
    return bound_finish(lag, pos, served.amin(-1), n, m)


def fast_counts(w: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
    """The class-count solution for ``w = [B, N, M]``, with no loop over elements.

    The elements of one IRS carry nearly identical weight vectors (far field). An instance
    whose weights for every train lie within ``FAST_CLASS_RTOL`` (relative) of each other is
    one class; otherwise runs of consecutive elements whose weights for every train differ by
    less than that from one element to the next form a class (one per UAV in the
    simulator's element order; at most
    ``FAST_MAX_CLASSES``, the rest merged into the last). The counts per class and train
    come from the class mean weights (:func:`.counts.class_counts`: exact for one class of
    identical elements, sequential fill and class trades for several), and each class's
    counts become contiguous index blocks (:func:`blocks_to_trains`).

    Returns ``train_of [B, N]``, objective ``[B]``, a valid bound ``[B]`` (the least of the
    counting bound on the per-train maxima, ``min_m sum_n w`` and the class Lagrangian bound
    :func:`class_lagrangian_bound`), served ``[B, M]`` and whether each instance's classes
    are clean ``[B]``: every class's weights for every train within ``FAST_CLASS_RTOL`` of
    each other (one IRS per class), so the class model holds and the solution stands; for the
    other instances :func:`.refine.fast_refine` refines it.
    """
    b, n, m = w.shape
    dt, dev = w.dtype, w.device
    tiny = torch.finfo(dt).tiny
    hmax, hmin = _extremes_over_elements(w)
    one_class = _one_class(hmax, hmin)  # every element alike: one IRS
    g = 1
    if not bool(one_class.all()):
        # a new class where some train's weight jumps by more than FAST_CLASS_RTOL
        jump = (
            (w[:, 1:] - w[:, :-1]).abs() > FAST_CLASS_RTOL * torch.maximum(w[:, 1:], w[:, :-1])
        ).any(-1)
        seg = torch.zeros(b, n, dtype=torch.long, device=dev)
        seg[:, 1:] = jump.cumsum(-1).clamp_max(FAST_MAX_CLASSES - 1)
        seg[one_class] = 0
        g = int(seg[:, -1].max()) + 1
    if g == 1:
        csum = w.sum(1).unsqueeze(1)  # [B, 1, M]
        ccnt = torch.full((b, 1), float(n), dtype=dt, device=dev)
        cmax = hmax.unsqueeze(1)
        clean = one_class
    else:
        idx = seg.unsqueeze(-1).expand(b, n, m)
        wide = _wide(dev)
        csum = torch.zeros(b, g, m, dtype=wide, device=dev).scatter_add_(1, idx, w.to(wide))
        ccnt = torch.zeros(b, g, dtype=dt, device=dev).scatter_add_(
            1, seg, torch.ones(b, n, dtype=dt, device=dev)
        )
        cmax = torch.zeros(b, g, m, dtype=dt, device=dev).scatter_reduce_(
            1, idx, w, "amax", include_self=False
        )
        cmin = torch.full((b, g, m), math.inf, dtype=dt, device=dev).scatter_reduce_(
            1, idx, w, "amin", include_self=False
        )
        empty = (ccnt == 0).unsqueeze(-1)
        cmax = cmax.masked_fill(empty, 0.0)
        clean = ((cmax <= cmin * (1.0 + FAST_CLASS_RTOL)) | empty).all(-1).all(-1)
        clean = clean & ~(jump.sum(-1) >= FAST_MAX_CLASSES)  # no classes merged by the cap
    hmean = (csum / ccnt.clamp_min(1.0).unsqueeze(-1).to(csum.dtype)).to(dt).clamp_min(tiny)
    kk = class_counts(hmean, ccnt).long()  # [B, G, M], each class's row sums to its size
    t = blocks_to_trains(kk, n)
    own = w.gather(2, t.unsqueeze(-1)).squeeze(-1)
    served = torch.zeros(b, m, dtype=dt, device=dev).scatter_add_(1, t, own)
    zmin = served.amin(-1)
    pos = (hmax > 0).all(-1)
    hs = torch.where(hmax > 0, hmax, torch.ones_like(hmax))
    cnt = (count_split(hs, n) * hs).amin(-1)
    tot = csum.sum(1).amin(-1)
    bound = bound_finish(torch.minimum(cnt, tot), pos, zmin, n, m)
    if g > 1:
        bound = torch.minimum(bound, class_lagrangian_bound(cmax, ccnt, served, pos, n, m))
    return t, zmin, bound, served, clean


def _unblock(x: Tensor, rows: int) -> Tensor:
    """``[Kb, M, Kc] -> [rows, M]``: the channel's rows-innermost blocks back to rows."""
    kb, m, kc = x.shape
    return x.movedim(-1, 1).reshape(kb * kc, m)[:rows]


def fast_factored(
    f: WeightFactors, n_uav: int = 1, compiled: bool = True
) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """``fast`` for instances of ``n_uav`` IRSs each from the weights' product form
    ``w = x * head`` (:func:`marl_irs.channel.additive_weight_factors`, one row per UAV and
    instance, ``K = B * n_uav``), without forming ``[B, n_uav * N, M]``: what
    :func:`fast_counts` computes for an instance whose classes are clean (one per UAV).

    The class test is :func:`fast_counts`'s, skipped where the channel's deviation bound
    certifies it (``max/min <= e^(2 dev)``; the paper's geometry always), else computed on
    ``fl(x_max * head)`` and ``fl(x_min * head)``, which equal the extremes of the multiplied-out
    weights since rounding is monotone. The mean weights ``head * sum_n x / N`` give the
    counts (:func:`count_split`), realised as the same contiguous blocks
    (:func:`blocks_to_trains`). A train's served weight is ``head`` times the sum of ``x``
    over its block, the difference of two prefix sums: within a row of the array by one small
    matmul with a triangular matrix, across rows in float64.

    Several UAVs on the CPU (``compiled``, the default): the sums by the compiled kernels of
    :mod:`.class_sums` instead (:func:`_factored_classes_cpu`); ``compiled=False`` runs the
    torch ops, as other devices do (the same counts and ``train_of``; tests/test_multiclass.py).

    Returns ``train_of [B, n_uav * N]``, served ``[B, M]`` (the same as the multiplied-out
    weights' to float rounding), the counts per UAV and train ``[B, n_uav, M]`` (float,
    integral) and whether each instance's rows are each one class ``[B]``; the others must
    be solved on the weights themselves (:func:`solve_fast_unchecked`).
    """
    x, head, dev, rows = f
    kb, nx, ny, m, kc = x.shape
    n = nx * ny
    dt, device = x.dtype, x.device
    f64 = _wide(device)
    certain = 2.0 * dev.amax(-1) <= math.log1p(FAST_CLASS_RTOL) - 1e-4  # rounding of x: ~1e-6
    if bool(certain.all()):
        one_class = certain
    else:
        xv = x.view(kb, n, m, kc)
        hmax = _unblock((xv.amax(1) * head.view(kb, m, kc)), rows)
        hmin = _unblock((xv.amin(1) * head.view(kb, m, kc)), rows)
        one_class = _one_class(hmax, hmin)
    if n_uav > 1 and compiled and device.type == "cpu":
        return _factored_classes_cpu(x, head, rows, n_uav, one_class)
    tri = torch.ones(ny, ny, dtype=dt, device=device).tril_()
    # inclusive prefix sums along each row of the array: cinc[.., i, j, ..] = sum_{j' <= j} x
    cinc = torch.matmul(tri, x.view(kb * nx, ny, m * kc)).view(kb, n, m, kc)
    row_sum = cinc.view(kb, nx, ny, m, kc)[:, :, -1].to(f64)  # [Kb, Nx, M, Kc]
    row_cum = row_sum.cumsum(1)
    before = row_cum - row_sum  # sum of the rows before row i
    h64 = head.view(kb, m, kc).to(f64)
    if n_uav == 1:
        xsum = row_cum[:, -1]
    else:  # several classes: as fast_counts forms its class means (a float64 sum), so that
        # both paths trade on the same rounded means
        xsum = x.view(kb, n, m, kc).to(f64).sum(1)
    hmean = _unblock(xsum * h64 / n, rows).to(dt).clamp_min(torch.finfo(dt).tiny)
    b = rows // n_uav
    if n_uav == 1:
        k = count_split(hmean, n)  # [K, M]
    else:
        cnt = torch.full((b, n_uav), float(n), dtype=dt, device=device)
        k = class_counts(hmean.view(b, n_uav, m), cnt).view(rows, m)
    train_of = blocks_to_trains(k.long().view(b, n_uav, m), n * n_uav)
    # served_m = head_m (P_m(end_m) - P_m(start_m)), P_m(p) = sum_{n < p} x[n, m]
    kl = block_rows(k, kc).contiguous()  # [Kb, M, Kc]
    end = kl.cumsum(1)
    pts = torch.stack([end - kl, end], 1)  # [Kb, 2, M, Kc]: each train's block [start, end)
    last = (pts - 1.0).clamp_min(0.0).long()  # the block's last element before the point
    pref = before.gather(1, torch.div(last, ny, rounding_mode="floor")) + cinc.gather(1, last).to(
        f64
    )
    pref = torch.where(pts > 0, pref, torch.zeros_like(pref))
    served = _unblock((pref[:, 1] - pref[:, 0]) * h64, rows).to(dt)
    if n_uav > 1:
        served = served.view(b, n_uav, m).sum(1)
        one_class = one_class.view(b, n_uav).all(-1)
    return train_of, served, k.view(b, n_uav, m), one_class


def _factored_classes_cpu(
    x: Tensor, head: Tensor, rows: int, n_uav: int, one_class: Tensor
) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """:func:`fast_factored` for several UAVs on the CPU, by the compiled sums of
    :mod:`.class_sums` on numpy views of ``x`` and ``head`` (no ``[Kb, N, M, Kc]``-sized torch
    temporaries): the same class means (an exact float64 sum for one-class rows), the same
    counts, blocks and ``train_of``; each train's served weight summed in float64 and rounded
    once."""
    kb, nx, ny, m, kc = x.shape
    n = nx * ny
    dt = x.dtype
    xv = x.detach().view(kb, n, m, kc).numpy()
    hv = head.detach().view(kb, m, kc).numpy().astype(np.float64)
    xsum = row_sums(xv)  # [Kb, M, Kc] float64
    hmean = _unblock(torch.from_numpy(xsum * hv / n), rows).to(dt).clamp_min(torch.finfo(dt).tiny)
    b = rows // n_uav
    cnt = torch.full((b, n_uav), float(n), dtype=dt)
    k = class_counts(hmean.view(b, n_uav, m), cnt).view(rows, m)
    served, train_of = block_sums(xv, hv, k.numpy(), n_uav)
    served = torch.from_numpy(served).to(dt)
    return torch.from_numpy(train_of), served, k.view(b, n_uav, m), one_class.view(b, n_uav).all(-1)
