"""Scenario construction: the fixed paper layout and random layouts sampled per episode.

A :class:`Scenario` is a batch of initial conditions (BS, UAV start positions, tracks and
trains); :mod:`marl_irs.sim` evolves it. ``layout="paper"`` reproduces the fixed evaluation
scenario (docs/model.md), ``layout="random"`` samples a new BS position, track (straight or
curved) and train schedule per episode, as the paper trains.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from marl_irs.config import EnvConfig, TrackConfig
from marl_irs.geometry import (
    TrainState,
    arc_track,
    cumulative_length,
    pad_polylines,
    point_on_track,
    straight_track,
)

#: vertices of every track polyline in a batch (arcs sampled with this many, straight padded)
TRACK_VERTICES = 65
#: spacing between consecutive trains on one track in the default schedule
TRAIN_SPACING_M = 400.0


@dataclass
class Scenario:
    """A batch of initial conditions.

    Attributes:
        bs_m: ``[B, 3]`` base-station positions.
        uav_start_m: ``[B, U, 3]`` initial UAV positions.
        trains: the trains at slot 0 (:class:`marl_irs.geometry.TrainState`).
    """

    bs_m: Tensor
    uav_start_m: Tensor
    trains: TrainState

    @property
    def batch_size(self) -> int:
        return int(self.bs_m.shape[0])

    def index(self, idx: Tensor) -> Scenario:
        return Scenario(self.bs_m[idx], self.uav_start_m[idx], self.trains.index(idx))


def track_polyline(track: TrackConfig) -> Tensor:
    """The ``[P, 3]`` float64 polyline of a configured track."""
    if track.kind == "straight":
        return straight_track(tuple(track.start_xy_m), tuple(track.end_xy_m))
    return arc_track(
        tuple(track.center_xy_m),
        track.radius_m,
        math.radians(track.start_deg),
        math.radians(track.end_deg),
        TRACK_VERTICES,
    )


def default_schedule(cfg: EnvConfig) -> tuple[list[int], list[float], list[int]]:
    """Train tracks, start arc lengths and directions of the paper layout.

    Unless configured: trains alternate between tracks 0 and 1 (all on track 0 if there is one
    track); on even tracks they run forwards from 1,750 m before the BS's x, on odd tracks
    backwards from 1,750 m after it, consecutive trains of one track 400 m apart (the later
    ones closer to the BS), so with 4 trains the two pairs meet at the BS's x at slot 15.5 and
    spread apart to +-2.25 km by the end of a 40-slot episode.
    """
    n_tracks = len(cfg.tracks)
    polys = [track_polyline(t) for t in cfg.tracks]
    tr = cfg.train
    track = (
        list(tr.track)
        if tr.track is not None
        else [m % min(2, n_tracks) for m in range(cfg.n_train)]
    )
    direction = (
        list(tr.direction) if tr.direction is not None else [1 if k % 2 == 0 else -1 for k in track]
    )
    if tr.start_s_m is not None:
        return track, [float(s) for s in tr.start_s_m], direction
    starts = []
    count = [0] * n_tracks
    bs_x = cfg.bs_m[0]
    for m in range(cfg.n_train):
        k = track[m]
        j = count[k]
        count[k] += 1
        target_x = (
            bs_x - 1750.0 + TRAIN_SPACING_M * j
            if direction[m] > 0
            else bs_x + 1750.0 - TRAIN_SPACING_M * j
        )
        starts.append(_arc_length_at_x(polys[k], target_x))
    return track, starts, direction


def _arc_length_at_x(poly: Tensor, x: float) -> float:
    """Arc length of the polyline point whose x is closest to ``x`` (densely searched)."""
    cl = cumulative_length(poly)
    s = torch.linspace(float(cl[0]), float(cl[-1]), 20001, dtype=torch.float64)
    pos, _ = point_on_track(poly.expand(s.shape[0], *poly.shape), cl.expand(s.shape[0], -1), s)
    best = s[(pos[:, 0] - x).abs().argmin()].reshape(1)
    for _ in range(3):  # Newton steps along the track: exact on straight segments
        p, tan = point_on_track(poly.unsqueeze(0), cl.unsqueeze(0), best)
        if abs(float(tan[0, 0])) < 1e-9:
            break
        best = best + (x - p[0, 0]) / tan[0, 0]
    return float(best[0])


def default_uav_start(cfg: EnvConfig, bs_m: Tensor, first_track: Tensor) -> Tensor:
    """The SU position (midway between the BS and the nearest point of the first track, 100 m
    or the band's nearest altitude), UAVs spread along x by twice the minimum separation."""
    # nearest point on the polyline: search densely along it
    cl = cumulative_length(first_track)
    s = torch.linspace(float(cl[0]), float(cl[-1]), 20001, dtype=torch.float64)
    pos, _ = point_on_track(
        first_track.expand(s.shape[0], *first_track.shape), cl.expand(s.shape[0], -1), s
    )
    near = pos[torch.linalg.vector_norm(pos[:, :2] - bs_m[:2], dim=-1).argmin()]
    mid = 0.5 * (bs_m[:2] + near[:2])
    z = min(max(100.0, cfg.uav.l_min_m), cfg.uav.l_max_m)
    gap = max(2.0 * cfg.uav.min_separation_m, 20.0)
    xs = (torch.arange(cfg.n_uav, dtype=torch.float64) - (cfg.n_uav - 1) / 2.0) * gap
    out = torch.zeros(cfg.n_uav, 3, dtype=torch.float64)
    out[:, 0] = mid[0] + xs
    out[:, 1] = mid[1]
    out[:, 2] = z
    return out


def su_start_m(cfg: EnvConfig, bs_m: Tensor, track_m: Tensor, altitude_m: float = 100.0) -> Tensor:
    """The static SU positions ``[B, U, 3]`` of a batch of layouts: midway between each BS
    (``bs_m [B, 3]``) and the nearest point of its first track (``track_m [B, P, 3]``, the
    polyline's vertices), at ``altitude_m`` clamped to the band, UAVs spread along x by
    ``max(2 min_separation, 20 m)`` (as :func:`default_uav_start`, on the exact segments)."""
    a_m, b_m = track_m[:, :-1], track_m[:, 1:]
    seg_m = b_m - a_m
    bs = bs_m.unsqueeze(1)
    t = (((bs - a_m) * seg_m).sum(-1) / (seg_m * seg_m).sum(-1).clamp_min(1e-12)).clamp(0.0, 1.0)
    foot_m = a_m + t.unsqueeze(-1) * seg_m
    dist_m = torch.linalg.vector_norm((foot_m - bs)[..., :2], dim=-1)
    nearest = dist_m.argmin(-1)[:, None, None].expand(-1, 1, 3)
    near_m = foot_m.gather(1, nearest).squeeze(1)  # [B, 3]
    mid_m = 0.5 * (bs_m[:, :2] + near_m[:, :2])
    z_m = min(max(altitude_m, cfg.uav.l_min_m), cfg.uav.l_max_m)
    gap_m = max(2.0 * cfg.uav.min_separation_m, 20.0)
    index = torch.arange(cfg.n_uav, dtype=bs_m.dtype, device=bs_m.device)
    dx_m = (index - (cfg.n_uav - 1) / 2.0) * gap_m
    out = torch.empty(bs_m.shape[0], cfg.n_uav, 3, dtype=bs_m.dtype, device=bs_m.device)
    out[..., 0] = mid_m[:, None, 0] + dx_m
    out[..., 1] = mid_m[:, None, 1]
    out[..., 2] = z_m
    return out


def paper_scenario(
    cfg: EnvConfig,
    batch: int = 1,
    dtype: torch.dtype = torch.float32,
    device: torch.device | str | None = None,
) -> Scenario:
    """The fixed evaluation scenario of ``cfg`` (its BS, tracks and train schedule), ``batch``
    times."""
    polys = [track_polyline(t) for t in cfg.tracks]
    verts = pad_polylines(polys)  # [K, P, 3]
    track, starts, direction = default_schedule(cfg)
    bs = torch.tensor(cfg.bs_m, dtype=torch.float64)
    if cfg.uav.start_m is not None:
        uav0 = torch.tensor(cfg.uav.start_m, dtype=torch.float64)
    else:
        uav0 = default_uav_start(cfg, bs, polys[0])
    speed = torch.tensor([cfg.train.speed_mps * d for d in direction], dtype=torch.float64)
    trains = TrainState(
        vertices=verts.expand(batch, *verts.shape).clone(),
        cum_len=cumulative_length(verts).expand(batch, -1, -1).clone(),
        track_of=torch.tensor(track, dtype=torch.long).expand(batch, -1).clone(),
        s_m=torch.tensor(starts, dtype=torch.float64).expand(batch, -1).clone(),
        v_mps=speed.expand(batch, -1).clone(),
    )
    sc = Scenario(bs.expand(batch, 3).clone(), uav0.expand(batch, -1, -1).clone(), trains)
    return scenario_to(sc, dtype, device)


def scenario_to(sc: Scenario, dtype: torch.dtype, device: torch.device | str | None) -> Scenario:
    """``sc`` in ``dtype`` on ``device``."""
    return Scenario(
        sc.bs_m.to(device=device, dtype=dtype),
        sc.uav_start_m.to(device=device, dtype=dtype),
        sc.trains.to(dtype, device),
    )


def sample_scenarios(
    cfg: EnvConfig,
    batch: int,
    generator: torch.Generator,
    dtype: torch.dtype = torch.float32,
    device: torch.device | str | None = None,
) -> Scenario:
    """Random layouts: per scenario a BS uniform in ``area_m``; a double-track line through a
    random point of the area's central half, straight or (probability 1/2) a circular arc of
    radius 1.5–6 km, at a uniform heading, 6 km long; trains alternate between its two tracks
    in opposite directions, placed so that their paths cross the area during the episode (each
    passes the track's centre, +-600 m, at a uniform time; with ``cfg.train.random_schedule =
    "mixed"`` half of the layouts instead have all trains pass it at one common time, uniform in
    the episode's central 80 %: the trains meet, as in the paper layout); UAVs start uniformly in
    the area at uniform altitudes in the band.

    All randomness comes from ``generator`` (CPU), so a seed fixes the batch.
    """
    g = generator
    f64 = torch.float64

    def u(*shape: int) -> Tensor:
        return torch.rand(*shape, generator=g, dtype=f64)

    x0, x1, y0, y1 = cfg.area_m
    w, h = x1 - x0, y1 - y0
    bs = torch.stack(
        [x0 + w * u(batch), y0 + h * u(batch), torch.full((batch,), float(cfg.bs_m[2]), dtype=f64)],
        -1,
    )
    centre = torch.stack(
        [x0 + w * (0.25 + 0.5 * u(batch)), y0 + h * (0.25 + 0.5 * u(batch))], -1
    )  # [B, 2]
    heading = 2 * math.pi * u(batch)
    curved = u(batch) < 0.5
    radius = 1500.0 + 4500.0 * u(batch)
    half_len = 3000.0
    # arc parameter t in [-1, 1] along the track, 0 at the centre point
    t = torch.linspace(-1.0, 1.0, TRACK_VERTICES, dtype=f64)
    along = t * half_len  # [P]
    tangent = torch.stack([torch.cos(heading), torch.sin(heading)], -1)  # [B, 2]
    normal = torch.stack([-tangent[:, 1], tangent[:, 0]], -1)
    # straight: centre + along * tangent; arc of radius r bending towards the normal
    ang = along[None, :] / radius[:, None]  # [B, P]
    ox_arc = radius[:, None] * torch.sin(ang)
    oy_arc = radius[:, None] * (1.0 - torch.cos(ang))
    ox = torch.where(curved[:, None], ox_arc, along[None, :].expand(batch, -1))
    oy = torch.where(curved[:, None], oy_arc, torch.zeros_like(ox))
    polys = []
    for lane in (0.0, -10.0):
        xy = (
            centre[:, None, :]
            + ox[..., None] * tangent[:, None, :]
            + (oy + lane)[..., None] * normal[:, None, :]
        )
        polys.append(torch.cat([xy, torch.zeros(batch, TRACK_VERTICES, 1, dtype=f64)], -1))
    verts = torch.stack(polys, 1)  # [B, 2, P, 3]
    cl = cumulative_length(verts)
    m = cfg.n_train
    track_of = (torch.arange(m) % 2).expand(batch, -1).clone()
    direction = torch.where(track_of == 0, 1.0, -1.0).to(f64)
    mid_s = cl[:, :, -1].gather(1, track_of) / 2.0  # [B, M]
    travel = cfg.train.speed_mps * cfg.dt_s * cfg.horizon
    # trains are at the centre of the track at a uniform time in the episode, +-600 m
    cross_m = u(batch, m) * travel
    jitter_m = 1200.0 * (u(batch, m) - 0.5)
    lo, hi = cfg.uav.l_min_m, cfg.uav.l_max_m
    uav = torch.stack(
        [
            x0 + w * u(batch, cfg.n_uav),
            y0 + h * u(batch, cfg.n_uav),
            lo + (hi - lo) * u(batch, cfg.n_uav),
        ],
        -1,
    )
    if cfg.train.random_schedule == "mixed":  # drawn last: the other draws match "uniform"
        meet = u(batch) < 0.5
        common_m = (0.1 + 0.8 * u(batch)) * travel
        cross_m = torch.where(meet[:, None], common_m[:, None].expand(-1, m), cross_m)
    s0 = mid_s - direction * cross_m + jitter_m
    trains = TrainState(verts, cl, track_of, s0, direction * cfg.train.speed_mps)
    return scenario_to(Scenario(bs, uav, trains), dtype, device)


def make_scenarios(
    cfg: EnvConfig,
    batch: int,
    generator: torch.Generator | None = None,
    dtype: torch.dtype = torch.float32,
    device: torch.device | str | None = None,
) -> Scenario:
    """Scenarios of ``cfg.layout``: the fixed paper layout or random ones from ``generator``."""
    if cfg.layout == "paper":
        return paper_scenario(cfg, batch, dtype, device)
    if generator is None:
        raise ValueError("layout='random' needs a torch.Generator (seeded) to sample scenarios")
    return sample_scenarios(cfg, batch, generator, dtype, device)
