"""The classes ``exact`` proves with (:func:`marl_irs.assignment.multiclass.proof_segments`,
issue 13): two UAV-IRSs a few metres apart have weights within ``FAST_CLASS_RTOL`` of each
other, so the ``fast`` rule merges them into one class whose spread is the step between the
UAVs; ``exact`` splits such a class at its one dominant step and certifies where the merged
class left CP-SAT at its work limit (the uncertified slots of issue 14's evaluations)."""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

from marl_irs import assignment as A
from marl_irs.assignment.multiclass import MAX_CLASSES, class_segments, proof_segments
from marl_irs.channel import ChannelParams, element_weights

EVAL = Path(__file__).resolve().parents[1] / "eval"
sys.path.insert(0, str(EVAL))

from bench_assignment_common import BS, multi_weights  # noqa: E402


def _close_uavs(base_m: list[float], train_x_m: list[float], nx: int = 10) -> np.ndarray:
    """Two UAVs 4 m apart in x and 2 m in z (UAV 0 at ``base_m``), four trains at
    ``train_x_m`` on the two tracks: weights ``[2 nx^2, 4]``."""
    base = torch.tensor(base_m, dtype=torch.float64)
    uav = torch.stack([base, base + torch.tensor([4.0, 0.0, 2.0], dtype=torch.float64)])
    x = torch.tensor(train_x_m, dtype=torch.float64)
    trains = torch.stack([x, torch.tensor([0.0, -10.0, 0.0, -10.0]), torch.zeros(4)], -1)
    return element_weights(BS, uav, trains, ChannelParams(nx=nx, ny=nx)).numpy()


@pytest.mark.parametrize("nx", [4, 6, 8, 10, 20, 32])
def test_one_irs_is_one_class(nx):
    """Within one IRS the largest steps (the grid's row ends) are alike: no split, on either
    UAV of 8 random instances, so the one-UAV paths are unchanged."""
    n = nx * nx
    for seed in range(8):
        w = multi_weights(2, nx, 4, seed)
        for u in range(2):
            block = w[u * n : (u + 1) * n]
            assert proof_segments(block).tolist() == [0, n]
        np.testing.assert_array_equal(proof_segments(w), class_segments(w))


def test_split_at_dominant_steps_by_hand():
    """Three blocks of 40 alike rows, 2 % and 1 % apart (within FAST_CLASS_RTOL: one coarse
    class), inner steps of 1e-6: cut at both block ends (the largest step alone does not
    dominate the next). An even ramp of 1e-3 steps: none dominates, no cut. Blocks of 20: too
    small to cut (SPLIT_MIN_SIZE)."""
    ramp = 1e-6 * np.arange(40)[:, None]
    w = np.concatenate([1.0 + ramp, 1.02 + ramp, 1.0302 + ramp]) * np.array([1.0, 2.0])
    assert class_segments(w).tolist() == [0, 120]
    assert proof_segments(w).tolist() == [0, 40, 80, 120]
    even = (1.0 + 1e-3 * np.arange(120))[:, None] * np.array([1.0, 3.0])
    assert proof_segments(even).tolist() == [0, 120]
    assert proof_segments(w[::2]).tolist() == [0, 60]


def test_split_needs_a_step_above_the_floor_and_zero_rows_are_safe():
    """A step of 5e-5 (below SPLIT_MIN_RTOL) dominating exact ties is not split; rows of zeros
    give no NaN and split where a nonzero block begins."""
    w = np.ones((64, 2))
    w[32:] *= 1.0 + 5e-5
    assert proof_segments(w).tolist() == [0, 64]
    z = np.concatenate([np.zeros((32, 2)), np.full((32, 2), 1e-9)])
    assert proof_segments(z).tolist() == [0, 32, 64]


def test_split_stops_at_max_classes():
    """70 coarse classes 10 % apart (more than MAX_CLASSES): left as they are. 40 coarse
    classes of 256 rows, each of 8 blocks of 32 alike rows 0.5 % apart: 7 cuts each would
    make 320 classes; at most MAX_CLASSES, each a run of whole blocks."""
    many = np.repeat(1.1 ** np.arange(70), 32)[:, None] * np.ones((1, 2))
    np.testing.assert_array_equal(proof_segments(many), class_segments(many))
    blocks = np.repeat(1.005 ** np.arange(8), 32)
    w = np.concatenate([blocks * 1.2**c for c in range(40)])[:, None] * np.ones((1, 3))
    assert class_segments(w).size - 1 == 40
    starts = proof_segments(w)
    assert 40 < starts.size - 1 <= MAX_CLASSES
    assert (starts % 32 == 0).all() and starts[-1] == w.shape[0]


@pytest.mark.parametrize(
    "base_m,train_x_m",
    [
        ([473.2, 514.1, 242.2], [3126.0, -1368.0, 2010.0, 3101.0]),
        ([585.0, 309.9, 286.2], [-1777.0, 2026.0, 1379.0, -1844.0]),
    ],
)
def test_close_uavs_certify(base_m, train_x_m):
    """Two UAVs 4.5 m apart: the coarse rule merges them, ``exact`` proves with one class per
    UAV and certifies rel_gap = 1e-3 within a work limit of 2 deterministic seconds (with the
    merged class it stopped there at gaps of 2.4e-3 and 1.9e-3); the result is consistent."""
    w = _close_uavs(base_m, train_x_m)
    assert class_segments(w).tolist() == [0, 200]
    assert proof_segments(w).tolist() == [0, 100, 200]
    with warnings.catch_warnings():
        warnings.simplefilter("error", A.AssignmentNotProvenWarning)
        a = A.solve(w, "exact", rel_gap=1e-3, work_limit=2.0)
    assert a.status in ("optimal", "gap") and a.info["classes"] == 2
    assert (np.bincount(a.train_of, minlength=4) > 0).all()  # every train gets elements
    assert a.objective == pytest.approx(float(A.objective_of(w, a.train_of)), rel=1e-12)
    assert a.objective >= a.bound * (1 - 1e-3) and a.bound >= a.objective
