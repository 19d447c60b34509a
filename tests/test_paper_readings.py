"""The paper's other readings (issue 15, items 1, 2, 4, 6): hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from marl_irs.config import EnvConfig
from marl_irs.evaluation.layout_stats import layout_means, layout_statistics, layout_summary
from marl_irs.evaluation.methods import EvalResult, MethodSpec, ScenarioSet, TrajectorySet
from marl_irs.evaluation.readings import (
    SQUARES_M,
    convoy_config,
    expected_random_phase_power,
    fixed_irs_config,
    layout_config,
    midpoints,
    random_phase_power,
    snr_offset_config,
    squares_config,
    squares_track_points,
    track_circle,
)
from marl_irs.evaluation.stats import cluster_mean_ci, mean_ci

torch.set_num_threads(1)


# ----------------------------------------------------------------------------------------
# item 1: random phases
# ----------------------------------------------------------------------------------------
def test_random_phase_power_hand_cases() -> None:
    a = torch.ones(2, 1, dtype=torch.float64)
    t = torch.zeros(2, dtype=torch.long)
    # phases 0 and pi cancel, 0 and pi/2 give |1 + j|^2 = 2, equal phases give N^2 = 4
    cases = [((0.0, math.pi), 0.0), ((0.0, math.pi / 2), 2.0), ((0.3, 0.3), 4.0)]
    for th, want in cases:
        p = random_phase_power(a, t, torch.tensor(th, dtype=torch.float64))
        assert p.shape == (1,) and float(p[0]) == pytest.approx(want, abs=1e-12)
    # two trains: each only sums its own elements' amplitudes a[n, m]
    a2 = torch.tensor([[1.0, 9.0], [2.0, 9.0], [9.0, 3.0]], dtype=torch.float64)
    t2 = torch.tensor([0, 0, 1])
    p = random_phase_power(a2, t2, torch.zeros(3, dtype=torch.float64))
    assert p.tolist() == pytest.approx([9.0, 9.0])  # (1 + 2)^2, 3^2


def test_random_phases_expected_power_of_n_unit_elements_is_n() -> None:
    n = 16
    a = torch.ones(n, 1, dtype=torch.float64)
    t = torch.zeros(n, dtype=torch.long)
    assert float(expected_random_phase_power(a, t)[0]) == pytest.approx(n)  # not n^2 = 256
    gen = torch.Generator().manual_seed(0)
    draws = 20_000
    theta = 2 * math.pi * torch.rand(draws, n, generator=gen, dtype=torch.float64)
    p = random_phase_power(a.expand(draws, n, 1), t.expand(draws, n), theta)[:, 0]
    # |sum of n unit phasors|^2 has mean n and standard deviation n sqrt(1 - 1/n) (< n)
    assert float(p.mean()) == pytest.approx(n, abs=4 * n / math.sqrt(draws))
    # weighted amplitudes: E P = sum a^2 = 1 + 4 + 9
    a3 = torch.tensor([[1.0], [2.0], [3.0]], dtype=torch.float64)
    assert float(expected_random_phase_power(a3, torch.zeros(3, dtype=torch.long))[0]) == 14.0


def test_random_phase_power_rejects_mismatched_shapes() -> None:
    with pytest.raises(ValueError, match="element dimension"):
        random_phase_power(torch.ones(3, 2), torch.zeros(2, dtype=torch.long), torch.zeros(2))


# ----------------------------------------------------------------------------------------
# item 2: the squares
# ----------------------------------------------------------------------------------------
def test_squares_are_midpoints_of_the_bs_and_the_track_points() -> None:
    pts = squares_track_points((550.0, 350.0, 0.0))
    np.testing.assert_allclose(pts, [[50, 50], [1050, 50], [1050, 450]])
    # (550 + 50) / 2 = 300, (350 + 50) / 2 = 200; (550 + 1050) / 2 = 800; (350 + 450) / 2 = 400
    np.testing.assert_allclose(midpoints((550.0, 350.0, 0.0), pts, 100.0), SQUARES_M)
    (ux, uy), r, ang = track_circle(pts)
    assert (ux, uy) == pytest.approx((550.0, 250.0)) and r == pytest.approx(math.hypot(500, 200))
    np.testing.assert_allclose(ang, [-158.19859, -21.80141, 21.80141], atol=1e-4)


def _dist_to_polyline(p: np.ndarray, v: np.ndarray) -> float:
    a, b = v[:-1, :2], v[1:, :2]
    ab = b - a
    t = np.clip(((p - a) * ab).sum(-1) / (ab * ab).sum(-1), 0, 1)
    return float(np.linalg.norm(a + t[:, None] * ab - p, axis=-1).min())


def test_squares_layout_track_passes_the_points_and_trains_pass_them() -> None:
    from marl_irs.scenario import paper_scenario
    from marl_irs.sim import Simulator

    cfg = squares_config(EnvConfig())
    sc = paper_scenario(cfg, 1, torch.float64)
    v0 = sc.trains.vertices[0, 0].numpy()
    for p in squares_track_points():
        # 65 vertices over 280 degrees of a 538.5 m circle: chord sagitta r (1 - cos 2.2°) < 0.5 m
        assert _dist_to_polyline(p, v0) < 0.5
    sim = Simulator(cfg, 1, seed=0)
    sim.reset(seed=0)
    seen = np.full(3, np.inf)
    for _ in range(cfg.horizon):
        sim.step(torch.zeros(1, 1, 3))
        tp = sim.train_kinematics()[0][0, 0, :2].double().numpy()  # train 0 (track 0, +)
        seen = np.minimum(seen, np.linalg.norm(squares_track_points() - tp, axis=-1))
    assert np.all(seen < 60.0)  # within one slot's travel (100 m) of every point


def test_fixed_irs_config_three_sites() -> None:
    from marl_irs.sim import Simulator

    cfg = fixed_irs_config(squares_config(EnvConfig()))
    assert cfg.n_uav == 3
    sim = Simulator(cfg, 1, seed=0)
    sim.reset(seed=0)
    np.testing.assert_allclose(sim.uav[0].double().numpy(), SQUARES_M)
    sim.step(torch.zeros(1, 3, 3))  # hovering keeps them there
    np.testing.assert_allclose(sim.uav[0].double().numpy(), SQUARES_M, atol=1e-4)


# ----------------------------------------------------------------------------------------
# item 4: convoy and SNR offset
# ----------------------------------------------------------------------------------------
def test_convoy_and_snr_offset_configs() -> None:
    from marl_irs.sim import Simulator

    cfg = convoy_config(EnvConfig(), horizon=10, spacing_m=100.0)
    sim = Simulator(cfg, 1, seed=0)
    sim.reset(seed=0)
    x = sim.train_kinematics()[0][0, :, 0].double().numpy()
    # centre at 550 - 100 m/s * 5 s = 50; four trains 100 m apart
    np.testing.assert_allclose(x, [-100.0, 0.0, 100.0, 200.0], atol=1e-3)
    c = snr_offset_config(EnvConfig(), 160.0)
    # noise -100 -> -250 dBm (150 dB), the last 10 dB as power: 10 -> 20 dBm
    assert c.channel.noise_power_dbm == -250.0 and c.channel.tx_power_dbm == 20.0
    assert c.channel.snr_scale / EnvConfig().channel.snr_scale == pytest.approx(1e16)
    with pytest.raises(ValueError, match="offset_db"):
        snr_offset_config(EnvConfig(), -1.0)
    with pytest.raises(ValueError, match="layout"):
        layout_config(EnvConfig(), "nowhere")


def test_snr_offset_scales_the_element_snr() -> None:
    from marl_irs.channel import element_weights

    bs = torch.tensor([550.0, 350.0, 0.0], dtype=torch.float64)
    uav = torch.tensor([[550.0, 175.0, 100.0]], dtype=torch.float64)
    tr = torch.tensor([[300.0, 0.0, 0.0]], dtype=torch.float64)
    a0 = element_weights(bs, uav, tr, EnvConfig().channel, "coherent")
    a1 = element_weights(bs, uav, tr, snr_offset_config(EnvConfig(), 40.0).channel, "coherent")
    np.testing.assert_allclose((a1 / a0).numpy() ** 2, 1e4, rtol=1e-9)  # g x 10^(40/10)


# ----------------------------------------------------------------------------------------
# item 6: the layout as the unit
# ----------------------------------------------------------------------------------------
def test_cluster_mean_ci_uses_per_layout_means() -> None:
    # 2 seeds x 3 layouts: layout means 2, 4, 9 -> mean 5, s = sqrt(13), t_{0.975,2} = 4.3027
    vals = [[1.0, 3.0, 8.0], [3.0, 5.0, 10.0]]
    ci = cluster_mean_ci(vals)
    assert ci.n == 3 and ci.mean == pytest.approx(5.0)
    assert ci.half == pytest.approx(4.3027 * math.sqrt(13.0) / math.sqrt(3.0), rel=1e-4)
    pooled = mean_ci([v for r in vals for v in r])
    assert pooled.n == 6 and pooled.half < ci.half  # pooling pretends 6 independent samples
    with pytest.raises(ValueError):
        cluster_mean_ci([[1.0, 2.0], [1.0]])


def _toy_result() -> EvalResult:
    # R = 2 seeds for "learned", 1 for the oracle, S = 3 layouts, K = 1 slot, M = 1 train
    learned = np.array([[[1.0], [3.0], [8.0]], [[3.0], [5.0], [10.0]]])
    oracle = np.array([[[4.0], [5.0], [10.0]]])
    ms = tuple(
        MethodSpec(k, k, "learned" if "learned" in k else "oracle:fast", "OI", "x")
        for k in (
            "ou_oi_learned",
            "ou_si_learned",
            "ou_ri_learned",
            "su_oi",
            "ou_ri_oracle",
            "ou_si_oracle",
            "ou_oi_oracle",
        )
    )
    mins = {m.key: (learned if "learned" in m.key else oracle) for m in ms}
    rates = {k: v[..., None] for k, v in mins.items()}
    return EvalResult(EnvConfig(), ScenarioSet((0, 1, 2)), ms, mins, rates, TrajectorySet())


def test_layout_summary_and_fractions_have_n_layouts() -> None:
    res = _toy_result()
    lm = layout_means(res)
    np.testing.assert_allclose(lm.objective("ou_oi_learned"), [[2.0, 4.0, 9.0]])
    s = layout_summary(res)["ou_oi_learned"]
    assert s["all"]["n"] == 3 and s["all"]["unit"] == "layout"
    assert s["all"]["mean"] == pytest.approx(5.0)
    assert s["all"]["half"] == pytest.approx(4.3027 * math.sqrt(13 / 3), rel=1e-4)
    assert s["paper"]["n"] == 2 and s["paper"]["unit"] == "training seed"
    # learned / oracle per layout: 2/4, 4/5, 9/10 -> mean 0.7333 over 3 layouts
    fr = layout_statistics(res)["learned_over_oracle"]
    assert fr["all"]["n"] == 3 and fr["all"]["mean"] == pytest.approx((0.5 + 0.8 + 0.9) / 3)
    assert fr["paper"]["n"] == 2 and fr["paper"]["mean"] == pytest.approx((0.25 + 0.75) / 2)


def test_slot_geometry_reproduces_the_simulators_coherent_rates() -> None:
    from marl_irs.assignment import solve
    from marl_irs.channel import coherent_rate, element_weights
    from marl_irs.evaluation.methods import score_positions
    from marl_irs.evaluation.readings_stage import score_random_phases, slot_geometry

    cfg = EnvConfig().replace(rate_model="coherent", horizon=4, reward="minrate")
    pos = np.broadcast_to(np.array([[550.0, 175.0, 100.0]]), (5, 1, 3)).copy()
    want, want_rates = score_positions(cfg, pos, "equal", 3)
    bs, uavs, trains = slot_geometry(cfg, pos, 3)
    got = []
    for k in range(4):
        a = element_weights(bs, uavs[k], trains[k], cfg.channel, "coherent")
        t = solve(a, "equal").train_of
        served = (a * torch.nn.functional.one_hot(t, 4).to(a.dtype)).sum(0)
        got.append(float(coherent_rate(served, cfg.channel).min()))
    np.testing.assert_allclose(got, want, rtol=1e-5)
    # random phases keep 1/25 of the co-phased power per train in expectation (25 near-equal
    # elements each); at these SNRs the rate is linear in the power, so E R_m = R_m / 25
    # (within the Monte Carlo error of 400 draws: |Σ e^{jθ}|² has relative sd ~1 -> 5 %)
    rp_min, rp_rates = score_random_phases(cfg, pos, "equal", 3, draws=400)
    np.testing.assert_allclose(rp_rates / want_rates, 1 / 25, rtol=0.15)
    # and the expected minimum is below the minimum of the expectations
    assert np.all(rp_min < rp_rates.min(-1))


def test_magnitude_gains_do_not_depend_on_the_offset_while_the_rate_is_linear() -> None:
    from marl_irs.evaluation.magnitude import magnitude_sweep

    base = EnvConfig().replace(horizon=6)
    m = magnitude_sweep(base, {"offsets_db": [0, 20, 140], "layouts": ["paper"]})
    rows = m["layouts"]["paper"]["rows"]
    # g ~ 1e-8 and 1e-6: log2(1 + g) = g / ln 2 (1 - g/2 ...), every rate x 100, ratios kept
    for key in ("gain_over_su_oi", "gain_over_ou_si"):
        assert rows[1][key] == pytest.approx(rows[0][key], rel=1e-4)
    o0, o1 = rows[0]["objective_bps"], rows[1]["objective_bps"]
    for k in o0:
        assert o1[k] / o0[k] == pytest.approx(100.0, rel=1e-4)
    # +140 dB: the rate is logarithmic in the SNR, the gain over SU-OI shrinks
    assert rows[2]["gain_over_su_oi"] < 0.5 * rows[0]["gain_over_su_oi"]


def test_readings_table_small_case_is_consistent() -> None:
    from marl_irs.evaluation.readings_report import render_readings
    from marl_irs.evaluation.readings_stage import readings_table

    base = EnvConfig().replace(horizon=5)
    scen = ScenarioSet((0, 1))
    t = readings_table(base, "paper", "coherent", scen, {"xy_step_m": 55.0}, draws=8)
    s = t["summary"]
    for k, v in s.items():
        obj = np.asarray(t["min_rate_bps"][k]).sum(-1)  # [1, S]
        assert v["all"]["n"] == 2 and v["all"]["unit"] == "layout"
        assert v["all"]["mean"] == pytest.approx(obj.mean())
    # random phases keep a small fraction of the co-phased power: far below OU-OI and OU-SI
    for k in ("ou_ri_phase_oi", "ou_ri_phase_si"):
        assert s[k]["all"]["mean"] < 0.2 * s["ou_si_oracle"]["all"]["mean"]
    g = t["gains"]["ou_oi_oracle/su_oi"]["all"]["mean"]
    obj = {k: np.asarray(t["min_rate_bps"][k]).sum(-1)[0] for k in ("ou_oi_oracle", "su_oi")}
    assert g == pytest.approx(np.mean(obj["ou_oi_oracle"] / obj["su_oi"]) - 1)
    data = {
        "command": "test",
        "machine": {"date": "d", "cpu": "c", "cores": 1},
        "scenarios": "two",
        "seconds": 0.0,
        "readings": {"tables": [t]},
    }
    md = render_readings(data, {})
    assert "unit: layout" in md and "random phases, optimal association" in md
