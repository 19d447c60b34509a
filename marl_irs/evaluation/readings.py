"""The paper's other readings (issue 15, items 1, 2 and 4): random phases, the fixed-IRS
squares, the convoy layout and an SNR offset.

* **Random phases** (the paper's RI read literally, coherent model): every element's phase is
  uniform on ``[0, 2π)``, independently per element and slot, so train ``m`` receives
  ``P_m = |Σ_{n ∈ m} a[n, m] e^{jθ_n}|²`` (eq. 7, coherent, with the co-phasing term replaced by
  a random one). Its expectation is ``E P_m = Σ_{n ∈ m} a[n, m]²`` (the cross terms have zero
  mean): N unit elements give N, not the N² of co-phasing. The association is either the
  max-min one on these expected powers (eq. 9 on the weights ``a²``; ``a² = g`` is the additive
  model's weight up to ``B / ln 2`` wherever ``g ≪ 1``) or the equal split.
* **The squares** (DESIGN.md §2): the paper's fixed-IRS sites ``(300, 200, 100)``,
  ``(800, 200, 100)``, ``(800, 400, 100)`` are each the midpoint (in x, y; at 100 m) of the BS
  ``(550, 350, 0)`` and a track point ``2 s − bs``: ``(50, 50)``, ``(1050, 50)``, ``(1050, 450)``.
  :func:`squares_config` lays a double track along the circle through those three points
  (centre ``(550, 250)``, radius 538.5 m, the BS inside it), so the track bends around the BS;
  :func:`fixed_irs_config` reads SU-OI as three fixed IRSs (one per site, each with the
  configured array) hovering there.
* **Convoy** (:func:`convoy_config`): all trains on track 0 in one direction, 100 m apart, the
  convoy's centre passing the BS's x mid-window, over a shorter window (10 slots by default):
  the trains are at similar distances throughout.
* **SNR offset** (:func:`snr_offset_config`): every element SNR ``g = p α² F F β β / σ²``
  (eq. 5) times ``10^(offset/10)``, by the existing ``tx_power_dbm`` / ``noise_power_dbm``
  fields: the noise goes down first (to its −250 dBm limit), then the power up.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
import torch
from torch import Tensor

from marl_irs.config import EnvConfig, TrackConfig

__all__ = [
    "BS_PAPER_M",
    "LAYOUT_BUILDERS",
    "SQUARES_M",
    "convoy_config",
    "expected_random_phase_power",
    "fixed_irs_config",
    "layout_config",
    "random_phase_power",
    "snr_offset_config",
    "squares_config",
    "squares_track_points",
    "track_circle",
]

#: the paper's BS in our frame (DESIGN.md §2)
BS_PAPER_M = (550.0, 350.0, 0.0)
#: the paper's fixed-IRS sites (its green squares) in our frame (DESIGN.md §2)
SQUARES_M = ((300.0, 200.0, 100.0), (800.0, 200.0, 100.0), (800.0, 400.0, 100.0))
#: noise floor the channel config accepts (``ChannelParams.noise_power_dbm``)
NOISE_FLOOR_DBM = -250.0
TX_POWER_MAX_DBM = 100.0


# ----------------------------------------------------------------------------------------
# random phases (item 1)
# ----------------------------------------------------------------------------------------
def random_phase_power(amplitude: Tensor, train_of: Tensor, theta_rad: Tensor) -> Tensor:
    """Received power ``P_m = |Σ_n 1[train_of[n] = m] a[n, m] e^{jθ_n}|²`` ``[..., M]``.

    ``amplitude``: ``[..., N, M]`` element amplitudes (``element_weights(model="coherent")``);
    ``train_of``: ``[..., N]`` the association; ``theta_rad``: ``[..., N]`` the total phase of
    each element's path (LoS phase plus its random shift; with a uniform shift it is uniform).
    """
    if amplitude.shape[-2] != train_of.shape[-1] or theta_rad.shape != train_of.shape:
        raise ValueError(
            f"amplitude {tuple(amplitude.shape)}, train_of {tuple(train_of.shape)} and "
            f"theta_rad {tuple(theta_rad.shape)} must share the element dimension N"
        )
    a = amplitude.gather(-1, train_of.long().unsqueeze(-1)).squeeze(-1)  # [..., N]
    m = amplitude.shape[-1]
    onehot = torch.nn.functional.one_hot(train_of.long(), m).to(amplitude.dtype)  # [..., N, M]
    re = ((a * torch.cos(theta_rad)).unsqueeze(-1) * onehot).sum(-2)
    im = ((a * torch.sin(theta_rad)).unsqueeze(-1) * onehot).sum(-2)
    return re * re + im * im


def expected_random_phase_power(amplitude: Tensor, train_of: Tensor) -> Tensor:
    """``E P_m = Σ_n 1[train_of[n] = m] a[n, m]²`` ``[..., M]`` over independent uniform
    phases (the cross terms ``a_n a_n' E e^{j(θ_n − θ_n')}`` vanish)."""
    m = amplitude.shape[-1]
    onehot = torch.nn.functional.one_hot(train_of.long(), m).to(amplitude.dtype)
    return (amplitude * amplitude * onehot).sum(-2)


# ----------------------------------------------------------------------------------------
# the squares (item 2)
# ----------------------------------------------------------------------------------------
def squares_track_points(
    bs_m: Sequence[float] = BS_PAPER_M, sites_m: Sequence[Sequence[float]] = SQUARES_M
) -> np.ndarray:
    """Track points ``[S, 2]`` whose x-y midpoint with the BS is each site: ``2 s − bs``."""
    bs = np.asarray(bs_m, dtype=float)[:2]
    return np.array([2.0 * np.asarray(s, dtype=float)[:2] - bs for s in sites_m])


def midpoints(bs_m: Sequence[float], points_xy_m: np.ndarray, altitude_m: float) -> np.ndarray:
    """Sites ``[S, 3]``: the x-y midpoints of the BS and each point, at ``altitude_m``."""
    bs = np.asarray(bs_m, dtype=float)[:2]
    mid = 0.5 * (bs[None] + np.asarray(points_xy_m, dtype=float))
    return np.concatenate([mid, np.full((len(mid), 1), float(altitude_m))], 1)


def track_circle(points_xy_m: np.ndarray) -> tuple[tuple[float, float], float, np.ndarray]:
    """Centre, radius and the angles (degrees, increasing from the first point) of the circle
    through three points (the circumcircle)."""
    (ax, ay), (bx, by), (cx, cy) = np.asarray(points_xy_m, dtype=float)
    d = 2.0 * (ax * (by - cy) + bx * (cy - ay) + cx * (ay - by))
    if abs(d) < 1e-9:
        raise ValueError(f"the points {points_xy_m.tolist()} are collinear: no circle")
    a2, b2, c2 = ax * ax + ay * ay, bx * bx + by * by, cx * cx + cy * cy
    ux = (a2 * (by - cy) + b2 * (cy - ay) + c2 * (ay - by)) / d
    uy = (a2 * (cx - bx) + b2 * (ax - cx) + c2 * (bx - ax)) / d
    r = math.hypot(ax - ux, ay - uy)
    ang = np.degrees(
        np.arctan2(np.asarray(points_xy_m)[:, 1] - uy, np.asarray(points_xy_m)[:, 0] - ux)
    )
    ang = ang[0] + np.mod(ang - ang[0], 360.0)  # counter-clockwise from the first point
    return (float(ux), float(uy)), float(r), ang


def squares_config(
    cfg: EnvConfig, horizon: int = 20, margin_deg: float = 50.0, lane_m: float = 10.0
) -> EnvConfig:
    """``cfg`` on the squares layout: a double track on the circle through
    :func:`squares_track_points` (track 1 ``lane_m`` outside), from ``margin_deg`` before the
    first point to ``margin_deg`` after the last, counter-clockwise; trains alternate tracks,
    run in opposite directions from 160 m and 460 m inside either end, for ``horizon`` slots
    (2 km at 100 m/s: every train passes the three points)."""
    if not 1 <= int(horizon) <= 1000:
        raise ValueError(f"horizon = {horizon} must be in [1, 1000]")
    (ux, uy), r, ang = track_circle(squares_track_points(cfg.bs_m))
    t0, t1 = float(ang[0] - margin_deg), float(ang[-1] + margin_deg)
    if t1 - t0 >= 360.0:
        raise ValueError(f"margin_deg = {margin_deg} closes the circle (span {t1 - t0:.0f}°)")
    tracks = tuple(
        TrackConfig(
            kind="arc", center_xy_m=(ux, uy), radius_m=r + k * lane_m, start_deg=t0, end_deg=t1
        )
        for k in (0, 1)
    )
    lengths = [math.radians(t1 - t0) * (r + k * lane_m) for k in (0, 1)]
    track = tuple(m % 2 for m in range(cfg.n_train))
    direction = tuple(1 if k == 0 else -1 for k in track)
    starts, count = [], [0, 0]
    for k in track:
        off = 160.0 + 300.0 * count[k]
        count[k] += 1
        starts.append(off if k == 0 else lengths[1] - off)
    train = dataclasses.replace(
        cfg.train, track=track, start_s_m=tuple(starts), direction=direction
    )
    uav = dataclasses.replace(cfg.uav, start_m=None)
    return cfg.replace(tracks=tracks, train=train, uav=uav, horizon=int(horizon), layout="paper")


def fixed_irs_config(cfg: EnvConfig, sites_m: Sequence[Sequence[float]] = SQUARES_M) -> EnvConfig:
    """SU-OI read as fixed IRSs: one UAV-IRS (the configured array each) per site, starting
    there (hovering with zero actions keeps them there)."""
    sites = tuple(tuple(float(v) for v in s) for s in sites_m)
    uav = dataclasses.replace(cfg.uav, start_m=sites)
    return cfg.replace(n_uav=len(sites), uav=uav)


# ----------------------------------------------------------------------------------------
# the convoy and the SNR offset (item 4)
# ----------------------------------------------------------------------------------------
def convoy_config(cfg: EnvConfig, horizon: int = 10, spacing_m: float = 100.0) -> EnvConfig:
    """``cfg`` with every train on track 0, running +x ``spacing_m`` apart, the convoy's
    centre at the BS's x after ``horizon / 2`` slots (the paper's straight track, whose arc
    length is ``x + 2450`` m)."""
    if not 1 <= int(horizon) <= 1000:
        raise ValueError(f"horizon = {horizon} must be in [1, 1000]")
    if not 0.0 < spacing_m <= 1000.0:
        raise ValueError(f"spacing_m = {spacing_m} must be in (0, 1000]")
    from marl_irs.scenario import track_polyline

    poly = track_polyline(cfg.tracks[0])
    x_start = float(poly[0, 0])
    v = cfg.train.speed_mps
    centre_x = cfg.bs_m[0] - v * cfg.dt_s * horizon / 2.0
    m = cfg.n_train
    xs = [centre_x + (j - (m - 1) / 2.0) * spacing_m for j in range(m)]
    if cfg.tracks[0].kind != "straight" or float(poly[-1, 0]) <= x_start:
        raise ValueError("convoy_config needs track 0 straight and running +x (the paper's)")
    train = dataclasses.replace(
        cfg.train,
        track=(0,) * m,
        start_s_m=tuple(x - x_start for x in xs),
        direction=(1,) * m,
    )
    return cfg.replace(train=train, horizon=int(horizon), layout="paper")


def snr_offset_config(cfg: EnvConfig, offset_db: float) -> EnvConfig:
    """``cfg`` with every element SNR raised by ``offset_db`` (>= 0): the noise lowered by up
    to its floor (−250 dBm), the rest as more transmit power (up to 100 dBm)."""
    off = float(offset_db)
    ch = cfg.channel
    room_noise = ch.noise_power_dbm - NOISE_FLOOR_DBM
    room_power = TX_POWER_MAX_DBM - ch.tx_power_dbm
    if not 0.0 <= off <= room_noise + room_power:
        raise ValueError(
            f"offset_db = {offset_db} must be in [0, {room_noise + room_power:g}] dB "
            "(noise_power_dbm >= -250, tx_power_dbm <= 100)"
        )
    down = min(off, room_noise)
    ch = dataclasses.replace(
        ch, noise_power_dbm=ch.noise_power_dbm - down, tx_power_dbm=ch.tx_power_dbm + off - down
    )
    return cfg.replace(channel=ch)


#: evaluation layouts by name: the paper one and the two above
LAYOUT_BUILDERS = {
    "paper": lambda cfg: cfg.replace(layout="paper"),
    "squares": squares_config,
    "convoy": convoy_config,
}


def layout_config(cfg: EnvConfig, name: str) -> EnvConfig:
    """``cfg`` on the evaluation layout ``name`` (:data:`LAYOUT_BUILDERS`)."""
    if name not in LAYOUT_BUILDERS:
        raise ValueError(f"layout = {name!r} must be one of {sorted(LAYOUT_BUILDERS)}")
    return LAYOUT_BUILDERS[name](cfg)
