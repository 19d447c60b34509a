"""marl_irs.geometry and marl_irs.scenario: elements, tracks, train motion, UAV kinematics and
the paper / random scenarios, checked against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from marl_irs.channel import ChannelParams
from marl_irs.config import ConfigError, EnvConfig, RailwayConfig, TrackConfig, UAVConfig
from marl_irs.geometry import (
    TrainState,
    arc_track,
    cumulative_length,
    element_offsets,
    element_positions,
    move_uavs,
    pad_polylines,
    pairwise_distance,
    point_on_track,
    straight_track,
)
from marl_irs.scenario import make_scenarios, paper_scenario, sample_scenarios, track_polyline

F64 = torch.float64


# ----------------------------------------------------------------------------------------
# IRS elements (DESIGN.md §2)
# ----------------------------------------------------------------------------------------
def test_element_offsets_follow_design_numbering():
    p = ChannelParams(nx=3, ny=4, dx_m=0.01, dy_m=0.02)
    off = element_offsets(p, dtype=F64)
    assert off.shape == (12, 3)
    for i in range(3):
        for j in range(4):
            n = i * 4 + j
            np.testing.assert_allclose(
                off[n].numpy(), [(i - 1) * 0.01, (j - 1.5) * 0.02, 0.0], atol=1e-15
            )
    np.testing.assert_allclose(off.mean(0).numpy(), 0.0, atol=1e-15)  # centred on the UAV
    # the paper's 10 x 10 at 1 cm: a 9 cm square, corners 4.5 cm from the centre
    o = element_offsets(ChannelParams(), dtype=F64)
    assert o[:, 0].max().item() == pytest.approx(0.045) and o[:, 1].min().item() == pytest.approx(
        -0.045
    )
    assert torch.linalg.vector_norm(o, dim=-1).max().item() == pytest.approx(
        ChannelParams().array_radius_m
    )


def test_element_positions_uav_by_uav():
    p = ChannelParams(nx=2, ny=2, dx_m=1.0, dy_m=1.0)
    uavs = torch.tensor([[[0.0, 0.0, 100.0], [10.0, 0.0, 200.0]]], dtype=F64)  # [B=1, U=2, 3]
    pos = element_positions(uavs, p)
    assert pos.shape == (1, 8, 3)
    np.testing.assert_allclose(pos[0, :4, 2].numpy(), 100.0)
    np.testing.assert_allclose(pos[0, 4:, 2].numpy(), 200.0)
    np.testing.assert_allclose(pos[0, 4].numpy(), [9.5, -0.5, 200.0])


# ----------------------------------------------------------------------------------------
# tracks: polylines with arc-length parametrisation
# ----------------------------------------------------------------------------------------
def test_straight_track_arc_length():
    poly = straight_track((0.0, 0.0), (300.0, 400.0))
    cl = cumulative_length(poly)
    assert cl[-1].item() == pytest.approx(500.0)
    s = torch.tensor([0.0, 250.0, 500.0, 600.0, -50.0], dtype=F64)
    pos, tan = point_on_track(poly.expand(5, 2, 3), cl.expand(5, 2), s)
    np.testing.assert_allclose(
        pos.numpy(),
        [[0, 0, 0], [150, 200, 0], [300, 400, 0], [360, 480, 0], [-30, -40, 0]],
        atol=1e-9,
    )
    np.testing.assert_allclose(
        tan.numpy(), np.tile([0.6, 0.8, 0.0], (5, 1)), atol=1e-12
    )  # extended past both ends


def test_arc_track_points_lie_on_the_circle_at_their_arc_length():
    r, a0, a1 = 1000.0, 0.0, math.pi / 2
    poly = arc_track((0.0, 0.0), r, a0, a1, n_vertices=65)
    cl = cumulative_length(poly)
    # a polyline of 64 chords is shorter than the arc by ~ L (dtheta)^2 / 24
    dtheta = (a1 - a0) / 64
    assert cl[-1].item() == pytest.approx(r * (a1 - a0) * (1 - dtheta**2 / 24), rel=1e-6)
    s = torch.linspace(0.0, float(cl[-1]), 101, dtype=F64)
    pos, tan = point_on_track(poly.expand(101, 65, 3), cl.expand(101, 65), s)
    radius = torch.linalg.vector_norm(pos[:, :2], dim=-1)
    assert (radius <= r + 1e-9).all() and (
        radius >= r * math.cos(dtheta / 2) - 1e-9
    ).all()  # sagitta < 0.8 m
    assert r - radius.min().item() < 0.8
    angle = torch.atan2(pos[:, 1], pos[:, 0])
    np.testing.assert_allclose(angle.numpy(), (s / cl[-1] * (a1 - a0)).numpy(), atol=2e-4)
    np.testing.assert_allclose(torch.linalg.vector_norm(tan, dim=-1).numpy(), 1.0, atol=1e-12)
    # tangents are perpendicular to the radius (counter-clockwise motion)
    radial = pos[:, :2] / radius[:, None]
    assert (radial * tan[:, :2]).sum(-1).abs().max().item() < 0.03


def test_padded_polylines_keep_their_lengths():
    a = straight_track((0.0, 0.0), (100.0, 0.0))
    b = arc_track((0.0, 0.0), 50.0, 0.0, math.pi, n_vertices=9)
    verts = pad_polylines([a, b])
    assert verts.shape == (2, 9, 3)
    cl = cumulative_length(verts)
    assert cl[0, -1].item() == pytest.approx(100.0)
    # past the end of the padded straight track the train keeps going straight
    pos, tan = point_on_track(verts[0:1], cl[0:1], torch.tensor([130.0], dtype=F64))
    np.testing.assert_allclose(pos[0].numpy(), [130.0, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(tan[0].numpy(), [1.0, 0.0, 0.0], atol=1e-12)
    with pytest.raises(ValueError, match="2 vertices"):
        pad_polylines([a[:1]])


def test_track_polyline_of_configs():
    line = track_polyline(TrackConfig(kind="straight", start_xy_m=(0.0, 0.0), end_xy_m=(10.0, 0.0)))
    assert line.shape == (2, 3)
    arc = track_polyline(
        TrackConfig(kind="arc", center_xy_m=(0.0, 0.0), radius_m=100.0, start_deg=90.0, end_deg=0.0)
    )
    np.testing.assert_allclose(arc[0].numpy(), [0.0, 100.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(
        arc[-1].numpy(), [100.0, 0.0, 0.0], atol=1e-9
    )  # clockwise from 90 to 0 degrees


# ----------------------------------------------------------------------------------------
# trains moving along tracks
# ----------------------------------------------------------------------------------------
def two_track_state(speeds=(100.0, -80.0, 50.0)) -> TrainState:
    verts = pad_polylines(
        [straight_track((0.0, 0.0), (1000.0, 0.0)), arc_track((0.0, 0.0), 500.0, 0.0, math.pi, 65)]
    )
    verts = verts.unsqueeze(0)  # [B=1, K=2, P, 3]
    return TrainState(
        vertices=verts,
        cum_len=cumulative_length(verts),
        track_of=torch.tensor([[0, 0, 1]]),
        s_m=torch.tensor([[100.0, 900.0, 0.0]], dtype=F64),
        v_mps=torch.tensor([list(speeds)], dtype=F64),
    )


def test_trains_move_at_their_speed_on_several_tracks():
    st = two_track_state()
    pos0, vel0 = st.positions()
    np.testing.assert_allclose(pos0[0, :2].numpy(), [[100, 0, 0], [900, 0, 0]], atol=1e-9)
    np.testing.assert_allclose(pos0[0, 2].numpy(), [500, 0, 0], atol=1e-9)
    np.testing.assert_allclose(
        torch.linalg.vector_norm(vel0, dim=-1)[0].numpy(), [100, 80, 50], atol=1e-9
    )
    assert vel0[0, 1, 0].item() == pytest.approx(-80.0)  # negative speed: towards the start
    st5 = st
    for _ in range(5):
        st5 = st5.advanced(1.0)
    pos5, _ = st5.positions()
    np.testing.assert_allclose(pos5[0, 0].numpy(), [600, 0, 0], atol=1e-9)
    np.testing.assert_allclose(pos5[0, 1].numpy(), [500, 0, 0], atol=1e-9)
    # on the arc the train has covered 250 m of arc length, i.e. ~0.5 rad
    assert math.atan2(pos5[0, 2, 1].item(), pos5[0, 2, 0].item()) == pytest.approx(
        250.0 / 500.0 / (1 - (math.pi / 64) ** 2 / 24), abs=2e-4
    )
    assert torch.linalg.vector_norm(pos5[0, 2, :2]).item() == pytest.approx(500.0, abs=0.8)
    # dtype conversion and indexing keep the state
    assert st.to(torch.float32).s_m.dtype == torch.float32
    assert st.index(torch.tensor([0])).s_m.shape == (1, 3)


# ----------------------------------------------------------------------------------------
# UAV kinematics: C6 speed bound, C7 altitude band
# ----------------------------------------------------------------------------------------
def test_move_uavs_speed_bound_and_altitude_band():
    uavs = torch.tensor(
        [[[0.0, 0.0, 100.0], [0.0, 0.0, 60.0], [0.0, 0.0, 340.0], [0.0, 0.0, 200.0]]], dtype=F64
    )
    action = torch.tensor(
        [[[1.0, 1.0, 1.0], [0.0, 0.0, -1.0], [0.0, 0.5, 1.0], [5.0, float("nan"), 0.0]]], dtype=F64
    )
    new, disp, left = move_uavs(uavs, action, v_max_mps=55.0, dt_s=1.0, l_min_m=50.0, l_max_m=350.0)
    step = torch.linalg.vector_norm(new - uavs, dim=-1)[0]
    assert (step <= 55.0 + 1e-9).all()
    np.testing.assert_allclose(
        new[0, 0].numpy(), [55 / math.sqrt(3)] * 2 + [100 + 55 / math.sqrt(3)], atol=1e-9
    )
    assert new[0, 1, 2].item() == 50.0 and new[0, 2, 2].item() == 350.0  # clamped into the band
    assert left[0].tolist() == [False, True, True, False]
    np.testing.assert_allclose(
        new[0, 3].numpy(), [55.0, 0.0, 200.0]
    )  # clipped to [-1, 1], NaN -> 0
    torch.testing.assert_close(disp, new - uavs)


def test_move_uavs_random_actions_respect_bounds():
    g = torch.Generator().manual_seed(0)
    uavs = torch.rand(256, 3, 3, generator=g, dtype=F64) * torch.tensor(
        [1000.0, 700.0, 300.0], dtype=F64
    ) + torch.tensor([0.0, 0.0, 50.0], dtype=F64)
    for _ in range(5):
        a = torch.randn(256, 3, 3, generator=g, dtype=F64) * 2
        new, _, _ = move_uavs(uavs, a, 55.0, 1.0, 50.0, 350.0)
        assert (torch.linalg.vector_norm(new - uavs, dim=-1) <= 55.0 + 1e-9).all()
        assert (new[..., 2] >= 50.0).all() and (new[..., 2] <= 350.0).all()
        uavs = new


def test_pairwise_distance():
    u = torch.tensor([[0.0, 0.0, 100.0], [30.0, 40.0, 100.0], [0.0, 0.0, 150.0]], dtype=F64)
    d = pairwise_distance(u)
    assert d[0, 1].item() == pytest.approx(50.0) and d[1, 0].item() == pytest.approx(50.0)
    assert d[0, 2].item() == pytest.approx(50.0)
    assert torch.isinf(torch.diagonal(d)).all()


# ----------------------------------------------------------------------------------------
# scenarios
# ----------------------------------------------------------------------------------------
def test_paper_scenario_layout():
    cfg = EnvConfig()
    sc = paper_scenario(cfg, batch=3, dtype=F64)
    assert sc.batch_size == 3
    np.testing.assert_allclose(sc.bs_m.numpy(), np.tile([550.0, 350.0, 0.0], (3, 1)))
    np.testing.assert_allclose(sc.uav_start_m[0].numpy(), [[550.0, 175.0, 100.0]])  # SU position
    pos, vel = sc.trains.positions()
    # default schedule (docs/model.md): track 0 forwards from BS x - 1750 m, track 1 backwards
    # from BS x + 1750 m, 400 m apart on each track (to the schedule's 0.3 m search grid)
    np.testing.assert_allclose(
        pos[0].numpy(), [[-1200, 0, 0], [2300, -10, 0], [-800, 0, 0], [1900, -10, 0]], atol=0.5
    )
    np.testing.assert_allclose(vel[0, :, 0].numpy(), [100, -100, 100, -100], atol=1e-9)
    assert sc.trains.track_of[0].tolist() == [0, 1, 0, 1]
    # over the 40-slot episode every train passes the BS's x
    end, _ = sc.trains.advanced(cfg.horizon * cfg.dt_s).positions()
    assert ((pos[0, :, 0] - 550) * (end[0, :, 0] - 550) < 0).all()
    # identical copies, float32 by default
    assert paper_scenario(cfg).bs_m.dtype == torch.float32
    torch.testing.assert_close(sc.trains.s_m[0], sc.trains.s_m[2])


def test_paper_scenario_follows_its_config():
    cfg = EnvConfig(
        n_uav=2,
        n_train=3,
        uav=UAVConfig(start_m=((100.0, 100.0, 80.0), (200.0, 100.0, 90.0))),
        train=RailwayConfig(
            speed_mps=50.0, track=(1, 1, 0), start_s_m=(0.0, 10.0, 20.0), direction=(1, -1, 1)
        ),
        tracks=(
            TrackConfig(kind="straight", start_xy_m=(0.0, 0.0), end_xy_m=(1000.0, 0.0)),
            TrackConfig(
                kind="arc", center_xy_m=(0.0, 0.0), radius_m=500.0, start_deg=0.0, end_deg=90.0
            ),
        ),
    )
    sc = paper_scenario(cfg, dtype=F64)
    np.testing.assert_allclose(sc.uav_start_m[0].numpy(), [[100, 100, 80], [200, 100, 90]])
    pos, vel = sc.trains.positions()
    np.testing.assert_allclose(pos[0, 0].numpy(), [500.0, 0.0, 0.0], atol=1e-9)  # arc start
    np.testing.assert_allclose(pos[0, 2].numpy(), [20.0, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(torch.linalg.vector_norm(vel[0], dim=-1).numpy(), 50.0, atol=1e-9)
    assert vel[0, 1, 1].item() < 0  # backwards along the arc


def test_random_scenarios_are_seeded_and_inside_the_area():
    cfg = EnvConfig(layout="random", n_uav=2, n_train=4)
    a = make_scenarios(cfg, 64, torch.Generator().manual_seed(1), dtype=F64)
    b = make_scenarios(cfg, 64, torch.Generator().manual_seed(1), dtype=F64)
    c = make_scenarios(cfg, 64, torch.Generator().manual_seed(2), dtype=F64)
    torch.testing.assert_close(a.bs_m, b.bs_m)
    torch.testing.assert_close(a.trains.s_m, b.trains.s_m)
    assert not torch.allclose(a.bs_m, c.bs_m)
    x0, x1, y0, y1 = cfg.area_m
    assert (
        (a.bs_m[:, 0] >= x0) & (a.bs_m[:, 0] <= x1) & (a.bs_m[:, 1] >= y0) & (a.bs_m[:, 1] <= y1)
    ).all()
    assert (a.bs_m[:, 2] == cfg.bs_m[2]).all()
    z = a.uav_start_m[..., 2]
    assert (z >= cfg.uav.l_min_m).all() and (z <= cfg.uav.l_max_m).all()
    assert a.uav_start_m.shape == (64, 2, 3)
    with pytest.raises(ValueError, match="Generator"):
        make_scenarios(cfg, 2)


def test_random_tracks_are_6km_double_tracks_and_trains_cross_the_area():
    cfg = EnvConfig(layout="random")
    sc = sample_scenarios(cfg, 120, torch.Generator().manual_seed(3), dtype=F64)
    verts, cl = sc.trains.vertices, sc.trains.cum_len  # [B, 2, P, 3], [B, 2, P]
    length = cl[:, 0, -1]
    assert (length > 5990).all() and (length <= 6000 + 1e-6).all()
    gap = torch.linalg.vector_norm(verts[:, 0] - verts[:, 1], dim=-1)  # lanes 10 m apart
    np.testing.assert_allclose(gap.numpy(), 10.0, atol=1e-6)
    # some straight, some curved (straight: all vertices collinear)
    mid = verts[:, 0, 32, :2]
    chord_mid = 0.5 * (verts[:, 0, 0, :2] + verts[:, 0, -1, :2])
    bow = torch.linalg.vector_norm(mid - chord_mid, dim=-1)
    assert (bow < 1e-6).float().mean().item() == pytest.approx(0.5, abs=0.15)
    # each train passes within ~700 m of the track's centre point during the episode
    best = torch.full((120, cfg.n_train), math.inf, dtype=F64)
    st = sc.trains
    for _ in range(cfg.horizon + 1):
        pos, _ = st.positions()
        best = torch.minimum(best, torch.linalg.vector_norm(pos[..., :2] - mid[:, None], dim=-1))
        st = st.advanced(cfg.dt_s)
    assert (best < 700).all()
    # track centre points lie in the central half of the service area
    x0, x1, y0, y1 = cfg.area_m
    assert (mid[:, 0] >= x0 + 0.25 * (x1 - x0) - 1e-6).all() and (
        mid[:, 0] <= x0 + 0.75 * (x1 - x0) + 1e-6
    ).all()


def test_mixed_schedule_makes_half_the_random_layouts_meet_and_keeps_the_rest():
    """``train.random_schedule = mixed``: the same BS, tracks and UAV starts as ``uniform`` for
    one seed; about half the layouts keep uniform's train positions, in the others every train
    passes the track's centre at one common time (within the +-600 m jitter), in the episode's
    central 80 %."""
    import dataclasses

    base = EnvConfig(layout="random")
    mixed = base.replace(train=dataclasses.replace(base.train, random_schedule="mixed"))
    a = sample_scenarios(base, 400, torch.Generator().manual_seed(5), dtype=F64)
    b = sample_scenarios(mixed, 400, torch.Generator().manual_seed(5), dtype=F64)
    for x, y in ((a.bs_m, b.bs_m), (a.uav_start_m, b.uav_start_m)):
        torch.testing.assert_close(x, y, rtol=0, atol=0)
    torch.testing.assert_close(a.trains.vertices, b.trains.vertices, rtol=0, atol=0)
    same = (a.trains.s_m == b.trains.s_m).all(-1)
    assert 0.4 < same.float().mean().item() < 0.6
    # time (in m of travel) at which each train passes its track's centre, up to the jitter
    mid_s = b.trains.cum_len[:, :, -1].gather(1, b.trains.track_of) / 2.0
    cross_m = (mid_s - b.trains.s_m) * torch.sign(b.trains.v_mps)
    spread_m = cross_m.max(-1).values - cross_m.min(-1).values
    travel_m = base.train.speed_mps * base.dt_s * base.horizon
    assert (spread_m[~same] <= 1200.0 + 1e-6).all()
    assert (spread_m[same] > 1200.0).float().mean().item() > 0.5  # uniform times spread out
    centre_m = cross_m[~same].mean(-1)
    assert (centre_m > 0.1 * travel_m - 600.0).all() and (centre_m < 0.9 * travel_m + 600.0).all()
    with pytest.raises(ConfigError, match=r"train\.random_schedule = 'meet' is not allowed"):
        EnvConfig(train=RailwayConfig(random_schedule="meet"))
