"""The class-count search that gives CP-SAT its hint in ``exact``'s class stage (issue 13):
the LP dive and the chain search against brute force on small class models, feasibility,
monotonicity and determinism, and the share of ``rel_gap`` left to CP-SAT."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from marl_irs.assignment.class_lp import lp_dive
from marl_irs.assignment.class_search import count_search
from marl_irs.assignment.exact import _gap_share_left
from marl_irs.assignment.multiclass import class_count_search


def model_value(ci: np.ndarray, di: np.ndarray, k: np.ndarray) -> int:
    return int((ci + di * k).sum(0).min())


def compositions(n: int, m: int):
    """Every ``[m]`` vector of non-negative integers summing to ``n``."""
    for bars in itertools.combinations(range(n + m - 1), m - 1):
        edges = (-1, *bars, n + m - 1)
        yield [edges[i + 1] - edges[i] - 1 for i in range(m)]


def brute_force_model(ci: np.ndarray, di: np.ndarray, sizes: np.ndarray) -> int:
    best = -1
    rows = [list(compositions(int(s), di.shape[1])) for s in sizes]
    for pick in itertools.product(*rows):
        best = max(best, model_value(ci, di, np.array(pick)))
    return best


def random_model(rng: np.random.Generator, g: int, m: int, spread: float):
    """Integer slopes of a few orders of magnitude (UAVs near and far), small offsets."""
    di = np.round(2**20 * 10 ** rng.uniform(-spread, 0, (g, m))).astype(np.int64) + 1
    ci = rng.integers(0, 2**16, (g, m))
    sizes = rng.integers(2, 6, g)
    k0 = np.zeros((g, m), np.int64)
    k0[:, 0] = sizes  # everything on train 0: a poor start
    return ci, di, sizes, k0


@pytest.mark.parametrize("g,m", [(2, 2), (2, 3), (3, 2), (3, 3)])
def test_search_reaches_brute_force_on_small_models(g: int, m: int) -> None:
    rng = np.random.default_rng(100 * g + m)
    hits = 0
    for _ in range(30):
        ci, di, sizes, k0 = random_model(rng, g, m, 2.0)
        k, z = class_count_search(ci, di, sizes, k0, 50, 0)
        assert k.dtype == np.int64 and (k >= 0).all() and (k.sum(1) == sizes).all()
        assert z == model_value(ci, di, k)
        opt = brute_force_model(ci, di, sizes)
        assert z <= opt
        hits += z == opt
    assert hits >= 27, hits  # measured 30 / 30 for every shape


def test_search_never_below_its_start_and_is_deterministic() -> None:
    rng = np.random.default_rng(7)
    for _ in range(40):
        g, m = int(rng.integers(2, 9)), int(rng.integers(2, 17))
        di = np.round(2**30 * 10 ** rng.uniform(-3, 0, (g, m))).astype(np.int64) + 1
        ci = rng.integers(0, 2**20, (g, m))
        sizes = rng.integers(1, 120, g)
        k0 = np.stack([np.bincount(rng.integers(0, m, s), minlength=m) for s in sizes])
        z0 = model_value(ci, di, k0)
        for kicks in (0, 30):
            k1 = k0.copy()
            z1 = count_search(k1, ci, di, sizes, kicks, 3)
            k2 = k0.copy()
            z2 = count_search(k2, ci, di, sizes, kicks, 3)
            assert z1 >= z0 and z1 == model_value(ci, di, k1)
            assert (k1 == k2).all() and z1 == z2
            assert (k1 >= 0).all() and (k1.sum(1) == sizes).all()


def test_count_search_completes_row_sums() -> None:
    """Counts summing to less or more than a class's size are completed before the search."""
    ci = np.zeros((2, 3), np.int64)
    di = np.array([[10, 20, 30], [30, 20, 10]], np.int64)
    sizes = np.array([4, 4])
    k = np.array([[0, 0, 1], [5, 1, 0]], np.int64)
    z = count_search(k, ci, di, sizes, 0, 0)
    assert (k.sum(1) == sizes).all() and (k >= 0).all()
    assert z == model_value(ci, di, k) == brute_force_model(ci, di, sizes)


def test_lp_dive_gives_integral_counts_within_supply() -> None:
    rng = np.random.default_rng(11)
    for _ in range(50):
        g, m = int(rng.integers(1, 9)), int(rng.integers(1, 17))
        h = 10 ** rng.uniform(-3, 0, (g, m))
        cnt = rng.integers(0, 100, g).astype(np.float64)
        off = rng.uniform(0, 1, m) * (rng.random() < 0.5)
        h0 = h.copy()
        k = np.full((g, m), -1.0)
        assert lp_dive(h, cnt, off, k)
        assert (h == h0).all()  # not changed
        assert (k == np.rint(k)).all() and (k >= 0).all() and (k.sum(1) <= cnt).all()


def test_lp_dive_on_two_trains_by_hand() -> None:
    """One class of 3 elements, weights 1 and 2, no offsets: the LP gives 2 : 1 (Z = 2), which
    is integral, so the dive stops there."""
    k = np.zeros((1, 2))
    assert lp_dive(np.array([[1.0, 2.0]]), np.array([3.0]), np.zeros(2), k)
    assert k.tolist() == [[2.0, 1.0]]


def test_gap_share_left_by_hand() -> None:
    # the hint's model value 1.0005e9 at scale s = 1e9 / 1e-3, realised at lb = 1e-3 (a loss of
    # 5e-4): a bound <= lb / (1 - 1e-3) is what certifies, 1e9 / 0.999 / 1.0005e9 - 1 =
    # 5.0075e-4 above the hint, i.e. 0.50075 of rel_gap, less 2 %: 0.49074
    left = (1e9 / 0.999) / 1.0005e9 - 1.0
    assert _gap_share_left(1e-3, 1e12, 1.0005e9, 1e-3, 1e-3) == pytest.approx(0.98 * left / 1e-3)
    assert _gap_share_left(1e-3, 1e12, 1.0005e9, 1e-3, 1e-3) == pytest.approx(0.49074, rel=1e-4)
    assert _gap_share_left(1e-3, 1e12, 1.002e9, 1e-3, 1e-3) == 0.0  # lost more than rel_gap
    assert _gap_share_left(1e-3, 1e12, 1.0e9, 0.0, 0.0) == 0.0  # rel_gap = 0: prove it
    assert math.isfinite(_gap_share_left(1e-3, 1e12, 0.0, 1e-3, 1e-3))
