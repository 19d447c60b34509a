"""Class counts for several classes of alike elements (one per UAV-IRS): the counts
``k[g, m]`` of elements of class ``g`` serving train ``m`` that maximise
``min_m sum_g k[g, m] h[g, m]`` (eq. 9 at class level, on the class mean weights ``h``),
computed by the compiled (numba) kernels of :mod:`.class_lp` and :mod:`.class_kernels`.

One implementation for every caller: the batched ``fast`` method (:func:`.counts.class_counts`
passes numpy views of its tensors to :func:`class_counts_batch`), the single-environment slot
(:mod:`marl_irs.sim.single`) and ``exact``'s class stage (its warm start) call the same kernel,
so the executors give the same counts. Per instance:

1. the LP relaxation (counts real, ``sum_m k[g, m] <= |g|``) by the revised primal simplex
   (float64, ``G + M`` rows: a few µs);
2. its counts rounded down; the elements that leaves one at a time to the worst train, from
   the class that serves it best;
3. trades between the worst train ``b`` and each other train ``a`` until none lifts ``b``: ``x``
   elements of class ``u`` move from ``a`` to ``b`` and ``y`` of the class ``v*(a)`` on ``b`` with
   the largest ``h_va / h_vb`` go back, the best ``(u, a, x, y)`` over the integer box (its
   corners and the points where the two levels meet, rounded both ways), made if it lifts the
   pair's lower level above ``s_b (1 + 4 eps)``; at most ``CLASS_SWAP_ROUNDS * G * M`` trades.
   The other trains are untouched, so the sorted levels rise lexicographically.

Where the simplex does not finish (a pivot cap against cycling) the start is the sequential
fill (class by class, water-filled onto the levels the classes before it reached). For one
class the water-fill from empty trains is the optimum. The result is never below the rounded
LP's objective, so never below the LP value minus one element of every class per train
(``Z_LP - max_m sum_g h[g, m]``). Deterministic: fixed scan orders, strict comparisons. The
trades run in the weights' dtype (float32 or float64), the LP in float64.

:func:`fill_levels` / :func:`fill_class` (pure Python, one class) serve the one-UAV
single-environment slot, where a call into a kernel costs as much as the whole fill.
"""

from __future__ import annotations

import math

import numpy as np

from marl_irs.assignment.class_kernels import counts_kernel, swaps_kernel
from marl_irs.assignment.class_lp import lp_counts_batch

__all__ = [
    "CLASS_SWAP_ROUNDS",
    "class_counts_batch",
    "class_counts_np",
    "class_swaps_batch",
    "class_swaps_np",
    "fill_class",
    "fill_levels",
]

#: ``fast`` with several classes: at most this many class trades per class and train
CLASS_SWAP_ROUNDS = 4

_SHRINK: dict = {}  # fill_class's 1 - 16 eps per dtype


def fill_class(h: np.ndarray, cnt: int) -> np.ndarray:
    """Counts ``k [M]`` (int64, ``sum k = cnt``) of ``cnt`` identical elements with weights
    ``h [M] > 0`` that maximise ``min_m k_m h_m``: :func:`marl_irs.assignment.counts.count_split`
    (:func:`fill_levels` from empty trains, whose water level is ``(cnt - M)^+ / sum_m 1/h_m``).
    Python floats (float64): M is small."""
    shrink = _SHRINK.get(h.dtype)
    if shrink is None:
        shrink = _SHRINK[h.dtype] = 1.0 - 16.0 * float(np.finfo(h.dtype).eps)
    return np.array(fill_levels([0.0] * h.shape[0], h.tolist(), cnt, shrink), dtype=np.int64)


def fill_levels(s: list, h: list, cnt: int, shrink: float) -> list[int]:
    """Counts ``k [M]`` (``sum k = cnt``) of ``cnt`` identical elements with weights ``h [M] > 0``
    onto trains at levels ``s [M]`` maximising ``min_m (s_m + k_m h_m)``: one instance of
    :func:`marl_irs.assignment.counts.fill_class`, step by step (its water level, ceilings,
    single elements to the first worst train, rounding leftover). ``s``, ``h``: lists of the
    dtype's scalars (Python floats for float64, ``np.float32``), so every operation rounds as
    torch's does; ``shrink`` is ``1 - 16 eps``."""
    m = len(h)
    base = max(cnt - m, 0)
    if any(s):  # the water level: the lowest over prefixes of the trains sorted by level
        num = den = 0.0 * h[0]
        lev = math.inf
        for j in sorted(range(m), key=s.__getitem__):  # stable, as torch's sort at these sizes
            inv = 1.0 / h[j]
            num = num + s[j] * inv
            den = den + inv
            lev = min(lev, (base + num) / den)
    else:  # empty trains: the full prefix's (count_split's) level
        lev = base / sum(1.0 / x for x in h)
    k = []
    for sj, x in zip(s, h):
        q = (lev - sj) / x
        k.append(min(math.ceil(q * shrink), cnt) if q > 0.0 and q != math.inf else 0)
    total = sum(k)
    lv = [sj + kj * x for sj, kj, x in zip(s, k, h)]
    for _ in range(m):
        if total >= cnt:
            break
        i = lv.index(min(lv))  # the first worst train
        k[i] += 1
        lv[i] = s[i] + k[i] * h[i]
        total += 1
    if total < cnt:  # float rounding or trains without weight: the rest to the worst train
        k[lv.index(min(lv))] += cnt - total
    elif total > cnt:  # an overshoot from the largest count
        k[k.index(max(k))] -= total - cnt
    return k


_CONSTANTS: dict = {}  # kernel_constants per dtype


def kernel_constants(dt: np.dtype) -> np.ndarray:
    """The kernels' float constants in ``dt``: ``[0, 1, 1 - 16 eps, 1 + 4 eps, inf]`` (made
    once per dtype; read-only)."""
    out = _CONSTANTS.get(dt)
    if out is None:
        eps = float(np.finfo(dt).eps)
        out = np.array([0.0, 1.0, 1.0 - 16.0 * eps, 1.0 + 4.0 * eps, np.inf], dtype=dt)
        out.flags.writeable = False
        _CONSTANTS[dt] = out
    return out


def _check_float(h: np.ndarray) -> np.ndarray:
    """``h`` C-contiguous; a clear error for a dtype the kernels do not take."""
    if h.dtype not in (np.float32, np.float64):
        raise TypeError(f"class weights must be float32 or float64, got {h.dtype}")
    return np.ascontiguousarray(h)


def class_counts_batch(
    h: np.ndarray, cnt: np.ndarray, rounds_per_pair: int = CLASS_SWAP_ROUNDS
) -> np.ndarray:
    """Counts ``[B, G, M]`` (``h``'s float dtype, integral; row ``g`` sums to ``cnt[:, g]``) of
    ``G`` classes of alike elements with class weights ``h [B, G, M] > 0`` and sizes
    ``cnt [B, G]`` (integral): the module docstring's LP start, placement and at most
    ``rounds_per_pair * G * M`` trades per instance."""
    h = _check_float(h)
    b, g, m = h.shape
    c = np.ascontiguousarray(cnt, dtype=h.dtype).reshape(b, g)
    out = np.empty_like(h)
    kf = np.empty((b, g, m))
    lp_ok = np.empty(b, dtype=np.bool_)
    lp_counts_batch(h, c, kf, lp_ok)
    counts_kernel(h, c, kf, lp_ok, kernel_constants(h.dtype), int(rounds_per_pair) * g * m, out)
    return out


def class_counts_np(h: np.ndarray, cnt) -> np.ndarray:
    """:func:`class_counts_batch` for one instance ``h [G, M]``, ``cnt [G]``: int64 counts."""
    return class_counts_batch(h[None], np.asarray(cnt)[None])[0].astype(np.int64)


def class_swaps_batch(kk: np.ndarray, h: np.ndarray, rounds: int) -> np.ndarray:
    """The trades alone (module docstring, step 3) on counts ``kk [B, G, M]`` for class weights
    ``h [B, G, M] > 0``: at most ``rounds`` per instance; a new array in ``h``'s dtype."""
    h = _check_float(h)
    out = np.array(kk, dtype=h.dtype, copy=True, order="C")
    if h.shape[1] > 1 and h.shape[2] > 1 and rounds > 0:
        swaps_kernel(out, h, kernel_constants(h.dtype), int(rounds))
    return out


def class_swaps_np(kk: np.ndarray, h: np.ndarray, rounds: int) -> np.ndarray:
    """:func:`class_swaps_batch` for one instance ``kk, h [G, M]``."""
    return class_swaps_batch(kk[None], h[None], rounds)[0]
