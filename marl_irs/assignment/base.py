"""What every stage of the assignment shares: the result type :class:`Assignment`, its
warnings, the optimality and bound tolerances, and the served weights of an assignment."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from torch import Tensor

#: ``optimal=True`` iff ``objective >= bound * (1 - OPT_RTOL)``.
OPT_RTOL = 1e-9
#: relative inflation of every float-computed bound (covers the worst-case rounding of sums of
#: up to ~1e5 float64 terms).
BOUND_SLACK = 1e-11


class AssignmentNotProvenWarning(RuntimeWarning):
    """``method="exact"`` returned before the requested gap was proven (see ``status``)."""


class AssignmentTimeLimitWarning(AssignmentNotProvenWarning):
    """The time limit stopped ``method="exact"`` before the requested gap was proven."""


class AssignmentWorkLimitWarning(AssignmentNotProvenWarning):
    """The deterministic work limit stopped ``method="exact"`` before the requested gap was
    proven (the same instances on every machine)."""


@dataclass
class Assignment:
    """Result of :func:`solve` (numpy arrays for numpy input, tensors for tensor input).

    Attributes:
        train_of: ``[N]`` / ``[B, N]`` int64, the train each element serves (``i[n, m]`` of
            eq. 9 is ``train_of[n] == m``).
        objective: min over trains of the served weight (``Z`` of eq. 9), float, ``[]``/``[B]``.
        bound: a valid upper bound on the optimum ``Z*`` for the weights given, ``[]``/``[B]``
            (NaN for the fixed schemes ``equal``/``random``, which compute none; never inf:
            :func:`solve` refuses weights whose sums would overflow).
        optimal: proven optimal (``objective >= bound (1 - OPT_RTOL)``), bool ``[]``/``[B]``.
        wall_time_s: solver wall time in seconds (whole batch).
        method: the method used.
        status: ``"optimal"``, ``"gap"`` (certified within ``rel_gap``, not proven optimal),
            ``"time_limit"`` (stopped by the wall-clock limit before the gap was reached),
            ``"work_limit"`` (stopped by the deterministic work limit: machine-independent),
            ``"incomplete"`` (every stage finished without reaching the gap: an instance too
            large for the CP-SAT stage, see ``CPSAT_MAX_PAIRS``), ``"heuristic"``
            (``fast``: no search, gap as reported) or ``"fixed"`` (``equal``/``random``); for a
            batch, the worst status over its instances.
        served: ``[M]`` / ``[B, M]`` served weight of every train.
        info: solver statistics (e.g. which stage closed the gap, CP-SAT status).
    """

    train_of: Any
    objective: Any
    bound: Any
    optimal: Any
    wall_time_s: float
    method: str
    status: str
    served: Any
    info: dict = field(default_factory=dict)

    @property
    def gap(self) -> Any:
        """Certified relative gap ``(bound - objective) / bound`` (0 where ``bound == 0``)."""
        b, o = self.bound, self.objective
        if isinstance(b, Tensor):
            return torch.where(
                b > 0, (b - o) / b.clamp_min(torch.finfo(b.dtype).tiny), torch.zeros_like(b)
            )
        b = np.asarray(b, dtype=np.float64)
        o = np.asarray(o, dtype=np.float64)
        with np.errstate(divide="ignore", invalid="ignore"):
            g = np.where(b > 0, (b - o) / np.where(b > 0, b, 1.0), 0.0)
        return g if g.ndim else float(g)


def served_by_train(w: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Served weight ``[M]`` of every train under ``train_of = t [N]`` for ``w [N, M]``."""
    return np.bincount(t, weights=w[np.arange(w.shape[0]), t], minlength=w.shape[1])


@dataclass(frozen=True)
class StageLimits:
    """What each stage of ``exact`` (one instance) runs under: ``tol`` the relative gap that
    certifies (``max(rel_gap, OPT_RTOL)``), the requested ``rel_gap``, ``work`` deterministic
    CP-SAT seconds per stage, the wall-clock ``deadline`` (``time.perf_counter()`` time, ``inf``
    for none) and CP-SAT's ``seed``."""

    tol: float
    rel_gap: float
    work: float
    deadline: float
    seed: int | None
