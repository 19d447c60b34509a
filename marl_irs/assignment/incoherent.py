"""Eq. 9 when several UAVs' signals add in power: the coherent model with
``env.inter_uav = "incoherent"`` (docs/model.md, "Combining across UAVs").

``U`` UAVs of ``N`` elements each (numbered UAV by UAV), amplitudes ``a[n, m] >= 0``
(:func:`marl_irs.channel.element_weights`, coherent). Each UAV co-phases its own elements; the
UAVs are not synchronised, so train ``m`` receives ``P_m = sum_u S_um^2`` with
``S_um = sum_{n in u} i[n, m] a[n, m]``, and ``max min_m B log2(1 + P_m)`` is
``max min_m P_m`` (every element to one train): no longer linear in ``i``. Objectives, bounds
and served values are amplitudes ``sqrt(P_m)`` (:func:`marl_irs.channel.incoherent_amplitude`),
as the coherent path reports eq. 9's ``Z`` on the amplitudes; one UAV is :func:`solve` itself.

``fast`` (batched torch) works on per-UAV counts ``c_um`` over the UAVs' mean amplitudes (an
IRS's elements are nearly alike): a greedy fill and the coherent ``fast`` solution's counts,
each improved by count trades, realised as blocks. Its bound is the least of three valid ones.
``exact`` (numpy, per instance, :mod:`.incoherent_exact`) polishes that, then solves the count
model on CP-SAT (its proven bound is valid: each UAV's ``c`` largest amplitudes bound what any
``c`` of its elements give a train) and, for small instances, the element model.
"""

from __future__ import annotations

import math
import time
import warnings
from typing import Any

import numpy as np
import torch
from torch import Tensor

from marl_irs.assignment.api import solve
from marl_irs.assignment.base import (
    BOUND_SLACK,
    OPT_RTOL,
    Assignment,
    AssignmentNotProvenWarning,
    AssignmentTimeLimitWarning,
    AssignmentWorkLimitWarning,
)
from marl_irs.assignment.counts import blocks_to_trains
from marl_irs.assignment.exact import DEFAULT_WORK_LIMIT
from marl_irs.assignment.incoherent_exact import exact_one
from marl_irs.channel import incoherent_amplitude, uav_amplitude_sums
from marl_irs.config import ConfigError, check_number

#: count trades of ``fast``: at most this many rounds per (UAV, train) pair
INCOHERENT_ROUNDS_PER_PAIR = 4
_RANK = {"optimal": 0, "gap": 1, "heuristic": 2, "incomplete": 3, "work_limit": 4, "time_limit": 5}
_WARNINGS = {
    "incomplete": (AssignmentNotProvenWarning, "every stage finished"),
    "work_limit": (AssignmentWorkLimitWarning, "deterministic work limit reached"),
    "time_limit": (AssignmentTimeLimitWarning, "time limit reached"),
}


def incoherent_served(weights: Tensor, train_of: Tensor, n_uav: int) -> Tensor:
    """``sqrt(sum_u S_um^2)`` ``[..., M]`` of an assignment (module docstring)."""
    return incoherent_amplitude(uav_amplitude_sums(weights, train_of, n_uav))


def _cross(d: Tensor, s1: Tensor, g1: Tensor, s2: Tensor, g2: Tensor) -> Tensor:
    """The ``x >= 0`` where ``(s1 + x g1)^2 - s1^2`` (rising) makes up ``d >= 0`` on
    ``(s2 - x g2)^2 - s2^2`` (falling): the root of ``A x^2 + 2 Bc x = d`` in its stable form
    (``inf`` where there is none)."""
    a, bc = g1 * g1 - g2 * g2, s1 * g1 + s2 * g2
    den = bc + torch.sqrt((bc * bc + a * d).clamp_min(0.0))
    return torch.where(den > 0, d / den.clamp_min(1e-300), torch.full_like(d, math.inf))


def _greedy(h: Tensor, n: int) -> Tensor:
    """Counts ``[B, U, M]``: blocks of ``max(1, free / M)`` elements to the weakest train from
    the UAV with the largest marginal power per element ``(2 S + k h) h``."""
    b, u, m = h.shape
    c = torch.zeros_like(h)
    free = torch.full((b, u), float(n), dtype=h.dtype, device=h.device)
    rows = torch.arange(b, device=h.device)
    for _ in range(u * n):  # each round places >= 1 element of every unfinished instance
        if not bool((free > 0).any()):
            break
        s = c * h
        jb = (s * s).sum(1).argmin(-1)
        hb, sb = h[rows, :, jb], s[rows, :, jb]
        k = torch.where(free > 0, torch.floor(free / m).clamp_min(1.0), 0.0)
        uu = torch.where(free > 0, (2.0 * sb + k * hb) * hb, -math.inf).argmax(-1)
        kk = k[rows, uu]
        c[rows, uu, jb] += kk
        free[rows, uu] -= kk
    return c


def _trade_round(c: Tensor, h: Tensor) -> tuple[Tensor, Tensor]:
    """One round of count trades on every instance's weakest train ``b``: ``x`` elements of a
    UAV ``u`` from a train ``a`` to ``b`` (at the crossing of the two trains' parabolas, or all
    of them), or all of them against ``y`` of the UAV ``v`` on ``b`` that ``a`` values most
    relative to ``b`` (``max h_va / h_vb``). The best trade (the first in a fixed order among
    equals) is made if it lifts the pair's lower power above ``P_b`` (the sorted powers rise
    lexicographically). Returns the new counts and whether each instance improved."""
    b, u, m = c.shape
    rows = torch.arange(b, device=c.device)
    s = c * h
    p = (s * s).sum(1)  # [B, M]
    pb, jb = p.min(-1)
    sb, hb, cb = (x[rows, :, jb].unsqueeze(-1) for x in (s, h, c))  # [B, U, 1]: UAVs on b
    pa, pbv = p.unsqueeze(1), pb.view(b, 1, 1)
    other = (torch.arange(m, device=c.device) != jb.unsqueeze(-1)).unsqueeze(1)  # a != b
    xs = torch.floor(_cross(pa - pbv, sb, hb, s, h)).clamp_max(c)  # moves
    x = torch.stack([xs, torch.minimum(xs + 1.0, c)], 1)  # unimodal: the crossing's floor, ceil
    s1, h1, sb1, hb1 = (z.unsqueeze(1) for z in (s, h, sb, hb))
    na = pa.unsqueeze(1) - x * h1 * (2.0 * s1 - x * h1)
    nb = pbv.unsqueeze(1) + x * hb1 * (2.0 * sb1 + x * hb1)
    val_m = torch.minimum(na, nb).masked_fill(~(other.unsqueeze(1) & (x > 0)), -math.inf)
    eff = (h / hb.clamp_min(1e-300)).masked_fill(cb <= 0, -1.0)  # [B, V, M]
    v = eff.argmax(1, keepdim=True)  # [B, 1, M]: v*(a)
    hva, sva = h.gather(1, v), s.gather(1, v)
    hvb, svb, cvb = (z.expand(b, u, m).gather(1, v) for z in (hb, sb, cb))
    cvb = torch.where(eff.gather(1, v) > 0, cvb, torch.zeros_like(cvb))
    pa0 = pa - s * s  # a after all of u left, b after they came
    pb0 = pbv + c * hb * (2.0 * sb + c * hb)
    ys = torch.floor(_cross((pb0 - pa0).clamp_min(0.0), sva, hva, svb, hvb)).clamp_max(cvb)
    y = torch.stack([ys, torch.minimum(ys + 1.0, cvb)], 1)
    hva, sva, hvb, svb = (z.unsqueeze(1) for z in (hva, sva, hvb, svb))
    na = pa0.unsqueeze(1) + y * hva * (2.0 * sva + y * hva)
    nb = pb0.unsqueeze(1) - y * hvb * (2.0 * svb - y * hvb)
    same = torch.arange(u, device=c.device).view(1, u, 1) == v
    ok_e = (other & (c > 0) & ~same).unsqueeze(1) & (y > 0)
    val_e = torch.minimum(na, nb).masked_fill(~ok_e, -math.inf)
    best, idx = torch.cat([val_m, val_e], 1).view(b, -1).max(-1)
    k = 2 * u * m
    exch, rem = idx >= k, idx % k
    flat = rem % (u * m)
    xm = x.reshape(b, -1).gather(1, rem[:, None])[:, 0]
    xe = c.reshape(b, -1).gather(1, flat[:, None])[:, 0]
    ok = best > pb * (1.0 + 8.0 * torch.finfo(c.dtype).eps)
    xv = torch.where(exch, xe, xm) * ok
    yv = torch.where(exch, y.reshape(b, -1).gather(1, rem[:, None])[:, 0], 0.0) * ok
    uu, aa = flat // m, flat % m
    vv = v.view(b, m).gather(1, aa[:, None])[:, 0]
    at = torch.stack([uu * m + aa, uu * m + jb, vv * m + jb, vv * m + aa], 1)
    step = torch.stack([-xv, xv, -yv, yv], 1)
    return (c.reshape(b, -1).scatter_add(1, at, step)).view(b, u, m), ok


def _trades(c: Tensor, h: Tensor, rounds: int) -> Tensor:
    """:func:`_trade_round` (at most ``rounds``) on the instances still improving."""
    c = c.clone()
    active = torch.arange(c.shape[0], device=c.device)
    for _ in range(rounds):
        new, ok = _trade_round(c[active], h[active])
        c[active] = new
        active = active[ok]
        if not active.numel():
            break
    return c


def _bounds(w: Tensor, n_uav: int, power: Tensor, coh_bound: Tensor) -> Tensor:
    """Valid amplitude bounds ``[B]`` (float64 weights ``[B, U*N, M]``, the best powers
    ``[B, M]``), the least of: ``sqrt(P) <= sum_u S_um`` (the coherent bound),
    ``sqrt(min_m sum_u T_um^2)`` (``T``: all of a UAV) and the Lagrangian
    ``min_m P_m <= sum_m l_m P_m <= sum_u (sum_{n in u} max_m sqrt(l_m) a[n, m])^2``."""
    b, un, m = w.shape
    wu = w.view(b, n_uav, un // n_uav, m)
    tot = wu.sum(2)  # [B, U, M]
    out = torch.minimum(coh_bound, (tot * tot).sum(1).amin(-1).sqrt())
    inv = 1.0 / power.clamp_min(1e-300)
    for lam in (inv / inv.sum(-1, keepdim=True), torch.full_like(power, 1.0 / m)):
        lu = (wu * lam.sqrt().view(b, 1, 1, m)).amax(-1).sum(-1)  # [B, U]
        out = torch.minimum(out, (lu * lu).sum(-1).sqrt())
    return out * (1.0 + BOUND_SLACK)


def _fast(w: Tensor, n_uav: int, coh: Assignment) -> tuple[Tensor, Tensor]:
    """``fast`` on ``[B, U*N, M]`` weights (module docstring): ``train_of`` and the bound
    (float64); the coherent solution ``coh`` is a start and a candidate. Each instance is
    scaled by its largest weight (powers neither underflow nor overflow)."""
    b, un, m = w.shape
    unit = w.double().amax((1, 2)).clamp_min(torch.finfo(torch.float64).tiny)
    w64, n = w.double() / unit.view(b, 1, 1), un // n_uav
    h = w64.view(b, n_uav, n, m).mean(2)
    c0 = torch.zeros(b, n_uav * m, dtype=torch.float64, device=w.device)
    grp = coh.train_of + torch.arange(un, device=w.device) // n * m
    c0.scatter_add_(1, grp, torch.ones(b, un, dtype=torch.float64, device=w.device))
    best_t, best = coh.train_of, incoherent_served(w64, coh.train_of, n_uav)
    starts = torch.cat([c0.view(b, n_uav, m), _greedy(h, n)])  # both starts in one batch
    kk = _trades(starts, torch.cat([h, h]), INCOHERENT_ROUNDS_PER_PAIR * n_uav * m)
    for t in blocks_to_trains(kk.long(), un).split(b):
        served = incoherent_served(w64, t, n_uav)
        better = (served.amin(-1) > best.amin(-1)).unsqueeze(-1)
        best_t, best = torch.where(better, t, best_t), torch.where(better, served, best)
    bound = _bounds(w64, n_uav, best * best, coh.bound.double() / unit)
    return best_t, bound * unit * (1.0 + 4.0 * torch.finfo(torch.float64).eps)


def _round_up(x64: Tensor, dtype: torch.dtype) -> Tensor:
    """``x64`` in ``dtype``, never below it (a bound stays a bound)."""
    y = x64.to(dtype)
    return torch.where(y.double() < x64, torch.nextafter(y, torch.full_like(y, math.inf)), y)


def solve_incoherent(
    weights: Any,
    n_uav: int,
    method: str = "exact",
    *,
    rel_gap: float = 0.0,
    time_limit_s: float | None = None,
    seed: int | None = None,
    work_limit: float | None = None,
) -> Assignment:
    """Max-min assignment when ``n_uav`` UAVs' signals add in power (module docstring).

    Args:
        weights: amplitudes ``[U*N, M]`` / ``[B, U*N, M]`` (array or tensor, finite, ``>= 0``,
            ``M <= U*N``), the elements UAV by UAV, ``N`` each.
        n_uav: ``U``, a divisor of the element count; ``1``: :func:`solve` itself.
        method: ``"exact"`` or ``"fast"``; ``rel_gap`` (on the amplitude ``sqrt(P)``),
            ``time_limit_s``, ``seed`` and ``work_limit`` as for :func:`solve`'s ``exact``.

    Returns:
        :class:`Assignment` with ``objective``, ``bound`` and ``served`` on the amplitude scale
        ``sqrt(P_m)``; ``status`` ``"heuristic"`` for ``fast``, else as :func:`solve`'s.

    Raises:
        ValueError: as :func:`solve`, and for ``n_uav`` not a positive divisor of ``U*N``.
    """
    if method not in ("exact", "fast"):
        raise ValueError(f"method = {method!r} is not allowed: choose one of ['exact', 'fast']")
    try:
        n_uav = check_number("n_uav", n_uav, lo=1, integer=True)
    except ConfigError as e:
        raise ValueError(str(e)) from None
    t0 = time.perf_counter()
    kw = {"rel_gap": rel_gap, "time_limit_s": time_limit_s, "seed": seed, "work_limit": work_limit}
    if n_uav == 1:  # one UAV: eq. 9 on the amplitudes
        return solve(weights, method, **(kw if method == "exact" else {}))
    solve(weights, "equal", **kw)  # the checks of the arguments and weights
    is_torch = isinstance(weights, Tensor)
    w = weights.detach() if is_torch else torch.from_numpy(np.asarray(weights, dtype=np.float64))
    w = w if w.is_floating_point() else w.double()
    if w.shape[-2] % n_uav:
        raise ValueError(f"n_uav = {n_uav} must divide the {w.shape[-2]} elements")
    batched = w.dim() == 3
    wb = w if batched else w.unsqueeze(0)
    with torch.no_grad():
        t, bound = _fast(wb, n_uav, solve(wb, "fast"))
    status, info = "heuristic", {}
    if method == "exact":
        w64 = wb.double().cpu().numpy()
        limit = math.inf if time_limit_s is None else float(time_limit_s)
        work = DEFAULT_WORK_LIMIT if work_limit is None else float(work_limit)
        outs = [
            exact_one(w64[i], n_uav, t[i].cpu().numpy(), float(bi), rel_gap, work, limit, seed)
            for i, bi in enumerate(bound)
        ]
        t = torch.as_tensor(np.stack([o[0] for o in outs]), device=w.device)
        bound = torch.tensor([o[1] for o in outs], dtype=torch.float64, device=w.device)
        status = max((o[2] for o in outs), key=_RANK.__getitem__)
        info = {"instances": [o[3] for o in outs]} if batched else outs[0][3]
        _warn([o[2] for o in outs], rel_gap)
    served = incoherent_served(wb.double(), t, n_uav)
    obj = served.amin(-1)
    bound = torch.maximum(bound, obj)
    res = [t, obj.to(w.dtype), _round_up(bound, w.dtype), obj >= bound * (1.0 - OPT_RTOL)]
    res.append(served.to(w.dtype))
    if not batched:
        res = [x[0] for x in res]
    if not is_torch:
        res = [x.cpu().numpy() for x in res]
        if not batched:
            res[1:4] = float(res[1]), float(res[2]), bool(res[3])
    return Assignment(*res[:4], time.perf_counter() - t0, method, status, res[4], info)


def _warn(states: list[str], rel_gap: float) -> None:
    """One warning, of the worst reason's class, for the instances ``exact`` left uncertified."""
    bad = [s for s in states if s in _WARNINGS]
    if bad:
        cls, why = _WARNINGS[max(bad, key=_RANK.__getitem__)]
        warning = cls(
            f"solve_incoherent(method='exact'): rel_gap={rel_gap:g} not proven on {len(bad)} of "
            f"{len(states)} instance(s) ({why}); returning the best assignment found with "
            "optimal=False and its bound (see .gap)"
        )
        warning.n_uncertified = len(bad)
        warnings.warn(warning, stacklevel=3)
