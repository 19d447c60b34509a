"""The simulator core: physics in the loop, rewards, episodes, resets, robustness."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from marl_irs.assignment import solve
from marl_irs.channel import ChannelParams, element_weights, rates_from_weights, train_rates
from marl_irs.config import EnvConfig, UAVConfig
from marl_irs.geometry import TrainState
from marl_irs.scenario import make_scenarios
from marl_irs.sim import Simulator, reward_scale, slot_rates_and_counts
from marl_irs.sim.slot import fast_product_slot

SMALL = ChannelParams(nx=3, ny=3)


def _clone_trains(t: TrainState) -> TrainState:
    return TrainState(
        t.vertices.clone(), t.cum_len.clone(), t.track_of.clone(), t.s_m.clone(), t.v_mps.clone()
    )


def _move_np(p: np.ndarray, a: np.ndarray, v: float, dt: float, lo: float, hi: float) -> np.ndarray:
    """C6/C7 by hand: clip to [-1, 1] (NaN -> 0), scale, clip the norm, clamp the altitude."""
    a = np.clip(np.nan_to_num(a, nan=0.0, posinf=1.0, neginf=-1.0), -1.0, 1.0) * v * dt
    n = np.linalg.norm(a, axis=-1, keepdims=True)
    a = a * np.minimum(1.0, v * dt / np.maximum(n, 1e-30))
    q = p + a
    q[..., 2] = np.clip(q[..., 2], lo, hi)
    return q


def test_paper_reset_state():
    cfg = EnvConfig()
    sim = Simulator(cfg, 2, seed=0)
    # SU position: midway between BS (550, 350) and the track y = 0, at 100 m
    assert torch.allclose(sim.uav, torch.tensor([550.0, 175.0, 100.0]).expand(2, 1, 3))
    assert sim.t.tolist() == [0, 0] and not sim.done.any()
    # R̄(0) from channel + assignment directly
    pos, _ = sim.trains.positions()
    w = element_weights(sim.bs, sim.uav, pos, cfg.channel, cfg.rate_model)
    a = solve(w, "fast")
    r = rates_from_weights(w, a.train_of, cfg.channel, cfg.rate_model)
    torch.testing.assert_close(sim.min_rate_bps, r.amin(-1))
    # observation layout, normalised by hand: area centre (550, 350), L = 550, band 50..350
    obs = sim.observation()
    lay = sim.obs_layout()
    assert obs.shape == (2, 1, sim.obs_dim) == (2, 1, 3 + 3 + 16 + 2)
    torch.testing.assert_close(
        obs[0, 0, lay["own_position"]], torch.tensor([0.0, -175.0 / 550.0, -100.0 / 150.0])
    )
    torch.testing.assert_close(obs[0, 0, lay["bs"]], torch.tensor([0.0, 0.0, -200.0 / 150.0]))
    tx = (pos[0, :, :2] - torch.tensor([550.0, 350.0])) / 550.0
    torch.testing.assert_close(obs[0, 0, lay["train_xy"]], tx.reshape(-1))
    torch.testing.assert_close(obs[0, 0, lay["train_vxy"]], torch.tensor([1.0, 0.0, -1.0, 0.0] * 2))
    assert float(obs[0, 0, lay["time"]]) == 0.0
    assert sim.global_state().shape == (2, sim.state_dim)


@pytest.mark.parametrize(
    "n_uav,model,bits",
    [(1, "additive", None), (2, "additive", None), (2, "coherent", None), (1, "coherent", 2)],
)
def test_rollout_recomputed_from_channel_and_assignment(n_uav, model, bits):
    """R̄(k), rates, assignment, positions and reward of a random rollout, recomputed directly."""
    cfg = EnvConfig(
        layout="random",
        n_uav=n_uav,
        n_train=3,
        channel=SMALL,
        horizon=12,
        uav=UAVConfig(separation="none"),
        rate_model=model,
        phase_bits=bits,
        inter_uav="coherent",  # in-phase across UAVs: one solve() on the element amplitudes
    )
    b = 5
    sim = Simulator(cfg, b, seed=3)
    trains = _clone_trains(sim.trains)
    bs = sim.bs.clone()
    uav = sim.uav.double().numpy()
    scale = reward_scale(cfg)
    g = torch.Generator().manual_seed(1)
    for k in range(1, cfg.horizon + 1):
        action = 1.5 * torch.randn(b, n_uav, 3, generator=g)  # many outside [-1, 1]
        out = sim.step(action)
        # kinematics by hand
        uav_ref = _move_np(
            uav,
            action.double().numpy(),
            cfg.uav.v_max_mps,
            cfg.dt_s,
            cfg.uav.l_min_m,
            cfg.uav.l_max_m,
        )
        np.testing.assert_allclose(sim.uav.double().numpy(), uav_ref, rtol=0, atol=1e-3)
        uav = sim.uav.double().numpy()
        # trains advanced k times from the initial state, positions via TrainState
        trains = trains.advanced(cfg.dt_s)
        tpos, _ = trains.positions()
        w = element_weights(bs, sim.uav, tpos, cfg.channel, cfg.rate_model)
        a = solve(w, "fast")
        if bits is None:
            rates = rates_from_weights(w, a.train_of, cfg.channel, cfg.rate_model)
        else:
            rates = train_rates(bs, sim.uav, tpos, a.train_of, cfg.channel, model, bits)
        torch.testing.assert_close(out.train_of, a.train_of)
        torch.testing.assert_close(out.rates_bps, rates, rtol=1e-5, atol=0)
        torch.testing.assert_close(out.min_rate_bps, rates.amin(-1), rtol=1e-5, atol=0)
        ref_reward = rates.amin(-1) / scale - cfg.uav.band_penalty * out.left_band.sum(-1)
        torch.testing.assert_close(out.reward, ref_reward, rtol=1e-5, atol=1e-7)
        assert not out.terminated.any()
        assert bool(out.truncated.all()) == (k == cfg.horizon)


def _near_states(
    sim: Simulator, g: torch.Generator, n_near: int
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The simulator's state with the first ``n_near`` UAVs moved to within ~1 m of a train
    (the near field: elements far from one class) and one straight above a train."""
    bs, uav, tpos = sim.bs.clone(), sim.uav.clone(), sim.train_kinematics()[0].clone()
    for i in range(n_near):
        j = i % tpos.shape[1]
        off = torch.randn(3, generator=g, dtype=uav.dtype) * 0.5
        uav[i, 0] = tpos[i, j] + off.abs() + torch.tensor([0.0, 0.0, 0.3], dtype=uav.dtype)
    if n_near:
        uav[n_near, 0] = tpos[n_near, 0] + torch.tensor([0.0, 0.0, 50.0], dtype=uav.dtype)
    return bs, uav, tpos


@pytest.mark.parametrize(
    "layout,n_train,nxy,dtype,n_near,power_dbm",
    [
        ("paper", 4, 10, torch.float32, 0, 10.0),
        ("random", 4, 10, torch.float32, 7, -60.0),
        ("random", 6, 3, torch.float32, 3, -60.0),
        ("random", 1, 4, torch.float32, 0, 10.0),
        ("random", 4, 10, torch.float32, 3, 10.0),
        ("random", 3, 10, torch.float64, 5, -60.0),
        ("random", 3, (1, 7), torch.float32, 3, -60.0),
        ("random", 2, (5, 1), torch.float32, 0, 10.0),
    ],
)
def test_fused_one_uav_slot_equals_channel_then_solver(
    layout, n_train, nxy, dtype, n_near, power_dbm
):
    """The one-UAV fast slot from the weights' product form (B >= 64) gives solve(w, "fast")'s
    assignment and served weights, also with UAVs in the near field: rows whose class test is
    computed, and rows that are not one class and fall back to the weights (at low power, where
    log(1 + g) stays linear across the array; at the paper's power a UAV ~1 m from a train is
    not linear and the whole batch takes the general path)."""
    nx, ny = nxy if isinstance(nxy, tuple) else (nxy, nxy)
    cfg = EnvConfig(
        layout=layout, n_train=n_train, channel=ChannelParams(nx=nx, ny=ny, tx_power_dbm=power_dbm)
    )
    b = 150
    sim = Simulator(cfg, b, seed=4, dtype=dtype)
    g = torch.Generator().manual_seed(2)
    checked = 0
    for k in range(6):
        sim.step(2.0 * torch.rand(b, 1, 3, generator=g, dtype=dtype) - 1.0)
        bs, uav, tpos = _near_states(sim, g, n_near if k % 2 else 0)
        fused = fast_product_slot(cfg, bs, uav, tpos)
        w = element_weights(bs, uav, tpos, cfg.channel)
        ref = solve(w, "fast")
        if fused is None:  # log(1 + g) not linear across some array (float64: at 1e-16)
            assert dtype == torch.float64 or (power_dbm > 0 and k % 2 and n_near)
            continue
        served, train_of, counts = fused
        ref_counts = torch.zeros(b, 1, n_train, dtype=torch.long).scatter_add_(
            -1, ref.train_of.unsqueeze(1), torch.ones_like(ref.train_of.unsqueeze(1))
        )
        assert torch.equal(counts, ref_counts)
        torch.testing.assert_close(train_of, ref.train_of, rtol=0, atol=0)
        torch.testing.assert_close(served, ref.served, rtol=1e-5, atol=0)
        rates, t2, c2 = slot_rates_and_counts(
            cfg, bs, uav, tpos, None, None
        )  # what the simulator uses
        assert torch.equal(c2, counts)
        torch.testing.assert_close(rates, served, rtol=0, atol=0)
        torch.testing.assert_close(t2, train_of, rtol=0, atol=0)
        checked += 1
    assert checked or dtype == torch.float64
    # the counts the simulator keeps from the assignment, after steps and a partial reset
    for reset in (False, True):
        if reset:
            sim.reset(mask=torch.arange(b) % 3 == 0)
        to = sim.train_of.unsqueeze(1)
        want = torch.zeros(b, 1, n_train, dtype=torch.long).scatter_add_(
            -1, to, torch.ones_like(to)
        )
        assert torch.equal(sim.elements_per_train(), want)
    # several UAVs, or too few rows: the general path
    assert fast_product_slot(cfg, sim.bs[:10], sim.uav[:10], sim.train_kinematics()[0][:10]) is None


def test_actions_clipped_speed_and_band():
    cfg = EnvConfig(n_uav=1, channel=SMALL)
    sim = Simulator(cfg, 6, seed=0)
    step = cfg.uav.v_max_mps * cfg.dt_s
    a = torch.tensor(
        [
            [[5.0, 0, 0]],
            [[1.0, 1.0, 1.0]],
            [[-1e9, 0, 0]],
            [[math.nan, 0, 1.0]],
            [[0, 0, -100.0]],
            [[0.3, -0.4, 0.0]],
        ]
    )
    p0 = sim.uav.clone()
    out = sim.step(a)
    d = sim.uav - p0
    # x beyond 1 is clipped to 1: exactly one full step
    torch.testing.assert_close(d[0, 0], torch.tensor([step, 0.0, 0.0]))
    # (1, 1, 1) has its norm clipped to v_max dt
    torch.testing.assert_close(d[1, 0], torch.full((3,), step / math.sqrt(3.0)))
    torch.testing.assert_close(d[2, 0], torch.tensor([-step, 0.0, 0.0]))
    torch.testing.assert_close(d[3, 0], torch.tensor([0.0, 0.0, step]))  # NaN counts as 0
    # down from 100 m by 55 -> 45 < l_min: clamped at 50 and flagged
    assert float(sim.uav[4, 0, 2]) == pytest.approx(50.0)
    assert out.left_band[:, 0].tolist() == [False, False, False, False, True, False]
    torch.testing.assert_close(d[5, 0], torch.tensor([0.3 * step, -0.4 * step, 0.0]))
    assert out.reward[4] == pytest.approx(
        float(out.min_rate_bps[4]) / sim.reward_scale_bps - cfg.uav.band_penalty, rel=1e-5
    )


def _extreme_actions(g: torch.Generator, b: int, u: int) -> torch.Tensor:
    a = torch.randn(b, u, 3, generator=g) * 3.0
    kind = torch.randint(0, 4, (b, 1, 1), generator=g)
    a = torch.where(kind == 1, torch.sign(a) * 1e30, a)
    a = torch.where(kind == 2, torch.full_like(a, math.nan), a)
    a = torch.where(kind == 3, torch.sign(a) * math.inf, a)
    return a


@pytest.mark.parametrize("n_uav,separation", [(1, "penalty"), (3, "hard")])
def test_many_random_extreme_steps_finite_and_within_limits(n_uav, separation):
    """1e5 (1 UAV) / 5e4 (3 UAVs) environment-steps of random and extreme actions (1e30, inf,
    NaN), random layouts with partial resets: everything finite, speed and band respected."""
    cfg = EnvConfig(
        layout="random",
        n_uav=n_uav,
        n_train=4,
        channel=SMALL,
        horizon=25,
        uav=UAVConfig(separation=separation),
    )
    b = 2000 if n_uav == 1 else 1000
    sim = Simulator(cfg, b, seed=7)
    g = torch.Generator().manual_seed(0)
    step = cfg.uav.v_max_mps * cfg.dt_s
    for _ in range(50):
        prev = sim.uav.clone()
        out = sim.step(_extreme_actions(g, b, n_uav))
        for x in (out.obs, out.reward, out.rates_bps, out.min_rate_bps, sim.global_state()):
            assert torch.isfinite(x).all()
        assert (out.rates_bps >= 0).all()
        disp = torch.linalg.vector_norm(sim.uav - prev, dim=-1)
        assert float(disp.max()) <= step * (1 + 1e-5)
        z = sim.uav[..., 2]
        assert float(z.min()) >= cfg.uav.l_min_m and float(z.max()) <= cfg.uav.l_max_m
        if out.done.any():
            sim.reset(out.done)
    assert int(sim.episode.max()) >= 1


def test_default_config_extreme_steps_finite():
    """The paper's 10 x 10 IRS: 1e4 steps with extreme actions, all finite."""
    cfg = EnvConfig(layout="random")
    sim = Simulator(cfg, 500, seed=1)
    g = torch.Generator().manual_seed(2)
    for _ in range(20):
        out = sim.step(_extreme_actions(g, 500, 1))
        assert (
            torch.isfinite(out.obs).all()
            and torch.isfinite(out.reward).all()
            and torch.isfinite(out.rates_bps).all()
        )


def test_hard_separation_and_penalty():
    start = ((500.0, 300.0, 100.0), (560.0, 300.0, 100.0))
    toward = torch.tensor([[[1.0, 0, 0], [-1.0, 0, 0]]])
    # hard: UAVs 60 m apart fly head-on; a move that ends < 20 m apart is cancelled
    cfg = EnvConfig(
        n_uav=2,
        channel=SMALL,
        uav=UAVConfig(start_m=start, separation="hard", min_separation_m=20.0),
    )
    sim = Simulator(cfg, 1, seed=0)
    sim.step(toward * 0.2)  # 11 m each: 38 m apart, allowed
    assert float(sim.uav[0, 1, 0] - sim.uav[0, 0, 0]) == pytest.approx(38.0, abs=1e-3)
    out = sim.step(toward * 0.2)  # would be 16 m: both cancelled
    assert float(sim.uav[0, 1, 0] - sim.uav[0, 0, 0]) == pytest.approx(38.0, abs=1e-3)
    assert int(out.separation_violations[0]) == 0
    # penalty: the move happens and costs separation_penalty per violating pair
    cfg = EnvConfig(
        n_uav=2,
        channel=SMALL,
        uav=UAVConfig(start_m=start, separation="penalty", separation_penalty=0.5),
    )
    sim = Simulator(cfg, 1, seed=0)
    out = sim.step(toward * 0.5)  # 27.5 m each: 5 m apart
    assert float(sim.uav[0, 1, 0] - sim.uav[0, 0, 0]) == pytest.approx(5.0, abs=1e-3)
    assert int(out.separation_violations[0]) == 1
    assert float(out.reward[0]) == pytest.approx(
        float(out.min_rate_bps[0]) / sim.reward_scale_bps - 0.5, rel=1e-5
    )


def test_paper_reward_eq15():
    """Static UAV on the paper layout: R̄ grows while the trains approach, then falls."""
    cfg = EnvConfig(reward="paper", channel=SMALL)
    sim = Simulator(cfg, 1, seed=0)
    scale = sim.reward_scale_bps
    prev = float(sim.min_rate_bps[0])
    for _ in range(cfg.horizon):
        out = sim.step(torch.zeros(1, 1, 3))
        r = float(out.min_rate_bps[0])
        if r < prev:
            assert (
                float(out.reward[0]) == 0.0
                and bool(out.terminated[0])
                and not bool(out.truncated[0])
            )
            break
        assert float(out.reward[0]) == pytest.approx((r - prev) / scale, rel=1e-4, abs=1e-9)
        assert not bool(out.done[0])
        prev = r
    else:
        pytest.fail("R̄ never fell")
    assert 5 < int(sim.t[0]) < cfg.horizon
    # leaving the band: -1 and terminate
    sim.reset()
    out = sim.step(torch.tensor([[[0.0, 0.0, -1.0]]]))
    assert float(out.reward[0]) == -1.0 and bool(out.terminated[0])
    # R0 above every rate: 0 and terminate
    sim = Simulator(cfg.replace(r0_bps=1e12), 1, seed=0)
    out = sim.step(torch.zeros(1, 1, 3))
    assert float(out.reward[0]) == 0.0 and bool(out.terminated[0])


def test_minrate_truncates_at_horizon_and_scale_is_su_mean():
    cfg = EnvConfig(channel=SMALL, horizon=30)
    sim = Simulator(cfg, 1, seed=0)
    rbar = []
    for k in range(1, cfg.horizon + 1):
        out = sim.step(torch.zeros(1, 1, 3))
        rbar.append(float(out.min_rate_bps[0]))
        assert not bool(out.terminated[0])
        assert bool(out.truncated[0]) == (k == cfg.horizon)
    # the auto scale is the mean R̄ of the static SU UAV over the paper episode
    assert sim.reward_scale_bps == pytest.approx(float(np.mean(rbar)), rel=1e-4)
    assert Simulator(cfg.replace(reward_scale_bps=2.5), 1).reward_scale_bps == 2.5


def test_partial_reset_and_seeding():
    cfg = EnvConfig(layout="random", channel=SMALL)
    sim = Simulator(cfg, 6, seed=11)
    for _ in range(3):
        sim.step(torch.rand(6, 1, 3) * 2 - 1)
    before = {k: getattr(sim, k).clone() for k in ("bs", "uav", "t", "min_rate_bps")}
    s_before = sim.trains.s_m.clone()
    mask = torch.tensor([True, False, False, True, False, False])
    sim.generator.manual_seed(5)
    sim.reset(mask)
    # the two reset envs got the two scenarios a fresh generator with seed 5 samples in one call
    ref = make_scenarios(cfg, 2, torch.Generator().manual_seed(5))
    torch.testing.assert_close(sim.bs[mask], ref.bs_m)
    torch.testing.assert_close(sim.uav[mask], ref.uav_start_m)
    torch.testing.assert_close(sim.trains.s_m[mask], ref.trains.s_m)
    assert sim.t[mask].tolist() == [0, 0] and sim.t[~mask].tolist() == [3, 3, 3, 3]
    for k in ("bs", "uav", "min_rate_bps"):
        torch.testing.assert_close(getattr(sim, k)[~mask], before[k][~mask])
    torch.testing.assert_close(sim.trains.s_m[~mask], s_before[~mask])
    assert sim.episode.tolist() == [1, 0, 0, 1, 0, 0]
    # reset(seed=...) is reproducible
    a, b = Simulator(cfg, 4, seed=0), Simulator(cfg, 4, seed=99)
    oa, ob = a.reset(seed=123), b.reset(seed=123)
    torch.testing.assert_close(oa, ob)
    assert not torch.equal(a.reset(seed=124), ob)
