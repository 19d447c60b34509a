"""Timings used by the reports: assignment time per slot vs number of elements, and
simulator throughput (env-steps/s).

Instances are real ones: the channel weights of the paper layout with the UAV at its start
(the SU point) at several slots of the episode, so the time is what one slot of the
environment costs, not that of synthetic random weights.
"""

from __future__ import annotations

import dataclasses
import statistics
import time
import warnings
from collections.abc import Sequence

import torch

from marl_irs.assignment import AssignmentNotProvenWarning, solve
from marl_irs.config import EnvConfig
from marl_irs.sim import Simulator, channel_weights

__all__ = [
    "assignment_instances",
    "assignment_times",
    "env_steps_per_s",
    "exact_limits",
    "instance_slots",
]


def instance_slots(horizon: int, n_slots: int) -> list[int]:
    """The slots ``k`` (1-based) of :func:`assignment_instances`: ``n_slots`` spread over the
    episode, at the middles of ``n_slots`` equal parts (fewer where they coincide)."""
    return sorted({max(1, round(horizon * (i + 0.5) / n_slots)) for i in range(n_slots)})


def exact_limits(time_limit_s: float | None, work_limit: float | None) -> dict[str, float | None]:
    """``solve(..., "exact")`` keywords for the limits: ``time_limit_s`` always (``None`` = no
    wall-clock cap), ``work_limit`` only where set (``None`` = the solver's default budget)."""
    kw: dict[str, float | None] = {"time_limit_s": time_limit_s}
    if work_limit is not None:
        kw["work_limit"] = work_limit
    return kw


def assignment_instances(cfg: EnvConfig, n_slots: int = 5) -> list[torch.Tensor]:
    """Weights ``[U*N, M]`` (float64) of ``n_slots`` slots spread over the episode of ``cfg``'s
    paper layout (:func:`instance_slots`), UAVs hovering at their start."""
    sim = Simulator(cfg.replace(layout="paper", assignment="fast"), 1, seed=0, dtype=torch.float64)
    sim.reset(seed=0)
    ks = instance_slots(cfg.horizon, n_slots)
    out = []
    for k in range(1, cfg.horizon + 1):
        sim.step(torch.zeros(1, cfg.n_uav, 3))
        if k in ks:
            tpos, _ = sim.train_kinematics()
            out.append(channel_weights(sim.cfg, sim.bs[0], sim.uav[0], tpos[0]).double())
    return out


def assignment_times(
    cfg: EnvConfig,
    sides: Sequence[int] = (4, 6, 8, 10, 14, 20),
    methods: Sequence[str] = ("exact", "fast", "equal", "random"),
    n_slots: int = 5,
    repeats: int = 3,
    time_limit_s: float | None = None,
    work_limit: float | None = None,
) -> dict:
    """Median wall time of one slot's assignment (``solve`` on one ``[U*N, M]`` instance) for
    ``nx = ny = side`` elements per UAV.

    ``exact`` runs with ``rel_gap = cfg.assignment_rel_gap`` (the gap the environment asks for)
    and the limits ``time_limit_s`` (``None``, the default: no wall-clock cap, so which
    instances are certified does not depend on the machine) and ``work_limit`` (deterministic
    budget; ``None`` = the solver's default), see :func:`exact_limits`.

    Returns ``{"n_elements": [...], "seconds": {method: [...]}, "max_seconds": {...},
    "optimal_fraction": [...], "uncertified_slots": [[k, ...], ...], "rel_gap": g}``:
    per side, the share of exact instances certified within the gap (status ``optimal`` or
    ``gap``) and the slots ``k`` (:func:`instance_slots`) of those that were not. An instance
    whose first solve takes over 1 s is not repeated.
    """
    exact_kw = {"rel_gap": cfg.assignment_rel_gap, **exact_limits(time_limit_s, work_limit)}
    res: dict = {
        "n_elements": [],
        "seconds": {m: [] for m in methods},
        "max_seconds": {m: [] for m in methods},
        "optimal_fraction": [],
        "uncertified_slots": [],
        "rel_gap": cfg.assignment_rel_gap,
    }
    for side in sides:
        c = cfg.replace(channel=dataclasses.replace(cfg.channel, nx=int(side), ny=int(side)))
        inst = assignment_instances(c, n_slots)
        slots = instance_slots(c.horizon, n_slots)
        res["n_elements"].append(c.n_elements)
        opt = []
        for m in methods:
            ts = []
            for w in inst:
                for r in range(repeats):
                    kw = exact_kw if m == "exact" else ({"seed": r} if m == "random" else {})
                    t0 = time.perf_counter()
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore", AssignmentNotProvenWarning)
                        a = solve(w, m, **kw)
                    ts.append(time.perf_counter() - t0)
                    if m == "exact" and r == 0:
                        opt.append(a.status in ("optimal", "gap"))
                    if ts[-1] > 1.0:
                        break
            res["seconds"][m].append(statistics.median(ts))
            res["max_seconds"][m].append(max(ts))
        res["optimal_fraction"].append(sum(opt) / len(opt) if opt else float("nan"))
        res["uncertified_slots"].append([k for k, ok in zip(slots, opt) if not ok])
    return res


def env_steps_per_s(
    cfg: EnvConfig, batch: int = 64, steps: int | None = None, assignment: str = "fast"
) -> float:
    """Env-steps per second of :class:`Simulator` (``batch`` envs, random actions, ``assignment``),
    after one warm-up step."""
    sim = Simulator(cfg.replace(assignment=assignment), batch, seed=0)
    steps = steps or cfg.horizon
    g = torch.Generator().manual_seed(0)
    sim.step(torch.rand(batch, cfg.n_uav, 3, generator=g) * 2 - 1)
    t0 = time.perf_counter()
    done = 0
    for _ in range(steps):
        if bool(sim.done.all()):
            sim.reset()
        sim.step(torch.rand(batch, cfg.n_uav, 3, generator=g) * 2 - 1)
        done += batch
    return done / (time.perf_counter() - t0)
