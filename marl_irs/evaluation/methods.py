"""The paper's methods as (trajectory, assignment) pairs, and their evaluation over seeds.

A *method* is a UAV trajectory flown under an element-to-train assignment
(DESIGN.md §3): ``OI`` = ``exact`` (the BILP solved to proven optimality), ``SI`` = ``equal``
(fixed equal split), ``RI`` = ``random`` (uniform per element and slot). Trajectories:

* ``su``: :class:`~marl_irs.controllers.StaticController` (the paper's SU);
* ``learned``: a trained SAC policy (:class:`~marl_irs.training.evaluation.PolicyController`)
  flown closed-loop under OI; under SI / RI its *recorded* positions are replayed
  (:class:`ReplayController`), which is the reading "the OI-trained policy's trajectory with
  that assignment";
* ``oracle:<method>``: :func:`~marl_irs.controllers.plan_oracle`'s DP trajectory planned with
  that assignment, the reading "a trajectory optimised for that assignment": OI is planned
  with ``fast`` (within ~0.1-1.5 % of exact, and ``exact`` per grid cell would take hours), SI
  with ``equal``, RI with ``equal`` by default (the random split's expectation; planning on one
  seeded ``random`` draw lets the DP over-fit that draw, see :func:`paper_methods`);
* ``fa:<h>``: the fixed-altitude baseline (the oracle's DP at altitude ``h`` after a straight
  climb, as :class:`~marl_irs.controllers.FixedAltitudeController`, planned with ``fast``);
* ``random``: uniformly random actions (a floor).

Every trajectory becomes positions ``[K+1, U, 3]``; every method is scored by replaying them
on a :class:`~marl_irs.sim.Simulator` built with ``cfg.replace(assignment=...)`` (one code path
for all methods; for the learned policy under OI the replay equals the closed-loop rollout,
tests/test_eval.py checks it). The per-slot ``R̄(k)`` of every method, trajectory seed (training
seed) and scenario seed is kept, so every number of the report can be recomputed from it.

Scenario seeds (:class:`ScenarioSet`): seed 0 is the fixed paper scenario; seed ``j >= 1``
jitters it, each train's start by ``U(-jitter_train_m, jitter_train_m)`` along its track and
the BS by ``U(-jitter_bs_m, jitter_bs_m)`` in x and y (the SU point follows the BS), drawn from
``numpy.random.default_rng(j)``. The ``random`` assignment of scenario ``j`` is drawn from the
simulator seeded with ``10_000 + j``.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import Tensor

from marl_irs.config import EnvConfig
from marl_irs.controllers import (
    Controller,
    RandomController,
    StaticController,
    plan_oracle,
    rollout,
)
from marl_irs.scenario import default_schedule
from marl_irs.sim import Simulator

log = logging.getLogger(__name__)

__all__ = [
    "ASSIGNMENT_OF",
    "MethodSpec",
    "PAPER_METHODS",
    "paper_methods",
    "ReplayController",
    "ScenarioSet",
    "TrajectorySet",
    "EvalResult",
    "build_trajectories",
    "score_methods",
    "fixed_altitude_methods",
    "method_table",
]

#: the paper's assignment schemes -> :func:`marl_irs.assignment.solve` methods
ASSIGNMENT_OF = {"OI": "exact", "SI": "equal", "RI": "random"}
SCORE_SEED_OFFSET = 10_000


# ----------------------------------------------------------------------------------------
# scenarios
# ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ScenarioSet:
    """Scenario seeds of the evaluation: ``0`` = the paper scenario, ``j >= 1`` jittered."""

    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    jitter_train_m: float = 150.0
    jitter_bs_m: float = 20.0

    def config(self, cfg: EnvConfig, seed: int) -> EnvConfig:
        """The paper-layout config of scenario ``seed`` (``cfg`` itself for seed 0)."""
        cfg = cfg.replace(layout="paper")
        if int(seed) == 0:
            return cfg
        rng = np.random.default_rng(int(seed))
        track, starts, direction = default_schedule(cfg)
        starts = [float(s + rng.uniform(-self.jitter_train_m, self.jitter_train_m)) for s in starts]
        x, y, z = cfg.bs_m
        bs = (
            float(x + rng.uniform(-self.jitter_bs_m, self.jitter_bs_m)),
            float(y + rng.uniform(-self.jitter_bs_m, self.jitter_bs_m)),
            float(z),
        )
        train = dataclasses.replace(
            cfg.train, track=tuple(track), start_s_m=tuple(starts), direction=tuple(direction)
        )
        return cfg.replace(bs_m=bs, train=train)

    def describe(self) -> str:
        return (
            f"scenario seeds {list(self.seeds)}: seed 0 = the fixed paper scenario, seed j >= 1 "
            f"= train starts jittered by U(±{self.jitter_train_m:g} m) along the track and the "
            f"BS by U(±{self.jitter_bs_m:g} m) in x, y"
        )


# ----------------------------------------------------------------------------------------
# replay
# ----------------------------------------------------------------------------------------
class ReplayController(Controller):
    """Steer to recorded positions: at slot ``t`` move to ``positions[t + 1]``.

    ``positions``: ``[K+1, U, 3]`` (same for every env) or ``[K+1, B, U, 3]``. The recorded
    moves are feasible (C6, C7), so the replay reproduces them exactly (up to float rounding).
    After the last recorded slot the UAVs hover.
    """

    name = "replay"

    def __init__(self, positions: Tensor | np.ndarray) -> None:
        p = torch.as_tensor(np.asarray(positions), dtype=torch.float64)
        if p.dim() == 3:
            p = p.unsqueeze(1)
        if p.dim() != 4 or p.shape[-1] != 3:
            raise ValueError(
                f"positions must be [K+1, U, 3] or [K+1, B, U, 3], got {tuple(p.shape)}"
            )
        self.positions = p

    def act(self, sim: Simulator) -> Tensor:
        step = sim.cfg.uav.v_max_mps * sim.cfg.dt_s
        p = self.positions
        k = (sim.t + 1).clamp_max(p.shape[0] - 1).cpu()
        b_idx = torch.arange(sim.batch_size) % p.shape[1]
        target = p[k, b_idx].to(device=sim.device, dtype=sim.dtype)  # [B, U, 3]
        out = (target - sim.uav) / step
        done = (sim.t + 1 >= p.shape[0]).to(sim.device)
        return torch.where(done[:, None, None], torch.zeros_like(out), out)


# ----------------------------------------------------------------------------------------
# methods
# ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class MethodSpec:
    """A method of the report: trajectory ``trajectory`` flown under scheme ``scheme``."""

    key: str
    label: str
    trajectory: str
    scheme: str  # OI | SI | RI
    reading: str  # "learned" | "oracle" | "baseline"

    @property
    def assignment(self) -> str:
        return ASSIGNMENT_OF[self.scheme]


def paper_methods(ri_plan: str = "equal", ri_draw_row: bool = True) -> tuple[MethodSpec, ...]:
    """The paper's four methods in both readings (learned / oracle trajectory) and a floor.

    ``ri_plan``: what the OU-RI oracle plans with: ``equal`` (default; the random assignment's
    expected split, so the plan maximises the expected objective rather than one draw) or
    ``random`` (one seeded draw per cell, which the DP then over-fits). ``ri_draw_row`` adds
    the other one as an extra row.
    """
    other = "random" if ri_plan == "equal" else "equal"
    rows = [
        MethodSpec("su_oi", "SU-OI", "su", "OI", "baseline"),
        MethodSpec("ou_ri_learned", "OU-RI (learned traj.)", "learned", "RI", "learned"),
        MethodSpec("ou_si_learned", "OU-SI (learned traj.)", "learned", "SI", "learned"),
        MethodSpec("ou_oi_learned", "OU-OI (learned)", "learned", "OI", "learned"),
        MethodSpec("ou_ri_oracle", "OU-RI (oracle traj.)", f"oracle:{ri_plan}", "RI", "oracle"),
        MethodSpec("ou_si_oracle", "OU-SI (oracle traj.)", "oracle:equal", "SI", "oracle"),
        MethodSpec("ou_oi_oracle", "OU-OI (oracle)", "oracle:fast", "OI", "oracle"),
    ]
    if ri_draw_row:
        rows.append(
            MethodSpec(
                f"ou_ri_oracle_{other}",
                f"OU-RI (oracle traj. planned with {other})",
                f"oracle:{other}",
                "RI",
                "oracle",
            )
        )
    rows.append(MethodSpec("random_oi", "random policy, OI", "random", "OI", "baseline"))
    return tuple(rows)


PAPER_METHODS: tuple[MethodSpec, ...] = paper_methods()


def fixed_altitude_methods(altitudes: Iterable[float]) -> tuple[MethodSpec, ...]:
    """Fig. 10's fixed-altitude baselines (optimised horizontal path, OI)."""
    return tuple(
        MethodSpec(
            f"fa{int(h)}_oi", f"fixed altitude {h:g} m, OI", f"fa:{float(h):g}", "OI", "oracle"
        )
        for h in altitudes
    )


def method_table(
    altitudes: Iterable[float] = (100.0, 200.0, 300.0),
    learned: bool = True,
    ri_plan: str = "equal",
    ri_draw_row: bool = True,
) -> tuple[MethodSpec, ...]:
    """All methods of the paper report (the learned ones only if there is a policy)."""
    ms = paper_methods(ri_plan, ri_draw_row) + fixed_altitude_methods(altitudes)
    return tuple(m for m in ms if learned or m.trajectory != "learned")


# ----------------------------------------------------------------------------------------
# trajectories
# ----------------------------------------------------------------------------------------
@dataclass
class TrajectorySet:
    """Positions ``[R, S, K+1, U, 3]`` per trajectory kind (``R`` = 1 except for ``learned``,
    one per policy) over the scenario seeds ``S``; ``seconds`` = wall time to make each."""

    positions: dict[str, np.ndarray] = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)


def _positions_of(sim: Simulator, controller: Controller, seed: int) -> np.ndarray:
    res = rollout(sim, controller, seed=seed)
    return res.positions[:, 0].double().cpu().numpy()  # [K+1, U, 3]


def _policy_controller(actor) -> Controller:
    from marl_irs.training.evaluation import PolicyController

    return PolicyController(actor)


def build_trajectories(
    cfg: EnvConfig,
    scenarios: ScenarioSet,
    kinds: Sequence[str],
    *,
    actors: Sequence = (),
    grid_kw: dict | None = None,
    plan_cfg: EnvConfig | None = None,
    reuse: TrajectorySet | None = None,
    on_progress: Callable[[str], None] | None = None,
    fly_assignment: str = "exact",
) -> TrajectorySet:
    """Make the trajectories ``kinds`` on every scenario seed.

    Args:
        cfg: the base config (its paper layout is jittered per seed).
        kinds: ``su``, ``learned``, ``random``, ``oracle:<plan method>`` (the DP oracle planned
            with assignment ``fast`` | ``equal`` | ``random``), ``fa:<altitude>`` (fixed altitude,
            planned with ``fast``).
        actors: the trained policies (``learned`` is flown closed-loop under OI on ``cfg``).
        grid_kw: oracle grid options (:func:`marl_irs.controllers.make_grid`).
        plan_cfg: config the oracles plan on (default ``cfg``; e.g. the continuous-phase model
            when scoring b-bit quantisation, whose per-cell planning is ~5x slower).
        reuse: take kinds already in this set instead of recomputing them.
        fly_assignment: the assignment the learned policy flies under (its observation holds
            the last R̄, so the path depends on it; OI = ``exact``).
    """
    out = TrajectorySet()
    pcfg = plan_cfg or cfg
    say = on_progress or (lambda s: log.info(s))
    for kind in kinds:
        if reuse is not None and kind in reuse.positions:
            out.positions[kind] = reuse.positions[kind]
            out.seconds[kind] = reuse.seconds.get(kind, 0.0)
            continue
        t0 = time.perf_counter()
        per_r: list[list[np.ndarray]] = []
        if kind == "learned":
            if not actors:
                raise ValueError("the 'learned' trajectory needs at least one policy")
            for actor in actors:
                row = []
                for s in scenarios.seeds:
                    sim = Simulator(
                        scenarios.config(cfg, s).replace(assignment=fly_assignment),
                        1,
                        seed=SCORE_SEED_OFFSET + s,
                    )
                    row.append(_positions_of(sim, _policy_controller(actor), SCORE_SEED_OFFSET + s))
                per_r.append(row)
        else:
            row = []
            for s in scenarios.seeds:
                if kind == "su":
                    sim = Simulator(scenarios.config(cfg, s).replace(assignment="fast"), 1, seed=s)
                    row.append(_positions_of(sim, StaticController(), s))
                elif kind == "random":
                    sim = Simulator(scenarios.config(cfg, s).replace(assignment="fast"), 1, seed=s)
                    row.append(_positions_of(sim, RandomController(seed=SCORE_SEED_OFFSET + s), s))
                elif kind.startswith("oracle:"):
                    sim = Simulator(scenarios.config(pcfg, s), 1, seed=s)
                    sim.reset(seed=s)
                    plan = plan_oracle(sim, 0, grid_kw=grid_kw, method=kind.split(":", 1)[1])
                    row.append(plan.positions.double().cpu().numpy())
                elif kind.startswith("fa:"):
                    h = float(kind.split(":", 1)[1])
                    sim = Simulator(scenarios.config(pcfg, s), 1, seed=s)
                    sim.reset(seed=s)
                    plan = plan_oracle(sim, 0, grid_kw=grid_kw, method="fast", altitude_m=h)
                    row.append(plan.positions.double().cpu().numpy())
                else:
                    raise ValueError(f"unknown trajectory kind {kind!r}")
            per_r.append(row)
        out.positions[kind] = np.stack([np.stack(r) for r in per_r])
        out.seconds[kind] = time.perf_counter() - t0
        say(f"trajectory {kind}: {out.seconds[kind]:.1f} s")
    return out


# ----------------------------------------------------------------------------------------
# scoring
# ----------------------------------------------------------------------------------------
@dataclass
class EvalResult:
    """Per-slot ``R̄(k)`` of every method: ``min_rate_bps[key]`` ``[R, S, K]`` (bit/s),
    ``objective(key)`` = ``Σ_k R̄(k)`` ``[R, S]``, ``rates_bps[key]`` ``[R, S, K, M]``."""

    cfg: EnvConfig
    scenarios: ScenarioSet
    methods: tuple[MethodSpec, ...]
    min_rate_bps: dict[str, np.ndarray]
    rates_bps: dict[str, np.ndarray]
    trajectories: TrajectorySet

    def objective(self, key: str) -> np.ndarray:
        return self.min_rate_bps[key].sum(-1)

    def spec(self, key: str) -> MethodSpec:
        for m in self.methods:
            if m.key == key:
                return m
        raise KeyError(key)

    def to_dict(self) -> dict:
        return {
            "methods": [dataclasses.asdict(m) for m in self.methods],
            "scenario_seeds": list(self.scenarios.seeds),
            "min_rate_bps": {k: v.tolist() for k, v in self.min_rate_bps.items()},
        }


def score_positions(
    cfg: EnvConfig, positions: np.ndarray, assignment: str, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """``R̄(k)`` ``[K]`` and rates ``[K, M]`` of recorded positions ``[K+1, U, 3]`` replayed on
    ``cfg`` (paper layout) with ``assignment``."""
    c = cfg.replace(assignment=assignment, reward="minrate")
    sim = Simulator(c, 1, seed=seed, dtype=torch.float64)
    res = rollout(sim, ReplayController(positions), seed=seed)
    return res.min_rate_bps[:, 0].numpy(), res.rates_bps[:, 0].numpy()


def score_methods(
    cfg: EnvConfig,
    scenarios: ScenarioSet,
    methods: Sequence[MethodSpec],
    trajectories: TrajectorySet,
    assignment_of: dict[str, str] | None = None,
) -> EvalResult:
    """Replay every method's trajectory under its assignment on every scenario seed.

    ``assignment_of`` overrides the scheme -> solver map (e.g. ``{"OI": "fast"}`` where exact
    CP-SAT per slot is too slow, as on the 1024-element realistic preset)."""
    amap = {**ASSIGNMENT_OF, **(assignment_of or {})}
    mins: dict[str, np.ndarray] = {}
    rates_bps: dict[str, np.ndarray] = {}
    for m in methods:
        pos = trajectories.positions[m.trajectory]  # [R, S, K+1, U, 3]
        rr, ra = [], []
        for r in range(pos.shape[0]):
            row_m, row_r = [], []
            for j, s in enumerate(scenarios.seeds):
                mr, rt = score_positions(
                    scenarios.config(cfg, s), pos[r, j], amap[m.scheme], SCORE_SEED_OFFSET + s
                )
                row_m.append(mr)
                row_r.append(rt)
            rr.append(np.stack(row_m))
            ra.append(np.stack(row_r))
        mins[m.key] = np.stack(rr)
        rates_bps[m.key] = np.stack(ra)
    return EvalResult(cfg, scenarios, tuple(methods), mins, rates_bps, trajectories)
