"""The channel model: per-element SNRs, assignment weights and train rates (DESIGN.md §2).

Everything is batch-first torch (``[..., n, m]``), float32 or float64, differentiable with
respect to the UAV positions, and computed in the log domain so that no NaN/inf leaves it:

* ``log g[n, m]`` (eq. 1, 4, 5) is assembled from logarithms of distances and of the pattern,
  so tiny gains never underflow before they are multiplied and huge ones never overflow;
* a point on or above the IRS plane (``cos(theta) <= 0``) gets ``F = 0``, i.e. the floor
  :data:`LOG_FLOOR` (rates and amplitudes exactly 0 in float32 and float64);
* distances are clamped below at ``ChannelParams.min_dist_m`` (a UAV straight above a train or
  the BS, or zero distance, is finite and has finite gradients).

Element ``n`` of UAV ``u`` sits at ``uav_u + offset_n`` (offsets in the horizontal plane,
:func:`marl_irs.geometry.element_offsets`), so the altitude difference of a link is the same for
all elements of a UAV and ``|p_n - q|^2 = |c_u - q|^2 + (2 vx ox_i + ox_i^2) + (2 vy oy_j + oy_j^2)``
separates in the element's row and column. The exact per-element computation is therefore:

1. in float64, per UAV and train (small): ``log g`` at the UAV centre and the coefficients of
   the squared-distance ratios ``r = d_n^2 / d_c^2`` (~``1 +- 1e-3`` in the paper case);
2. at full size ``[..., U*N, M]``, in the input dtype: ``r_t = X_i + Y_j``, one log, one fused
   add, one exp (``g_n / g_c``) and one multiply by the centre value (for the additive model the
   exact centre rate, when ``log(1 + g)`` is linear in ``g`` to the dtype's precision across the
   array; otherwise a per-element series or softplus), in place in a reused buffer when no
   gradient is needed, laid out rows-innermost; the last operation writes the output directly.

Because the full-size exponent is only the small deviation from the centre value, float32
results stay within ~1e-6 of float64. ``ChannelParams.far_field=True`` evaluates every element at
its UAV's centre instead; :func:`far_field_log_error_bound` bounds its error (docs/model.md).
"""

from __future__ import annotations

import functools
import math
import threading
from dataclasses import asdict, dataclass
from typing import Literal, NamedTuple

import torch
from torch import Tensor

from marl_irs.config.validate import ConfigError, check_choice, check_number

from marl_irs.config import (  # noqa: F401 - re-exported
    PATHLOSS_MODELS,
    RATE_MODELS,
    ChannelParams,
    db_to_linear,
    dbm_to_watt,
    pattern_gain,
)

#: log-gain given to blocked links (F = 0): exp(LOG_FLOOR / 2) == 0 in float32 and float64, so
#: both the rates and the amplitudes of blocked links are exactly 0.
LOG_FLOOR = -2000.0
#: log-gain ceiling (g <= e^60 ~ 1e26): only reached at sub-millimetre distances.
LOG_CEIL = 60.0


def _resolve(params: ChannelParams | None) -> ChannelParams:
    if params is None:
        return ChannelParams()
    if not isinstance(params, ChannelParams):
        raise TypeError(f"params must be a ChannelParams, got {type(params).__name__}")
    return params


def _check_inputs(bs: Tensor, uavs: Tensor, trains: Tensor) -> None:
    for name, t, rank in (("bs", bs, 1), ("uavs", uavs, 2), ("trains", trains, 2)):
        if not isinstance(t, Tensor):
            raise TypeError(f"{name} must be a torch.Tensor, got {type(t).__name__}")
        if t.dim() < rank or t.shape[-1] != 3:
            want = "[..., 3]" if rank == 1 else "[..., K, 3]"
            raise ValueError(f"{name} must have shape {want}, got {tuple(t.shape)}")
        if not t.is_floating_point():
            raise TypeError(f"{name} must be a floating-point tensor, got {t.dtype}")
    if not (bs.dtype == uavs.dtype == trains.dtype):
        raise TypeError(f"bs, uavs, trains must share a dtype, got {bs.dtype}, {uavs.dtype}, {trains.dtype}")


def _log_dz(dz: Tensor, q: float) -> Tensor:
    """``q log(dz)`` for altitude gaps ``dz``; blocked links (``dz <= 0``, F = 0) get
    :data:`LOG_FLOOR` (finite, so gradients stay finite)."""
    tiny = torch.finfo(dz.dtype).tiny
    val = q * torch.log(dz.clamp_min(tiny))
    return torch.where(dz > 0, val, LOG_FLOOR)


class _Small(NamedTuple):
    """The per-(UAV, train) part of the channel, flattened to ``K = prod(batch) * U`` rows.

    Computed in float64 (float32 on devices without it): a few values per UAV and train, so the
    large logarithms never meet float32 and the float32 output stays within ~1e-6 of float64.
    """

    batch: torch.Size  # broadcast batch shape
    n_uav: int
    lc: Tensor  # [K, M] log g at the UAV centre
    dev: Tensor  # [K, M] bound on |log g_n - lc| over the UAV's elements
    vb_x: Tensor  # [K] UAV centre minus BS, x
    vb_y: Tensor  # [K] ... y
    vt_x: Tensor  # [K, M] UAV centre minus train, x
    vt_y: Tensor  # [K, M] ... y
    s_b: Tensor  # [K] |v_b|^2
    s_t: Tensor  # [K, M] |v_t|^2
    c_b: float  # (q + delta_bu) / 2
    c_t: float  # (q + delta_ut) / 2
    log_g_max: float  # upper bound of log g over every element and train
    dev_max: float  # largest dev
    close_t: bool  # some element may be closer than min_dist_m to a train
    close_b: bool  # ... to the BS


def _small(bs: Tensor, uavs: Tensor, trains: Tensor, p: ChannelParams) -> _Small:
    _check_inputs(bs, uavs, trains)
    batch = torch.broadcast_shapes(bs.shape[:-1], uavs.shape[:-2], trains.shape[:-2])
    n_uav, n_train = uavs.shape[-2], trains.shape[-2]
    wd = torch.float32 if uavs.device.type == "mps" else torch.float64
    u, b, t = uavs.to(wd), bs.to(wd), trains.to(wd)
    d_bu, d_ut = p.exponents()
    q = p.pattern_exponent
    c_b, c_t = 0.5 * (q + d_bu), 0.5 * (q + d_ut)
    eps = p.min_dist_m
    # coordinate by coordinate: broadcasts over a trailing dimension of 3 cost ~10x more
    (ux, uy, uz), (bx, by, bz), (tx, ty, tz) = u.unbind(-1), b.unbind(-1), t.unbind(-1)

    def to_bs(a_u: Tensor, a_b: Tensor) -> Tensor:  # BS -> UAV centre, [K]
        return (a_u - a_b.unsqueeze(-1)).expand(*batch, n_uav).reshape(-1)

    def to_trains(a_u: Tensor, a_t: Tensor) -> Tensor:  # train -> UAV centre, [K, M]
        return (a_u.unsqueeze(-1) - a_t.unsqueeze(-2)).expand(*batch, n_uav, n_train).reshape(-1, n_train)

    vb_x, vb_y, vb_z = to_bs(ux, bx), to_bs(uy, by), to_bs(uz, bz)
    vt_x, vt_y, vt_z = to_trains(ux, tx), to_trains(uy, ty), to_trains(uz, tz)
    s_b = vb_x * vb_x + vb_y * vb_y + vb_z * vb_z
    s_t = vt_x * vt_x + vt_y * vt_y + vt_z * vt_z
    lc = (
        _log_dz(vt_z, q)
        - c_t * torch.log(s_t.clamp_min(eps * eps))
        + (_log_dz(vb_z, q) - c_b * torch.log(s_b.clamp_min(eps * eps)) + p.log_gain_constant()).unsqueeze(-1)
    )
    # far-field deviation bound from d_c - r <= d_n <= d_c + r (docs/model.md)
    r = p.array_radius_m
    d_b, d_t = torch.sqrt(s_b), torch.sqrt(s_t)

    def hop_dev(d: Tensor, c: float) -> Tensor:
        lo, mid, hi = (d - r).clamp_min(eps), d.clamp_min(eps), (d + r).clamp_min(eps)
        return (2.0 * c) * torch.log(torch.maximum(mid / lo, hi / mid))

    dev = hop_dev(d_t, c_t) + hop_dev(d_b, c_b).unsqueeze(-1)
    if lc.numel():  # one host sync for every data-dependent branch
        stats = torch.stack([
            (lc + dev).amax(), dev.amax(), (d_t - r < eps).any().to(wd), (d_b - r < eps).any().to(wd)
        ]).detach().tolist()
    else:
        stats = [LOG_FLOOR, 0.0, 0.0, 0.0]
    return _Small(
        batch, n_uav, lc, dev, vb_x, vb_y, vt_x, vt_y, s_b, s_t, c_b, c_t, stats[0], stats[1], bool(stats[2]), bool(stats[3])
    )


@functools.lru_cache(maxsize=64)
def _offset_polys(nx: int, ny: int, dx: float, dy: float, dtype: torch.dtype, device: torch.device) -> tuple[Tensor, Tensor]:
    """``[1, o_x, o_x^2]`` per row ``[Nx, 3]`` and ``[o_y, o_y^2]`` per column ``[Ny, 2]``."""
    ox = (torch.arange(nx, dtype=dtype, device=device) - (nx - 1) / 2.0) * dx
    oy = (torch.arange(ny, dtype=dtype, device=device) - (ny - 1) / 2.0) * dy
    return torch.stack([torch.ones_like(ox), ox, ox * ox], -1), torch.stack([oy, oy * oy], -1)


#: largest per-thread scratch buffer kept between calls (bytes)
WORKSPACE_MAX_BYTES = 64 * 2**20
_scratch = threading.local()


def _workspace(shape: torch.Size, dtype: torch.dtype, device: torch.device) -> Tensor:
    """A scratch tensor of ``shape``, reused between calls of this thread when small enough
    (fresh large allocations cost page faults comparable to the arithmetic on them). It never
    leaves this module: results are copied out of it."""
    n = math.prod(shape)
    if n * torch.finfo(dtype).bits // 8 > WORKSPACE_MAX_BYTES:
        return torch.empty(shape, dtype=dtype, device=device)
    bufs = getattr(_scratch, "bufs", None)
    if bufs is None:
        bufs = _scratch.bufs = {}
    key = (dtype, device)
    buf = bufs.get(key)
    if buf is None or buf.numel() < n:
        buf = bufs[key] = torch.empty(n, dtype=dtype, device=device)
    return buf[:n].view(shape)


#: rows ``K = batch * U`` from which the per-element tensors are laid out batch-innermost
BATCH_INNER_MIN_ROWS = 64
#: rows per block of the batch-innermost layout (fast broadcasts and a cache-friendly transpose)
ROW_BLOCK = 32


def block_rows(x: Tensor, kc: int) -> Tensor:
    """``[K, *rest] -> [ceil(K / kc), *rest, kc]``, rows padded by repeating the last one."""
    pad = (-x.shape[0]) % kc
    if pad:
        x = torch.cat([x, x[-1:].expand(pad, *x.shape[1:])], 0)
    return x.view(-1, kc, *x.shape[1:]).movedim(1, -1)


def _exact_exponent(
    sm: _Small,
    p: ChannelParams,
    scale: float,
    shift: float,
    dtype: torch.dtype,
    inplace: bool,
    exponentiate: bool = False,
    centre: Tensor | None = None,
) -> tuple[Tensor, Tensor | None, bool]:
    """``e = scale * (log g + shift)`` for every element, exactly (no far-field approximation).

    With ``r = max(d_n^2, eps^2) / max(d_c^2, eps^2)`` per hop (``~1 +- 1e-3`` in the paper case),
    ``log g_n = lc - c_b log r_b - c_t log r_t`` and ``|v + o|^2 = |v|^2 + (2 vx ox + ox^2) +
    (2 vy oy + oy^2)``, so ``r_t = X[i] + Y[j]`` with ``X``, ``Y`` from tiny matmuls. The
    full-size tensors are laid out ``[K / 32, Nx, Ny, M, 32]`` (rows innermost, so every
    broadcast runs over contiguous rows) when ``K >= BATCH_INNER_MIN_ROWS``, else
    ``[K, M, Nx, Ny]``; only the final copy (:func:`_to_logical`) makes them ``[..., U*N, M]``.
    With ``exponentiate``, ``exp(e) = exp(e - e_centre) * exp(e_centre)``: the full-size
    exponent is then small (``|e - e_centre| <= dev``), so float32 loses nothing to its magnitude.

    Returns ``(e, None, batch_inner)``, or with ``exponentiate`` ``(exp(e - e_centre),
    exp(e_centre), batch_inner)``, the second broadcastable against the first (the caller
    multiplies, fused with its last operation); ``centre`` ``[K, M]`` replaces ``exp(e_centre)``
    when given.
    """
    k, m = sm.lc.shape
    wd, device = sm.lc.dtype, sm.lc.device
    eps2 = p.min_dist_m**2
    px, py = _offset_polys(p.nx, p.ny, p.dx_m, p.dy_m, wd, device)  # [Nx, 3], [Ny, 2]
    inv_t = 1.0 / sm.s_t.clamp_min(eps2)  # [K, M]
    inv_b = 1.0 / sm.s_b.clamp_min(eps2)  # [K]
    cx = torch.stack([sm.s_t * inv_t, 2.0 * sm.vt_x * inv_t, inv_t], 1)  # [K, 3, M]
    cy = torch.stack([2.0 * sm.vt_y * inv_t, inv_t], 1)  # [K, 2, M]
    cbx = torch.stack([sm.s_b * inv_b, 2.0 * sm.vb_x * inv_b, inv_b], 1)  # [K, 3]
    cby = torch.stack([2.0 * sm.vb_y * inv_b, inv_b], 1)  # [K, 2]
    head = scale * (sm.lc + shift)  # [K, M]
    if exponentiate:
        head = torch.exp(head) if centre is None else centre
    lo_t, lo_b = eps2 * inv_t, eps2 * inv_b
    close_t, close_b = sm.close_t, sm.close_b  # an element may be closer than eps
    batch_inner = k >= BATCH_INNER_MIN_ROWS
    nx, ny = p.nx, p.ny
    if batch_inner:  # [Kb, Nx, Ny, M, Kc]
        kc = ROW_BLOCK
        kb = -(-k // kc)
        xt = (px @ block_rows(cx, kc).reshape(kb, 3, m * kc)).to(dtype).view(kb, nx, 1, m, kc)
        yt = (py @ block_rows(cy, kc).reshape(kb, 2, m * kc)).to(dtype).view(kb, 1, ny, m, kc)
        xb = (px @ block_rows(cbx, kc)).to(dtype).view(kb, nx, 1, 1, kc)
        yb = (py @ block_rows(cby, kc)).to(dtype).view(kb, 1, ny, 1, kc)
        lo_t = block_rows(lo_t, kc).to(dtype).contiguous().view(kb, 1, 1, m, kc)
        lo_b = block_rows(lo_b, kc).to(dtype).contiguous().view(kb, 1, 1, 1, kc)
        head = block_rows(head, kc).to(dtype).contiguous().view(kb, 1, 1, m, kc)
    else:  # [K, M, Nx, Ny]
        xt = (cx.transpose(1, 2) @ px.t()).to(dtype).view(k, m, nx, 1)
        yt = (cy.transpose(1, 2) @ py.t()).to(dtype).view(k, m, 1, ny)
        xb = (cbx @ px.t()).to(dtype).view(k, 1, nx, 1)
        yb = (cby @ py.t()).to(dtype).view(k, 1, 1, ny)
        lo_t = lo_t.to(dtype).view(k, m, 1, 1)
        lo_b = lo_b.to(dtype).view(k, 1, 1, 1)
        head = head.to(dtype).view(k, m, 1, 1)
    r_b = xb + yb  # one value per element, M times smaller than the full tensors
    if close_b:
        r_b = torch.maximum(r_b, lo_b)
    log_r_b = torch.log(r_b) * (-scale * sm.c_b)
    if inplace:  # no autograd: one reused buffer, every full-size step in place
        r_t = torch.add(xt, yt, out=_workspace(torch.broadcast_shapes(xt.shape, yt.shape), dtype, device))
        if close_t:
            r_t = torch.maximum(r_t, lo_t, out=r_t)
        e = torch.add(log_r_b, r_t.log_(), alpha=-scale * sm.c_t, out=r_t)
        return (e.exp_(), head, batch_inner) if exponentiate else (e.add_(head), None, batch_inner)
    r_t = xt + yt
    if close_t:
        r_t = torch.maximum(r_t, lo_t)
    e = torch.add(log_r_b, torch.log(r_t), alpha=-scale * sm.c_t)
    return (torch.exp(e), head, batch_inner) if exponentiate else (e + head, None, batch_inner)


#: largest far-field deviation bound (in log g) for which exp(e) is formed as a product
MAX_SPLIT_DEV = 40.0


def _output(x: Tensor, batch_inner: bool, sm: _Small, n_el: int) -> tuple[Tensor, Tensor]:
    """A fresh ``[rows, N*M]`` tensor for the result and a view of it in ``x``'s layout, so the
    last elementwise operation writes the final ``[..., U*N, M]`` order directly."""
    k, m = sm.lc.shape
    if batch_inner:  # x: [Kb, Nx, Ny, M, Kc]; out rows (kb, kc), columns (i, j, m)
        kb, kc = x.shape[0], x.shape[-1]
        out = torch.empty(kb * kc, n_el * m, dtype=x.dtype, device=x.device)
        return out, out.view(kb, kc, *x.shape[1:-1]).movedim(1, -1)
    out = torch.empty(k, n_el * m, dtype=x.dtype, device=x.device)  # x: [K, M, Nx, Ny]
    return out, out.view(k, *x.shape[2:], m).movedim(-1, 1)


def _finish(out: Tensor, sm: _Small, n_el: int) -> Tensor:
    """``[rows, N*M]`` (rows possibly padded) -> ``[*batch, U*N, M]``."""
    k, m = sm.lc.shape
    return out[:k].view(*sm.batch, sm.n_uav * n_el, m)


def _to_logical(x: Tensor, batch_inner: bool, sm: _Small, n_el: int) -> Tensor:
    """A per-element tensor of :func:`_exact_exponent`'s layout as ``[*batch, U*N, M]``, in
    fresh memory (``x`` may live in the reused workspace)."""
    if x.requires_grad:
        k, m = sm.lc.shape
        if batch_inner:
            x = x.movedim(-1, 1).reshape(-1, n_el * m)  # [Kb, Kc, Nx, Ny, M] -> rows
        else:
            x = x.movedim(1, -1).reshape(k, n_el * m)
        return _finish(x, sm, n_el)
    out, phys = _output(x, batch_inner, sm, n_el)
    phys.copy_(x)
    return _finish(out, sm, n_el)


def _far_to_logical(x: Tensor, sm: _Small, n_el: int) -> Tensor:
    """A per-(UAV, train) tensor ``[K, M]`` repeated for every element: ``[*batch, U*N, M]``."""
    k, m = x.shape
    return x.unsqueeze(1).expand(k, n_el, m).reshape(*sm.batch, sm.n_uav * n_el, m)


def _series_terms(log_g_max: float, dtype: torch.dtype, max_terms: int = 4) -> int | None:
    """Terms of ``log(1 + g) = g (1 - g/2 + g^2/3 - ...)`` that reach ``dtype``'s precision
    (relative truncation error ``g^K / (K + 1) <= eps / 4``) for all ``g <= e^log_g_max``;
    ``None`` if more than ``max_terms`` would be needed."""
    tol = torch.finfo(dtype).eps / 4.0
    g = math.exp(min(log_g_max, 0.0))
    for k in range(1, max_terms + 1):
        if g**k / (k + 1) <= tol:
            return k
    return None


def _needs_grad(*ts: Tensor) -> bool:
    return torch.is_grad_enabled() and any(t.requires_grad for t in ts)


def log_element_snr(
    bs: Tensor, uavs: Tensor, trains: Tensor, params: ChannelParams | None = None
) -> Tensor:
    """Natural log of the per-element received SNR ``g[n, m]`` (eq. 1, 4, 5; DESIGN.md §2).

    ``log g = log C + q log dz_b - (q + delta_bu)/2 log d_b^2 + q log dz_t - (q + delta_ut)/2 log d_t^2``
    with ``cos(theta) = dz / d`` (eq. 1, ``F = cos^q``), ``beta(d) = rho0 (d/d0)^-delta`` (eq. 4)
    and ``C`` from :meth:`ChannelParams.log_gain_constant` (Tang: ``delta = 2`` on both hops).

    Args:
        bs: base-station position ``[..., 3]`` (metres).
        uavs: UAV positions ``[..., U, 3]``.
        trains: train positions ``[..., M, 3]``.
        params: channel constants; ``None`` = the paper's.

    Returns:
        ``[..., U*N, M]``, elements numbered UAV by UAV, ``n = i * ny + j`` within a UAV.
        Entries are in ``[LOG_FLOOR, LOG_CEIL]``.
    """
    p = _resolve(params)
    sm = _small(bs, uavs, trains, p)
    dtype = uavs.dtype
    if p.far_field:
        return _far_to_logical(sm.lc.clamp(LOG_FLOOR, LOG_CEIL).to(dtype), sm, p.n_elements)
    e, _, layout = _exact_exponent(sm, p, 1.0, 0.0, dtype, not _needs_grad(bs, uavs, trains))
    return _to_logical(e.clamp(LOG_FLOOR, LOG_CEIL), layout, sm, p.n_elements)


def far_field_log_error_bound(
    bs: Tensor, uavs: Tensor, trains: Tensor, params: ChannelParams | None = None
) -> Tensor:
    """Bound ``[..., U, M]`` (float64) on ``|log g[n, m] - log g_centre[u, m]|`` over the
    elements ``n`` of UAV ``u``: the error of the far-field fast path in ``log g``.

    ``(q + delta_bu) log(d_b / (d_b - r)) + (q + delta_ut) log(d_t / (d_t - r))``, ``r`` the
    array's half-diagonal (:attr:`ChannelParams.array_radius_m`), ``d`` the centre distances
    (docs/model.md, "Far-field fast path").
    """
    p = _resolve(params)
    sm = _small(bs, uavs, trains, p)
    return sm.dev.reshape(*sm.batch, sm.n_uav, sm.lc.shape[-1])


def element_weights(
    bs: Tensor,
    uavs: Tensor,
    trains: Tensor,
    params: ChannelParams | None = None,
    model: str = "additive",
) -> Tensor:
    """Assignment weights ``w[..., n, m] >= 0`` for every element (of all UAVs) and train.

    The public contract. ``model="additive"`` (the paper's eq. 9) gives the element rates
    ``R[n, m] = B log2(1 + g[n, m])`` in bit/s; ``model="coherent"`` gives the amplitudes
    ``a[n, m] = sqrt(g[n, m])`` whose in-phase sum sets the train SNR (DESIGN.md §2).

    Accuracy: float32 results are within ~1e-6 (relative) of float64 ones. ``log(1 + g)`` is
    evaluated exactly at each UAV's centre and scaled per element when that is exact to the
    dtype's precision (float32 with the paper's values), else by its series when a few terms
    reach the dtype's precision, else as ``softplus(log g)``.

    Args:
        bs: ``[..., 3]``; uavs: ``[..., U, 3]``; trains: ``[..., M, 3]`` (metres, z up).
        params: :class:`ChannelParams` (``None`` = the paper's table 1).
        model: ``"additive"`` or ``"coherent"``.

    Returns:
        ``[..., U*N, M]`` in the dtype of the inputs, finite, differentiable in the positions.
        With ``params.far_field`` and one UAV it is a broadcast view (stride 0 over the
        elements, which share one value; ``clone()`` before writing into it), which
        :func:`marl_irs.assignment.solve` recognises and solves without a per-element pass.
    """
    if model not in RATE_MODELS:
        raise ValueError(f"model = {model!r} is not allowed: choose one of {list(RATE_MODELS)}")
    p = _resolve(params)
    sm = _small(bs, uavs, trains, p)
    dtype = uavs.dtype
    to_rate = p.bandwidth_hz / math.log(2.0)
    if p.far_field:
        log_g = sm.lc.clamp(LOG_FLOOR, LOG_CEIL)
        w = torch.nn.functional.softplus(log_g) * to_rate if model == "additive" else torch.exp(0.5 * log_g)
        return _far_to_logical(w.to(dtype), sm, p.n_elements)

    inplace = not _needs_grad(bs, uavs, trains)
    log_g_max = sm.log_g_max
    # exp(e - e_centre) * exp(e_centre) needs both factors finite: |e - e_centre| <= dev
    split = sm.dev_max <= MAX_SPLIT_DEV
    n_el = p.n_elements
    centre = None
    if model == "additive":
        terms = _series_terms(log_g_max, dtype)
        if terms is None:  # large SNRs somewhere: softplus(log g) = log(1 + g), overflow-free
            e, _, layout = _exact_exponent(sm, p, 1.0, 0.0, dtype, inplace)
            return _to_logical(torch.nn.functional.softplus(e.clamp(LOG_FLOOR, LOG_CEIL)) * to_rate, layout, sm, n_el)
        scale, shift = 1.0, math.log(to_rate)  # y = (B / ln 2) g
        centre = _linear_centre(sm, p, dtype)
        if centre is not None:
            terms = 1
    else:
        terms, scale, shift = 1, 0.5, 0.0  # a = sqrt(g)
        split = split and log_g_max <= LOG_CEIL
    if not split:  # extreme near field: exponentiate the full exponent, clamped
        e, _, layout = _exact_exponent(sm, p, scale, shift, dtype, inplace)
        x, head = torch.exp(e.clamp(max=scale * (LOG_CEIL + shift))), None
    else:
        x, head, layout = _exact_exponent(sm, p, scale, shift, dtype, inplace, exponentiate=True, centre=centre)
    # additive: R = y (1 - c y / 2 + (c y)^2 / 3 - ...) with c = ln 2 / B (terms chosen above)
    c = 1.0 / to_rate
    if inplace:  # the last operation writes the output's final layout directly
        out, phys = _output(x, layout, sm, n_el)
        if terms == 1:
            torch.mul(x, head, out=phys) if head is not None else phys.copy_(x)
        else:
            y = x.mul_(head) if head is not None else x
            if terms == 2:
                torch.addcmul(y, y, y, value=-0.5 * c, out=phys)
            else:
                torch.mul(y, _log1p_poly(y, c, terms), out=phys)
        return _finish(out, sm, n_el)
    y = x * head if head is not None else x
    if terms == 2:
        y = torch.addcmul(y, y, y, value=-0.5 * c)
    elif terms > 2:
        y = y * _log1p_poly(y, c, terms)
    return _to_logical(y, layout, sm, n_el)


def _linear_centre(sm: _Small, p: ChannelParams, dtype: torch.dtype) -> Tensor | None:
    """The exact centre rates ``R_c [K, M]`` (bit/s) when the additive weights are
    ``R_n = (g_n / g_c) R_c`` to ``dtype``'s precision across every array, else ``None``.

    ``log(1 + g_c x) = x log(1 + g_c) (1 + O(g_c |x - 1| / 2))`` for ``x = g_n / g_c =
    e^(+-dev)``: linear when that error is below the precision (the paper's values in float32),
    with both factors finite (``dev <= MAX_SPLIT_DEV``) and ``log(1 + g)`` within reach of its
    series (:func:`_series_terms`).
    """
    if _series_terms(sm.log_g_max, dtype) is None or sm.dev_max > MAX_SPLIT_DEV:
        return None
    g_max = math.exp(min(sm.log_g_max, 0.0))
    if 0.5 * g_max * math.expm1(sm.dev_max) > torch.finfo(dtype).eps / 4.0:
        return None
    return torch.nn.functional.softplus(sm.lc) * (p.bandwidth_hz / math.log(2.0))


class WeightFactors(NamedTuple):
    """Additive weights in product form, ``w[k, n, m] = x[k, n, m] * head[k, m]``, in the exact
    channel's internal rows-innermost layout (:func:`additive_weight_factors`).

    ``x`` lives in this thread's scratch buffer: the next channel call on the thread may
    overwrite it, so consume it first.
    """

    x: Tensor  # [Kb, Nx, Ny, M, Kc]: g_n / g_centre of element (i, j) of row k = kb * Kc + kc
    head: Tensor  # [Kb, 1, 1, M, Kc]: the exact centre rate R_c (bit/s)
    dev: Tensor  # [K, M] float64: bound on |log x| over each row's elements
    rows: int  # K = batch * U (the last block padded by repeating row K - 1)


def additive_weight_factors(
    bs: Tensor, uavs: Tensor, trains: Tensor, params: ChannelParams | None = None
) -> WeightFactors | None:
    """The additive :func:`element_weights` as the product ``x * head`` before it is multiplied
    out and transposed to ``[..., U*N, M]``, for consumers that reduce over the elements
    themselves (the simulator's one-UAV ``fast`` slot, :func:`marl_irs.sim.slot_rates`):
    ``fl(x * head)`` is exactly what :func:`element_weights` returns, element by element.

    ``None`` where that form is not what :func:`element_weights` computes: the far-field
    channel, gradients, fewer than :data:`BATCH_INNER_MIN_ROWS` rows, or SNRs at which
    ``log(1 + g)`` is not linear across the array (:func:`_linear_centre`).
    """
    p = _resolve(params)
    if p.far_field or _needs_grad(bs, uavs, trains):
        return None
    sm = _small(bs, uavs, trains, p)
    if sm.lc.shape[0] < BATCH_INNER_MIN_ROWS:
        return None
    dtype = uavs.dtype
    centre = _linear_centre(sm, p, dtype)
    if centre is None:
        return None
    shift = math.log(p.bandwidth_hz / math.log(2.0))
    x, head, _ = _exact_exponent(sm, p, 1.0, shift, dtype, True, exponentiate=True, centre=centre)
    return WeightFactors(x, head, sm.dev, sm.lc.shape[0])


def _log1p_poly(y: Tensor, c: float, terms: int) -> Tensor:
    """``1 - (c y)/2 + (c y)^2/3 - ...`` (``terms`` terms), so that ``y * poly = log(1 + c y) / c``;
    Horner in ``y`` with coefficients ``a_k = (-c)^k / (k + 1)``."""
    poly = torch.mul(y, (-c) ** (terms - 1) / terms)
    for k in range(terms - 2, 0, -1):
        poly = poly.add_((-c) ** k / (k + 1)).mul_(y)
    return poly.add_(1.0)


def served_weight(weights: Tensor, train_of: Tensor) -> Tensor:
    """``sum_n 1[train_of[n] = m] * w[n, m]`` for every train: ``[..., N, M] -> [..., M]``.

    This is the quantity the assignment maximises the minimum of (``Z`` of eq. 9): the train
    rates in the additive model, the amplitude sums in the coherent one.
    """
    if train_of.shape != weights.shape[:-1]:
        raise ValueError(
            f"train_of must have shape {tuple(weights.shape[:-1])}, got {tuple(train_of.shape)}"
        )
    idx = train_of.long()
    picked = weights.gather(-1, idx.unsqueeze(-1)).squeeze(-1)
    out = torch.zeros(weights.shape[:-2] + weights.shape[-1:], dtype=weights.dtype, device=weights.device)
    return out.scatter_add(-1, idx, picked)


def coherent_rate(amplitude_sum: Tensor, params: ChannelParams | None = None) -> Tensor:
    """``B log2(1 + S^2)`` for a (magnitude of a) coherent amplitude sum ``S >= 0``."""
    p = _resolve(params)
    tiny = torch.finfo(amplitude_sum.dtype).tiny
    log_snr = 2.0 * torch.log(amplitude_sum.clamp_min(tiny))
    rate = torch.nn.functional.softplus(log_snr) * (p.bandwidth_hz / math.log(2.0))
    return torch.where(amplitude_sum > 0, rate, torch.zeros_like(rate))


def rates_from_weights(
    weights: Tensor, train_of: Tensor, params: ChannelParams | None = None, model: str = "additive"
) -> Tensor:
    """Train rates ``R_m`` in bit/s from weights of :func:`element_weights` and an assignment.

    ``additive`` (eq. 9): ``R_m = sum_n i[n, m] R[n, m]``; ``coherent`` with continuous phases:
    ``R_m = B log2(1 + (sum_n i[n, m] a[n, m])^2)``.
    """
    if model not in RATE_MODELS:
        raise ValueError(f"model = {model!r} is not allowed: choose one of {list(RATE_MODELS)}")
    served = served_weight(weights, train_of)
    return served if model == "additive" else coherent_rate(served, params)


def los_phase(
    bs: Tensor, uavs: Tensor, trains: Tensor, params: ChannelParams | None = None
) -> Tensor:
    """LoS phase ``-2 pi (d_bn + d_nm) / lambda`` of the path BS -> element n -> train m.

    Computed in float64 (path lengths of kilometres at centimetre wavelengths), returned as
    ``[..., U*N, M]`` float64 in ``(-pi, pi]``.
    """
    from marl_irs.geometry import element_positions

    p = _resolve(params)
    _check_inputs(bs, uavs, trains)
    pos = element_positions(uavs.double(), p)  # [..., UN, 3]
    d_b = torch.linalg.vector_norm(pos - bs.double().unsqueeze(-2), dim=-1)  # [..., UN]
    d_t = torch.linalg.vector_norm(pos.unsqueeze(-2) - trains.double().unsqueeze(-3), dim=-1)
    path = d_b.unsqueeze(-1) + d_t
    cycles = path / p.wavelength_m
    frac = cycles - torch.floor(cycles)  # fractional wavelengths, exact enough in float64
    return torch.remainder(-2.0 * math.pi * frac + math.pi, 2.0 * math.pi) - math.pi


def quantize_phase(phase: Tensor, bits: int | None) -> Tensor:
    """Round phases to the nearest of ``2^bits`` levels ``k 2 pi / 2^bits`` (``None``: as is)."""
    if bits is None:
        return phase
    check_number("phase_bits", bits, lo=1, hi=16, integer=True)
    step = 2.0 * math.pi / (2**bits)
    return torch.round(phase / step) * step


def element_phases(
    bs: Tensor,
    uavs: Tensor,
    trains: Tensor,
    train_of: Tensor,
    params: ChannelParams | None = None,
    bits: int | None = None,
) -> Tensor:
    """Phase shift of each element, co-phasing the train it serves (``[..., U*N]``, float64).

    Element ``n`` serving train ``m`` cancels its LoS phase: ``theta_n = -psi[n, m]``,
    quantised to ``bits`` bits if given (eq. 5's ``Phi``).
    """
    psi = los_phase(bs, uavs, trains, params)
    own = psi.gather(-1, train_of.long().unsqueeze(-1)).squeeze(-1)
    return quantize_phase(torch.remainder(-own, 2.0 * math.pi), bits)


def train_rates(
    bs: Tensor,
    uavs: Tensor,
    trains: Tensor,
    train_of: Tensor,
    params: ChannelParams | None = None,
    model: str = "additive",
    phase_bits: int | None = None,
) -> Tensor:
    """Train rates ``R_m`` (bit/s, ``[..., M]``) of an assignment under either rate model.

    ``additive``: eq. 9. ``coherent``: each element co-phases its train; with ``phase_bits``
    the phases are quantised and ``R_m = B log2(1 + |sum_n i[n,m] a[n,m] e^{j(psi+theta)}|^2)``.
    """
    p = _resolve(params)
    weights = element_weights(bs, uavs, trains, p, model)
    if model == "additive" or phase_bits is None:
        return rates_from_weights(weights, train_of, p, model)
    psi = los_phase(bs, uavs, trains, p)  # [..., UN, M]
    theta = element_phases(bs, uavs, trains, train_of, p, phase_bits)  # [..., UN]
    idx = train_of.long().unsqueeze(-1)
    err = (psi.gather(-1, idx).squeeze(-1) + theta).to(weights.dtype)  # residual phase
    amp = weights.gather(-1, idx).squeeze(-1)
    m = weights.shape[-1]
    shape = weights.shape[:-2] + (m,)
    re = torch.zeros(shape, dtype=amp.dtype, device=amp.device).scatter_add(-1, idx.squeeze(-1), amp * torch.cos(err))
    im = torch.zeros(shape, dtype=amp.dtype, device=amp.device).scatter_add(-1, idx.squeeze(-1), amp * torch.sin(err))
    return coherent_rate(torch.sqrt(re * re + im * im), p)
