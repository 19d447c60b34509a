"""The single-environment numpy executor (marl_irs.sim.single) against the torch core it mirrors."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import torch

import marl_irs.sim.single as single
from marl_irs.assignment import count_split, solve
from marl_irs.assignment.counts import class_counts
from marl_irs.assignment.counts import fill_class as fill_class_torch
from marl_irs.channel import ChannelParams, element_weights
from marl_irs.config import EnvConfig
from marl_irs.envs import IRSUAVParallelEnv, build_config
from marl_irs.sim import Simulator
from marl_irs.sim.single import class_counts_np, fill_class, fill_levels
from marl_irs.sim.slot import slot_rates

SMALL = {"nx": 3, "ny": 3}


def _executor(cfg: EnvConfig, seed: int = 0):
    return Simulator(cfg, 1, seed=seed, executor="numpy").single


def _geometry(g: torch.Generator, n: int, n_uav: int, n_train: int, dtype=torch.float64):
    """Random BS / UAVs / trains, with a share of extreme cases: a UAV straight above a train
    (horizontal offset 0, then 1 mm), a train at the UAV's altitude (blocked link, F = 0) and a UAV
    within millimetres of the BS."""
    out = []
    for i in range(n):
        bs = torch.tensor([550.0, 350.0, 0.0], dtype=dtype)
        uav = torch.stack(
            [
                torch.rand(n_uav, generator=g) * 1100,
                torch.rand(n_uav, generator=g) * 700,
                50 + torch.rand(n_uav, generator=g) * 300,
            ],
            -1,
        ).to(dtype)
        tr = torch.stack(
            [
                torch.rand(n_train, generator=g) * 1100 - 200,
                torch.rand(n_train, generator=g) * 20 - 10,
                torch.zeros(n_train),
            ],
            -1,
        ).to(dtype)
        kind = i % 6
        if kind == 1:
            tr[0, :2] = uav[0, :2]
        elif kind == 2:
            tr[0, :2] = uav[0, :2] + 1e-3
        elif kind == 3:
            tr[0, 2] = uav[0, 2]  # on the IRS plane: cos(theta) = 0
        elif kind == 4:
            uav[0] = bs + torch.tensor([1e-3, 0.0, 50.0], dtype=dtype)
            uav[0, 2] = 1e-3  # below l_min: the channel does not care
        out.append((bs, uav, tr))
    return out


@pytest.mark.parametrize(
    "model,far,n_uav", list(itertools.product(["additive", "coherent"], [False, True], [1, 2]))
)
def test_weights_match_element_weights(model, far, n_uav):
    """Per-element weights equal marl_irs.channel.element_weights (float64 to 1e-9, float32 to
    1e-5), finite and >= 0, including a UAV above a train, blocked links and near-zero distances."""
    ch = ChannelParams(nx=4, ny=5, far_field=far)
    g = torch.Generator().manual_seed(3)
    for dtype, rtol in ((torch.float64, 1e-9), (torch.float32, 1e-5)):
        cfg = EnvConfig(n_uav=n_uav, n_train=3, channel=ch, rate_model=model)
        ex = Simulator(cfg, 1, seed=0, dtype=dtype, executor="numpy").single
        for bs, uav, tr in _geometry(g, 12, n_uav, 3, dtype):
            ref = element_weights(bs, uav, tr, ch, model).numpy()
            got = ex.weights(bs.numpy(), uav.numpy(), tr.numpy())
            assert got.shape == ref.shape == (n_uav * ch.n_elements, 3) and got.dtype == ref.dtype
            assert np.isfinite(got).all() and (got >= 0).all()
            np.testing.assert_allclose(got, ref, rtol=rtol, atol=1e-30)
            if far and n_uav == 1:
                assert got.strides[0] == 0  # the stride-0 view the fast solver recognises


def test_fill_class_iscount_split_and_optimal():
    """Counts equal the torch core's count_split on random weights, and match enumeration of
    every split on small ones."""
    rng = np.random.default_rng(0)
    for _ in range(400):
        m = int(rng.integers(1, 9))
        n = int(rng.integers(m, 60))
        h = rng.uniform(0.01, 1.0, m) * (10.0 ** rng.integers(-6, 7))
        if rng.random() < 0.3:
            h[:] = h[0]  # ties
        k = fill_class(h, n)
        ref = count_split(torch.from_numpy(h)[None], n)[0].numpy()
        assert k.sum() == n and (k >= 0).all()
        np.testing.assert_array_equal(k, ref)
        if m <= 3 and n <= 12:
            best = max(
                min(c * x for c, x in zip(cs, h))
                for cs in itertools.product(range(n + 1), repeat=m)
                if sum(cs) == n
            )
            assert (k * h).min() == pytest.approx(best, rel=1e-12)


def test_one_class_assignment_matches_fast_solver():
    """On one UAV's weights the executor's assignment is solve(w, "fast")'s (same train_of and
    served weight), for paper-geometry weights and for the far field's identical elements."""
    g = torch.Generator().manual_seed(5)
    for far in (False, True):
        cfg = EnvConfig(channel=ChannelParams(far_field=far))
        ex = _executor(cfg)
        for bs, uav, tr in _geometry(g, 30, 1, 4, torch.float32):
            wt = ex.weights_t(bs.numpy(), uav.numpy(), tr.numpy())
            w = wt.T
            got = ex.assign_one_class(wt)
            if got is None:  # the elements are not alike (a train right below): the torch core
                assert not far
                continue
            ref = solve(torch.from_numpy(np.ascontiguousarray(w)), "fast")
            np.testing.assert_array_equal(got[0], ref.train_of.numpy())
            np.testing.assert_allclose(got[1], ref.served.numpy(), rtol=2e-6)


CONFIGS = [
    {},
    {"rate_model": "coherent"},
    {"channel": {"far_field": True}},
    {"reward": "paper"},
    {"layout": "random", "n_train": 8},
    {"n_uav": 2},
    {"n_uav": 3, "layout": "random", "channel": SMALL},
    {"assignment": "exact", "channel": SMALL},
    {"assignment": "random", "channel": SMALL},
    {"rate_model": "coherent", "phase_bits": 2, "channel": SMALL},
    {"n_uav": 2, "uav": {"separation": "hard"}, "channel": SMALL},
]


@pytest.mark.parametrize(
    "kw", CONFIGS, ids=lambda kw: ",".join(f"{k}={v}" for k, v in kw.items()) or "paper"
)
def test_rollouts_match_torch_executor(kw):
    """Same seed and actions (many outside [-1, 1], NaN): the numpy and torch executors give
    the same trajectories, rates, rewards and flags over two episodes. ``fast`` (computed in
    numpy, one or several UAVs) agrees to float rounding; the slots it delegates to the torch
    core are the torch core's exactly."""
    cfg = build_config(horizon=20, **kw)
    own = cfg.assignment == "fast" and cfg.phase_bits is None
    a = Simulator(cfg, 1, seed=4, executor="torch", record_paths=True)
    b = Simulator(cfg, 1, seed=4, executor="numpy", record_paths=True)
    assert (a.executor, b.executor) == ("torch", "numpy")
    g = torch.Generator().manual_seed(1)
    for k in range(40):
        act = 1.5 * torch.randn(1, cfg.n_uav, 3, generator=g)
        if k % 7 == 3:
            act[0, 0, 1] = math.nan
        oa, ob = a.step(act), b.step(act)
        if own:
            torch.testing.assert_close(b.uav, a.uav, rtol=0, atol=2e-4)
            for f in ("rates_bps", "min_rate_bps", "reward"):
                torch.testing.assert_close(getattr(ob, f), getattr(oa, f), rtol=2e-5, atol=1e-9)
            torch.testing.assert_close(ob.obs, oa.obs, rtol=1e-4, atol=1e-5)
        else:
            assert torch.equal(b.uav, a.uav)
            assert torch.equal(ob.train_of, oa.train_of)
            torch.testing.assert_close(ob.rates_bps, oa.rates_bps, rtol=1e-6, atol=0)
            torch.testing.assert_close(ob.reward, oa.reward, rtol=1e-5, atol=1e-7)
            torch.testing.assert_close(ob.obs, oa.obs, rtol=1e-5, atol=1e-6)
        for f in ("terminated", "truncated", "left_band", "separation_violations"):
            assert torch.equal(getattr(ob, f), getattr(oa, f)), f
        for x in (ob.obs, ob.reward, ob.rates_bps, ob.penalty):
            assert x.shape[0] == 1 and torch.isfinite(x).all()
        assert ob.obs.dtype == oa.obs.dtype and ob.train_of.dtype == oa.train_of.dtype
        assert torch.equal(b.t, a.t) and torch.equal(b.done, a.done)
        assert torch.equal(b.path, a.path) if not own else torch.allclose(b.path, a.path, atol=2e-4)
        if bool(oa.done[0]):
            a.reset()
            b.reset()
    assert int(b.episode[0]) >= 1


def test_executor_choice_and_errors():
    cfg = EnvConfig(channel=ChannelParams(**SMALL))
    assert Simulator(cfg, 1).executor == "numpy"
    assert Simulator(cfg, 2).executor == "torch"
    assert Simulator(cfg, 1, executor="torch").executor == "torch"
    with pytest.raises(
        ValueError, match="executor = 'numpy' cannot run this simulator: batch_size = 3"
    ):
        Simulator(cfg, 3, executor="numpy")
    with pytest.raises(ValueError, match="executor = 'jax' is not allowed"):
        Simulator(cfg, 1, executor="jax")
    with pytest.raises(ValueError, match="step_arrays runs one environment"):
        Simulator(cfg, 2).step_arrays(np.zeros((1, 3)))
    assert IRSUAVParallelEnv(channel=SMALL).sim.executor == "numpy"
    assert IRSUAVParallelEnv(channel=SMALL, executor="torch").sim.executor == "torch"


def test_parallel_env_executors_agree_and_stay_finite():
    """10^4 ParallelEnv steps with random and extreme actions (1e30, inf, NaN) on random
    layouts: finite, within v_max and the band, and the torch executor sees the same episode."""
    kw = {"layout": "random", "channel": SMALL, "horizon": 50, "uav": {"separation": "none"}}
    envs = [IRSUAVParallelEnv(executor=e, seed=2, **kw) for e in ("auto", "torch")]
    for e in envs:
        e.reset(seed=11)
    rng = np.random.default_rng(0)
    cfg = envs[0].cfg
    step = cfg.uav.v_max_mps * cfg.dt_s
    lo, hi = cfg.uav.l_min_m, cfg.uav.l_max_m
    for k in range(10_000):
        a = rng.normal(size=3).astype(np.float32) * 3
        kind = k % 5
        if kind == 1:
            a = np.sign(a) * np.float32(1e30)
        elif kind == 2:
            a[:] = np.nan
        elif kind == 3:
            a = np.sign(a) * np.float32(np.inf)
        env = envs[0]
        prev = env.sim.uav.clone()
        obs, rew, term, trunc, info = env.step({"uav_0": a})
        assert np.isfinite(obs["uav_0"]).all() and math.isfinite(rew["uav_0"])
        assert (
            np.isfinite(info["uav_0"]["rates"]).all()
            and info["uav_0"]["elements_per_train"].sum() == cfg.n_elements
        )
        assert float(torch.linalg.vector_norm(env.sim.uav - prev)) <= step * (1 + 1e-5)
        assert lo <= float(env.sim.uav[0, 0, 2]) <= hi
        if k < 400:  # the torch executor on the same episode
            o2, r2, *_ = envs[1].step({"uav_0": a})
            np.testing.assert_allclose(o2["uav_0"], obs["uav_0"], rtol=1e-4, atol=1e-5)
            assert r2["uav_0"] == pytest.approx(rew["uav_0"], rel=1e-4, abs=1e-9)
        if term["uav_0"] or trunc["uav_0"]:
            env.reset()
            if k < 400:
                envs[1].reset()
    assert int(envs[0].sim.episode[0]) >= 150


def _class_instances(rng, n: int, dt):
    """Random class weights ``h [G, M]`` and sizes for 2, 3, 4 and 8 classes: spread classes,
    near-identical ones (relative 1e-9 apart) and weights on a coarse grid (exact ties)."""
    for i in range(n):
        g, m = (2, 3, 4, 8)[i % 4], int(rng.integers(1, 9))
        h = rng.uniform(0.1, 1, (1, m)) * rng.uniform(0.2, 5, (g, 1)) * rng.uniform(0.5, 2, (g, m))
        if i % 5 == 1:
            h = np.round(h * 4) / 4 + 0.25  # exact ties between trains and classes
        elif i % 5 == 2:
            h = h[:1] * (1 + 1e-9 * rng.standard_normal((g, m)))  # near-identical classes
        yield h.astype(dt), rng.integers(1, 120, g)


@pytest.mark.parametrize("dt", [np.float64, np.float32])
def test_class_counts_np_equals_torch_class_counts(dt):
    """On 400 random instances (2-8 classes, ties, near-ties) the numpy counts are the batched
    torch class_counts' (one kernel), rows sum to the class sizes, and the trades never lower
    the objective below the sequential fill's by more than the LP start's rounding guarantee
    allows (one element of every class per train)."""
    rng = np.random.default_rng(7)
    hs, cnts, gots = [], [], []
    for h, cnt in _class_instances(rng, 400, dt):
        ref = class_counts(torch.from_numpy(h)[None], torch.from_numpy(cnt.astype(dt))[None])
        got = class_counts_np(h, cnt)
        assert got.dtype == np.int64 and (got >= 0).all()
        np.testing.assert_array_equal(got.sum(1), cnt)
        np.testing.assert_array_equal(got, ref[0].numpy().astype(np.int64))
        # an empty class (as batches of fewer classes are padded) changes nothing
        pad = np.concatenate([h, np.full((1, h.shape[1]), np.finfo(dt).tiny, dt)])
        np.testing.assert_array_equal(class_counts_np(pad, np.append(cnt, 0))[:-1], got)
        acc = torch.zeros(1, h.shape[1], dtype=torch.float64)
        for j in range(h.shape[0]):  # the sequential fill alone, in float64
            hj = torch.from_numpy(h[j : j + 1].astype(np.float64))
            acc = (
                acc
                + fill_class_torch(acc, hj, torch.tensor([float(cnt[j])], dtype=torch.float64)) * hj
            )
        h64 = h.astype(np.float64)
        slack = h64.sum(0).max()
        assert (got * h64).sum(0).min() >= float(acc.min()) * (1 - 1e-6) - slack
        if h.shape == (2, 4):
            hs.append(h), cnts.append(cnt), gots.append(got)
    # a batch of equal shapes gives each instance's own counts
    batch = class_counts(
        torch.from_numpy(np.stack(hs)), torch.from_numpy(np.stack(cnts).astype(dt))
    )
    np.testing.assert_array_equal(batch.numpy().astype(np.int64), np.stack(gots))


def _class_optimum(h: np.ndarray, cnt: np.ndarray) -> float:
    """max_k min_m sum_g k[g, m] h[g, m] over every split of every class (enumeration)."""
    g, m = h.shape
    splits = [[c for c in itertools.product(range(n + 1), repeat=m) if sum(c) == n] for n in cnt]
    return max((np.array(ks) * h).sum(0).min() for ks in itertools.product(*splits))


@pytest.mark.parametrize("dt", [np.float64, np.float32])
def test_class_counts_near_the_enumerated_optimum(dt):
    """Tiny instances (2-3 classes, 2-3 trains, <= 7 elements a class): the counts' objective
    never exceeds the enumerated optimum and is never below it by more than one element of
    every class per train (the LP start's rounding, which the trades only improve); on most
    instances it is the optimum (117 of 150, as many as the sequential fill and trades that it
    replaced; the misses are instances of 1-7 elements a class, where one element is a large
    share of a train)."""
    rng = np.random.default_rng(11)
    hit = 0
    for i in range(150):
        g, m = 2 + i % 2, 2 + (i // 2) % 2
        h = rng.uniform(0.1, 1, (1, m)) * rng.uniform(0.2, 5, (g, 1)) * rng.uniform(0.5, 2, (g, m))
        h = h.astype(dt)
        cnt = rng.integers(1, 8, g)
        got = class_counts_np(h, cnt)
        h64 = h.astype(np.float64)
        z, opt = (got * h64).sum(0).min(), _class_optimum(h64, cnt)
        assert z <= opt * (1 + 1e-6)
        assert z >= opt - h64.sum(0).max()
        hit += z >= opt * (1 - 1e-6)
    assert hit >= 0.75 * 150, hit


def test_fill_levels_is_torch_fill_class_and_optimal():
    """From non-zero train levels: torch's fill_class counts, and by enumeration the best
    max-min ``min_m (s_m + k_m h_m)`` on small instances."""
    rng = np.random.default_rng(3)
    shrink = 1.0 - 16.0 * float(np.finfo(np.float64).eps)
    for i in range(300):
        m = int(rng.integers(1, 5))
        n = int(rng.integers(1, 14))
        h = rng.uniform(0.1, 2.0, m)
        s = rng.uniform(0.0, 3.0, m) * (i % 3 > 0)  # a third from empty trains
        k = fill_levels(s.tolist(), h.tolist(), n, shrink)
        ref = fill_class_torch(
            torch.from_numpy(s)[None],
            torch.from_numpy(h)[None],
            torch.tensor([float(n)], dtype=torch.float64),
        )
        assert k == ref[0].long().tolist() and sum(k) == n
        best = max(
            min(sj + c * x for sj, c, x in zip(s, cs, h))
            for cs in itertools.product(range(n + 1), repeat=m)
            if sum(cs) == n
        )
        assert min(sj + c * x for sj, c, x in zip(s, k, h)) == pytest.approx(best, rel=1e-12)


def _count_fallbacks(monkeypatch) -> list:
    """Record every slot the numpy executor hands to the torch slot."""
    calls: list = []
    torch_slot = single.slot_rates

    def counting(*args, **kw):
        calls.append(1)
        return torch_slot(*args, **kw)

    monkeypatch.setattr(single, "slot_rates", counting)
    return calls


@pytest.mark.parametrize("n_uav", [2, 3, 4])
@pytest.mark.parametrize("model", ["additive", "coherent"])
def test_multi_uav_slot_equals_torch_slot(n_uav, model, monkeypatch):
    """Random states with several UAVs in the band. On the kernels' own weights the numpy
    assignment is torch's ``fast`` exactly (train_of; served to float rounding). Against the
    torch slot (marl_irs.sim.slot.slot_rates, its own channel): the same train_of and rates to
    float rounding wherever the elements per (UAV, train) agree: everywhere in float64, all
    but at most one of 40 states in float32, where the two channels' weights (4e-7 apart)
    send the trades' local search another way at a near-tie; the numpy path takes most
    states (the rest, e.g. a UAV right above a train, go to the torch slot)."""
    calls = _count_fallbacks(monkeypatch)
    g = torch.Generator().manual_seed(11 + n_uav)
    for dtype, rtol in ((torch.float64, 1e-9), (torch.float32, 2e-5)):
        # the numpy kernels add UAVs in phase (inter_uav=incoherent takes the torch slot)
        cfg = build_config(n_uav=n_uav, n_train=2 * n_uav, rate_model=model, inter_uav="coherent")
        ex = Simulator(cfg, 1, seed=0, dtype=dtype, executor="numpy").single
        assert ex.numpy_slot
        calls.clear()
        n, differ = 40, 0
        for bs, uav, tr in _geometry(g, n, n_uav, cfg.n_train, dtype):
            uav[:, 2] = uav[:, 2].clamp(cfg.uav.l_min_m, cfg.uav.l_max_m)
            wt = ex.weights_t(bs.numpy(), uav.numpy(), tr.numpy())
            own = ex.assign_classes(wt)
            if own is not None:
                a = solve(torch.from_numpy(np.ascontiguousarray(wt.T)), "fast")
                np.testing.assert_array_equal(own[0], a.train_of.numpy())
                np.testing.assert_allclose(own[1], a.served.numpy(), rtol=rtol)
            got, t_got = ex.slot_rates(bs.numpy(), uav.numpy(), tr.numpy(), None)
            ref, t_ref = slot_rates(cfg, bs[None], uav[None], tr[None])
            ref, t_ref = ref[0].numpy(), t_ref[0].numpy()
            assert t_got.dtype == np.int64 and got.dtype == ref.dtype
            per = [
                np.bincount(t.reshape(n_uav, -1)[i], minlength=cfg.n_train)
                for t in (t_got, t_ref)
                for i in range(n_uav)
            ]
            if all(np.array_equal(x, y) for x, y in zip(per[:n_uav], per[n_uav:])):
                np.testing.assert_array_equal(t_got, t_ref)
                np.testing.assert_allclose(got, ref, rtol=rtol, atol=0)
            else:  # a near-tie of the trades under the channels' float rounding
                differ += 1
        assert differ <= (0 if dtype == torch.float64 else 1)
        assert len(calls) <= n // 4, f"{len(calls)} of {n} slots went to the torch slot"


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_two_uav_episode_numpy_equals_torch(dtype, monkeypatch):
    """A 2-UAV episode (default scenario, random actions): the numpy executor computes every
    slot itself and gives the torch executor's assignment (elements per UAV and train) and
    rates, rewards and observations to float rounding."""
    calls = _count_fallbacks(monkeypatch)
    cfg = build_config(n_uav=2, horizon=60)
    a = Simulator(cfg, 1, seed=3, dtype=dtype, executor="torch")
    b = Simulator(cfg, 1, seed=3, dtype=dtype, executor="numpy")
    g = torch.Generator().manual_seed(2)
    for _ in range(60):
        act = torch.rand(1, 2, 3, generator=g) * 2 - 1
        oa, ob = a.step(act), b.step(act)
        np.testing.assert_array_equal(b.elements_per_train_np(), a.elements_per_train_np())
        assert torch.equal(ob.train_of, oa.train_of)
        torch.testing.assert_close(ob.rates_bps, oa.rates_bps, rtol=2e-5, atol=0)
        torch.testing.assert_close(ob.reward, oa.reward, rtol=2e-5, atol=1e-9)
        torch.testing.assert_close(ob.obs, oa.obs, rtol=1e-4, atol=1e-5)
        assert torch.equal(ob.terminated, oa.terminated) and torch.equal(ob.truncated, oa.truncated)
    assert len(calls) <= 3, f"{len(calls)} of 60 slots went to the torch slot"


@pytest.mark.parametrize("dt", [np.float32, np.float64])
def test_uav_classes_kernel_equals_numpy_formula(dt):
    """The compiled one-class-per-UAV fast assignment (uav_classes_one) gives, on random
    several-UAV states, what the numpy formula gives: class means as float64 sums in element
    order, class_counts_np, blocks, served summed in float64; None where a UAV's elements are
    not one class or two UAVs' elements are one."""
    from marl_irs.assignment.class_sums import uav_classes_one

    g = torch.Generator().manual_seed(21)
    checked = 0
    for n_uav in (2, 3, 4):
        cfg = build_config(n_uav=n_uav, n_train=2 * n_uav)
        ex = _executor(cfg)
        for bs, uav, tr in _geometry(g, 30, n_uav, cfg.n_train, torch.float64):
            wt = ex.weights_t(bs.numpy(), uav.numpy(), tr.numpy()).astype(dt)
            got = uav_classes_one(wt, n_uav, 0.05)
            m, un = wt.shape
            w3 = wt.reshape(m, n_uav, -1)
            hi, lo = w3.max(2), w3.min(2)
            e0, e1 = w3[:, :-1, -1], w3[:, 1:, 0]
            clean = (hi <= lo * dt(1.05)).all() and (
                np.abs(e1 - e0) > dt(0.05) * np.maximum(e1, e0)
            ).any(0).all()
            assert (got is not None) == bool(clean)
            if got is None:
                continue
            size = np.full(n_uav, un // n_uav)
            h = np.maximum((w3.astype(np.float64).sum(2) / size).T.astype(dt), np.finfo(dt).tiny)
            kk = class_counts_np(h, size)
            t = np.repeat(np.tile(np.arange(m), n_uav), kk.reshape(-1))
            served = np.bincount(t, weights=wt[t, np.arange(un)], minlength=m).astype(dt)
            np.testing.assert_array_equal(got[0], t)
            np.testing.assert_array_equal(got[1], served)
            checked += 1
    assert checked >= 30


def test_count_violations_numpy_equals_torch_distances():
    """count_violations on CPU tensors (numpy on their views) counts the pairs that torch's
    pairwise_distance puts below dmin, also exactly at dmin and for one UAV."""
    from marl_irs.geometry import pairwise_distance
    from marl_irs.sim.rules import count_violations

    g = torch.Generator().manual_seed(0)
    for dt in (torch.float32, torch.float64):
        for u in (1, 2, 3, 8):
            x = torch.rand(500, u, 3, generator=g, dtype=dt) * 40
            x[::7, -1] = x[::7, 0] + torch.tensor([20.0, 0, 0], dtype=dt)  # at the threshold
            ref = (pairwise_distance(x) < 20.0).sum((-1, -2)) // 2
            got = count_violations(x, 20.0)
            assert got.dtype == torch.long and torch.equal(got, ref)
            assert int(ref.max()) >= (1 if u > 1 else 0)
