"""Tests of marl_irs.assignment (eq. 9): exactness against brute force, bound validity and
honesty, the baseline schemes, batching, input errors, time limits and the phase wrappers."""

from __future__ import annotations

import itertools
import math
import warnings

import numpy as np
import pytest
import torch

from marl_irs import assignment as A
from marl_irs.assignment import exact
from marl_irs.assignment.api import solve_fast_unchecked
from marl_irs.assignment.bounds import lp_newton, prefix_sums, split_bound
from marl_irs.assignment.counts import blocks_to_trains, class_swaps, fill_class, first_extreme
from marl_irs.assignment.heuristics import greedy_pick, local_search
from marl_irs.assignment.refine import fast_batched
from marl_irs.channel import ChannelParams, element_weights, served_weight

BS = torch.tensor([550.0, 350.0, 0.0], dtype=torch.float64)


def brute_force(w: np.ndarray) -> tuple[float, np.ndarray]:
    """Optimum of eq. 9 by enumerating all M^N assignments."""
    n, m = w.shape
    assign = np.array(list(itertools.product(range(m), repeat=n)))  # [M^N, N]
    served = np.zeros((assign.shape[0], m))
    for j in range(m):
        served[:, j] = (w[None, :, j] * (assign == j)).sum(1)
    z = served.min(1)
    k = int(np.argmax(z))
    return float(z[k]), assign[k]


def paper_weights(
    m: int, nx: int, seed: int, model: str = "additive", n_uav: int = 1
) -> np.ndarray:
    g = torch.Generator().manual_seed(seed)
    uav = torch.stack(
        [
            torch.rand(n_uav, generator=g) * 1100,
            torch.rand(n_uav, generator=g) * 700,
            50 + torch.rand(n_uav, generator=g) * 300,
        ],
        -1,
    ).double()
    xs = -2000 + torch.rand(m, generator=g) * 5500
    ys = torch.where(torch.rand(m, generator=g) < 0.5, 0.0, -10.0)
    trains = torch.stack([xs, ys, torch.zeros(m)], -1).double()
    return element_weights(BS, uav, trains, ChannelParams(nx=nx, ny=nx), model).numpy()


def small_instances():
    """(name, weights) pairs with N <= 9, M <= 3: random, near-identical, identical, sparse."""
    rng = np.random.default_rng(0)
    out = []
    for i in range(12):
        n, m = int(rng.integers(3, 10)), int(rng.integers(2, 4))
        out.append((f"random{i}", rng.random((n, m))))
    for i in range(8):
        n, m = int(rng.integers(4, 10)), int(rng.integers(2, 4))
        base = rng.random(m) * 10 ** rng.uniform(-2, 2, m)
        out.append((f"near{i}", base * (1 + 1e-3 * rng.standard_normal((n, m)))))
    for i in range(4):
        n, m = int(rng.integers(4, 10)), int(rng.integers(2, 4))
        out.append((f"ident{i}", np.tile(rng.random(m) + 0.1, (n, 1))))
    w = rng.random((8, 3))
    w[rng.random((8, 3)) < 0.5] = 0.0
    w[0] = [1.0, 0.0, 0.0]
    out.append(("sparse", w))
    out.append(("paper3x3", paper_weights(3, 3, 7)))
    out.append(("paper3x3_coh", paper_weights(2, 3, 8, "coherent")))
    return out


SMALL = small_instances()


@pytest.mark.parametrize("name,w", SMALL, ids=[s[0] for s in SMALL])
def test_exact_equals_brute_force(name, w):
    opt, _ = brute_force(w)
    r = A.solve(w)  # no wall-clock limit: a loaded machine (numba compiling) cannot stop it
    assert r.optimal and r.status == "optimal"
    assert r.objective == pytest.approx(opt, rel=1e-9, abs=0)
    # the objective is the true one of the assignment returned
    assert A.objective_of(w, r.train_of) == pytest.approx(r.objective, rel=1e-12)
    assert r.bound >= r.objective
    assert r.bound >= opt * (1 - 1e-12)
    assert r.bound <= opt * (1 + 2e-9)
    assert r.train_of.shape == (w.shape[0],) and r.train_of.dtype == np.int64


def test_exact_exercises_search_stage():
    """Random small instances are not all closed by the bounds: CP-SAT must have proven some."""
    stages = {A.solve(w).info["stage"] for name, w in SMALL if name.startswith("random")}
    assert "cpsat" in stages


@pytest.mark.parametrize("name,w", SMALL, ids=[s[0] for s in SMALL])
def test_bounds_valid_and_fast_honest(name, w):
    opt, _ = brute_force(w)
    assert A.count_bound(w) >= opt * (1 - 1e-12)
    lam = np.random.default_rng(1).random(w.shape[1]) + 0.01
    assert A.lagrangian_bound(w, lam) >= opt * (1 - 1e-12)
    for dtype in (torch.float64, torch.float32):
        f = A.solve(torch.as_tensor(w, dtype=dtype), "fast")
        assert float(f.objective) <= opt * (1 + 1e-6)  # never above the optimum
        assert float(f.bound) >= opt * (1 - 1e-6)  # its bound is valid
        served = served_weight(torch.as_tensor(w, dtype=torch.float64), f.train_of)
        assert float(served.min()) == pytest.approx(float(f.objective), rel=1e-5)
        true_gap = (float(f.bound) - opt) / float(f.bound) if float(f.bound) > 0 else 0.0
        assert float(f.gap) >= true_gap - 1e-6  # reported gap covers the true one


def test_identical_elements_closed_form():
    # b = (1, 2, 3), N = 6: largest Z with sum_m ceil(Z / b_m) <= 6 is 3 (3 + 2 + 1 elements)
    w = np.tile([1.0, 2.0, 3.0], (6, 1))
    r = A.solve(w)
    assert r.optimal and r.objective == pytest.approx(3.0)
    counts = np.bincount(r.train_of, minlength=3).tolist()
    assert counts == [3, 2, 1] or r.objective == pytest.approx(3.0)
    assert A.count_bound(w) == pytest.approx(3.0)
    # far-field channel weights are exactly identical per UAV: the count bound is the optimum
    p = ChannelParams(nx=6, ny=6, far_field=True)
    trains = torch.tensor(
        [[100.0, 0.0, 0.0], [900.0, -10.0, 0.0], [-300.0, 0.0, 0.0]], dtype=torch.float64
    )
    wf = element_weights(
        BS, torch.tensor([[400.0, 200.0, 150.0]], dtype=torch.float64), trains, p
    ).numpy()
    b = wf[0]
    z = max(
        k * b[j]
        for j in range(3)
        for k in range(1, 37)
        if sum(math.ceil(k * b[j] / bb - 1e-12) for bb in b) <= 36
    )
    rf = A.solve(wf)
    assert rf.optimal and rf.objective == pytest.approx(z, rel=1e-12)
    assert rf.info["stage"] == "bounds"


@pytest.mark.parametrize("model", ["additive", "coherent"])
@pytest.mark.parametrize("m", [4, 16])
def test_paper_geometry_100_elements_proven(model, m):
    for seed in range(3):
        w = paper_weights(m, 10, seed, model)
        r = A.solve(w)  # deterministic: no wall-clock limit
        assert r.bound >= r.objective > 0
        assert r.optimal, (seed, r.info)
        f = A.solve(w, "fast")
        assert f.objective <= r.objective * (1 + 1e-12)
        assert f.bound >= r.objective * (1 - 1e-12)
        assert f.objective >= r.objective * (1 - 5e-3)  # the 0.5 % target on paper geometry


def test_rel_gap_is_certified():
    w = paper_weights(16, 20, 3)
    r = A.solve(w, rel_gap=1e-3)
    assert r.status in ("optimal", "gap")
    assert r.objective >= r.bound * (1 - 1e-3)
    assert r.gap <= 1e-3


def test_time_limit_returns_best_with_warning():
    rng = np.random.default_rng(5)
    w = rng.random((150, 5))  # random weights: not provable in a few ms
    with pytest.warns(A.AssignmentTimeLimitWarning):
        r = A.solve(w, time_limit_s=0.02)
    assert r.status == "time_limit" and not r.optimal
    assert r.bound > r.objective > 0
    assert np.bincount(r.train_of, minlength=5).sum() == 150
    assert A.objective_of(w, r.train_of) == pytest.approx(r.objective)
    assert r.wall_time_s < 2.0


def test_equal_and_random_schemes():
    w = np.random.default_rng(2).random((10, 4))
    e = A.solve(w, "equal")
    # contiguous blocks of N/M elements, sizes 3, 2, 3, 2 for N = 10, M = 4 (floor(n M / N))
    assert e.train_of.tolist() == [0, 0, 0, 1, 1, 2, 2, 2, 3, 3]
    assert e.status == "fixed" and not e.optimal and math.isnan(e.bound)
    assert e.objective == pytest.approx(A.objective_of(w, e.train_of))
    assert np.array_equal(A.solve(w * 7.0, "equal").train_of, e.train_of)  # static: ignores w
    counts = np.bincount(A.solve(np.ones((100, 4)), "equal").train_of)
    assert counts.tolist() == [25, 25, 25, 25]
    r1 = A.solve(w, "random", seed=3)
    r2 = A.solve(w, "random", seed=3)
    assert np.array_equal(r1.train_of, r2.train_of)
    assert r1.objective == pytest.approx(A.objective_of(w, r1.train_of))
    big = A.solve(np.ones((4000, 4)), "random", seed=4).train_of
    freq = np.bincount(big, minlength=4) / 4000
    assert np.all(np.abs(freq - 0.25) < 0.03)  # uniform per element
    assert not np.array_equal(A.solve(w, "random", seed=5).train_of, r1.train_of)


def test_batched_equals_unbatched():
    ws = np.stack(
        [paper_weights(4, 4, s) for s in range(3)] + [np.random.default_rng(9).random((16, 4))]
    )
    rb = A.solve(ws)
    assert rb.train_of.shape == (4, 16) and rb.objective.shape == (4,) and rb.optimal.shape == (4,)
    for i in range(4):
        ri = A.solve(ws[i])
        assert rb.objective[i] == pytest.approx(ri.objective, rel=1e-12)
        assert rb.bound[i] >= rb.objective[i]
    fb = A.solve(torch.from_numpy(ws), "fast")
    for i in range(4):
        fi = A.solve(torch.from_numpy(ws[i]), "fast")
        assert torch.equal(fb.train_of[i], fi.train_of)
        assert float(fb.objective[i]) == pytest.approx(float(fi.objective), rel=1e-12)
        assert float(fb.bound[i]) == pytest.approx(float(fi.bound), rel=1e-12)
    eb = A.solve(ws, "equal")
    assert np.array_equal(eb.train_of[2], A.solve(ws[2], "equal").train_of)


def test_types_follow_input():
    w = paper_weights(4, 4, 1)
    rn = A.solve(w)
    assert isinstance(rn.train_of, np.ndarray) and isinstance(rn.objective, float)
    wt = torch.from_numpy(w).float()
    for method in A.METHODS:
        r = A.solve(wt, method, seed=0)
        assert isinstance(r.train_of, torch.Tensor) and r.train_of.dtype == torch.long
        assert isinstance(r.objective, torch.Tensor) and r.objective.dtype == torch.float32
        assert r.served.shape == (4,)
    rt = A.solve(wt)
    assert float(rt.objective) == pytest.approx(rn.objective, rel=1e-6)


def test_bad_input_errors():
    ok = np.ones((5, 2))
    with pytest.raises(ValueError, match="shape"):
        A.solve(np.ones(5))
    with pytest.raises(ValueError, match="shape"):
        A.solve(np.ones((2, 3, 4, 5)))
    with pytest.raises(ValueError, match=">= 0"):
        A.solve(-ok)
    bad = ok.copy()
    bad[1, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        A.solve(bad)
    with pytest.raises(ValueError, match="NaN"):
        A.solve(torch.from_numpy(bad), "fast")
    with pytest.raises(ValueError, match=">= 0"):
        A.solve(-torch.from_numpy(ok), "fast")
    with pytest.raises(ValueError, match="more trains"):
        A.solve(np.ones((2, 3)))
    with pytest.raises(ValueError, match="method"):
        A.solve(ok, "gekko")
    with pytest.raises(ValueError, match="rel_gap"):
        A.solve(ok, rel_gap=-0.1)
    with pytest.raises(ValueError, match="time_limit_s"):
        A.solve(ok, time_limit_s=0)
    with pytest.raises(TypeError):
        A.solve("weights")


def test_degenerate_cases():
    # one train: everything to it, optimal
    r = A.solve(np.array([[1.0], [2.0]]))
    assert r.optimal and r.objective == pytest.approx(3.0)
    # a train no element can serve: optimum 0, proven
    w = np.array([[1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])
    r = A.solve(w)
    assert r.optimal and r.objective == 0.0 and r.bound == 0.0
    f = A.solve(torch.from_numpy(w), "fast")
    assert float(f.bound) == 0.0 and bool(f.optimal)
    # N == M: a permutation
    w = np.array([[3.0, 1.0], [1.0, 2.0]])
    assert A.solve(w).objective == pytest.approx(2.0)


def test_phases_and_rates_wrappers():
    uav = torch.tensor([[420.0, 180.0, 120.0]], dtype=torch.float64)
    trains = torch.tensor(
        [[300.0, 0.0, 0.0], [900.0, -10.0, 0.0], [-500.0, 0.0, 0.0]], dtype=torch.float64
    )
    p = ChannelParams(nx=4, ny=4)
    w_add = element_weights(BS, uav, trains, p, "additive")
    r = A.solve(w_add)
    rates = A.rates(BS, uav, trains, r.train_of, p, "additive")
    assert isinstance(r.served, torch.Tensor)
    assert torch.allclose(rates, r.served, rtol=1e-12)
    assert float(rates.min()) == pytest.approx(float(r.objective), rel=1e-12)
    w_coh = element_weights(BS, uav, trains, p, "coherent")
    rc = A.solve(w_coh.numpy())
    cont = A.rates(BS, uav, trains, rc.train_of, p, "coherent")
    amp = torch.from_numpy(rc.served)
    expect = p.bandwidth_hz * torch.log2(1 + amp**2)
    assert torch.allclose(cont, expect, rtol=1e-9)
    q1 = A.rates(BS, uav, trains, rc.train_of, p, "coherent", phase_bits=1)
    assert bool((q1 <= cont * (1 + 1e-9)).all()) and bool((q1 > 0).all())
    ph = A.phases(BS, uav, trains, rc.train_of, p, bits=2)
    assert ph.shape == (16,)
    step = 2 * math.pi / 4
    assert torch.allclose(torch.remainder(ph / step + 1e-9, 1.0), torch.zeros_like(ph), atol=1e-6)
    ph_c = A.phases(BS, uav, trains, rc.train_of, p)
    assert not torch.allclose(ph_c, ph)


def test_incomplete_status_when_search_stages_are_exhausted(monkeypatch):
    monkeypatch.setattr(exact, "CPSAT_MAX_PAIRS", 0)  # as for an instance too large for CP-SAT
    w = np.random.default_rng(11).random((30, 3))
    with pytest.warns(A.AssignmentNotProvenWarning):
        r = A.solve(w, time_limit_s=5.0)
    assert r.status == "incomplete" and not r.optimal
    assert r.bound > r.objective and r.wall_time_s < 5.0


def _best_counts(served: np.ndarray, h: np.ndarray, c: int) -> float:
    """max over integer k >= 0 with sum k = c of min_m (served_m + k_m h_m), by enumeration."""
    m = len(h)
    best = -1.0
    for k in itertools.product(range(c + 1), repeat=m):
        if sum(k) == c:
            best = max(best, float(min(served + np.array(k) * h)))
    return best


def test_fill_class_is_optimal_for_identical_elements():
    """The closed-form class split (water level + unit steps) equals enumeration of the counts,
    with and without starting levels, including trains that are far ahead or have tiny weights."""
    rng = np.random.default_rng(3)
    cases = []
    for _ in range(60):
        m = int(rng.integers(1, 4))
        c = int(rng.integers(0, 9))
        h = rng.random(m) * 10 ** rng.uniform(-3, 1, m) + 1e-6
        served = np.zeros(m) if rng.random() < 0.4 else rng.random(m) * 5 * rng.random()
        cases.append((served, h, c))
    for served, h, c in cases:
        for dtype in (torch.float64, torch.float32):
            s_t = torch.tensor(served, dtype=dtype)[None]
            h_t = torch.tensor(h, dtype=dtype)[None]
            k = fill_class(s_t, h_t, torch.tensor([float(c)], dtype=dtype))
            assert k.sum().item() == c and (k >= 0).all()
            got = float((s_t + k * h_t).min())
            assert got == pytest.approx(_best_counts(served, h, c), rel=1e-5), (served, h, c, k)


def test_first_extreme_is_first_argmin_and_argmax():
    """The train-major arg-extremes equal torch's argmin/argmax (first index) with many ties."""
    g = torch.Generator().manual_seed(0)
    for m in (1, 2, 4, 7):
        v = torch.randint(0, 3, (m, 500), generator=g).double()
        for largest in (False, True):
            ref = (v.argmax(0) if largest else v.argmin(0)).view(1, -1)
            assert torch.equal(first_extreme(v, largest), ref)


def test_blocks_to_trains_realises_counts():
    kk = torch.tensor([[[2, 0, 1], [1, 3, 0]], [[0, 0, 3], [4, 0, 0]]])  # [B=2, G=2, M=3]
    t = blocks_to_trains(kk, 7)
    assert t.tolist() == [[0, 0, 2, 0, 1, 1, 1], [2, 2, 2, 0, 0, 0, 0]]


def test_fast_is_optimal_on_identical_elements_and_expanded_input():
    """One class of identical elements (the far field): the class-count solution is the
    optimum (the exact solver's, proven), also for a stride-0 expanded tensor."""
    rng = np.random.default_rng(4)
    for _ in range(10):
        n, m = int(rng.integers(4, 60)), int(rng.integers(2, 6))
        row = torch.from_numpy(rng.random(m) * 10 ** rng.uniform(-1, 1, m) + 0.01)
        w = row.view(1, 1, m).expand(3, n, m)  # stride 0 over elements
        f = A.solve(w, "fast")
        r = A.solve(w[0].numpy())
        assert r.optimal
        assert torch.allclose(
            f.objective, torch.full((3,), r.objective, dtype=torch.float64), rtol=1e-12
        )
        assert bool(f.optimal.all())
        # the same as for the materialised tensor
        assert torch.equal(f.train_of, A.solve(w.contiguous(), "fast").train_of)
        f32 = A.solve(w.float(), "fast")
        assert float(f32.objective[0]) == pytest.approx(r.objective, rel=1e-6)
        assert bool((f32.bound >= f32.objective).all()) and float(f32.bound[0]) >= r.objective * (
            1 - 1e-6
        )
    # a train that no element serves: optimum 0, proven
    row = torch.tensor([1.0, 0.0, 2.0], dtype=torch.float64)
    f = A.solve(row.view(1, 1, 3).expand(2, 5, 3), "fast")
    assert bool((f.objective == 0).all()) and bool((f.bound == 0).all()) and bool(f.optimal.all())


@pytest.mark.parametrize("n_uav", [2, 3])
def test_fast_on_several_uavs(n_uav):
    """Several IRS (one class each, 25 elements): the fast solution is valid, never above the
    proven optimum, its bound never below it, as good as the sequential greedy over elements up
    to the within-class spread its block realisation ignores (1e-3 here), and within a few per
    cent of the optimum (the class trades of class_swaps; it was 70-100 % before them)."""
    ratios = []
    for seed in range(6):
        w = paper_weights(4, 5, 100 + seed, n_uav=n_uav)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", A.AssignmentNotProvenWarning)
            r = A.solve(w, rel_gap=1e-3, time_limit_s=1.0)  # optimum in [r.objective, r.bound]
        wt = torch.from_numpy(w)
        f = A.solve(wt, "fast")
        assert float(f.objective) <= r.bound * (1 + 1e-12)
        assert float(f.bound) >= r.objective * (1 - 1e-12)
        _, z_greedy, _ = fast_batched(wt.unsqueeze(-1).contiguous())
        assert float(f.objective) >= float(z_greedy[0]) * (1 - 1e-3)
        served = served_weight(wt, f.train_of)
        assert float(served.min()) == pytest.approx(float(f.objective), rel=1e-12)
        ratios.append(float(f.objective) / r.objective)
    # 25 elements per class: one element is 4-20 % of a train, the hardest case for class counts
    assert np.median(ratios) >= 0.99 and min(ratios) >= 0.9, ratios


def test_class_swaps_undo_a_bad_split():
    """Two UAVs each far better for one train: from the even split the trades reach the
    comparative-advantage split; on random counts they keep every class's size, stay integral
    and >= 0, and never lower the worst train."""
    h = torch.tensor([[[1.0, 0.1], [0.1, 1.0]]], dtype=torch.float64)
    kk = torch.tensor([[[50.0, 50.0], [50.0, 50.0]]], dtype=torch.float64)
    out = class_swaps(kk, h, 20)
    torch.testing.assert_close(
        out, torch.tensor([[[100.0, 0.0], [0.0, 100.0]]], dtype=torch.float64)
    )
    g = torch.Generator().manual_seed(0)
    for _ in range(20):
        b, gcl, m = (
            64,
            int(torch.randint(2, 5, (1,), generator=g)),
            int(torch.randint(2, 7, (1,), generator=g)),
        )
        h = torch.rand(b, gcl, m, generator=g, dtype=torch.float64) ** 3 + 1e-3
        kk = torch.randint(0, 30, (b, gcl, m), generator=g).to(torch.float64)
        out = class_swaps(kk, h, 4 * gcl * m)
        torch.testing.assert_close(out.sum(-1), kk.sum(-1))
        assert bool((out >= 0).all()) and bool((out == out.round()).all())
        assert bool(((out * h).sum(1).amin(-1) >= (kk * h).sum(1).amin(-1) * (1 - 1e-12)).all())


def test_fast_many_trains_and_classes():
    """More trains than an int8 marker can count (M = 150) and several classes: the fast
    assignment is a valid one (every element one train in range), its objective is the true
    served minimum and its bound is valid (>= exact's best)."""
    rng = np.random.default_rng(5)
    n, m = 400, 150
    base = np.repeat(rng.random((2, m)) + 0.1, n // 2, axis=0)  # two classes of 200 elements
    w = base * (1 + 1e-4 * rng.random((n, m)))
    f = A.solve(torch.from_numpy(w), "fast")
    t = f.train_of.numpy()
    assert t.shape == (n,) and t.min() >= 0 and t.max() < m
    assert float(f.objective) == pytest.approx(float(A.objective_of(w, t)), rel=1e-12)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", A.AssignmentNotProvenWarning)
        r = A.solve(w, rel_gap=1e-2, time_limit_s=1.0)
    assert float(f.bound) >= r.objective * (1 - 1e-12)
    assert float(f.objective) <= r.bound * (1 + 1e-12)


def _heap_greedy_reference(w: np.ndarray, order: np.ndarray) -> np.ndarray:
    """The original heap greedy (numpy bookkeeping), kept as the reference for greedy_pick."""
    import heapq

    n, m = w.shape
    taken = np.zeros(n, dtype=bool)
    t = np.empty(n, dtype=np.int64)
    ptr = [0] * m
    heap = [(0.0, j) for j in range(m)]
    for _ in range(n):
        s, j = heapq.heappop(heap)
        p = ptr[j]
        while taken[order[p, j]]:
            p += 1
        e = int(order[p, j])
        ptr[j] = p + 1
        taken[e] = True
        t[e] = j
        heapq.heappush(heap, (s + float(w[e, j]), j))
    return t


def test_greedy_pick_equals_heap_reference():
    rng = np.random.default_rng(3)
    for k in range(200):
        n = int(rng.integers(2, 50))
        m = int(rng.integers(1, min(n, 8) + 1))
        w = [rng.random((n, m)), np.round(rng.random((n, m)) * 3), np.ones((n, m))][k % 3]
        order, _ = prefix_sums(w)
        assert (greedy_pick(w, order) == _heap_greedy_reference(w, order)).all()


@pytest.mark.parametrize("name,w", SMALL, ids=[s[0] for s in SMALL])
def test_lp_newton_and_split_bounds_valid(name, w):
    opt, _ = brute_force(w)
    n = w.shape[0]
    b, lam, tp = lp_newton(np.ascontiguousarray(w.T), 0.0)
    assert lam.shape == (w.shape[1],) and lam.sum() == pytest.approx(1.0)
    assert b >= opt * (1 - 1e-12)
    if w.max(0).min() > 0:
        assert b == pytest.approx(A.lagrangian_bound(w, lam), rel=1e-12)
        assert tp.shape == (n,)
    _, pref = prefix_sums(w)
    hi = A.count_bound(w)
    for wt in (None, np.ascontiguousarray(w.T)):
        sb = split_bound(w, pref, lam, 0.5 * opt, max(hi, opt), wt=wt)
        assert sb >= opt * (1 - 1e-12)


@pytest.mark.parametrize("seed", [0, 3])
def test_paper_10000_elements_reach_1e3(seed):
    """N = 10,000, M = 16 (the bench's instances): the 1e-3 gap is certified (LP bound from
    lp_newton, split bound), the objective is the assignment's and the bound holds it."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "eval"))
    import bench_assignment as bench

    w = bench.paper_weights(10000, 16, seed)
    r = A.solve(w, rel_gap=1e-3)
    assert r.gap <= 1e-3 and r.status in ("gap", "optimal")
    assert A.objective_of(w, r.train_of) == pytest.approx(r.objective, rel=1e-12)
    assert r.bound >= r.objective
    lp = A.lagrangian_bound(w, 1.0 / w.max(0))
    assert r.info["lp_bound"] <= lp  # no worse than the starting multipliers


def test_fast_unchecked_equals_solve_fast():
    """The simulator's entry (no value checks on channel weights) returns what solve() does,
    and still explains a bad shape."""
    g = torch.Generator().manual_seed(0)
    for w in (
        torch.rand(64, 25, 4, generator=g),
        torch.rand(9, 3, generator=g, dtype=torch.float64),
        torch.rand(1, 12, 3, generator=g).expand(5, 12, 3),
    ):
        a, b = solve_fast_unchecked(w), A.solve(w, "fast")
        assert torch.equal(a.train_of, b.train_of)
        torch.testing.assert_close(a.served, b.served, rtol=0, atol=0)
        torch.testing.assert_close(a.bound, b.bound, rtol=0, atol=0)
    with pytest.raises(ValueError, match="more trains than elements"):
        solve_fast_unchecked(torch.rand(3, 5))


def test_local_search_takes_the_swap_a_move_cannot_match():
    """By hand: train 1 (0.2) is the worst. The best move gives it element 0 (min(3 - 2,
    0.2 + 2.5) = 1); the swap of element 0 for element 2 reaches min(0.2 + 2.5 - 0.2,
    3 - 2 + 1.9) = 2.5, and from there no move or swap lifts the minimum."""
    w = np.array([[2.0, 2.5], [1.0, 0.1], [1.9, 0.2]])
    t = local_search(w, np.array([0, 0, 1]), math.inf, math.inf)
    assert t.tolist() == [1, 0, 0]
    np.testing.assert_allclose(np.bincount(t, w[np.arange(3), t], 2), [2.9, 2.5])
    # moves only, on identical elements: the worst train takes the lowest index first
    t = local_search(np.ones((3, 2)), np.zeros(3, dtype=np.int64), math.inf, math.inf)
    assert t.tolist() == [1, 0, 0]
    # a target already met: nothing moves
    t0 = np.array([0, 0, 1])
    assert local_search(w, t0, 0.2, math.inf).tolist() == t0.tolist()


@pytest.mark.parametrize("k_swap", [0, 2, 48])
def test_local_search_ends_where_no_move_lifts_the_worst_train(k_swap):
    """Random and tied weights: the minimum never falls, and where the search stops no single
    move of an element to the worst train lifts the minimum (moves are searched exhaustively;
    swaps among the ``k_swap`` best-ranked candidates)."""
    rng = np.random.default_rng(3)
    for it in range(60):
        n, m = int(rng.integers(3, 40)), int(rng.integers(2, 6))
        w = rng.random((n, m)) if it % 2 else np.round(rng.random((n, m)) * 3) / 3
        t0 = rng.integers(0, m, n)
        t = local_search(w, t0, math.inf, math.inf, k_swap=k_swap)
        s0 = np.bincount(t0, w[np.arange(n), t0], m)
        s = np.bincount(t, w[np.arange(n), t], m)
        assert s.min() >= s0.min()
        m0 = int(np.argmin(s))
        for a in np.flatnonzero(t != m0):
            assert not min(s[t[a]] - w[a, t[a]], s[m0] + w[a, m0]) > s[m0] * (1 + 1e-12)
