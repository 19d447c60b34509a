"""The oracle's grid of UAV positions and the dynamic programme over it.

Oracle resolution (:func:`make_grid`): cells ``start + (i h, j h, l z)`` with
``h = xy_step_m`` (default ``v_max dt / 2`` = 27.5 m), ``z = z_step_m`` (default 50 m,
anchored at the start altitude so the paper's 100/200/300 m are levels) inside ``area_m``
(plus ``margin_m``) and the band; a move may go to any cell within ``v_max dt`` (C6; 13
horizontal moves and 2 vertical ones by default). :func:`dp_max_path` is the best path over
this grid (``O(K C n_moves)``), :func:`reachable` the cells it can reach per slot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from marl_irs.config import EnvConfig

__all__ = ["Grid", "dp_max_path", "make_grid", "reachable"]

_EPS = 1e-9  # rounding slack of the cell counts and of the reach test


@dataclass
class Grid:
    """A regular grid of UAV positions and the moves between them.

    Attributes:
        points: ``[C, 3]`` float64 cell positions.
        neighbours: ``[C, n_moves]`` long, the cells reachable in one slot (``-1``: off-grid).
        start: index of the start cell.
        shape: cells along x, y, z.
        xy_step_m, z_step_m: spacing.
    """

    points: Tensor
    neighbours: Tensor
    start: int
    shape: tuple[int, int, int]
    xy_step_m: float
    z_step_m: float


def _steps(lo_m: float, start_m: float, hi_m: float, step_m: float) -> Tensor:
    """Integer offsets ``i`` with ``lo_m <= start_m + i step_m <= hi_m`` (up to rounding)."""
    first = -math.floor((start_m - lo_m) / step_m + _EPS)
    return torch.arange(first, math.floor((hi_m - start_m) / step_m + _EPS) + 1)


def _z_values(
    cfg: EnvConfig, start_z_m: float, z_step_m: float | None, z_levels: tuple[float, ...] | None
) -> tuple[Tensor, float]:
    """The grid's altitudes (float64) and their spacing (``inf`` for a single level)."""
    if z_levels is not None:
        zs_m = sorted(float(z) for z in z_levels)
        if not any(abs(z - start_z_m) < 1e-6 for z in zs_m):
            raise ValueError(f"start altitude {start_z_m} is not one of z_levels {zs_m}")
        step_m = (zs_m[1] - zs_m[0]) if len(zs_m) > 1 else math.inf
        gaps_m = [zs_m[i + 1] - zs_m[i] for i in range(len(zs_m) - 1)]
        if len(zs_m) > 1 and any(abs(g - step_m) > 1e-6 for g in gaps_m):
            raise ValueError("z_levels must be evenly spaced")
        return torch.tensor(zs_m, dtype=torch.float64), step_m
    step_m = float(z_step_m) if z_step_m is not None else math.inf
    if not math.isfinite(step_m):
        return torch.tensor([start_z_m], dtype=torch.float64), step_m
    il = _steps(cfg.uav.l_min_m, start_z_m, cfg.uav.l_max_m, step_m)
    return start_z_m + il.to(torch.float64) * step_m, step_m


def make_grid(
    cfg: EnvConfig,
    start_m: Tensor,
    *,
    xy_step_m: float | None = None,
    z_step_m: float | None = 50.0,
    z_levels: tuple[float, ...] | None = None,
    margin_m: float = 0.0,
) -> Grid:
    """The oracle's grid anchored at ``start_m`` (``[3]``, a cell).

    x, y: ``start + i * xy_step_m`` inside ``area_m`` widened by ``margin_m`` (and always the
    start); z: ``start_z + l * z_step_m`` inside the band, or only ``z_levels`` (then the start
    altitude must be one of them). Moves: every cell offset of norm ``<= v_max dt``.
    """
    start = [float(v) for v in start_m.reshape(3).tolist()]
    reach_m = cfg.uav.v_max_mps * cfg.dt_s
    h_m = reach_m / 2.0 if xy_step_m is None else float(xy_step_m)
    if h_m <= 0:
        raise ValueError(f"xy_step_m = {h_m} must be > 0")
    x0_m, x1_m, y0_m, y1_m = cfg.area_m
    x0_m, x1_m = min(x0_m - margin_m, start[0]), max(x1_m + margin_m, start[0])
    y0_m, y1_m = min(y0_m - margin_m, start[1]), max(y1_m + margin_m, start[1])
    ix = _steps(x0_m, start[0], x1_m, h_m)
    iy = _steps(y0_m, start[1], y1_m, h_m)
    z_vals_m, dz_m = _z_values(cfg, start[2], z_step_m, z_levels)
    nx, ny, nz = len(ix), len(iy), len(z_vals_m)
    xs_m = start[0] + ix.to(torch.float64) * h_m
    ys_m = start[1] + iy.to(torch.float64) * h_m
    gx, gy, gz = torch.meshgrid(xs_m, ys_m, z_vals_m, indexing="ij")
    points = torch.stack([gx.reshape(-1), gy.reshape(-1), gz.reshape(-1)], -1)
    # moves: integer offsets within the reach (C6)
    r = int(math.floor(reach_m / h_m + _EPS))
    rz = int(math.floor(reach_m / dz_m + _EPS)) if math.isfinite(dz_m) else 0
    offs = [
        (di, dj, dl)
        for di in range(-r, r + 1)
        for dj in range(-r, r + 1)
        for dl in range(-rz, rz + 1)
        if (di * h_m) ** 2 + (dj * h_m) ** 2 + ((dl * dz_m) ** 2 if dl else 0.0)
        <= reach_m * reach_m * (1 + _EPS)
    ]
    off = torch.tensor(offs, dtype=torch.long)  # [n_moves, 3]
    ii, jj, ll = torch.meshgrid(torch.arange(nx), torch.arange(ny), torch.arange(nz), indexing="ij")
    cell = torch.stack([ii.reshape(-1), jj.reshape(-1), ll.reshape(-1)], -1)  # [C, 3]
    tgt = cell[:, None, :] + off[None]  # [C, n_moves, 3]
    dims = torch.tensor([nx, ny, nz])
    ok = ((tgt >= 0) & (tgt < dims)).all(-1)
    lin = (tgt[..., 0] * ny + tgt[..., 1]) * nz + tgt[..., 2]
    neighbours = torch.where(ok, lin, torch.full_like(lin, -1))
    i0 = int((ix == 0).nonzero()[0])
    j0 = int((iy == 0).nonzero()[0])
    l0 = int((z_vals_m - start[2]).abs().argmin())
    return Grid(points, neighbours, (i0 * ny + j0) * nz + l0, (nx, ny, nz), h_m, dz_m)


def dp_max_path(rewards: Tensor, neighbours: Tensor, start: int) -> tuple[float, Tensor]:
    """Best path over slots ``1..K`` starting from cell ``start`` at slot 0.

    ``rewards [K, C]`` (``-inf`` = forbidden), ``neighbours [C, n_moves]`` (``-1`` = none).
    Maximises ``sum_k rewards[k-1, c_k]`` over paths with ``c_k`` a neighbour of ``c_{k-1}``.
    Returns ``(value, cells [K])``; backward recursion, ``O(K C n_moves)``.
    """
    k_n, c_n = rewards.shape
    nb = torch.where(neighbours < 0, torch.full_like(neighbours, c_n), neighbours)
    pad = torch.tensor([-math.inf], dtype=rewards.dtype)
    value = rewards[-1]
    choice = []
    for k in range(k_n - 2, -1, -1):
        cand = torch.cat([value, pad])[nb]  # [C, n_moves]
        best, arg = cand.max(-1)
        choice.append(arg)
        value = rewards[k] + best
    choice.reverse()  # choice[k]: move from the cell of slot k+1 to slot k+2
    cand = torch.cat([value, pad])[nb[start]]
    v0, a0 = cand.max(-1)
    cells = [int(nb[start, a0])]
    for k in range(k_n - 1):
        c = cells[-1]
        cells.append(int(nb[c, choice[k][c]]))
    return float(v0), torch.tensor(cells, dtype=torch.long)


def reachable(grid: Grid, k_n: int) -> Tensor:
    """``[K, C]`` bool: cells reachable from the start cell in exactly ``k = 1..K`` slots
    (hovering is a move, so the sets grow with ``k``)."""
    c_n = grid.points.shape[0]
    nb = torch.where(grid.neighbours < 0, torch.full_like(grid.neighbours, c_n), grid.neighbours)
    r = torch.zeros(c_n + 1, dtype=torch.bool)
    r[grid.start] = True
    out = []
    for _ in range(k_n):
        r = torch.cat([r[nb].any(-1), torch.zeros(1, dtype=torch.bool)])
        out.append(r[:c_n])
    return torch.stack(out)
