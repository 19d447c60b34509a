"""The per-element CP-SAT stage of ``exact`` with the class counts (issue 13: several UAVs at
``rel_gap = 0``): every class of alike elements gets its count per train and the bound
``S_gm <= P_gm(k_gm)`` (the sum of its ``k`` largest integer weights). Brute force on tiny
instances, a valid bound from bad hints, and the 2 UAVs x 100 x 4 instance the plain model
leaves open at the same work limit."""

from __future__ import annotations

import itertools
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from marl_irs import assignment as A
from marl_irs.assignment.base import OPT_RTOL, served_by_train
from marl_irs.assignment.cpsat import solve_cpsat
from marl_irs.assignment.multiclass import class_segments
from tests.brute_force import eq9_optimum

EVAL = Path(__file__).resolve().parents[1] / "eval"
sys.path.insert(0, str(EVAL))

from bench_assignment_common import multi_weights  # noqa: E402


def _classes(rng: np.random.Generator, sizes: tuple[int, ...], m: int, spread: float):
    """Classes of alike rows: a class level per train times ``1 + spread * u``, ``u`` uniform
    in [-1, 1) per element and train (``spread`` 0.5: adversarial, widely spread in a class)."""
    rows = []
    for size in sizes:
        level = 10.0 ** rng.uniform(-1.0, 1.0, m)
        rows.append(level * (1.0 + spread * rng.uniform(-1.0, 1.0, (size, m))))
    return np.concatenate(rows)


@pytest.mark.parametrize("spread", [1e-3, 0.3])
@pytest.mark.parametrize("sizes,m", [((3, 3), 3), ((2, 3, 2), 3), ((4, 4), 2)])
def test_class_counts_model_equals_brute_force(sizes, m, spread):
    """With the class counts the model's optimum is the brute-force optimum (to the integer
    rounding, <= N / 2^40 relative), its bound is valid and tight, from a bad hint (every
    element on train 0) and a lower bound far below the optimum. (Sizes (3, 3), spread 1e-3,
    4th draw: OR-Tools 9.15's inclusion presolve proved 0.515 there, against 0.959; the
    plain model too, checked below.)"""
    rng = np.random.default_rng(17 * len(sizes) + m)
    for _ in range(4):
        w = _classes(rng, sizes, m, spread)
        segments = np.concatenate([[0], np.cumsum(sizes)])  # valid for any partition
        if spread < 0.05:  # alike rows: ``exact`` finds the same classes
            assert np.array_equal(class_segments(w), segments)
        z_star = eq9_optimum(w)
        hint = np.zeros(w.shape[0], dtype=np.int64)
        lb = max(float(served_by_train(w, hint).min()), 1e-3 * z_star)
        ub = float(w.max(1).sum())  # every element's best weight: a valid bound
        for seg in (segments, None):  # with the class counts, and the plain model
            t, bound, status = solve_cpsat(w, hint, lb, ub, 0.0, math.inf, 0, 20.0, seg)
            assert status == "OPTIMAL"
            z = float(served_by_train(w, t).min())
            assert z == pytest.approx(z_star, rel=1e-9)
            assert z_star <= bound <= z_star * (1.0 + 1e-9)


def test_class_counts_prove_two_uavs_the_plain_model_leaves_open():
    """2 UAVs x 100 elements x 4 trains (paper-like weights, instance 0 of the benchmark row):
    at a work limit of 2 deterministic seconds the plain per-element model stops short of a
    proof (``FEASIBLE``), the model with the class counts proves it (``OPTIMAL``, within half of
    ``OPT_RTOL``), and ``solve`` reports it ``optimal``."""
    w = multi_weights(2, 10, 4, 0)
    segments = class_segments(w)
    assert segments.size - 1 == 2
    a = A.solve(w, "exact", rel_gap=1e-3)  # a certified start and bound
    t0, lb, ub = np.asarray(a.train_of), float(a.objective), float(a.bound)
    plain = solve_cpsat(w, t0, lb, ub, 0.0, math.inf, 0, 2.0)
    counts = solve_cpsat(w, t0, lb, ub, 0.0, math.inf, 0, 2.0, segments)
    assert plain[2] == "FEASIBLE" and counts[2] == "OPTIMAL"
    z = float(served_by_train(w, counts[0]).min())
    assert z >= counts[1] * (1.0 - OPT_RTOL)
    assert z >= float(served_by_train(w, plain[0]).min())  # no worse than the plain model's
    exact = A.solve(w, "exact", rel_gap=0.0)
    assert exact.status == "optimal" and exact.optimal
    assert exact.objective == pytest.approx(z, rel=1e-9)


def test_proof_gap_by_hand():
    """CP-SAT's gap at ``rel_gap = 0``: 0.9 of ``OPT_RTOL`` less the rounding, less
    ``BOUND_SLACK``; nothing where the rounding alone uses ``OPT_RTOL`` up."""
    from marl_irs.assignment.cpsat import proof_gap

    assert proof_gap(0.0) == pytest.approx(0.9e-9 - 1e-11, rel=1e-12)
    assert proof_gap(200 / 2**40) == pytest.approx(0.9 * (1e-9 - 200 / 2**40) - 1e-11, rel=1e-12)
    assert proof_gap(1.5e-9) == 0.0
    # what it leaves: gap + rounding + slack stays below OPT_RTOL
    for r in (0.0, 1e-10, 5e-10, 9e-10):
        assert proof_gap(r) + r + 1e-11 < OPT_RTOL


def _count_relaxation_brute_force(w: np.ndarray, sizes: tuple[int, ...]) -> float:
    """max over all class counts of min_m sum_g P_gm(k_gm) (the prefix sums of each class's
    sorted weights): the count relaxation by enumeration."""
    starts = np.concatenate([[0], np.cumsum(sizes)])
    m = w.shape[1]
    prefixes = [
        np.concatenate([np.zeros((1, m)), np.cumsum(-np.sort(-w[a:b], axis=0), axis=0)])
        for a, b in zip(starts[:-1], starts[1:])
    ]
    per_class = [
        [k for k in itertools.product(range(size + 1), repeat=m) if sum(k) == size]
        for size in sizes
    ]
    best = 0.0
    for ks in itertools.product(*per_class):
        level = sum(p[np.array(k), np.arange(m)] for p, k in zip(prefixes, ks))
        best = max(best, float(level.min()))
    return best


@pytest.mark.parametrize("spread", [1e-3, 0.3])
@pytest.mark.parametrize("sizes,m", [((3, 3), 3), ((2, 3, 2), 3), ((4, 5), 2)])
def test_prefix_bound_is_the_count_relaxation(sizes, m, spread):
    """``prefix_bound`` equals the count relaxation by enumeration (to the integer rounding),
    lies above the brute-force optimum of eq. 9, and its counts are feasible counts."""
    from marl_irs.assignment.class_exact import prefix_bound

    rng = np.random.default_rng(31 * len(sizes) + m)
    starts = np.concatenate([[0], np.cumsum(sizes)])
    for _ in range(3):
        w = _classes(rng, sizes, m, spread)
        relax, z_star = _count_relaxation_brute_force(w, sizes), eq9_optimum(w)
        hint = np.zeros((len(sizes), m), dtype=np.int64)
        hint[:, 0] = sizes
        lb = 0.5 * z_star  # an incumbent well below the optimum
        bound, counts, status = prefix_bound(
            w, starts, hint, lb, float(w.max(1).sum()), 0.0, 20.0, math.inf, 0
        )
        assert status == "OPTIMAL"
        assert relax <= bound <= relax * (1.0 + 1e-9)
        assert bound >= z_star * (1.0 - 1e-12)
        assert (counts >= 0).all() and (counts.sum(1) == sizes).all()


def test_tangent_points_by_hand():
    """All tangents up to PREFIX_ALL_TANGENTS elements; beyond, the window around the hint,
    every PREFIX_TANGENT_STRIDE-th and the last, sorted and unique."""
    from marl_irs.assignment import class_exact as ce

    assert ce.tangent_points(5, 2).tolist() == [0, 1, 2, 3, 4]
    assert ce.tangent_points(ce.PREFIX_ALL_TANGENTS, 0).size == ce.PREFIX_ALL_TANGENTS
    pts = ce.tangent_points(1024, 500)
    window = set(range(500 - ce.PREFIX_TANGENT_WINDOW, 500 + ce.PREFIX_TANGENT_WINDOW))
    stride = set(range(0, 1024, ce.PREFIX_TANGENT_STRIDE))
    assert pts.tolist() == sorted(window | stride | {1023})
    assert ce.tangent_points(1024, 0)[: ce.PREFIX_TANGENT_WINDOW].tolist() == list(
        range(ce.PREFIX_TANGENT_WINDOW)
    )


@pytest.mark.parametrize("sizes,m", [((3, 3), 3), ((2, 3, 2), 3)])
def test_prefix_bound_with_some_tangents_is_still_a_bound(monkeypatch, sizes, m):
    """With only some tangents of each prefix sum (forced: a window of 1 around the hint and
    every 2nd) the model is a relaxation of the count relaxation: its bound lies at or above
    the enumerated relaxation and the brute-force optimum of eq. 9."""
    from marl_irs.assignment import class_exact as ce

    monkeypatch.setattr(ce, "PREFIX_ALL_TANGENTS", 0)
    monkeypatch.setattr(ce, "PREFIX_TANGENT_WINDOW", 1)
    monkeypatch.setattr(ce, "PREFIX_TANGENT_STRIDE", 2)
    rng = np.random.default_rng(7 * len(sizes) + m)
    starts = np.concatenate([[0], np.cumsum(sizes)])
    for _ in range(3):
        w = _classes(rng, sizes, m, 0.3)
        relax, z_star = _count_relaxation_brute_force(w, sizes), eq9_optimum(w)
        hint = np.zeros((len(sizes), m), dtype=np.int64)
        hint[:, 0] = sizes
        bound, _, status = ce.prefix_bound(
            w, starts, hint, 0.5 * z_star, float(w.max(1).sum()), 0.0, 20.0, math.inf, 0
        )
        assert status == "OPTIMAL"
        assert bound >= relax * (1.0 - 1e-12) and bound >= z_star * (1.0 - 1e-12)


def test_realize_tight_first_by_hand():
    """Two trains, one class of 3 and one of 2: train 1 has the lower count bound, so it takes
    its best elements first (element 1 of class 0, element 3 of class 1); train 0 gets the
    rest. Counts are kept exactly."""
    from marl_irs.assignment.class_exact import realize_tight_first

    w = np.array(
        [
            [5.0, 1.0],
            [5.1, 1.2],  # both trains' best of class 0: train 1 (tighter) takes it
            [5.2, 1.1],
            [0.5, 3.0],
            [0.4, 3.1],
        ]
    )
    starts = np.array([0, 3, 5])
    counts = np.array([[2, 1], [1, 1]])  # train 0: 2 of class 0, 1 of class 1
    t = realize_tight_first(w, starts, counts)
    # levels: train 0 5.2 + 5.1 + 0.5 = 10.8, train 1 1.2 + 3.1 = 4.3: train 1 first
    assert t.tolist() == [0, 1, 0, 0, 1]
    assert served_by_train(w, t)[1] == pytest.approx(1.2 + 3.1)


def test_prefix_stage_certifies_two_uavs():
    """2 UAVs x 100 x 4, instance 1 of the benchmark row: ``exact`` at ``rel_gap = 0`` proves
    it in the class stage by the compiled count relaxation (its realisation meets its bound),
    before any CP-SAT."""
    w = multi_weights(2, 10, 4, 1)
    a = A.solve(w, "exact", rel_gap=0.0)
    assert a.optimal and a.status == "optimal"
    assert a.info["stage"] == "classes" and a.info["class_status"] == "DP"
    assert a.info["prefix_status"] == "DP" and "cpsat_status" not in a.info
    assert a.objective >= a.info["prefix_bound"] * (1.0 - OPT_RTOL)


@pytest.mark.parametrize("spread", [1e-3, 0.3])
@pytest.mark.parametrize("sizes,m", [((4, 4), 3), ((5, 4), 2), ((4, 6), 3)])
def test_two_class_dp_is_the_count_relaxation(sizes, m, spread):
    """The compiled two-class bisection (``class_dp``) brackets the enumerated count
    relaxation: its bound lies at most ``rtol`` above it and never below, its counts are
    feasible and reach the lower end; it agrees with CP-SAT's ``prefix_bound``."""
    from marl_irs.assignment.class_exact import prefix_bound, two_class_prefix_bound

    rng = np.random.default_rng(53 * len(sizes) + m + sum(sizes))
    starts = np.concatenate([[0], np.cumsum(sizes)])
    for _ in range(3):
        w = _classes(rng, sizes, m, spread)
        relax = _count_relaxation_brute_force(w, sizes)
        lb, ub = 0.5 * relax, float(w.max(1).sum())
        bound, counts = two_class_prefix_bound(w, starts, lb, ub, 1e-12)
        assert relax * (1.0 - 1e-12) <= bound <= relax * (1.0 + 1e-12 + 2e-11)  # + slack
        assert (counts.sum(1) == sizes).all() and (counts >= 0).all()
        level = np.zeros(m)
        for c, (a, b) in enumerate(zip(starts[:-1], starts[1:])):
            top = -np.sort(-w[a:b], axis=0)
            level += np.array([top[: counts[c, j], j].sum() for j in range(m)])
        assert level.min() >= relax * (1.0 - 2e-12)  # the counts reach the relaxation
        hint = np.zeros((2, m), dtype=np.int64)
        hint[:, 0] = sizes
        b_cp, _, status = prefix_bound(w, starts, hint, lb, ub, 0.0, 20.0, math.inf, 0)
        assert status == "OPTIMAL" and b_cp == pytest.approx(bound, rel=1e-9)


def test_count_relaxation_certifies_a_large_four_uav_slot():
    """A slot of the static baseline's rollouts on the 4 x 8 held-out set (scenario seed 4242,
    4 UAVs x 100 elements x 8 trains; ``tests/data/eval_slot_4x100x8.npy``, captured at
    4184a9b, where it stopped ``incomplete`` at a gap of 1.07e-3): too many pairs for the
    per-element CP-SAT, the class stage leaves the gap open, and the count relaxation (its
    tangents' model) with its counts realised certifies 1e-3 within 2 deterministic
    seconds."""
    from marl_irs.assignment.exact import CPSAT_MAX_PAIRS

    w = np.load(Path(__file__).parent / "data" / "eval_slot_4x100x8.npy", allow_pickle=False)
    assert w.shape == (400, 8) and w.size > CPSAT_MAX_PAIRS
    a = A.solve(w, "exact", rel_gap=1e-3, work_limit=2.0)
    assert a.status == "gap" and a.info["stage"] == "prefix"
    assert a.info["prefix_status"] == "OPTIMAL" and "cpsat_status" not in a.info
    assert a.objective >= a.bound * (1.0 - 1e-3)
    assert a.objective == pytest.approx(served_by_train(w, a.train_of).min(), rel=1e-12)
