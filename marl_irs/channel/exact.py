"""The exact per-element exponent and the memory layout of the full-size tensors.

Element ``n`` of UAV ``u`` sits at ``uav_u + offset_n`` (offsets in the horizontal plane,
:func:`marl_irs.geometry.element_offsets`), so the altitude difference of a link is the same for
all elements of a UAV and
``|p_n - q|^2 = |c_u - q|^2 + (2 vx ox_i + ox_i^2) + (2 vy oy_j + oy_j^2)``
separates in the element's row and column. The exact per-element computation is therefore:

1. in float64, per UAV and train (small, :mod:`marl_irs.channel.centre`): ``log g`` at the UAV
   centre and the coefficients of the squared-distance ratios ``r = d_n^2 / d_c^2``
   (~``1 +- 1e-3`` in the paper case);
2. at full size ``[..., U*N, M]``, in the input dtype: ``r_t = X_i + Y_j``, one log, one fused
   add, one exp (``g_n / g_c``) and one multiply by the centre value (for the additive model the
   exact centre rate, when ``log(1 + g)`` is linear in ``g`` to the dtype's precision across the
   array; otherwise a per-element series or softplus), in place in a reused buffer when no
   gradient is needed, laid out rows-innermost; the last operation writes the output directly.

Because the full-size exponent is only the small deviation from the centre value, float32
results stay within ~1e-6 of float64.
"""

from __future__ import annotations

import functools
import math
import threading

import torch
from torch import Tensor

from marl_irs.channel.centre import SmallPart
from marl_irs.config import ChannelParams
from marl_irs.geometry import axis_offsets


@functools.lru_cache(maxsize=64)
def _offset_polys(
    nx: int, ny: int, dx: float, dy: float, dtype: torch.dtype, device: torch.device
) -> tuple[Tensor, Tensor]:
    """``[1, o_x, o_x^2]`` per row ``[Nx, 3]`` and ``[o_y, o_y^2]`` per column ``[Ny, 2]``."""
    ox = axis_offsets(nx, dx, dtype, device)
    oy = axis_offsets(ny, dy, dtype, device)
    return torch.stack([torch.ones_like(ox), ox, ox * ox], -1), torch.stack([oy, oy * oy], -1)


#: largest per-thread scratch buffer kept between calls (bytes)
WORKSPACE_MAX_BYTES = 64 * 2**20


_scratch = threading.local()


def _workspace(shape: torch.Size, dtype: torch.dtype, device: torch.device) -> Tensor:
    """A scratch tensor of ``shape``, reused between calls of this thread when small enough
    (fresh large allocations cost page faults comparable to the arithmetic on them). It never
    leaves the channel except as :attr:`marl_irs.channel.WeightFactors.x`: results are copied
    out of it."""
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


def exact_exponent(
    sm: SmallPart,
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
    ``[K, M, Nx, Ny]``; only the final copy (:func:`to_logical`) makes them ``[..., U*N, M]``.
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
        r_t = torch.add(
            xt, yt, out=_workspace(torch.broadcast_shapes(xt.shape, yt.shape), dtype, device)
        )
        if close_t:
            r_t = torch.maximum(r_t, lo_t, out=r_t)
        e = torch.add(log_r_b, r_t.log_(), alpha=-scale * sm.c_t, out=r_t)
        return (e.exp_(), head, batch_inner) if exponentiate else (e.add_(head), None, batch_inner)
    r_t = xt + yt
    if close_t:
        r_t = torch.maximum(r_t, lo_t)
    e = torch.add(log_r_b, torch.log(r_t), alpha=-scale * sm.c_t)
    return (torch.exp(e), head, batch_inner) if exponentiate else (e + head, None, batch_inner)


def output_buffer(x: Tensor, batch_inner: bool, sm: SmallPart, n_el: int) -> tuple[Tensor, Tensor]:
    """A fresh ``[rows, N*M]`` tensor for the result and a view of it in ``x``'s layout, so the
    last elementwise operation writes the final ``[..., U*N, M]`` order directly."""
    k, m = sm.lc.shape
    if batch_inner:  # x: [Kb, Nx, Ny, M, Kc]; out rows (kb, kc), columns (i, j, m)
        kb, kc = x.shape[0], x.shape[-1]
        out = torch.empty(kb * kc, n_el * m, dtype=x.dtype, device=x.device)
        return out, out.view(kb, kc, *x.shape[1:-1]).movedim(1, -1)
    out = torch.empty(k, n_el * m, dtype=x.dtype, device=x.device)  # x: [K, M, Nx, Ny]
    return out, out.view(k, *x.shape[2:], m).movedim(-1, 1)


def finish_output(out: Tensor, sm: SmallPart, n_el: int) -> Tensor:
    """``[rows, N*M]`` (rows possibly padded) -> ``[*batch, U*N, M]``."""
    k, m = sm.lc.shape
    return out[:k].view(*sm.batch, sm.n_uav * n_el, m)


def to_logical(x: Tensor, batch_inner: bool, sm: SmallPart, n_el: int) -> Tensor:
    """A per-element tensor of :func:`exact_exponent`'s layout as ``[*batch, U*N, M]``, in
    fresh memory (``x`` may live in the reused workspace)."""
    if x.requires_grad:
        k, m = sm.lc.shape
        if batch_inner:
            x = x.movedim(-1, 1).reshape(-1, n_el * m)  # [Kb, Kc, Nx, Ny, M] -> rows
        else:
            x = x.movedim(1, -1).reshape(k, n_el * m)
        return finish_output(x, sm, n_el)
    out, phys = output_buffer(x, batch_inner, sm, n_el)
    phys.copy_(x)
    return finish_output(out, sm, n_el)


def far_to_logical(x: Tensor, sm: SmallPart, n_el: int) -> Tensor:
    """A per-(UAV, train) tensor ``[K, M]`` repeated for every element: ``[*batch, U*N, M]``."""
    k, m = x.shape
    return x.unsqueeze(1).expand(k, n_el, m).reshape(*sm.batch, sm.n_uav * n_el, m)
