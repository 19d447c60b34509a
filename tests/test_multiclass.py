"""Several classes of alike elements (several UAV-IRSs): the exact method against brute force,
the class model's bound, the multi-UAV product-form slot against the per-element path, the
deterministic work limit and its errors."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch

from marl_irs import assignment as A
from marl_irs.assignment.classes import fast_factored
from marl_irs.assignment.counts_np import class_counts_np
from marl_irs.assignment.multiclass import (
    class_bound_cpsat,
    class_lp_bound,
    class_segments,
    element_dual_bound,
    realize_class_counts,
    subclass_prices,
    subclass_start,
    subclasses,
)
from marl_irs.channel import additive_weight_factors, element_weights, served_weight
from marl_irs.envs import build_config
from marl_irs.sim import Simulator, channel_weights
from marl_irs.sim.slot import fast_product_slot
from tests.brute_force import eq9_optimum


def class_instance(rng, sizes, m, spread):
    """Classes of ``sizes`` elements: a class vector (across classes up to 30x apart) times
    ``1 + spread * U(-1, 1)`` per element and train."""
    rows = []
    for c in sizes:
        base = rng.uniform(0.03, 1.0, m) * rng.uniform(0.1, 1.0)
        rows.append(base * (1.0 + spread * rng.uniform(-1, 1, (c, m))))
    return np.concatenate(rows)


CASES = [((2, 3), 2), ((3, 2, 4), 2), ((2, 2, 2), 3), ((4, 3), 3), ((3, 3, 3), 2)]


@pytest.mark.parametrize("spread", [1e-3, 0.3])
@pytest.mark.parametrize("sizes,m", CASES)
def test_exact_equals_brute_force_on_classes(sizes, m, spread):
    """Near-identical (1e-3) and widely spread (30 %) classes: exact = brute force, proven;
    fast <= exact <= its bound; fast's bound >= the optimum; float32 and batches too."""
    rng = np.random.default_rng(hash((sizes, m, spread)) % 2**32)
    for _ in range(3):
        w = class_instance(rng, sizes, m, spread)
        opt = eq9_optimum(w)
        ex = A.solve(w, rel_gap=0.0)
        assert ex.optimal and ex.objective == pytest.approx(opt, rel=1e-9)
        assert ex.bound >= opt * (1 - 1e-12)
        fa = A.solve(w, "fast")
        assert fa.objective <= opt * (1 + 1e-12) and fa.bound >= opt * (1 - 1e-12)
        f32 = A.solve(torch.from_numpy(w).float(), "fast")
        assert float(f32.objective) <= opt * (1 + 1e-5) and float(f32.bound) >= opt * (1 - 1e-5)
        batch = A.solve(torch.from_numpy(np.stack([w, w[::-1].copy()])), rel_gap=0.0)
        assert bool(batch.optimal.all())
        assert float(batch.objective[0]) == pytest.approx(opt, rel=1e-9)
        assert float(batch.objective[1]) == pytest.approx(eq9_optimum(w[::-1]), rel=1e-9)


@pytest.mark.parametrize("sizes,m", CASES)
def test_class_model_bound_is_valid(sizes, m):
    """The class-count model's bound (tangents of the sorted class weights at any warm-start
    counts) is never below the brute-force optimum, also with spread classes."""
    rng = np.random.default_rng(7 + len(sizes) * m)
    for spread in (1e-3, 0.3):
        w = class_instance(rng, sizes, m, spread)
        opt = eq9_optimum(w)
        starts = np.concatenate([[0], np.cumsum(sizes)])
        for _ in range(3):
            k0 = np.stack([rng.multinomial(c, np.ones(m) / m) for c in sizes])
            bound, counts, status = class_bound_cpsat(
                w, starts, k0, opt, w.sum(0).min(), 0.0, 5.0, np.inf, 0
            )
            assert status == "OPTIMAL"
            assert bound >= opt * (1 - 1e-12)
            assert (counts.sum(1) == np.array(sizes)).all()
            # its LP relaxation's dual bound too (no search; also priced element by element,
            # which can fall below the class model's, never below the optimum)
            ub = w.sum(0).min()
            assert class_lp_bound(w, starts, k0, ub) >= opt * (1 - 1e-12)
        for depth in (0, 1, 2):  # the element LP at sub-class prices, and at random prices
            lam = subclass_prices(w, starts, ub, depth)
            assert lam.min() >= 0 and lam.sum() == pytest.approx(1.0)
            assert element_dual_bound(w, lam, ub) >= opt * (1 - 1e-12)
        assert element_dual_bound(w, rng.random(m), opt) >= opt * (1 - 1e-12)


def element_lp_optimum(w: np.ndarray) -> float:
    """The LP relaxation of eq. 9 element by element, by GLOP."""
    from ortools.linear_solver import pywraplp

    n, m = w.shape
    lp = pywraplp.Solver.CreateSolver("GLOP")
    x = [[lp.NumVar(0, 1, "") for _ in range(m)] for _ in range(n)]
    z = lp.NumVar(0, lp.infinity(), "z")
    for i in range(n):
        lp.Add(sum(x[i]) == 1)
    for j in range(m):
        lp.Add(sum(float(w[i, j]) * x[i][j] for i in range(n)) >= z)
    lp.Maximize(z)
    assert lp.Solve() == pywraplp.Solver.OPTIMAL
    return z.solution_value()


def test_subclass_prices_approach_the_element_lp():
    """Widely spread classes: the element LP bound at the class means' prices is above the
    element LP's optimum (GLOP), sub-classes bring it down to within 0.2 % of it (from 1.1 %),
    and the class model's own bound (CP-SAT, integer), which lets trains share a class's best
    elements, stays above 1 %."""
    rng = np.random.default_rng(3)
    sizes, m = (60, 60, 60), 4
    w = class_instance(rng, sizes, m, 0.3)
    starts = np.concatenate([[0], np.cumsum(sizes)])
    ub = w.sum(0).min()
    lp = element_lp_optimum(w)
    b = [element_dual_bound(w, subclass_prices(w, starts, ub, d), ub) for d in (0, 2, 4)]
    assert all(v >= lp * (1 - 1e-9) for v in b)
    assert b[2] <= lp * (1 + 2e-3) < b[0]
    k0 = np.stack([rng.multinomial(c, np.ones(m) / m) for c in sizes])
    cls, _, status = class_bound_cpsat(w, starts, k0, lp * 0.9, ub, 0.0, 5.0, np.inf, 0)
    assert status == "OPTIMAL" and cls > lp * 1.01, (cls / lp, b[2] / lp)


def test_subclass_start_gives_each_subclass_its_counts():
    """Sub-classes partition every class into ``2**depth`` parts of alike elements; the start
    gives each part exactly the ``fast`` class counts of the parts' means; at depth 0 it is
    the class counts' realisation (the warm start)."""
    rng = np.random.default_rng(5)
    sizes, m = (40, 24, 33), 4
    w = class_instance(rng, sizes, m, 0.3)
    starts = np.concatenate([[0], np.cumsum(sizes)])
    ub = float(w.sum(0).min())
    hmean = np.add.reduceat(w, starts[:-1], axis=0) / np.array(sizes)[:, None]
    k = class_counts_np(hmean, np.array(sizes))
    assert np.array_equal(subclass_start(w, starts, ub, 0), realize_class_counts(w, starts, k))
    for depth in (1, 2):
        parts = subclasses(w, starts, ub, depth)
        assert len(parts) == 3 * 2**depth
        idx = np.sort(np.concatenate(parts))
        assert np.array_equal(idx, np.arange(w.shape[0]))  # a partition
        cls = np.searchsorted(starts, [p[0] for p in parts], side="right") - 1
        assert all(((p >= starts[c]) & (p < starts[c + 1])).all() for p, c in zip(parts, cls))
        t = subclass_start(w, starts, ub, depth)
        kk = class_counts_np(
            np.stack([w[p].mean(0) for p in parts]), np.array([p.size for p in parts])
        )
        got = np.stack([np.bincount(t[p], minlength=m) for p in parts])
        assert np.array_equal(got, kk)


def test_class_segments_follow_the_uavs():
    """Elements of 3 UAVs (paper channel): 3 classes at the UAV boundaries."""
    bs = torch.tensor([550.0, 350.0, 0.0], dtype=torch.float64)
    uavs = torch.tensor([[200.0, 300, 100], [600, 500, 200], [900, 100, 300]], dtype=torch.float64)
    trains = torch.tensor([[0.0, 0, 0], [800, -10, 0], [1500, 0, 0]], dtype=torch.float64)
    wt = element_weights(bs, uavs, trains).numpy()
    assert class_segments(wt).tolist() == [0, 100, 200, 300]


def test_exact_is_deterministic_and_certifies_several_uavs():
    """Paper-like weights of 2 and 4 UAVs: exact (rel_gap 1e-3, no wall-clock limit) certifies
    and gives the same assignment on a second call."""
    cfg = build_config(n_uav=4, n_train=8)
    sim = Simulator(cfg, 3, seed=3, executor="torch")
    g = torch.Generator().manual_seed(3)
    for _ in range(2):
        sim.step(torch.rand(3, 4, 3, generator=g) * 2 - 1)
    tpos, _ = sim.train_kinematics()
    w = channel_weights(cfg, sim.bs, sim.uav, tpos).double()
    a = A.solve(w, rel_gap=1e-3)
    b = A.solve(w, rel_gap=1e-3)
    assert torch.equal(a.train_of, b.train_of) and torch.equal(a.objective, b.objective)
    assert bool((a.gap <= 1e-3).all()), a.gap
    served = served_weight(w, a.train_of)
    assert torch.allclose(served.amin(-1), a.objective, rtol=1e-12)
    fast = A.solve(w, "fast")
    assert bool((fast.objective <= a.bound * (1 + 1e-12)).all())


def test_work_limit_errors_and_warning():
    w = np.random.default_rng(0).random((12, 3))
    for bad in (0.0, -1.0, float("nan"), True, "5"):
        with pytest.raises(ValueError, match="work_limit"):
            A.solve(w, work_limit=bad)
    # random weights at a tiny budget: not proven, one warning counting the instances
    wr = np.random.default_rng(1).random((2, 60, 6))
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        r = A.solve(wr, rel_gap=0.0, work_limit=1e-4)
    nots = [x for x in rec if issubclass(x.category, A.AssignmentNotProvenWarning)]
    if not bool(np.all(r.optimal)):
        assert len(nots) == 1
        assert nots[0].message.n_uncertified == int((~np.asarray(r.optimal)).sum())
        assert r.status in ("work_limit", "incomplete")


@pytest.mark.parametrize("n_uav,n_train", [(2, 4), (3, 5)])
def test_multi_uav_product_form_slot_agrees(n_uav, n_train):
    """The N-UAV fast slot from the product form (no [B, U*N, M] weights) against
    solve(channel_weights(...), "fast"): the same min rate to float rounding on nearly every
    instance (the class means are rounded differently, so a trade can tie-break otherwise),
    and its served rates are those of its own assignment everywhere."""
    cfg = build_config(n_uav=n_uav, n_train=n_train)
    b = 256
    sim = Simulator(cfg, b, seed=5, executor="torch")
    g = torch.Generator().manual_seed(5)
    for _ in range(3):
        sim.step(torch.rand(b, n_uav, 3, generator=g) * 2 - 1)
    tpos, _ = sim.train_kinematics()
    out = fast_product_slot(cfg, sim.bs, sim.uav, tpos)
    assert out is not None
    rates, train_of, counts = out
    w = channel_weights(cfg, sim.bs, sim.uav, tpos)
    ref = A.solve(w, "fast")
    own = served_weight(w.double(), train_of)
    assert torch.allclose(rates.double(), own, rtol=1e-5)
    assert counts.shape == (b, n_uav, n_train) and bool((counts.sum(-1) == 100).all())
    close = ((rates.amin(-1) / ref.objective) - 1).abs() <= 1e-5
    assert float(close.double().mean()) >= 0.97


@pytest.mark.parametrize("n_uav,n_train", [(2, 4), (3, 5), (4, 8)])
def test_multi_uav_product_form_kernels_equal_torch_ops(n_uav, n_train):
    """The several-UAV product-form slot on the CPU (compiled element sums) against the torch
    ops that other devices run, on the same factors: the same class counts, train_of and
    one-class flags, the served weights to float rounding (float32: in float64 the product form
    does not apply at the paper's power)."""
    dtype = torch.float32
    cfg = build_config(n_uav=n_uav, n_train=n_train)
    b = 96
    sim = Simulator(cfg, b, seed=6, dtype=dtype, executor="torch")
    g = torch.Generator().manual_seed(6)
    for _ in range(2):
        sim.step(torch.rand(b, n_uav, 3, generator=g, dtype=dtype) * 2 - 1)
    tpos, _ = sim.train_kinematics()
    f = additive_weight_factors(sim.bs, sim.uav, tpos, cfg.channel)
    assert f is not None
    t_k, s_k, k_k, one_k = fast_factored(f, n_uav)
    f = additive_weight_factors(sim.bs, sim.uav, tpos, cfg.channel)  # x is a scratch buffer
    t_t, s_t, k_t, one_t = fast_factored(f, n_uav, compiled=False)
    assert torch.equal(k_k, k_t) and torch.equal(t_k, t_t) and torch.equal(one_k, one_t)
    assert s_k.dtype == s_t.dtype == dtype
    torch.testing.assert_close(s_k, s_t, rtol=2e-6, atol=0)
    w = channel_weights(cfg, sim.bs, sim.uav, tpos).double()
    torch.testing.assert_close(s_k.double(), served_weight(w, t_k), rtol=2e-6, atol=0)


def test_realize_class_counts_by_hand_and_its_counts_on_random_classes():
    """By hand: one class of 3 elements, train 0 takes 1 and train 1 takes 2. Relative to the
    class means (4/3 each) the scores are 0, +-0.375: train 0 (fewer) picks first, element 1;
    identical elements go in index order. On random classes every train gets its counts."""
    w = np.array([[1.0, 1.0], [2.0, 1.0], [1.0, 2.0]])
    assert realize_class_counts(w, np.array([0, 3]), np.array([[1, 2]])).tolist() == [1, 0, 1]
    t = realize_class_counts(np.ones((4, 2)), np.array([0, 4]), np.array([[1, 3]]))
    assert t.tolist() == [0, 1, 1, 1]
    rng = np.random.default_rng(5)
    for _ in range(40):
        g, m = int(rng.integers(1, 5)), int(rng.integers(1, 6))
        sizes = rng.integers(1, 30, g)
        starts = np.concatenate([[0], np.cumsum(sizes)])
        kk = np.stack([np.bincount(rng.integers(0, m, s), minlength=m) for s in sizes])
        t = realize_class_counts(rng.random((int(starts[-1]), m)), starts, kk)
        cls = np.repeat(np.arange(g), sizes)
        got = np.zeros((g, m), dtype=np.int64)
        np.add.at(got, (cls, t), 1)
        assert np.array_equal(got, kk)
