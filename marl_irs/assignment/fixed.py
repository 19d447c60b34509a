"""The fixed schemes of the paper: ``equal`` (OU-SI, contiguous equal blocks) and
``random`` (OU-RI, every element to a uniformly random train)."""

from __future__ import annotations

import math
import time

import numpy as np
import torch

from marl_irs.assignment.base import Assignment, served_by_train
from marl_irs.channel import served_weight


def solve_fixed(w, method, is_torch, batched, seed, t0) -> Assignment:
    """``solve(w, "equal")`` or ``solve(w, "random", seed=seed)`` on checked weights."""
    shape = tuple(w.shape)
    n, m = shape[-2], shape[-1]
    lead = shape[:-2]
    if method == "equal":
        base = (np.arange(n) * m) // n
        t = np.broadcast_to(base, lead + (n,)).copy()
    else:
        rng = np.random.default_rng(seed)
        t = rng.integers(0, m, size=lead + (n,))
    t = t.astype(np.int64)
    if is_torch:
        tt = torch.from_numpy(t).to(w.device)
        served = served_weight(w, tt)
        zmin = served.amin(-1)
        bound = torch.full_like(zmin, math.nan)
        opt = torch.zeros_like(zmin, dtype=torch.bool)
        return Assignment(tt, zmin, bound, opt, time.perf_counter() - t0, method, "fixed", served)
    w64 = np.asarray(w, dtype=np.float64)
    ws = w64 if batched else w64[None]
    tb = t if batched else t[None]
    served = np.stack([served_by_train(ws[i], tb[i]) for i in range(ws.shape[0])])
    zmin = served.min(-1)
    if not batched:
        served, zmin = served[0], float(zmin[0])
    bound = np.full_like(np.asarray(zmin, dtype=np.float64), np.nan)
    bound = bound if batched else float("nan")
    opt = np.zeros_like(np.asarray(zmin), dtype=bool) if batched else False
    return Assignment(t, zmin, bound, opt, time.perf_counter() - t0, method, "fixed", served)
