"""Combining across UAVs (``env.inter_uav``; docs/model.md, "Combining across UAVs"): the
incoherent rate by hand, the max-min solver against brute force, and the simulator's step."""

from __future__ import annotations

import itertools
import math
import warnings

import numpy as np
import pytest
import torch

from marl_irs.assignment import solve, solve_incoherent
from marl_irs.channel import (
    ChannelParams,
    coherent_rate,
    element_weights,
    incoherent_amplitude,
    incoherent_rate,
    train_rates,
    uav_amplitude_sums,
)
from marl_irs.config import ConfigError, EnvConfig, build_config
from marl_irs.sim import Simulator
from marl_irs.sim.slot import incoherent_uavs

B_HZ = 20e6  # table 1's bandwidth


def _two_single_element_uavs():
    """BS at the origin, one train 20 m along x; UAV 1 10 m above the BS, UAV 2 10 m above the
    train (one element each), and their SNRs by hand (eq. 1, 4, 5 with table 1: p / sigma^2 =
    1e11, rho0^2 = 1e-4, F = cos^3, delta = 2.6 / 2.8, alpha = 1)."""
    bs = torch.tensor([0.0, 0.0, 0.0], dtype=torch.float64)
    uavs = torch.tensor([[0.0, 0.0, 10.0], [20.0, 0.0, 10.0]], dtype=torch.float64)
    trains = torch.tensor([[20.0, 0.0, 0.0]], dtype=torch.float64)
    slant = math.sqrt(20.0**2 + 10.0**2)  # the other hop of each UAV
    c = 1e11 * 1e-4 * (10.0 / slant) ** 3  # one hop straight up/down: cos = 1
    g1 = c * 10.0**-2.6 * slant**-2.8
    g2 = c * slant**-2.6 * 10.0**-2.8
    return bs, uavs, trains, g1, g2


def test_two_single_element_uavs_by_hand():
    """Incoherent: B log2(1 + a1^2 + a2^2); coherent: B log2(1 + (a1 + a2)^2), a = sqrt(g)."""
    bs, uavs, trains, g1, g2 = _two_single_element_uavs()
    p = ChannelParams(nx=1, ny=1)
    to = torch.zeros(2, dtype=torch.long)
    want_inc = B_HZ * math.log2(1.0 + g1 + g2)
    want_coh = B_HZ * math.log2(1.0 + (math.sqrt(g1) + math.sqrt(g2)) ** 2)
    # g1 = 0.3741, g2 = 0.4394 (a1 ~ a2): in phase the SNR is ~2x the sum of the powers
    assert (g1, g2) == pytest.approx((0.37410, 0.43942), abs=1e-5)
    assert (want_inc, want_coh) == pytest.approx((17.1759e6, 27.8400e6), rel=1e-5)
    inc = train_rates(bs, uavs, trains, to, p, "coherent", inter_uav="incoherent")
    coh = train_rates(bs, uavs, trains, to, p, "coherent")
    assert inc.item() == pytest.approx(want_inc, rel=1e-12)
    assert coh.item() == pytest.approx(want_coh, rel=1e-12)
    a = element_weights(bs, uavs, trains, p, "coherent")  # [2, 1]
    assert a[:, 0].tolist() == pytest.approx([math.sqrt(g1), math.sqrt(g2)], rel=1e-12)
    s = uav_amplitude_sums(a, to, 2)  # [U, M]
    assert incoherent_rate(s, p).item() == pytest.approx(want_inc, rel=1e-12)
    # quantised phases: one element per UAV keeps its whole power, whatever its phase error
    for bits in (1, 2):
        q = train_rates(bs, uavs, trains, to, p, "coherent", bits, "incoherent")
        assert q.item() == pytest.approx(want_inc, rel=1e-12)
    # orthogonal band sharing goes through coherent_rate: (B / M) log2(1 + SNR) for M = 2
    p2 = ChannelParams(nx=1, ny=1, multiuser="orthogonal")
    two = torch.cat([trains, trains + 1000.0])
    r = train_rates(bs, uavs, two, to, p2, "coherent", inter_uav="incoherent")
    assert r[0].item() == pytest.approx(want_inc / 2, rel=1e-12)
    with pytest.raises(ValueError, match=r"inter_uav = 'both' is not allowed"):
        train_rates(bs, uavs, trains, to, p, "coherent", inter_uav="both")


def test_incoherent_amplitude_is_finite_and_exact_for_one_uav():
    s = torch.tensor([[3.0, 0.0, 1e-30], [4.0, 0.0, 0.0]], requires_grad=True)
    out = incoherent_amplitude(s)
    assert out.tolist() == pytest.approx([5.0, 0.0, 1e-30])
    out.sum().backward()
    assert torch.isfinite(s.grad).all()
    big = torch.tensor([[3e30], [4e30]], dtype=torch.float32)  # squares overflow float32
    assert incoherent_amplitude(big).item() == pytest.approx(5e30, rel=1e-6)
    assert torch.isfinite(incoherent_rate(big)).all() and incoherent_rate(s * 0).eq(0).all()
    one = torch.rand(5, 1, 4, dtype=torch.float64)
    assert torch.equal(incoherent_amplitude(one), one[:, 0])
    assert torch.equal(incoherent_rate(one), coherent_rate(one[:, 0]))


def _brute(w: torch.Tensor, n_uav: int) -> float:
    """The optimum ``max min_m sqrt(sum_u S_um^2)`` over every assignment."""
    un, m = w.shape
    every = torch.tensor(list(itertools.product(range(m), repeat=un)))
    served = incoherent_amplitude(uav_amplitude_sums(w.expand(len(every), un, m), every, n_uav))
    return float(served.amin(-1).max())


def _instances():
    """Tiny instances: random, IRS-like (alike elements within a UAV), with zero weights."""
    rng = np.random.default_rng(7)
    out = []
    for u, n, m in [(2, 2, 2), (2, 3, 2), (2, 4, 2), (3, 2, 3), (2, 3, 3), (3, 2, 2)]:
        out.append((u, rng.random((u * n, m)) ** 2))
        base = rng.random((u, 1, m)) * 10.0 ** rng.integers(-2, 1, (u, 1, 1))
        alike = base * (1.0 + 0.01 * rng.random((u, n, m)))
        out.append((u, alike.reshape(u * n, m)))
    z = rng.random((6, 3))
    z[:3, 0] = 0.0
    out.append((2, z))
    return out


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_exact_equals_brute_force_and_fast_is_below(dtype):
    """exact = the brute-force optimum (within rel_gap), every bound >= it,
    fast <= exact <= bound, and each objective is the true one of its assignment."""
    for u, w_np in _instances():
        w = torch.as_tensor(w_np, dtype=dtype)
        opt = _brute(w.double(), u)
        e = solve_incoherent(w, u, "exact", rel_gap=1e-6)
        f = solve_incoherent(w, u, "fast")
        tol = 1e-6 if dtype == torch.float32 else 1e-12
        assert float(e.objective) == pytest.approx(opt, rel=2e-6)
        assert float(e.bound) >= opt * (1 - tol) and float(f.bound) >= opt * (1 - tol)
        assert float(f.objective) <= float(e.objective) * (1 + tol) <= float(e.bound) * (1 + tol)
        assert bool(e.optimal) or e.status == "gap"
        assert e.status in ("optimal", "gap") and f.status == "heuristic"
        for a in (e, f):
            true = incoherent_amplitude(uav_amplitude_sums(w.double(), a.train_of, u)).min()
            assert float(a.objective) == pytest.approx(float(true), rel=tol)
            assert a.train_of.shape == (w.shape[0],) and a.objective.dtype == dtype


def test_batch_numpy_and_one_uav():
    """A batch gives each instance's own result; numpy in gives numpy out; one UAV is solve()."""
    rng = np.random.default_rng(3)
    w = rng.random((5, 6, 3)) ** 2
    batch = solve_incoherent(torch.from_numpy(w), 2, "exact", rel_gap=1e-6)
    assert batch.train_of.shape == (5, 6) and batch.bound.shape == (5,)
    for i in range(5):
        one = solve_incoherent(w[i], 2, "exact", rel_gap=1e-6)
        assert isinstance(one.objective, float) and isinstance(one.train_of, np.ndarray)
        assert one.objective == pytest.approx(float(batch.objective[i]), rel=1e-12)
        assert one.objective == pytest.approx(_brute(torch.from_numpy(w[i]), 2), rel=2e-6)
    f = solve_incoherent(torch.from_numpy(w), 2, "fast")
    assert (f.objective <= batch.objective * (1 + 1e-12)).all()
    for method in ("fast", "exact"):
        a, b = solve_incoherent(w[0], 1, method), solve(w[0], method)
        assert np.array_equal(a.train_of, b.train_of) and a.objective == b.objective


def test_scale_invariance():
    """Powers of 1e-300 underflow float64 and of 1e+300 overflow it: both solvers scale each
    instance first, so assignments, objectives and bounds scale with the weights."""
    w = torch.rand(2, 6, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    for method in ("fast", "exact"):
        ref = solve_incoherent(w, 2, method, rel_gap=1e-6)
        for k in (1e-150, 1e150):
            a = solve_incoherent(w * k, 2, method, rel_gap=1e-6)
            assert torch.equal(a.train_of, ref.train_of) and a.status == ref.status
            torch.testing.assert_close(a.objective / k, ref.objective, rtol=1e-12, atol=0)
            torch.testing.assert_close(a.bound / k, ref.bound, rtol=1e-12, atol=0)


def test_bad_arguments_are_refused():
    w = torch.rand(6, 2)
    with pytest.raises(ValueError, match="n_uav = 4 must divide the 6 elements"):
        solve_incoherent(w, 4, "fast")
    with pytest.raises(ValueError, match=r"method = 'equal' is not allowed"):
        solve_incoherent(w, 2, "equal")
    with pytest.raises(ValueError, match="NaN or inf"):
        solve_incoherent(w.masked_fill(w > 0.5, math.nan), 2, "fast")
    with pytest.raises(ValueError, match="rel_gap"):
        solve_incoherent(w, 2, "exact", rel_gap=1.5)
    with pytest.raises(ValueError, match="n_uav"):
        solve_incoherent(w, 0, "fast")


def test_config_field():
    assert EnvConfig().inter_uav == "incoherent" and not incoherent_uavs(EnvConfig())  # paper
    assert incoherent_uavs(build_config(n_uav=2, rate_model="coherent"))
    assert not incoherent_uavs(build_config(n_uav=2))  # additive: unused
    assert not incoherent_uavs(build_config(rate_model="coherent"))  # one UAV: the same
    assert not incoherent_uavs(build_config(n_uav=2, rate_model="coherent", inter_uav="coherent"))
    with pytest.raises(ConfigError) as e:
        EnvConfig(inter_uav="sync")
    assert str(e.value) == (
        "env.inter_uav = 'sync' is not allowed: choose one of ['coherent', 'incoherent']"
    )


SMALL = {"nx": 3, "ny": 3}


@pytest.mark.parametrize("method", ["fast", "exact", "equal", "random"])
def test_step_uses_the_incoherent_solver_and_rate(method):
    """The step's assignment is solve_incoherent's on the channel's amplitudes (fast, exact;
    equal and random keep theirs) and its rates B log2(1 + sum_u S_um^2) of that assignment,
    below the coherent sum's rate for the same assignment."""
    cfg = build_config(n_uav=2, n_train=3, rate_model="coherent", channel=SMALL, assignment=method)
    sim = Simulator(cfg, 3, seed=0, dtype=torch.float64)
    g = torch.Generator().manual_seed(1)
    for _ in range(2):
        sim.step(torch.rand(3, 2, 3, generator=g) * 2 - 1)
    tpos, _ = sim.train_kinematics()
    w = element_weights(sim.bs, sim.uav, tpos, cfg.channel, "coherent")
    if method in ("fast", "exact"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            a = solve_incoherent(w, 2, method, rel_gap=cfg.assignment_rel_gap)
        assert torch.equal(sim.train_of, a.train_of)
    elif method == "equal":
        assert torch.equal(sim.train_of, solve(w, "equal").train_of)
    power = (uav_amplitude_sums(w, sim.train_of, 2) ** 2).sum(-2)  # sum_u S_um^2
    want = B_HZ * torch.log1p(power) / math.log(2.0)
    torch.testing.assert_close(sim.rates_bps, want, rtol=1e-9, atol=0)
    coh = train_rates(sim.bs, sim.uav, tpos, sim.train_of, cfg.channel, "coherent")
    assert (coh >= sim.rates_bps * (1 - 1e-12)).all() and (coh > sim.rates_bps).any()


def test_step_executors_phase_bits_and_one_uav():
    """One environment: the numpy executor hands the incoherent slot to the torch one (same
    results); quantised phases add the UAVs' complex sums in power; one UAV: both options equal."""
    base = {"n_uav": 2, "n_train": 3, "rate_model": "coherent", "channel": SMALL}
    for extra in ({}, {"phase_bits": 2}):
        cfg = build_config(**base, **extra)
        a = Simulator(cfg, 1, seed=2, executor="torch")
        b = Simulator(cfg, 1, seed=2, executor="numpy")
        g = torch.Generator().manual_seed(0)
        for _ in range(3):
            act = torch.rand(1, 2, 3, generator=g) * 2 - 1
            oa, ob = a.step(act), b.step(act)
            assert torch.equal(oa.train_of, ob.train_of)
            torch.testing.assert_close(oa.rates_bps, ob.rates_bps, rtol=1e-6, atol=0)
        tpos, _ = a.train_kinematics()
        want = train_rates(
            a.bs, a.uav, tpos, a.train_of, cfg.channel, "coherent", cfg.phase_bits, "incoherent"
        )
        torch.testing.assert_close(a.rates_bps, want.to(a.rates_bps.dtype), rtol=1e-6, atol=0)
    one = {"rate_model": "coherent", "channel": SMALL}
    ra = Simulator(build_config(**one, inter_uav="incoherent"), 2, seed=5)
    rb = Simulator(build_config(**one, inter_uav="coherent"), 2, seed=5)
    for _ in range(3):
        act = torch.rand(2, 1, 3, generator=g) * 2 - 1
        assert torch.equal(ra.step(act).rates_bps, rb.step(act).rates_bps)


def test_slot_average_of_a_static_train_is_its_incoherent_rate() -> None:
    """Moving-train option: with the trains static within the slot, the slot average equals the
    instantaneous rate, and it adds the UAVs in power (below the in-phase sum)."""
    from marl_irs.channel import slot_averaged_rates, train_rates
    from marl_irs.channel.motion import stale_phase_rates

    p = ChannelParams(nx=2, ny=2)
    bs = torch.tensor([550.0, 350.0, 0.0], dtype=torch.float64)
    uavs = torch.tensor([[500.0, 150.0, 100.0], [620.0, 180.0, 140.0]], dtype=torch.float64)
    trains = torch.tensor([[400.0, 0.0, 0.0], [700.0, -10.0, 0.0]], dtype=torch.float64)
    train_of = torch.tensor([0, 1, 0, 1, 1, 0, 1, 0])
    sub = trains.expand(4, 2, 3)  # four sub-steps, the trains not moving
    inc = slot_averaged_rates(bs, uavs, sub, train_of, p, inter_uav="incoherent")
    coh = slot_averaged_rates(bs, uavs, sub, train_of, p, inter_uav="coherent")
    inst_inc = train_rates(bs, uavs, trains, train_of, p, "coherent", inter_uav="incoherent")
    inst_coh = train_rates(bs, uavs, trains, train_of, p, "coherent")
    torch.testing.assert_close(inc, inst_inc, rtol=1e-12, atol=0)
    torch.testing.assert_close(coh, inst_coh, rtol=1e-12, atol=0)
    assert torch.all(inc < coh)
    # and the stale-phase function itself, co-phased at the current positions
    torch.testing.assert_close(
        stale_phase_rates(bs, uavs, trains, train_of, p, inter_uav="incoherent"), inst_inc
    )
