"""Evaluation during and after training: fixed held-out scenarios, deterministic actions.

Two scenario sets: the paper scenario (``paper``) and ``eval.random_scenarios`` random layouts
drawn from ``eval.scenario_seed``, never a training seed (``heldout``). Every episode runs the
full horizon with the ``eval.assignment`` method (exact by default) and the ``minrate``
bookkeeping (no early termination), so ``sum_min_rate_bps`` is the paper's objective
``sum_k R̄(k)``. The learned policy is compared with the static (SU) and random controllers,
and on the paper scenario with the DP oracle when ``eval.oracle`` is set and there is one UAV.

Metric names (docs/metrics.md): ``eval/<set>/<controller>/<quantity>`` with ``<set>`` one of
``paper`` | ``heldout`` and ``<controller>`` one of ``policy`` | ``static`` | ``random`` |
``oracle`` (paper only), plus the ratios ``eval/paper/oracle_fraction`` and
``eval/paper/over_static`` (the learned policy over the oracle / the static controller).

Determinism: by default ``exact`` runs with no wall-clock cap (``eval.time_limit_s = None``),
bounded only by its deterministic work budget (``eval.work_limit``), so the numbers depend on
the seeds and the policy, not on the machine. The slot assignments that ``exact`` returned
without certifying ``eval.rel_gap`` are counted per set and controller,
``eval/<set>/<controller>/uncertified_slots`` (:func:`rollout_counted`; 0: every reported
number rests on certified assignments).
"""

from __future__ import annotations

import io
import logging
import re
import warnings
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict
from torch import Tensor
from torchrl.envs.utils import ExplorationType, set_exploration_type

from marl_irs.assignment import AssignmentNotProvenWarning
from marl_irs.config import EnvConfig
from marl_irs.controllers import (
    Controller,
    GreedyController,
    OracleController,
    RandomController,
    ReferenceController,
    RolloutResult,
    StaticController,
    best_per_env,
    rollout,
)
from marl_irs.envs import GROUP
from marl_irs.sim import Simulator
from marl_irs.training.config import REFERENCE_STARTS, EvalConfig, TrainConfig

log = logging.getLogger(__name__)

#: scenario set -> its name in the metric names
SETS = {"paper": "paper", "random": "heldout"}
#: the learned policy's Σ_k R̄(k) on the paper scenario (bit/s)
PAPER_METRIC = "eval/paper/policy/sum_min_rate_bps"
#: the same, averaged over the held-out random layouts (bit/s)
HELDOUT_METRIC = "eval/heldout/policy/sum_min_rate_bps"
#: the learned policy's Σ_k R̄(k) over the oracle's, on the paper scenario
ORACLE_FRACTION = "eval/paper/oracle_fraction"
#: "... on 3 of 4 instance(s) ...": how many instances of one solve() call a warning is about
_INSTANCES = re.compile(r"on (\d+) of \d+ instance")


class PolicyController(Controller):
    """A TorchRL actor reading ``(GROUP, "observation")`` as a controller (deterministic
    actions)."""

    name = "policy"
    chooses_moves = False  # the actor's actions are the env's (residual ones too)

    def __init__(self, actor: torch.nn.Module) -> None:
        self.actor = actor

    def act(self, sim: Simulator) -> Tensor:
        param = next(self.actor.parameters(), None)  # the actor may live on another device
        dev = param.device if param is not None else sim.device
        obs = sim.observation().to(device=dev, dtype=torch.float32)
        b, u = obs.shape[:2]
        group = TensorDict({"observation": obs}, batch_size=(b, u), device=dev)
        td = TensorDict({GROUP: group}, batch_size=(b,), device=dev)
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            self.actor(td)
        return td.get((GROUP, "action")).to(device=sim.device, dtype=sim.dtype)


def eval_config(cfg: EnvConfig, ev: EvalConfig, layout: str) -> EnvConfig:
    """The evaluation variant of a training env config: full horizons and the eval assignment
    with its exact settings (``rel_gap``, ``time_limit_s``, ``work_limit``)."""
    return cfg.replace(
        assignment=ev.assignment,
        assignment_rel_gap=ev.rel_gap,
        assignment_time_limit_s=ev.time_limit_s,
        assignment_work_limit=ev.work_limit,
        layout=layout,
        reward="minrate",
        episode_mode="trajectory",  # a hill-climb-trained policy is flown on the moving trains
    )


def baseline_env(cfg: EnvConfig) -> EnvConfig:
    """The env config the baselines (controllers that choose their moves: static, random,
    greedy, the oracle and the reference) are flown on: ``cfg`` without a policy's action
    parametrisation and observation (``action_base = "none"``, ``residual_power = 1``,
    ``base_scores = False``, ``base_levels = 3``, ``observation = "absolute"``). Those decide
    nothing for such a controller, whose moves :meth:`~marl_irs.sim.Simulator.action_for`
    maps to actions; on a residual env they would only add a greedy lookahead per slot and a
    round trip through the residual (float rounding). So policies of every parametrisation
    are scored against the same baselines, and share their cache entry
    (:mod:`marl_irs.training.baseline_cache`).
    """
    return cfg.replace(
        action_base="none",
        residual_power=1.0,
        base_scores=False,
        base_levels=3,
        observation="absolute",
    )


def scenario_sims(cfg: EnvConfig, ev: EvalConfig) -> dict[str, Simulator]:
    """The paper scenario and, with ``ev.random_scenarios > 0``, the held-out random layouts
    of ``ev.scenario_seed``, as evaluation simulators of ``cfg``."""
    sims = {"paper": Simulator(eval_config(cfg, ev, "paper"), 1, seed=ev.scenario_seed)}
    if ev.random_scenarios > 0:
        rcfg = eval_config(cfg, ev, "random")
        sims["random"] = Simulator(rcfg, ev.random_scenarios, seed=ev.scenario_seed)
    return sims


def uncertified_count(caught: list[warnings.WarningMessage]) -> int:
    """Assignment instances that ``solve(method="exact")`` returned without certifying its
    ``rel_gap``, from the :class:`~marl_irs.assignment.AssignmentNotProvenWarning` (and
    subclass) warnings it issued: each names ``k of B`` instances of one batched call (an
    ``n_uncertified`` attribute of the warning, where set, takes precedence; a warning naming no
    count counts once). Other warnings are ignored."""
    n = 0
    for w in caught:
        if not issubclass(w.category, AssignmentNotProvenWarning):
            continue
        k = getattr(w.message, "n_uncertified", None)
        if k is None:
            found = _INSTANCES.search(str(w.message))
            k = int(found.group(1)) if found else 1
        n += int(k)
    return n


def rollout_counted(
    sim: Simulator, controller: Controller, seed: int | None
) -> tuple[RolloutResult, int]:
    """:func:`marl_irs.controllers.rollout` of one episode, with the number of slot assignment
    instances (environments x slots, the reset's included) left uncertified
    (:func:`uncertified_count`). Those warnings are consumed; other warnings are re-issued."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", AssignmentNotProvenWarning)
        result = rollout(sim, controller, seed=seed)
    for w in caught:
        if not issubclass(w.category, AssignmentNotProvenWarning):
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno, source=w.source)
    return result, uncertified_count(caught)


class Evaluator:
    """Evaluate policies on the held-out scenarios of a :class:`TrainConfig`.

    Baselines (static, random and, for one UAV, the oracle on the paper scenario) are run once,
    at construction; :meth:`run` rolls the policy out on the same scenarios.
    """

    def __init__(self, cfg: TrainConfig, baseline_cache: Path | None = None) -> None:
        """``baseline_cache``: a directory where the greedy and reference rollouts of
        ``eval.reference`` are kept and reused (:mod:`marl_irs.training.baseline_cache`)."""
        self.cfg = cfg
        ev = cfg.eval
        #: controller -> scenario set -> uncertified slot assignments of its last rollouts
        self.uncertified: dict[str, dict[str, int]] = {}
        self.sims = scenario_sims(cfg.env, ev)  # the policy's
        plain = baseline_env(cfg.env)  # the baselines': the same scenarios, moves as actions
        self.baseline_sims = self.sims if plain == cfg.env else scenario_sims(plain, ev)
        self.baselines = {
            "static": self.run_controller(StaticController(), "static"),
            "random": self.run_controller(RandomController(seed=ev.scenario_seed), "random"),
        }
        if ev.oracle and cfg.env.n_uav == 1:
            # planned with the fast assignment on the grid, replayed with the eval assignment
            oracle = OracleController(method="fast")
            self.baselines["oracle"] = self.run_controller(oracle, "oracle", sets=("paper",))
        if ev.reference:
            self._reference_baselines(baseline_cache)
        #: set -> controller -> Σ_k R̄(k) per layout of the newest :meth:`run` (bit/s)
        self.per_layout: dict[str, dict[str, list[float]]] = {}

    def _reference_baselines(self, cache: Path | None) -> None:
        """The greedy and reference rollouts, from ``cache`` where it holds them."""
        from marl_irs.training import baseline_cache as bc

        if cache is not None:
            cache, key = Path(cache), bc.cache_key(self.cfg)
            stored = bc.load_baselines(cache, key)
            if stored is not None:
                log.info("evaluation: greedy and reference rollouts from %s/%s.npz", cache, key)
                self.baselines.update(stored[0])
                self.uncertified.update(stored[1])
                return
        # planned with the fast assignment, replayed (scored) with the eval assignment
        # greedy with the eval assignment: the reference's own greedy candidate, so the
        # reference is never below it on any layout
        ev = self.cfg.eval
        plan = ev.greedy_assignment  # greedy's lookahead (None: the eval's)
        self.baselines["greedy"] = self.run_controller(GreedyController(plan))
        reference = reference_controller(plan, REFERENCE_STARTS[ev.reference_starts])
        planned = self.run_controller(reference, "reference")
        # never below the greedy baseline on a layout, by construction: the planner compares
        # with greedy flown on its own one-environment copy, which can end elsewhere
        greedy = self.baselines["greedy"]
        self.baselines["reference"] = {k: best_per_env(r, greedy[k]) for k, r in planned.items()}
        if cache is not None:
            names = ("greedy", "reference")
            bc.save_baselines(
                cache,
                key,
                (
                    {n: self.baselines[n] for n in names},
                    {n: self.uncertified[n] for n in names},
                ),
            )

    def run_controller(
        self,
        controller: Controller,
        name: str | None = None,
        sets: tuple[str, ...] | None = None,
    ) -> dict[str, RolloutResult]:
        """One full episode of ``controller`` on every held-out scenario set (or on ``sets``):
        a controller that chooses its moves on :attr:`baseline_sims`, a policy on
        :attr:`sims`; the uncertified slot assignments go to ``self.uncertified[name]`` (default
        ``controller.name``) and, where there are any, to a logged warning."""
        name = name or controller.name
        sims = self.baseline_sims if controller.chooses_moves else self.sims
        runs, counts = {}, {}
        for k in sets or tuple(sims):
            sim = sims[k]
            runs[k], counts[k] = rollout_counted(sim, controller, self.cfg.eval.scenario_seed)
            if counts[k]:
                log.warning(
                    "evaluation: %d slot assignment(s) of %s on the %s set were not certified "
                    "within eval.rel_gap = %g (eval/%s/%s/uncertified_slots)",
                    counts[k],
                    name,
                    SETS[k],
                    self.cfg.eval.rel_gap,
                    SETS[k],
                    name,
                )
        self.uncertified[name] = counts
        return runs

    def _summarise(self, controller: str, runs: dict[str, RolloutResult]) -> dict[str, float]:
        """``eval/<set>/<controller>/sum_min_rate_bps`` (mean over the set's scenarios),
        ``.../mean_min_rate_bps`` (the same per slot) and ``.../uncertified_slots`` (slot
        assignments of the set's episodes that ``exact`` left uncertified) for every scenario
        set of ``runs``."""
        m: dict[str, float] = {}
        counts = self.uncertified.get(controller, {})
        for where, r in runs.items():
            name = SETS[where]
            value = float(r.objective.mean())
            m[f"eval/{name}/{controller}/sum_min_rate_bps"] = value
            m[f"eval/{name}/{controller}/mean_min_rate_bps"] = value / max(
                1, r.min_rate_bps.shape[0]
            )
            m[f"eval/{name}/{controller}/uncertified_slots"] = float(counts.get(where, 0))
        return m

    def run(self, actor: torch.nn.Module) -> tuple[dict[str, float], np.ndarray | None]:
        """Metrics ``eval/<set>/<controller>/...`` for the policy and the baselines, their
        ratios on the paper scenario, and a trajectory figure."""
        runs = self.run_controller(PolicyController(actor), "policy")
        metrics = self._summarise("policy", runs)
        for name, b in self.baselines.items():
            metrics.update(self._summarise(name, b))
        pol = metrics[PAPER_METRIC]
        metrics["eval/paper/over_static"] = pol / max(
            metrics["eval/paper/static/sum_min_rate_bps"], 1e-30
        )
        if "oracle" in self.baselines:
            metrics[ORACLE_FRACTION] = pol / max(
                metrics["eval/paper/oracle/sum_min_rate_bps"], 1e-30
            )
        self.per_layout = {
            SETS[k]: {
                name: per_layout(r[k])
                for name, r in (("policy", runs), *self.baselines.items())
                if k in r
            }
            for k in runs
        }
        if "reference" in self.baselines:
            metrics.update(layout_ratios(self.per_layout))
        figure = None
        if self.cfg.eval.figure:
            shown = {"policy": runs["paper"], "static": self.baselines["static"]["paper"]}
            if "oracle" in self.baselines:
                shown["oracle"] = self.baselines["oracle"]["paper"]
            figure = trajectory_figure(self.sims["paper"], shown)
        return metrics, figure


def per_layout(r: RolloutResult) -> list[float]:
    """``Σ_k R̄(k)`` of each environment (layout) of a rollout, bit/s."""
    return [float(v) for v in r.objective.double().cpu()]


def layout_ratios(table: dict[str, dict[str, list[float]]]) -> dict[str, float]:
    """``eval/<set>/reference_fraction`` and ``eval/<set>/over_greedy``: the mean over the set's
    layouts of the policy's ``Σ_k R̄(k)`` over the reference's / the greedy controller's on the
    same layout (each layout scored against its own planner; the layout is the unit), and
    ``eval/<set>/reference_fraction_min`` (the worst layout)."""
    out: dict[str, float] = {}
    for name, rows in table.items():
        pol = np.asarray(rows["policy"])
        for other, key in (("reference", "reference_fraction"), ("greedy", "over_greedy")):
            if other in rows:
                ratio = pol / np.maximum(np.asarray(rows[other]), 1e-30)
                out[f"eval/{name}/{key}"] = float(ratio.mean())
                if other == "reference":
                    out[f"eval/{name}/{key}_min"] = float(ratio.min())
    return out


def reference_controller(
    greedy_method: str | None = None, starts: tuple[str, ...] = REFERENCE_STARTS["all"]
) -> Controller:
    """The per-layout reference of the evaluation
    (:class:`marl_irs.controllers.ReferenceController`: the strengthened DP for one UAV,
    iterated best response for several; never below greedy), without the ``exact`` polish of
    the refined path (it adds a median 0.05 % for 10-25 s per one-UAV layout,
    docs/results_reference.md). ``greedy_method``: the assignment its greedy candidate plans
    with (``eval.greedy_assignment``; None: the simulator's); ``starts``: the best-response
    starts of several UAVs (``eval.reference_starts``)."""
    return ReferenceController(polish=False, greedy_method=greedy_method, starts=starts)


def trajectory_figure(sim: Simulator, runs: dict[str, RolloutResult]) -> np.ndarray:
    """Top view, altitude and R̄(k) of the first env's episodes, as an RGB ``uint8`` array."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    bs = sim.bs[0].double().cpu().numpy()
    ax = axes[0]
    ax.plot(*bs[:2], "k^", ms=9, label="BS")
    verts = sim.trains.vertices[0].double().cpu().numpy()
    for k in range(verts.shape[0]):
        ax.plot(verts[k, :, 0], verts[k, :, 1], color="0.6", lw=1)
    for name, r in runs.items():
        p = r.positions[:, 0].cpu().numpy()  # [K+1, U, 3] of the first env
        for u in range(p.shape[1]):
            ax.plot(p[:, u, 0], p[:, u, 1], "-", label=name if u == 0 else None)
            ax.plot(p[0, u, 0], p[0, u, 1], "o", color="k", ms=3)
        axes[1].plot(p[:, :, 2], label=name)
        slots = np.arange(1, r.min_rate_bps.shape[0] + 1)
        axes[2].plot(slots, r.min_rate_bps[:, 0].cpu().numpy(), label=name)
    x0, x1, y0, y1 = sim.cfg.area_m
    ax.set_xlim(x0 - 300, x1 + 300)
    ax.set_ylim(min(y0, -50) - 100, y1 + 100)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("top view (paper scenario)")
    ax.legend(fontsize=7)
    axes[1].set_xlabel("slot k")
    axes[1].set_ylabel("altitude [m]")
    axes[2].set_xlabel("slot k")
    axes[2].set_ylabel("R̄(k) [bit/s]")
    axes[2].legend(fontsize=7)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80)
    plt.close(fig)
    buf.seek(0)
    img = plt.imread(buf)
    return (img[..., :3] * 255).astype(np.uint8)


def save_figure(image: np.ndarray, path: Path) -> None:
    """Write an RGB array as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path.parent.mkdir(parents=True, exist_ok=True)
    plt.imsave(path, image)
