"""Geometry: IRS element positions, railway tracks, train motion and UAV kinematics.

Batch-first torch, metres and seconds, z up (DESIGN.md §2). Train motion
(:func:`point_on_segments`, :meth:`TrainState.advanced`) and UAV kinematics
(:func:`move_uavs`) also take numpy arrays: the simulator runs one environment on numpy views
of its state (:mod:`marl_irs.sim.core`), with these same functions.

* Tracks are polylines on the ground with an arc-length parametrisation; a straight track has
  two vertices, a curved one is a circular arc sampled densely (:func:`arc_track`). Tracks of a
  batch share one vertex count (shorter ones are padded by repeating their last vertex).
* A train is (track index, arc length ``s_m``, signed speed ``v_mps``); past either end of its
  track it continues along the end segment's direction (no train ever stops or jumps).
* UAV motion (C6, C7): an action ``(dx, dy, dz)`` in ``[-1, 1]^3`` scaled by ``v_max dt``, the
  displacement's norm clipped to ``v_max dt``, the altitude clamped to ``[l_min, l_max]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from marl_irs.arrays import namespace
from marl_irs.config import ChannelParams


# ----------------------------------------------------------------------------------------
# IRS elements
# ----------------------------------------------------------------------------------------
def axis_offsets(
    n: int, spacing_m: float, dtype: torch.dtype, device: torch.device | str | None = None
) -> Tensor:
    """Offsets ``[n]`` of the elements along one array axis: ``(i - (n-1)/2) * spacing_m``."""
    return (torch.arange(n, dtype=dtype, device=device) - (n - 1) / 2.0) * spacing_m


def element_offsets(
    params: ChannelParams | None = None,
    dtype: torch.dtype = torch.float32,
    device: torch.device | str | None = None,
) -> Tensor:
    """Offsets ``[N, 3]`` of the elements from the UAV centre (DESIGN.md §2).

    Element ``(i, j)`` is at ``((i - (Nx-1)/2) dx, (j - (Ny-1)/2) dy, 0)``, flat index
    ``n = i * Ny + j``.
    """
    p = params or ChannelParams()
    ox = axis_offsets(p.nx, p.dx_m, dtype, device)
    oy = axis_offsets(p.ny, p.dy_m, dtype, device)
    gi, gj = torch.meshgrid(ox, oy, indexing="ij")
    return torch.stack(
        [gi.reshape(-1), gj.reshape(-1), torch.zeros(p.n_elements, dtype=dtype, device=device)], -1
    )


def element_positions(uavs: Tensor, params: ChannelParams | None = None) -> Tensor:
    """Element positions ``[..., U*N, 3]`` of UAVs at ``[..., U, 3]``, numbered UAV by UAV."""
    off = element_offsets(params, dtype=uavs.dtype, device=uavs.device)
    pos = uavs.unsqueeze(-2) + off  # [..., U, N, 3]
    return pos.reshape(*uavs.shape[:-2], uavs.shape[-2] * off.shape[0], 3)


# ----------------------------------------------------------------------------------------
# Tracks
# ----------------------------------------------------------------------------------------
def straight_track(start_xy: tuple[float, float], end_xy: tuple[float, float]) -> Tensor:
    """A straight track from ``start_xy`` to ``end_xy`` as a ``[2, 3]`` polyline (z = 0)."""
    return torch.tensor(
        [[start_xy[0], start_xy[1], 0.0], [end_xy[0], end_xy[1], 0.0]], dtype=torch.float64
    )


def arc_track(
    center_xy: tuple[float, float],
    radius_m: float,
    start_rad: float,
    end_rad: float,
    n_vertices: int = 65,
) -> Tensor:
    """A circular-arc track (``[n_vertices, 3]`` polyline, z = 0) from ``start_rad`` to ``end_rad``.

    With 65 vertices a 90° arc of radius 1 km deviates from the true circle by < 0.08 m.
    """
    t = torch.linspace(start_rad, end_rad, n_vertices, dtype=torch.float64)
    x = center_xy[0] + radius_m * torch.cos(t)
    y = center_xy[1] + radius_m * torch.sin(t)
    return torch.stack([x, y, torch.zeros_like(x)], -1)


def pad_polylines(polylines: list[Tensor]) -> Tensor:
    """Stack polylines of different vertex counts into ``[K, P, 3]`` (repeat the last vertex)."""
    n = max(int(p.shape[0]) for p in polylines)
    out = []
    for p in polylines:
        if p.shape[0] < 2:
            raise ValueError("a track needs at least 2 vertices")
        pad = p[-1:].expand(n - p.shape[0], 3)
        out.append(torch.cat([p, pad], 0))
    return torch.stack(out, 0)


def cumulative_length(vertices: Tensor) -> Tensor:
    """Arc length ``[..., P]`` at each vertex of polylines ``[..., P, 3]`` (0 at the first)."""
    seg = torch.linalg.vector_norm(vertices[..., 1:, :] - vertices[..., :-1, :], dim=-1)
    return torch.cat([torch.zeros_like(seg[..., :1]), seg.cumsum(-1)], -1)


@dataclass
class TrackSegments:
    """Per-polyline data for :func:`point_on_segments`, precomputed once per track (a train's
    track never changes during an episode, so the simulator builds this at reset).

    Attributes:
        start: ``[..., P-1, 3]`` segment start vertices.
        tangent: ``[..., P-1, 3]`` unit tangents (``seg / max(|seg|, 1e-9)``).
        s0: ``[..., P-1]`` arc length at each segment start.
        cum_len: ``[..., P]`` contiguous arc lengths (searched).
        first, last: ``[...]`` long, first and last segments of positive length.
    """

    start: Tensor
    tangent: Tensor
    s0: Tensor
    cum_len: Tensor
    first: Tensor
    last: Tensor

    def index_put_(self, idx: Tensor, other: TrackSegments) -> None:
        """Overwrite the entries ``idx`` (of the first dimension) with ``other``'s."""
        for name in ("start", "tangent", "s0", "cum_len", "first", "last"):
            getattr(self, name)[idx] = getattr(other, name)


def track_segments(vertices: Tensor, cum_len: Tensor) -> TrackSegments:
    """:class:`TrackSegments` of polylines ``[..., P, 3]`` with arc lengths ``[..., P]``."""
    p = vertices.shape[-2]
    seg_len_all = cum_len[..., 1:] - cum_len[..., :-1]
    # first / last segment with positive length (padding repeats the final vertex)
    pos_seg = seg_len_all > 1e-9
    idx = torch.arange(p - 1, device=vertices.device).expand_as(seg_len_all)
    last_real = torch.where(pos_seg, idx, torch.zeros_like(idx)).amax(-1)
    first_real = torch.where(pos_seg, idx, torch.full_like(idx, p)).amin(-1).clamp_max(p - 2)
    a = vertices[..., :-1, :]
    seg = vertices[..., 1:, :] - a
    seg_len = torch.linalg.vector_norm(seg, dim=-1).clamp_min(1e-9)
    tangent = seg / seg_len.unsqueeze(-1)
    return TrackSegments(
        a.contiguous(),
        tangent,
        cum_len[..., :-1].contiguous(),
        cum_len.contiguous(),
        first_real,
        last_real,
    )


def point_on_segments(seg: TrackSegments, s_m: Tensor) -> tuple[Tensor, Tensor]:
    """Position and unit tangent at arc length ``s_m`` (``[...]``) on precomputed segments;
    outside ``[0, length]`` the end segments are extended. Torch tensors or numpy arrays (all
    of ``seg`` and ``s_m`` of one kind)."""
    xp = namespace(s_m)
    if seg.start.shape[-2] == 1:  # straight tracks (the paper's): the one segment, no search
        tangent = xp.asarray(seg.tangent[..., 0, :], copy=True)  # never a view of the segments
        return seg.start[..., 0, :] + tangent * (s_m - seg.s0[..., 0])[..., None], tangent
    # the segment holding s: (number of vertices at or before s) - 1, within the real ones
    k = (seg.cum_len <= s_m[..., None]).sum(-1) - 1
    k = xp.minimum(xp.maximum(k, seg.first), seg.last)
    k3 = k[..., None, None]
    a = xp.take_along_axis(seg.start, k3, axis=-2)[..., 0, :]
    tangent = xp.take_along_axis(seg.tangent, k3, axis=-2)[..., 0, :]
    s0 = xp.take_along_axis(seg.s0, k[..., None], axis=-1)[..., 0]
    pos = a + tangent * (s_m - s0)[..., None]
    return pos, tangent


def point_on_track(vertices: Tensor, cum_len: Tensor, s_m: Tensor) -> tuple[Tensor, Tensor]:
    """Position and unit tangent at arc length ``s_m`` on polylines.

    Args:
        vertices: ``[..., P, 3]`` (one polyline per train, already gathered).
        cum_len: ``[..., P]`` from :func:`cumulative_length`.
        s_m: ``[...]`` arc lengths; outside ``[0, length]`` the end segments are extended.

    Returns:
        ``(position [..., 3], tangent [..., 3])``. Same as
        ``point_on_segments(track_segments(vertices, cum_len), s_m)``.
    """
    return point_on_segments(track_segments(vertices, cum_len), s_m)


@dataclass
class TrainState:
    """Trains of a batch of scenarios.

    Attributes:
        vertices: ``[B, K, P, 3]`` track polylines.
        cum_len: ``[B, K, P]`` arc length at each vertex.
        track_of: ``[B, M]`` long, the track each train runs on.
        s_m: ``[B, M]`` arc-length position.
        v_mps: ``[B, M]`` signed speed along the track (negative: towards its start).
    """

    vertices: Tensor
    cum_len: Tensor
    track_of: Tensor
    s_m: Tensor
    v_mps: Tensor

    def gathered_tracks(self) -> tuple[Tensor, Tensor]:
        """Each train's own polyline ``[B, M, P, 3]`` and arc lengths ``[B, M, P]``."""
        b, m = self.track_of.shape
        p = self.vertices.shape[-2]
        idx = self.track_of[..., None, None].expand(b, m, p, 3)
        verts = self.vertices.gather(1, idx)
        cl = self.cum_len.gather(1, self.track_of[..., None].expand(b, m, p))
        return verts, cl

    def positions(self) -> tuple[Tensor, Tensor]:
        """``(positions [B, M, 3], velocities [B, M, 3])`` in metres and m/s."""
        verts, cl = self.gathered_tracks()
        pos, tan = point_on_track(verts, cl, self.s_m)
        return pos, tan * self.v_mps.unsqueeze(-1)

    def advanced(self, dt_s: float) -> TrainState:
        """The state ``dt_s`` seconds later."""
        return TrainState(
            self.vertices, self.cum_len, self.track_of, self.s_m + self.v_mps * dt_s, self.v_mps
        )

    def index(self, mask_or_idx: Tensor) -> TrainState:
        """The trains of the scenarios ``mask_or_idx`` (first dimension)."""
        return TrainState(
            self.vertices[mask_or_idx],
            self.cum_len[mask_or_idx],
            self.track_of[mask_or_idx],
            self.s_m[mask_or_idx],
            self.v_mps[mask_or_idx],
        )

    def to(self, dtype: torch.dtype, device: torch.device | str | None = None) -> TrainState:
        """The state in ``dtype`` on ``device`` (``track_of`` stays long)."""
        return TrainState(
            self.vertices.to(device=device, dtype=dtype),
            self.cum_len.to(device=device, dtype=dtype),
            self.track_of.to(device=device),
            self.s_m.to(device=device, dtype=dtype),
            self.v_mps.to(device=device, dtype=dtype),
        )


# ----------------------------------------------------------------------------------------
# UAV kinematics (C6, C7)
# ----------------------------------------------------------------------------------------
def move_uavs(
    uavs: Tensor, action: Tensor, v_max_mps: float, dt_s: float, l_min_m: float, l_max_m: float
) -> tuple[Tensor, Tensor, Tensor]:
    """Apply actions to UAVs.

    Args:
        uavs: ``[..., U, 3]`` positions.
        action: ``[..., U, 3]``; clipped to ``[-1, 1]`` (NaN counts as 0), scaled by
            ``v_max dt``, and the displacement's norm is clipped to ``v_max dt`` (C6).
        l_min_m, l_max_m: altitude band (C7); the new altitude is clamped into it.

    Returns:
        ``(new_positions, displacement, left_band)`` where ``left_band [..., U]`` says the
        unclamped altitude would have left the band.
    """
    xp = namespace(uavs)
    step = v_max_mps * dt_s
    a = action if action.dtype == uavs.dtype else xp.astype(action, uavs.dtype)
    a = xp.where(xp.isnan(a), 0.0, a).clip(-1.0, 1.0) * step
    norm = xp.linalg.vector_norm(a, axis=-1, keepdims=True)
    a = a * (step / norm.clip(min=step))  # a factor <= 1
    raw = uavs + a
    z = raw[..., 2]
    left = (z < l_min_m) | (z > l_max_m)
    new = xp.concat([raw[..., :2], z.clip(l_min_m, l_max_m)[..., None]], axis=-1)
    return new, new - uavs, left


def pairwise_distance(uavs: Tensor) -> Tensor:
    """Distances ``[..., U, U]`` between UAVs (``inf`` on the diagonal)."""
    diff = uavs.unsqueeze(-2) - uavs.unsqueeze(-3)
    d = torch.sqrt((diff * diff).sum(-1).clamp_min(1e-12))
    eye = torch.eye(uavs.shape[-2], dtype=torch.bool, device=uavs.device)
    return d.masked_fill(eye, math.inf)
