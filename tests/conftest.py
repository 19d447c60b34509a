"""Shared test set-up."""

from __future__ import annotations

import pytest
import torch


@pytest.fixture(autouse=True, scope="session")
def _one_torch_thread():
    """One intra-op thread: the tests use small tensors, where extra threads only add
    synchronisation (several-fold slower on a loaded 2-core machine)."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(autouse=True, scope="session")
def _compiled_kernels_warm():
    """Compile the numba kernels (marl_irs.assignment.class_kernels, class_lp, search_kernel,
    class_search, class_dp) once, for both float dtypes where they take either, before any
    test: on a fresh checkout (no numba cache) the first call compiles for seconds, which
    would otherwise land inside a timed solver call (a test with a wall-clock
    ``time_limit_s``)."""
    import numpy as np

    from marl_irs.assignment.counts_np import class_counts_batch, class_swaps_batch

    rng = np.random.default_rng(0)
    for dt in (np.float32, np.float64):
        h = (rng.random((2, 3, 4)) + 0.5).astype(dt)
        cnt = np.full((2, 3), 5, dtype=dt)
        kk = class_counts_batch(h, cnt)
        class_swaps_batch(kk, h, 4)
    from marl_irs.assignment import solve

    for dt in (torch.float32, torch.float64):  # the exact method's class stage (class_lp)
        w = torch.cat([torch.full((6, 3), 1.0), torch.full((6, 3), 2.0)]) * torch.tensor(
            [1.0, 1.3, 0.7]
        )
        solve(w.to(dt), "exact")
    from marl_irs.assignment.heuristics import local_search  # its compiled steps

    local_search(rng.random((8, 3)), np.zeros(8, dtype=np.int64), np.inf, np.inf)
    from marl_irs.assignment.multiclass import realize_class_counts  # its compiled selection

    realize_class_counts(rng.random((4, 2)), np.array([0, 2, 4]), np.array([[1, 1], [2, 0]]))
    from marl_irs.assignment.class_dp import two_class_bound  # the two-class relaxation
    from marl_irs.assignment.multiclass import class_count_search  # the count search, LP dive

    prefix = np.cumsum(np.vstack([np.zeros((1, 2)), rng.random((4, 2))]), 0).T.copy()
    two_class_bound(prefix, prefix, 0.1, 10.0, 1e-3)
    ci = np.array([[10, 20], [30, 5]], dtype=np.int64)
    class_count_search(ci, ci // 5 + 1, np.array([3, 3]), np.array([[2, 1], [1, 2]]), 2, 0)
    yield


@pytest.fixture
def greedy_methods(monkeypatch: pytest.MonkeyPatch) -> list:
    """The ``method`` argument of every :func:`marl_irs.sim.greedy_moves` call the greedy
    controller makes during the test (the call itself goes through unchanged)."""
    from marl_irs.controllers import baselines

    methods: list = []
    greedy_moves = baselines.greedy_moves

    def recorded(*args, **kw):
        methods.append(args[5] if len(args) > 5 else kw.get("method"))
        return greedy_moves(*args, **kw)

    monkeypatch.setattr(baselines, "greedy_moves", recorded)
    return methods
