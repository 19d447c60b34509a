"""Algorithm 1 read as a hill-climb per slot (issue 15, item 3): train on the frozen-train
episodes of :mod:`marl_irs.sim.hillclimb`, then fly the policy two ways against the DP oracle.

* **(a) feedback** -- the hill-climb-trained policy flown on the normal moving-train paper
  episode, one action per slot: the training's own evaluation
  (:class:`marl_irs.training.evaluation.Evaluator`, ``eval.assignment``, trains moving), scored
  by ``Σ_k R̄(k)`` against the DP oracle. One move of at most ``v_max dt`` per slot: the speed
  limit C6 holds between slots.
* **(b) Algorithm 1 literally** (:func:`algorithm1`) -- at each slot ``k = 1..H`` the trains are
  frozen at slot ``k`` and the policy takes up to ``T_max`` steps from where the previous slot's
  inner loop left the UAV, the loop ending when ``R̄`` falls (or a UAV leaves the band, or
  ``T_max``); reported per slot: ``R̄`` at the loop's end (where the UAV is), its peak over the
  loop, and the best ``R̄`` over the oracle's grid at slot ``k`` (:func:`grid_best`, no speed
  limit). A slot may move the UAV up to ``T_max v_max dt``: C6 does **not** hold between
  slots, so (b)'s ``Σ_k R̄`` is no trajectory the oracle could fly.
"""

from __future__ import annotations

import json
import math
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from marl_irs.assignment import AssignmentNotProvenWarning
from marl_irs.config import EnvConfig
from marl_irs.controllers import Controller
from marl_irs.controllers.grid import make_grid
from marl_irs.evaluation.logs import read_summary
from marl_irs.evaluation.machine import machine_info
from marl_irs.evaluation.runs import train_policies
from marl_irs.scenario import Scenario
from marl_irs.sim import Simulator, slot_rates
from marl_irs.training import load_policy
from marl_irs.training.config import EvalConfig
from marl_irs.training.evaluation import PolicyController, uncertified_count

__all__ = [
    "HILLCLIMB_OVERRIDES",
    "Algorithm1Result",
    "algorithm1",
    "algorithm1_config",
    "feedback_metrics",
    "grid_best",
    "render",
    "run_study",
]

#: the ``train/sac.py`` overrides of the hill-climb training (``env.hillclimb_steps`` added)
HILLCLIMB_OVERRIDES = ("env.n_uav=1", "env.episode_mode=hillclimb", "env.reward=paper")
#: the paper-scenario metrics of the training's evaluation that (a) reports
_FEEDBACK_KEYS = {
    "policy": ("eval/paper/policy/sum_min_rate_bps", "eval/policy/paper/sum_min_rate_bps"),
    "oracle": ("eval/paper/oracle/sum_min_rate_bps", "eval/oracle/paper/sum_min_rate_bps"),
    "static": ("eval/paper/static/sum_min_rate_bps", "eval/static/paper/sum_min_rate_bps"),
    "random": ("eval/paper/random/sum_min_rate_bps", "eval/random/paper/sum_min_rate_bps"),
}


@dataclass
class Algorithm1Result:
    """One execution of Algorithm 1 (``K`` slots, environment 0 of the paper layout).

    Attributes:
        start_bps, end_bps, peak_bps: ``[K]`` ``R̄`` (bit/s) at the start of slot ``k``'s inner
            loop (trains frozen at ``k``, the UAV where the previous loop ended), at its end,
            and the largest over the loop (the start included).
        best_bps: ``[K]`` the best ``R̄`` over the oracle's grid at slot ``k`` (``nan``: not
            computed).
        steps: ``[K]`` inner steps run; fell / left_band: ``[K]`` how the loop ended (neither:
            ``T_max`` steps).
        moved_m: ``[K]`` distance between the UAV's positions at the loop's start and end.
        positions: ``[K+1, U, 3]`` the UAV at the start and after each slot's loop.
        uncertified: slot assignments ``exact`` left uncertified.
    """

    start_bps: np.ndarray
    end_bps: np.ndarray
    peak_bps: np.ndarray
    best_bps: np.ndarray
    steps: np.ndarray
    fell: np.ndarray
    left_band: np.ndarray
    moved_m: np.ndarray
    positions: np.ndarray
    uncertified: int = 0

    def summary(self, step_m: float) -> dict[str, Any]:
        """Sums over the slots, the loops' endings and the moves against ``step_m``
        (``v_max dt``, C6)."""
        best = float(self.best_bps.sum())
        return {
            "sum_end_bps": float(self.end_bps.sum()),
            "sum_peak_bps": float(self.peak_bps.sum()),
            "sum_best_bps": best,
            "end_over_best": float(self.end_bps.sum()) / best if best > 0 else math.nan,
            "peak_over_best": float(self.peak_bps.sum()) / best if best > 0 else math.nan,
            "slots": int(self.end_bps.size),
            "mean_steps": float(self.steps.mean()),
            "slots_fell": int(self.fell.sum()),
            "slots_left_band": int(self.left_band.sum()),
            "slots_t_max": int((~self.fell & ~self.left_band).sum()),
            "max_moved_m": float(self.moved_m.max()),
            "slots_over_speed_limit": int((self.moved_m > step_m * (1 + 1e-6)).sum()),
            "uncertified": self.uncertified,
        }

    def to_dict(self) -> dict[str, Any]:
        return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in vars(self).items()}


def algorithm1_config(cfg: EnvConfig, ev: EvalConfig | None, steps: int) -> EnvConfig:
    """The env config of (b): the paper layout in hill-climb mode with ``T_max = steps``, the
    paper reward (its terminations end the inner loop) and the evaluation's assignment
    settings (``ev``; ``None`` keeps ``cfg``'s)."""
    kw: dict[str, Any] = {}
    if ev is not None:
        kw = {
            "assignment": ev.assignment,
            "assignment_rel_gap": ev.rel_gap,
            "assignment_time_limit_s": ev.time_limit_s,
            "assignment_work_limit": ev.work_limit,
        }
    return cfg.replace(
        layout="paper", reward="paper", episode_mode="hillclimb", hillclimb_steps=steps, **kw
    )


def algorithm1(
    controller: Controller,
    cfg: EnvConfig,
    *,
    best: bool = True,
    grid_kw: dict | None = None,
) -> Algorithm1Result:
    """Algorithm 1 literally on ``cfg`` (hill-climb mode, e.g. :func:`algorithm1_config`): for
    ``k = 1..horizon`` freeze the trains at slot ``k``, start the UAV where slot ``k-1``'s loop
    ended (slot 1: the scenario's start), run ``controller`` until the episode ends (``R̄``
    fell or a UAV left the band: terminated; ``hillclimb_steps``: truncated). ``best``: also
    :func:`grid_best` at every slot (one UAV)."""
    if cfg.episode_mode != "hillclimb":
        raise ValueError("algorithm1 needs env.episode_mode = 'hillclimb' (algorithm1_config)")
    sim = Simulator(cfg, 1, seed=0)
    sc0 = sim.sample_scenarios(1)
    pos = sc0.uav_start_m.clone()
    h = cfg.horizon
    rec: dict[str, list] = {k: [] for k in ("start", "end", "peak", "steps", "fell", "band")}
    moved, positions, trains_m = [], [pos[0].double().clone()], []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", AssignmentNotProvenWarning)
        for k in range(1, h + 1):
            sim.reset(scenario=Scenario(sc0.bs_m, pos, sc0.trains), slot=k)
            trains_m.append(sim.train_kinematics()[0][0].double().clone())
            start = float(sim.min_rate_bps[0])
            peak, n, fell, band = start, 0, False, False
            while not bool(sim.done[0]):
                out = sim.step(controller(sim))
                n += 1
                peak = max(peak, float(out.min_rate_bps[0]))
                band = bool(out.left_band[0].any())
                fell = bool(out.terminated[0]) and not band
            end_pos = sim.uav.clone()
            moved.append(float((end_pos - pos)[0].double().norm(dim=-1).max()))
            pos = end_pos
            positions.append(pos[0].double().clone())
            for key, v in zip(rec, (start, float(sim.min_rate_bps[0]), peak, n, fell, band)):
                rec[key].append(v)
    n_unc = uncertified_count(caught)
    best_bps = np.full(h, math.nan)
    if best and cfg.n_uav == 1:
        best_bps = grid_best(
            cfg, sc0.bs_m[0], sc0.uav_start_m[0, 0], torch.stack(trains_m), grid_kw=grid_kw
        )[0]
    return Algorithm1Result(
        start_bps=np.array(rec["start"]),
        end_bps=np.array(rec["end"]),
        peak_bps=np.array(rec["peak"]),
        best_bps=best_bps,
        steps=np.array(rec["steps"], dtype=np.int64),
        fell=np.array(rec["fell"], dtype=bool),
        left_band=np.array(rec["band"], dtype=bool),
        moved_m=np.array(moved),
        positions=torch.stack(positions).numpy(),
        uncertified=n_unc,
    )


def grid_best(
    cfg: EnvConfig,
    bs_m: Tensor,
    start_m: Tensor,
    trains_m: Tensor,
    *,
    grid_kw: dict | None = None,
    chunk: int = 8192,
) -> tuple[np.ndarray, np.ndarray]:
    """The best ``R̄`` of one UAV over the DP oracle's grid (:func:`make_grid` at ``start_m``,
    ``grid_kw``) for each slot's train positions ``trains_m [K, M, 3]``: the cells are scored
    with ``fast``, the best cell of each slot rescored with ``cfg.assignment``. Returns
    ``(best_bps [K], best_cell_m [K, 3])``; no speed limit: any cell at any slot."""
    grid = make_grid(cfg, start_m.double(), **(grid_kw or {}))
    pts = grid.points.to(torch.float32)
    k_n, c_n = trains_m.shape[0], pts.shape[0]
    table = torch.empty(k_n, c_n, dtype=torch.float64)
    bs = bs_m.to(torch.float32)
    for k in range(k_n):
        tr = trains_m[k].to(torch.float32)
        for lo in range(0, c_n, chunk):
            p = pts[lo : lo + chunk]
            n = p.shape[0]
            rates, _ = slot_rates(
                cfg, bs.expand(n, 3), p[:, None, :], tr.expand(n, -1, -1), method="fast", seed=0
            )
            table[k, lo : lo + n] = rates.amin(-1).double()
    cells = table.argmax(-1)
    best_m = pts[cells]  # [K, 3]
    rates, _ = slot_rates(cfg, bs.expand(k_n, 3), best_m[:, None, :], trains_m.float(), seed=0)
    rescored = rates.amin(-1).double()
    # rescoring can only refine the fast value of that cell; keep the larger of the two
    best = torch.maximum(rescored, table.max(-1).values)
    return best.numpy(), best_m.double().numpy()


def feedback_metrics(summary: dict) -> dict[str, float]:
    """(a) from a run's ``summary.json``: the paper-scenario ``Σ_k R̄(k)`` of the policy, the
    oracle, the static and random controllers (either metric naming) and the policy's fraction
    of the oracle."""
    ev = summary.get("eval", {})
    out = {}
    for name, keys in _FEEDBACK_KEYS.items():
        for key in keys:
            if key in ev:
                out[name] = float(ev[key])
                break
    if "policy" in out and out.get("oracle"):
        out["oracle_fraction"] = out["policy"] / out["oracle"]
    return out


def _evaluate_run(run_dir: Path, steps: int, grid_kw: dict | None) -> dict[str, Any]:
    """(a) and (b) of one finished run (its own eval settings; ``T_max = steps``)."""
    actor, tcfg = load_policy(run_dir)
    cfg = algorithm1_config(tcfg.env, tcfg.eval, steps)
    res = algorithm1(PolicyController(actor), cfg, grid_kw=grid_kw)
    step_m = cfg.uav.v_max_mps * cfg.dt_s
    s = read_summary(run_dir)
    return {
        "run": str(run_dir),
        "trained": {
            "episode_mode": tcfg.env.episode_mode,
            "reward": tcfg.env.reward,
            "hillclimb_steps": tcfg.env.hillclimb_steps,
            "frames": s.get("frames"),
            "wall_time_s": s.get("wall_time_s"),
            "seed": s.get("seed"),
        },
        "feedback": feedback_metrics(s),
        "algorithm1": {**res.summary(step_m), "slots_detail": res.to_dict()},
        "eval_assignment": cfg.assignment,
    }


def run_study(
    out: Path,
    *,
    steps: int = 20,
    extra: tuple[str, ...] = (),
    default_run: Path | None = None,
    threads: int = 1,
    grid_kw: dict | None = None,
) -> dict[str, Any]:
    """Train the hill-climb policy (``out/train``, reused if finished; overrides
    :data:`HILLCLIMB_OVERRIDES`, ``env.hillclimb_steps=steps``, then ``extra``), evaluate (a)
    and (b), and the same (b) for ``default_run`` (a default-formulation run) if given. Writes
    ``out/hillclimb_eval.json``; returns its content."""
    out = Path(out)
    overrides = [*HILLCLIMB_OVERRIDES, f"env.hillclimb_steps={steps}", *extra]
    (run,) = train_policies([out / "train"], [0], overrides, threads)
    result: dict[str, Any] = {
        "machine": machine_info(),
        "overrides": overrides,
        "steps": steps,
        "grid_kw": grid_kw,
        "hillclimb": _evaluate_run(run, steps, grid_kw),
    }
    if default_run is not None:
        result["default"] = _evaluate_run(Path(default_run), steps, grid_kw)
    (out / "hillclimb_eval.json").write_text(json.dumps(result, indent=1))
    return result


def _pct(x: float) -> str:
    return "n/a" if not math.isfinite(x) else f"{100 * x:.1f} %"


def render(result: dict[str, Any], command: str, commit: str) -> str:
    """The markdown report of :func:`run_study`'s result (``docs/results_hillclimb.md``)."""
    hc = result["hillclimb"]
    fb, a1, t, m = hc["feedback"], hc["algorithm1"], hc["trained"], result["machine"]
    k_n, t_max = a1["slots"], result["steps"]
    overrides = " ".join(result["overrides"])
    grid = result.get("grid_kw") or "its defaults: 27.5 m across, 50 m in altitude"
    if "default" in result:
        d = result["default"]
        default_row = _feedback_row(f"the default formulation (run `{d['run']}`)", d["feedback"])
    else:
        default_row = (
            "| the default formulation (`python train/sac.py env.n_uav=1`, commit ff0cb87, "
            "README; cited) | 132.55 | 134.43 | 98.6 % | 11.75 | 86.61 |"
        )
    head = (
        f"Command: `{command}`; {commit}; machine: {m['cpu']}, {m['cores']} cores, {m['date']}. "
        "The reading, its assumptions and where it lives: docs/model.md, "
        '"Algorithm 1 as a hill-climb per slot".'
    )
    training = (
        f"Training: `train/sac.py` defaults (configs/sac.yaml) with `{overrides}`: "
        f"{t['frames']} env-steps, {t['wall_time_s'] / 60:.1f} min of training wall time, "
        f"seed {t['seed']}. Each episode freezes the trains at a slot k drawn in [1, {k_n}] and "
        f"lets the UAV climb from the SU point for up to T_max = {t_max} steps under the paper "
        "reward (the episode ends when R̄ falls)."
    )
    part_a = (
        "One action per slot on the paper episode with the trains moving (the speed limit C6 "
        "holds between slots), scored by the training's evaluation (`eval.assignment`) "
        "against the DP oracle:"
    )
    part_b = (
        f"At each slot k = 1..{k_n} the trains are frozen at slot k and the policy takes up to "
        f"T_max = {t_max} steps from where slot k−1's loop left the UAV, stopping when R̄ falls "
        "(the paper reward's termination) or a UAV leaves the band. A slot may move the UAV up "
        "to T_max · v_max dt, so C6 does **not** hold between slots. `best` is the largest R̄ "
        f"over the oracle's grid ({grid}) at slot k with no speed limit (an upper bound per "
        "slot); the DP oracle's Σ, which respects C6, is beside it. The UAV stays where the "
        "loop ended, after the move that lowered R̄ if it fell (Algorithm 1 as written)."
    )
    lines = [
        "# Algorithm 1 as a hill-climb per slot (issue 15, item 3)",
        "",
        head,
        "",
        training,
        "",
        "## (a) The hill-climb policy flown as a feedback controller (trains moving)",
        "",
        part_a,
        "",
        "| policy trained on | Σ_k R̄(k) [bit/s] | DP oracle [bit/s] | fraction of the oracle "
        "| static SU | random |",
        "| --- | --- | --- | --- | --- | --- |",
        _feedback_row("hill-climb episodes (this run)", fb),
        default_row,
        "",
        "## (b) Algorithm 1 literally: an inner loop per slot, trains frozen",
        "",
        part_b,
        "",
        "| policy | Σ R̄ at the loops' ends | Σ R̄ peak in the loops | Σ best per slot "
        "| ends / best | DP oracle Σ (C6) | mean steps | loops ended: fell / band / T_max "
        "| slots moving > v_max dt | largest move [m] |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
        _a1_row("hill-climb policy", a1, fb.get("oracle")),
    ]
    if "default" in result:
        d = result["default"]
        lines.append(_a1_row("default-formulation policy", d["algorithm1"], fb.get("oracle")))
    return "\n".join([*lines, ""])


def _feedback_row(label: str, fb: dict) -> str:
    def f(k: str) -> str:
        return f"{fb[k]:.2f}" if k in fb else "n/a"

    return (
        f"| {label} | {f('policy')} | {f('oracle')} | {_pct(fb.get('oracle_fraction', math.nan))}"
        f" | {f('static')} | {f('random')} |"
    )


def _a1_row(label: str, a: dict, oracle: float | None) -> str:
    orc = f"{oracle:.2f}" if oracle else "n/a"
    return (
        f"| {label} | {a['sum_end_bps']:.2f} | {a['sum_peak_bps']:.2f} | {a['sum_best_bps']:.2f} "
        f"| {_pct(a['end_over_best'])} | {orc} | {a['mean_steps']:.1f} | {a['slots_fell']} / "
        f"{a['slots_left_band']} / {a['slots_t_max']} | {a['slots_over_speed_limit']} of "
        f"{a['slots']} | {a['max_moved_m']:.0f} |"
    )
