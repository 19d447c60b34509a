"""Physics options of issue 15 (items 7, 8, 10, 11) against values computed by hand.

* consistent rho0: ``rho0_db: null`` derives the free-space ``(lambda / (4 pi d0))^2``;
* aperture cell gain: ``cell_gain="aperture"`` caps Tang's ``G = 8`` at ``4 pi dx dy / lambda^2``;
* sharing the band: ``multiuser`` multicast / orthogonal / orthogonal_full_power;
* trains moving within a slot: stale phases and the slot-averaged rate.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from marl_irs.channel import (
    ChannelParams,
    additive_weight_factors,
    coherent_rate,
    doppler_hz,
    element_weights,
    log_element_snr,
    rates_from_weights,
    slot_averaged_rates,
    stale_phase_rates,
    substep_times,
    train_positions_at,
    train_rates,
)
from marl_irs.config import ConfigError, EnvConfig, env_config_from_dict
from marl_irs.config.channel_params import (
    Rho0WavelengthWarning,
    aperture_gain,
    free_space_rho0_db,
)
from marl_irs.geometry import TrainState

ENV_DIR = Path(__file__).resolve().parents[1] / "configs" / "env"
B_HZ = 20e6


def t64(x) -> torch.Tensor:
    return torch.tensor(x, dtype=torch.float64)


def load(name: str) -> EnvConfig:
    return env_config_from_dict(OmegaConf.load(ENV_DIR / f"{name}.yaml"))


# A geometry far from the paper's: a 10 x 10 array 120 m up, the BS and three trains around it.
BS = [550.0, 350.0, 0.0]
UAV = [[520.0, 180.0, 120.0]]
TRAINS = [[300.0, 0.0, 0.0], [800.0, -10.0, 0.0], [560.0, 0.0, 0.0]]


# ----------------------------------------------------------------------------------------
# item 7: rho0 consistent with lambda
# ----------------------------------------------------------------------------------------
def test_free_space_rho0_by_hand():
    # 1.26 / (4 pi) = 0.1002676; squared 0.0100536 -> 10 log10 = -19.977 dB
    assert free_space_rho0_db(1.26) == pytest.approx(-19.977, abs=2e-3)
    # 0.02 / (4 pi) = 0.00159155; squared 2.5330e-6 -> -55.963 dB
    assert free_space_rho0_db(0.02) == pytest.approx(-55.963, abs=2e-3)
    # d0 = 2 m halves lambda / (4 pi d0): 6.02 dB lower
    assert free_space_rho0_db(0.02, 2.0) == pytest.approx(-55.963 - 6.021, abs=2e-3)
    assert ChannelParams(rho0_db=None, wavelength_m=1.26).rho0_db_used == pytest.approx(
        -19.977, abs=2e-3
    )
    assert ChannelParams().rho0_db_used == -20.0  # the paper's value as set


def test_derived_rho0_scales_every_element_snr_by_its_square():
    paper = ChannelParams()
    derived = ChannelParams(rho0_db=None)  # lambda = 0.02 m: rho0 = -55.963 dB on both hops
    a = log_element_snr(t64(BS), t64(UAV), t64(TRAINS), paper)
    b = log_element_snr(t64(BS), t64(UAV), t64(TRAINS), derived)
    shift = 2.0 * (-55.963 + 20.0) / 10.0 * math.log(10.0)  # rho0 enters g squared
    np.testing.assert_allclose((b - a).numpy(), shift, atol=1e-3)
    # at lambda = 1.26 m the derived rho0 is the paper's -20 dB within 0.023 dB
    c = log_element_snr(
        t64(BS), t64(UAV), t64(TRAINS), ChannelParams(rho0_db=None, wavelength_m=1.26)
    )
    np.testing.assert_allclose((c - a).numpy(), 2 * 0.023 / 10 * math.log(10), atol=2e-3)


def test_inconsistent_rho0_and_lambda_warn_naming_both_fields():
    # 0.0857 / (4 pi) = 0.0068198 -> 20 log10 = -43.32 dB (3.5 GHz)
    with pytest.warns(
        Rho0WavelengthWarning,
        match=r"channel\.rho0_db = -20\.0 is inconsistent "
        r"with channel\.wavelength_m = 0\.0857.*-43\.32 dB.*rho0_db = null",
    ):
        ChannelParams(wavelength_m=0.0857)
    with warnings.catch_warnings():
        warnings.simplefilter("error", Rho0WavelengthWarning)
        ChannelParams()  # the paper's pair
        ChannelParams(rho0_db=None, wavelength_m=0.0857)  # derived
        ChannelParams(rho0_db=-42.5, wavelength_m=0.0857)  # within 1 dB of -43.32
        ChannelParams(pathloss="tang", wavelength_m=0.0857)  # rho0 unused
        for name in ("paper", "random", "multi", "realistic"):
            load(name)


@pytest.mark.parametrize(
    "value,pattern",
    [
        (True, r"channel\.rho0_db = True must be a real number >= -200 and <= 0"),
        (5.0, r"channel\.rho0_db = 5\.0 is out of range: must be >= -200 and <= 0"),
        ("-20", r"channel\.rho0_db = '-20' must be a real number"),
    ],
)
def test_bad_rho0_is_refused(value, pattern):
    with pytest.raises(ConfigError, match=pattern):
        ChannelParams(rho0_db=value)


def test_rho0_null_round_trips_through_yaml():
    d = OmegaConf.to_container(OmegaConf.load(ENV_DIR / "paper.yaml"))
    d["channel"]["rho0_db"] = None
    cfg = env_config_from_dict(d)
    assert cfg.channel.rho0_db is None
    assert cfg.channel.rho0_db_used == pytest.approx(-55.963, abs=2e-3)


# ----------------------------------------------------------------------------------------
# item 8: aperture-limited cell gain
# ----------------------------------------------------------------------------------------
def tang(**kw) -> ChannelParams:
    base = dict(pathloss="tang", nx=8, ny=8, dx_m=0.0428, dy_m=0.0428, wavelength_m=0.0856)
    base.update(kw)
    return ChannelParams(**base)


def test_half_wavelength_cells_have_aperture_gain_pi():
    assert aperture_gain(0.5, 0.5, 1.0) == pytest.approx(math.pi, rel=1e-15)
    assert tang(cell_gain="aperture").cell_gain_linear == pytest.approx(math.pi, rel=1e-12)
    assert tang().cell_gain_linear == 8.0  # cos^3: 2 (3 + 1)
    # cells of 2 lambda x 1 lambda: 4 pi * 2 = 25.1 > 8, the pattern's 8 stays
    assert tang(cell_gain="aperture", dx_m=0.1712, dy_m=0.0856).cell_gain_linear == 8.0


def test_aperture_gain_lowers_every_tang_snr_by_pi_over_8():
    pat = log_element_snr(t64(BS), t64(UAV), t64(TRAINS), tang())
    ap = log_element_snr(t64(BS), t64(UAV), t64(TRAINS), tang(cell_gain="aperture"))
    np.testing.assert_allclose((ap - pat).numpy(), math.log(math.pi / 8.0), rtol=1e-9)
    assert 10 * math.log10(math.pi / 8) == pytest.approx(-4.0594, abs=1e-4)  # the docs' -4.06 dB


def test_aperture_gain_is_refused_outside_tang_and_checked():
    with pytest.raises(
        ConfigError,
        match=r"channel\.cell_gain = 'aperture' applies to "
        r"channel\.pathloss = 'tang' only",
    ):
        ChannelParams(cell_gain="aperture")
    with pytest.raises(ConfigError, match=r"channel\.cell_gain = 'cap'.*\['pattern', 'aperture'\]"):
        tang(cell_gain="cap")


def test_realistic_preset_is_aperture_limited_and_consistent():
    ch = load("realistic").channel
    assert ch.cell_gain == "aperture" and ch.rho0_db is None
    assert ch.cell_gain_linear == pytest.approx(math.pi, rel=2e-3)  # dx = 0.0428 ~ lambda / 2
    assert EnvConfig().channel.cell_gain == "pattern"  # the paper's default unchanged


# ----------------------------------------------------------------------------------------
# item 10: sharing the band
# ----------------------------------------------------------------------------------------
# One element 10 m above the BS and both trains (straight below: F = 1 on both hops):
# g = p / sigma^2 * rho0^2 * 10^-2.6 * 10^-2.8 = 1e11 * 1e-4 * 10^-5.4 = 10^1.6 = 39.81.
ONE = dict(nx=1, ny=1)
G_ONE = 10**1.6
ONE_GEOM = (t64([0.0, 0.0, 0.0]), t64([[0.0, 0.0, 10.0]]), t64([[0.0, 0.0, 0.0]] * 2))


@pytest.mark.parametrize(
    "mode,bw,snr",
    [
        ("multicast", B_HZ, G_ONE),
        ("orthogonal", B_HZ / 2, G_ONE),  # power p/2 over noise sigma^2 / 2
        ("orthogonal_full_power", B_HZ / 2, 2 * G_ONE),  # power p over noise sigma^2 / 2
    ],
)
def test_band_sharing_rates_by_hand(mode, bw, snr):
    p = ChannelParams(multiuser=mode, **ONE)
    bs, uav, tr = ONE_GEOM
    want = bw * math.log2(1.0 + snr)  # 107.0 / 53.5 / 63.3 Mbit/s
    assert log_element_snr(bs, uav, tr, p)[0, 0].exp().item() == pytest.approx(snr, rel=1e-12)
    w_add = element_weights(bs, uav, tr, p, "additive")
    np.testing.assert_allclose(w_add.numpy(), want, rtol=1e-12)
    w_coh = element_weights(bs, uav, tr, p, "coherent")
    np.testing.assert_allclose(w_coh.numpy(), math.sqrt(snr), rtol=1e-12)
    assign = torch.tensor([0])
    for model in ("additive", "coherent"):
        r = train_rates(bs, uav, tr, assign, p, model)
        assert r[0].item() == pytest.approx(want, rel=1e-12) and r[1].item() == 0.0
    r = rates_from_weights(w_coh, assign, p, "coherent")
    assert r[0].item() == pytest.approx(want, rel=1e-12)
    assert coherent_rate(w_coh[0], p).tolist() == pytest.approx([want, want], rel=1e-12)
    assert p.band_share(2) == (bw, snr / G_ONE)


def test_orthogonal_weights_are_multicast_over_m_and_full_power_is_not_linear():
    bs, uav, tr = t64(BS), t64(UAV), t64(TRAINS)
    hi = dict(tx_power_dbm=100.0)  # g ~ 4 ... 80: log2(1 + g) far from linear
    multi = element_weights(bs, uav, tr, ChannelParams(**hi))
    orth = element_weights(bs, uav, tr, ChannelParams(multiuser="orthogonal", **hi))
    np.testing.assert_allclose(orth.numpy(), multi.numpy() / 3, rtol=1e-12)
    full = element_weights(bs, uav, tr, ChannelParams(multiuser="orthogonal_full_power", **hi))
    g = log_element_snr(bs, uav, tr, ChannelParams(**hi)).exp().numpy()
    assert g.min() > 4
    np.testing.assert_allclose(full.numpy(), B_HZ / 3 * np.log2(1 + 3 * g), rtol=1e-9)
    assert (full / orth).min() > 1.2  # log2(1 + 3 g) / log2(1 + g) at g <= 80


def test_orthogonal_product_form_matches_the_weights():
    # the simulator's one-UAV fast slot reads additive_weight_factors: it follows multiuser
    gen = torch.Generator().manual_seed(0)
    k, f32 = 90, torch.float32
    bs = torch.tensor(BS, dtype=f32).expand(k, 3)
    uav = torch.tensor(UAV, dtype=f32) + torch.rand(k, 1, 3, generator=gen, dtype=f32) * 50
    tr = torch.tensor(TRAINS, dtype=f32).expand(k, 3, 3).clone()
    multi = element_weights(bs, uav, tr, ChannelParams()).double()
    for mode, scale in (("orthogonal", 1 / 3), ("orthogonal_full_power", 1.0)):
        p = ChannelParams(multiuser=mode)
        f = additive_weight_factors(bs, uav, tr, p)
        assert f is not None
        kb, nx, ny, m, kc = f.x.shape
        got = (f.x * f.head).movedim(-1, 1).reshape(kb * kc, nx * ny, m)[:k]
        want = element_weights(bs, uav, tr, p)
        assert torch.equal(got, want)
        # paper SNRs ~1e-8: log2(1 + c g) = c g, so B/M * c = B/3 (split) or B (full power)
        np.testing.assert_allclose(want.double().numpy(), multi.numpy() * scale, rtol=1e-5)


def test_multiuser_is_validated():
    with pytest.raises(
        ConfigError,
        match=r"channel\.multiuser = 'tdma' is not allowed: choose "
        r"one of \['multicast', 'orthogonal', 'orthogonal_full_power'\]",
    ):
        ChannelParams(multiuser="tdma")
    assert EnvConfig().channel.multiuser == "multicast"
    paper = ChannelParams()
    assert paper.for_trains(4) is paper  # multicast: unchanged
    p = ChannelParams(multiuser="orthogonal")
    assert p.for_trains(4) is p.for_trains(4)  # cached
    assert p.for_trains(4).for_trains(4) == p.for_trains(4)  # idempotent
    assert p.for_trains(4).bandwidth_hz == 5e6 and p.for_trains(4).noise_power_dbm == -100.0
    with pytest.raises(ConfigError, match=r"n_train = 0 is out of range: must be >= 1"):
        p.for_trains(0)


# ----------------------------------------------------------------------------------------
# item 11: trains moving within a slot
# ----------------------------------------------------------------------------------------
def test_substep_times_by_hand():
    t, t_ref = substep_times(1.0, 0.5, per_update=2)
    assert t.tolist() == [0.125, 0.375, 0.625, 0.875] and t_ref.tolist() == [0, 0, 0.5, 0.5]
    t, t_ref = substep_times(1.0, None, per_update=4)  # phases set at the slot start only
    assert t.tolist() == [0.125, 0.375, 0.625, 0.875] and t_ref.tolist() == [0.0] * 4
    assert substep_times(1.0, 0.001, per_update=4)[0].shape == (4000,)
    with pytest.raises(ValueError, match=r"phase_update_s = 0\.3 must divide dt_s = 1\.0"):
        substep_times(1.0, 0.3)


def moving_trains(speed: float) -> TrainState:
    """Two trains on a straight track along x (y = 0), at x = 300 and 700, speed +-``speed``."""
    verts = t64([[[-5000.0, 0.0, 0.0], [5000.0, 0.0, 0.0]]])  # [1 track, 2 vertices, 3]
    return TrainState(
        verts[None],
        t64([[[0.0, 10000.0]]]),
        torch.tensor([[0, 0]]),
        t64([[5300.0, 5700.0]]),
        t64([[speed, -speed]]),
    )


def test_train_positions_follow_the_track_at_speed():
    x = train_positions_at(moving_trains(100.0), t64([0.0, 0.25, 1.0]))
    assert x.shape == (1, 3, 2, 3)
    np.testing.assert_allclose(x[0, :, 0, 0].numpy(), [300.0, 325.0, 400.0])
    np.testing.assert_allclose(x[0, :, 1, 0].numpy(), [700.0, 675.0, 600.0])


@pytest.mark.parametrize("bits", [None, 2])
def test_static_train_slot_average_equals_the_instantaneous_rate(bits):
    p = ChannelParams(nx=4, ny=4)
    trains = moving_trains(0.0)
    bs, uav = t64([BS]), t64([UAV])
    t, t_ref = substep_times(1.0, 0.25, per_update=3)
    x, x_ref = train_positions_at(trains, t), train_positions_at(trains, t_ref)
    assign = (torch.arange(16) % 2)[None]
    pos0, _ = trains.positions()
    for model in ("coherent", "additive"):
        got = slot_averaged_rates(
            bs, uav, x, assign, p, phase_trains_sub=x_ref, model=model, phase_bits=bits
        )
        want = train_rates(bs, uav, pos0, assign, p, model, bits if model == "coherent" else None)
        np.testing.assert_allclose(got.numpy(), want.numpy(), rtol=1e-12)


def test_refresh_at_every_sample_keeps_the_full_gain():
    # phases set for the very positions of each sample (the train moves by 0 within a period):
    # every sub-step is the co-phased rate there, the average their mean
    p = ChannelParams(nx=4, ny=4)
    trains = moving_trains(100.0)
    bs, uav = t64([BS]), t64([UAV])
    t, _ = substep_times(1.0, None, per_update=5)
    x = train_positions_at(trains, t)
    assign = (torch.arange(16) % 2)[None]
    got = slot_averaged_rates(bs, uav, x, assign, p, phase_trains_sub=x)
    per_step = torch.stack([train_rates(bs, uav, x[:, s], assign, p, "coherent") for s in range(5)])
    np.testing.assert_allclose(got.numpy(), per_step.mean(0).numpy(), rtol=1e-12)
    # stale phases lose gain: fixed at the slot start, the train 100 m further on
    stale = slot_averaged_rates(bs, uav, x, assign, p, phase_trains_sub=x[:, :1].expand_as(x))
    assert (stale < got).all()


def test_two_element_loss_of_coherence_by_hand():
    # two elements 1 cm apart along x, 100 m up; the train moves from x = 50 to x = 200 m.
    # The BS hop is common to both states; each element's phase error is the change of its
    # element-train path, Delta_n = -2 pi (d_n(B) - d_n(A)) / lambda, so
    # |S|^2 = a1^2 + a2^2 + 2 a1 a2 cos(Delta_1 - Delta_2).
    lam = 0.02
    p = ChannelParams(nx=2, ny=1, dx_m=0.01, dy_m=0.01, wavelength_m=lam)
    bs, uav = t64([0.0, 0.0, 0.0]), t64([[0.0, 0.0, 100.0]])
    a_pos, b_pos = t64([[50.0, 0.0, 0.0]]), t64([[200.0, 0.0, 0.0]])
    assign = torch.tensor([0, 0])
    got = stale_phase_rates(bs, uav, b_pos, assign, p, phase_trains=a_pos)
    xs = np.array([-0.005, 0.005])  # element x offsets

    def d(x_train: float) -> np.ndarray:
        return np.hypot(x_train - xs, 100.0)

    delta = -2 * np.pi * (d(200.0) - d(50.0)) / lam
    a1, a2 = element_weights(bs, uav, b_pos, p, "coherent")[:, 0].tolist()
    s2 = a1**2 + a2**2 + 2 * a1 * a2 * math.cos(delta[0] - delta[1])
    assert math.cos(delta[0] - delta[1]) == pytest.approx(0.165, abs=0.01)  # 1.40 rad
    assert got[0].item() == pytest.approx(B_HZ * math.log2(1 + s2), rel=1e-9)
    full = stale_phase_rates(bs, uav, b_pos, assign, p)  # refreshed at B: (a1 + a2)^2
    assert full[0].item() == pytest.approx(B_HZ * math.log2(1 + (a1 + a2) ** 2), rel=1e-9)
    assert got[0].item() / full[0].item() == pytest.approx(0.58, abs=0.01)  # low SNR: ~ S^2


def test_phase_update_s_is_validated():
    assert EnvConfig().phase_update_s is None
    assert EnvConfig(phase_update_s=0.001).phase_update_s == 0.001
    assert EnvConfig(phase_update_s=1).phase_update_s == 1
    for bad, pat in [
        (True, r"env\.phase_update_s = True must be a real number > 0 and <= 1"),
        (0.0, r"env\.phase_update_s = 0\.0 is out of range: must be > 0 and <= 1"),
        (2.0, r"env\.phase_update_s = 2\.0 is out of range: must be > 0 and <= 1"),
        (0.3, r"env\.phase_update_s = 0\.3 must divide env\.dt_s = 1\.0"),
    ]:
        with pytest.raises(ConfigError, match=pat):
            EnvConfig(phase_update_s=bad)


def test_doppler_at_the_carrier_presets():
    assert doppler_hz(100.0, 0.02) == pytest.approx(5000.0)  # paper's lambda: 15 GHz
    assert doppler_hz(100.0, load("realistic").channel.wavelength_m) == pytest.approx(
        1167.5, abs=0.1
    )  # 3.5 GHz: 100 / 0.08565


def test_train_positions_match_the_advanced_state_on_the_paper_and_an_arc_layout():
    from marl_irs.config import TrackConfig
    from marl_irs.scenario import paper_scenario

    arc = (TrackConfig(kind="arc"), TrackConfig(kind="arc", radius_m=1510.0))
    for cfg in (EnvConfig(), EnvConfig(tracks=arc)):
        tr = paper_scenario(cfg, 1, torch.float64, "cpu").trains
        times = t64([0.0, 0.3, 1.0])
        x = train_positions_at(tr, times)
        for s, dt in enumerate(times.tolist()):
            want, _ = tr.advanced(dt).positions()
            np.testing.assert_allclose(x[:, s].numpy(), want.numpy(), atol=1e-9)


def test_slot_average_refuses_bad_shapes_and_models():
    bs, uav = t64([BS]), t64([UAV])
    x = train_positions_at(moving_trains(10.0), t64([0.1, 0.2]))
    assign = (torch.arange(100) % 2)[None]
    with pytest.raises(ValueError, match=r"trains_sub must have shape \[\.\.\., S, M, 3\]"):
        slot_averaged_rates(bs, uav, x[..., :2], assign)
    with pytest.raises(ValueError, match=r"model = 'shannon' is not allowed"):
        slot_averaged_rates(bs, uav, x, assign, model="shannon")
