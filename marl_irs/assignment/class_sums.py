"""Compiled (numba) sums over the elements of the weights' product form ``w = x * head``
(:class:`marl_irs.channel.WeightFactors`, rows-innermost layout ``x [Kb, N, M, Kc]``, row
``r = kb * Kc + kc``) for the several-UAV ``fast`` slot (:func:`.classes.fast_factored` on the
CPU): each row's element sums (the class means) and, once the counts are known, each train's
block sums and the element-to-train map. One pass each over ``x`` instead of a float64 copy,
a prefix-sum matmul and gathers of torch tensors ``[Kb, N, M, Kc]``.

Both sums are taken in float64. For a row whose elements are one class (every train's weights
within ``FAST_CLASS_RTOL`` of each other, the only rows the slot keeps) the float64 sum of the
float32 (or float64-rounded) ``x`` values is exact in any order, so the class means are those
of the torch path bit for bit.

:func:`uav_classes_one` is the whole several-UAV ``fast`` assignment of one environment from its
per-element weights (the single-environment slot, :mod:`marl_irs.sim.single`) in one call.
"""

from __future__ import annotations

import numba
import numpy as np

from marl_irs.assignment.counts_np import class_counts_batch

__all__ = ["block_sums", "row_sums", "uav_classes_one"]

_FRAC: dict = {}  # uav_classes_one's [rtol, 1 + rtol, tiny] per (dtype, rtol)


@numba.njit(cache=True)
def _row_sums(x, out):  # pragma: no cover - compiled
    kb, n, m, kc = x.shape
    for b in range(kb):
        o = out[b]
        for j in range(m):
            for c in range(kc):
                o[j, c] = 0.0
        for e in range(n):
            xe = x[b, e]
            for j in range(m):
                for c in range(kc):
                    o[j, c] += xe[j, c]


@numba.njit(cache=True)
def _block_sums(x, head, k, n_uav, served, train_of):  # pragma: no cover - compiled
    kb, n, m, kc = x.shape
    rows = k.shape[0]
    cur = np.zeros(kc, np.int64)  # each row's current train
    nxt = np.zeros(kc, np.int64)  # the element where its block ends
    acc = np.zeros((kc, m))
    flat = train_of.reshape(-1)  # row r's elements at r * n ... (r + 1) * n - 1
    for b in range(kb):
        width = min(kc, rows - b * kc)
        for c in range(width):
            cur[c] = 0
            nxt[c] = int(k[b * kc + c, 0])
            for j in range(m):
                acc[c, j] = 0.0
        for q in range(n):  # element by element, all rows of the block: x read in order
            xq = x[b, q]
            for c in range(width):
                while q >= nxt[c]:
                    cur[c] += 1
                    nxt[c] += int(k[b * kc + c, cur[c]])
                j = cur[c]
                acc[c, j] += xq[j, c]
                flat[(b * kc + c) * n + q] = j
        for c in range(width):
            r = b * kc + c
            e = r // n_uav
            for j in range(m):
                served[e, j] += acc[c, j] * head[b, j, c]


def row_sums(x: np.ndarray) -> np.ndarray:
    """``sum_n x[kb, n, m, kc]`` in float64, ``[Kb, M, Kc]``, for ``x [Kb, N, M, Kc]``."""
    out = np.empty((x.shape[0], x.shape[2], x.shape[3]))
    _row_sums(np.ascontiguousarray(x), out)
    return out


def block_sums(
    x: np.ndarray, head: np.ndarray, k: np.ndarray, n_uav: int
) -> tuple[np.ndarray, np.ndarray]:
    """Served weights ``[B, M]`` (float64) and ``train_of [B, n_uav * N]`` (int64) of counts
    ``k [K, M]`` (rows ``K = B * n_uav``, integral) realised as contiguous blocks: row ``r``'s
    first ``k[r, 0]`` elements serve train 0, the next ``k[r, 1]`` train 1, ...; train ``m`` of
    instance ``e`` gets ``sum_u head[r, m] * sum_{n in its block} x[r, n, m]`` over the rows
    ``r = e * n_uav + u``. ``x [Kb, N, M, Kc]``, ``head [Kb, M, Kc]``."""
    rows, m = k.shape
    b, n = rows // n_uav, x.shape[1]
    served = np.zeros((b, m))
    train_of = np.empty((b, n_uav * n), dtype=np.int64)
    _block_sums(np.ascontiguousarray(x), np.ascontiguousarray(head), k, n_uav, served, train_of)
    return served, train_of


@numba.njit(cache=True)
def _uav_class_means(wt, n_uav, frac, h):  # pragma: no cover - compiled
    """:func:`uav_classes_one`'s class test and class means ``h [U, M]``; whether the elements
    are one class per UAV. ``frac = [rtol, 1 + rtol, tiny]`` in the dtype."""
    m, un = wt.shape
    n = un // n_uav
    rtol, grow, tiny = frac[0], frac[1], frac[2]
    for j in range(m):  # every UAV's elements one class for every train
        for u in range(n_uav):
            hi = wt[j, u * n]
            lo = hi
            for q in range(u * n + 1, (u + 1) * n):
                hi = max(hi, wt[j, q])
                lo = min(lo, wt[j, q])
            if not hi <= lo * grow:
                return False
    for u in range(1, n_uav):  # and a new class at every UAV boundary
        jump = False
        for j in range(m):
            a, b = wt[j, u * n - 1], wt[j, u * n]
            if abs(b - a) > rtol * max(a, b):
                jump = True
        if not jump:
            return False
    for u in range(n_uav):
        for j in range(m):
            acc = 0.0
            for q in range(u * n, (u + 1) * n):
                acc += wt[j, q]
            h[u, j] = max(acc / n, tiny)
    return True


@numba.njit(cache=True)
def _uav_blocks(wt, kk, train_of, served):  # pragma: no cover - compiled
    """The counts ``kk [U, M]`` as blocks (``train_of``) and the served weights (float64)."""
    m = wt.shape[0]
    for j in range(m):
        served[j] = 0.0
    pos = 0
    for u in range(kk.shape[0]):
        for j in range(m):
            for _ in range(int(kk[u, j])):
                train_of[pos] = j
                served[j] += wt[j, pos]
                pos += 1


def uav_classes_one(
    wt: np.ndarray, n_uav: int, rtol: float
) -> tuple[np.ndarray, np.ndarray] | None:
    """The ``fast`` assignment ``(train_of [U*N], served [M])`` of one environment from its
    train-major weights ``wt [M, U*N]`` (float32 or float64) where every UAV's elements are one
    class (every train's weights within ``rtol`` of each other) and some train's weight jumps
    by more than ``rtol`` at every UAV boundary: the class means (float64 sums in element
    order), :func:`.counts_np.class_counts_batch`'s counts, each class's counts as blocks, the
    served weights summed in float64 and rounded once. ``None`` where the elements are not
    one class per UAV."""
    dt = wt.dtype
    m, un = wt.shape
    frac = _FRAC.get((dt, rtol))
    if frac is None:
        frac = _FRAC[dt, rtol] = np.array([rtol, 1.0 + rtol, np.finfo(dt).tiny], dt)
    h = np.empty((1, n_uav, m), dt)
    if not _uav_class_means(wt, n_uav, frac, h[0]):
        return None
    kk = class_counts_batch(h, np.full((1, n_uav), un // n_uav))[0]
    train_of = np.empty(un, dtype=np.int64)
    served = np.empty(m)
    _uav_blocks(wt, kk, train_of, served)
    return train_of, served.astype(dt)
