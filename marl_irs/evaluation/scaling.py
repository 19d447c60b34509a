"""Scaling study: one sweep point per job (``eval/scaling.py``), aggregated after the sweep.

A point is ``(n_uav, n_train, side)`` with ``side x side`` elements per UAV on the paper
layout. Per point (:func:`run_point`):

* simulator throughput: env-steps/s of :class:`~marl_irs.sim.Simulator` (``env_batch`` envs,
  random actions, the ``fast`` assignment that training uses);
* assignment time of one slot (all UAVs' elements jointly), ``exact`` and ``fast``, on the
  paper scenario's instances (:func:`marl_irs.evaluation.timing.assignment_times`);
* a SAC policy trained as ``train/sac.py`` does (:func:`marl_irs.training.launch.train_runs`,
  ``logger=csv``; budget ``train.total_frames``);
* ``Σ_k R̄(k)`` on the paper scenario of the learned policy and the controllers (static SU,
  greedy lookahead, random, and the DP oracle up to ``oracle_max_uav`` UAVs), all with
  ``eval.assignment`` (``fast`` by default: ``exact`` CP-SAT on 800 x 16 instances would
  dominate the study's time);
* training time to ``target_fraction`` of the best non-oracle controller: the first training
  evaluation (eval/policy/paper/sum_min_rate_bps) at or above the target, converted to wall
  time as ``wall_time_s * frames / total_frames`` (the run's average rate; evaluations and
  start-up included).

Each job writes ``point.json`` into its Hydra job directory; :func:`aggregate` (run by
:class:`AggregateCallback` at the end of a multirun, or ``eval/scaling.py aggregate=DIR``)
reads all of them and writes ``scaling.json``, ``scaling.md``, ``scaling_*.png`` and the
marl-eval JSON, and with ``publish`` the figure to ``docs/figures/`` and the table into the
``scaling`` block of ``docs/results.md``.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import shutil
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

from marl_irs.config import EnvConfig
from marl_irs.evaluation.logs import read_scalar, read_summary
from marl_irs.evaluation.machine import ROOT, machine_info
from marl_irs.evaluation.runs import is_finished

log = logging.getLogger(__name__)

__all__ = ["AggregateCallback", "aggregate", "point_config", "run_point"]


def point_config(n_uav: int, n_train: int, side: int, base: EnvConfig | None = None) -> EnvConfig:
    """The paper layout with ``n_uav`` UAVs of ``side x side`` elements and ``n_train`` trains."""
    base = base or EnvConfig()
    ch = dataclasses.replace(base.channel, nx=int(side), ny=int(side))
    return base.replace(
        n_uav=int(n_uav), n_train=int(n_train), channel=ch, layout="paper", reward="minrate"
    )


def _train(point: Mapping, opts: Mapping, run_dir: Path, threads: int) -> dict:
    """The point's training run (reused when finished); returns its summary."""
    if is_finished(run_dir):
        return read_summary(run_dir)
    from marl_irs.training.launch import train_runs

    t = opts.get("train") or {}
    side = point["side"]
    ov = [
        f"env.n_uav={point['n_uav']}",
        f"env.n_train={point['n_train']}",
        f"env.channel.nx={side}",
        f"env.channel.ny={side}",
        f"collector.total_frames={int(t.get('total_frames', 100_000))}",
        f"seed={int(t.get('seed', 0))}",
        f"eval.assignment={(opts.get('eval') or {}).get('assignment', 'fast')}",
        "eval.oracle=false",
        "eval.figure=false",
        "eval.random_scenarios=0",
        f"eval.every_batches={int(t.get('eval_every_batches', 2))}",
        "checkpoint.every_batches=0",
        "logger=csv",
        "logger.progress=false",
        f"threads={threads}",
        *list(t.get("overrides") or []),
    ]
    return train_runs([(run_dir, ov)], jobs=1, threads=threads)[0]


def _objective(cfg: EnvConfig, controller, seed: int = 0) -> tuple[float, list[float]]:
    from marl_irs.controllers import rollout
    from marl_irs.sim import Simulator

    sim = Simulator(cfg, 1, seed=seed)
    r = rollout(sim, controller, seed=seed)
    return float(r.objective[0]), r.min_rate_bps[:, 0].tolist()


def run_point(point: Mapping, opts: Mapping, out: Path) -> dict:
    """Measure one sweep point into ``out/point.json`` (see the module docstring)."""
    from marl_irs.controllers import (
        GreedyController,
        OracleController,
        RandomController,
        StaticController,
    )
    from marl_irs.evaluation.timing import assignment_times, env_steps_per_s
    from marl_irs.training import load_policy
    from marl_irs.training.evaluation import PolicyController

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    threads = int(opts.get("threads", 1) or 0)
    if threads:
        torch.set_num_threads(threads)
    ev = opts.get("eval") or {}
    cfg = point_config(point["n_uav"], point["n_train"], point["side"])
    t_all = time.perf_counter()
    res: dict[str, Any] = {
        "n_uav": cfg.n_uav,
        "n_train": cfg.n_train,
        "side": int(point["side"]),
        "n_elements_per_uav": cfg.channel.n_elements,
        "n_elements": cfg.n_elements,
    }
    # throughput and assignment time
    res["env_steps_per_s"] = env_steps_per_s(cfg, int(ev.get("env_batch", 64)))
    at = assignment_times(
        cfg,
        sides=(int(point["side"]),),
        methods=("exact", "fast"),
        n_slots=int(ev.get("assign_slots", 5)),
        repeats=int(ev.get("assign_repeats", 2)),
        time_limit_s=float(ev.get("exact_time_limit_s", 10.0)),
    )
    res["assign_ms"] = {m: 1e3 * v[0] for m, v in at["seconds"].items()}
    res["assign_max_ms"] = {m: 1e3 * v[0] for m, v in at["max_seconds"].items()}
    res["exact_certified_fraction"] = at["optimal_fraction"][0]
    # training
    t0 = time.perf_counter()
    run_dir = out / "train"
    summary = _train(point, opts, run_dir, threads)
    res["train_wall_s"] = float(summary.get("wall_time_s") or (time.perf_counter() - t0))
    res["train_frames"] = int(summary.get("frames", 0))
    res["train_run"] = str(run_dir)
    # evaluation
    ecfg = cfg.replace(assignment=str(ev.get("assignment", "fast")))
    actor, _ = load_policy(run_dir)
    ctrl: dict[str, Any] = {
        "static": StaticController(),
        "greedy": GreedyController(),
        "random": RandomController(seed=0),
    }
    if cfg.n_uav <= int(ev.get("oracle_max_uav", 1)):
        ctrl["oracle"] = OracleController(method="fast")
    scores: dict[str, float] = {}
    per_slot: dict[str, list[float]] = {}
    ctrl_s: dict[str, float] = {}
    for name, c in {"learned": PolicyController(actor), **ctrl}.items():
        t1 = time.perf_counter()
        scores[name], per_slot[name] = _objective(ecfg, c)
        ctrl_s[name] = time.perf_counter() - t1
    res["objective_bps"] = scores
    res["min_rate_bps"] = per_slot
    res["controller_eval_s"] = ctrl_s
    best_name = max(
        (k for k in scores if k not in ("learned", "oracle", "random")), key=lambda k: scores[k]
    )
    best = scores[best_name]
    res["best_controller"] = best_name
    res["learned_over_best"] = scores["learned"] / best if best > 0 else math.nan
    res["learned_over_oracle"] = (
        scores["learned"] / scores["oracle"] if scores.get("oracle", 0) > 0 else None
    )
    frac = float(ev.get("target_fraction", 0.9))
    res["target_fraction"] = frac
    try:
        steps, vals = read_scalar(run_dir, "eval/policy/paper/sum_min_rate_bps")
        res["curve"] = [steps.tolist(), vals.tolist()]
        hit = [s for s, v in zip(steps, vals) if v >= frac * best]
        total = max(1, res["train_frames"])
        res["frames_to_target"] = float(hit[0]) if hit else None
        res["time_to_target_s"] = float(hit[0]) / total * res["train_wall_s"] if hit else None
    except FileNotFoundError:
        res["curve"], res["frames_to_target"], res["time_to_target_s"] = None, None, None
    res["point_wall_s"] = time.perf_counter() - t_all
    (out / "point.json").write_text(json.dumps(res, indent=1))
    return res


# ----------------------------------------------------------------------------------------
# aggregation
# ----------------------------------------------------------------------------------------
def _rows(sweep_dir: Path) -> list[dict]:
    rows = []
    for p in sorted(Path(sweep_dir).rglob("point.json")):
        try:
            rows.append(json.loads(p.read_text()))
        except json.JSONDecodeError:
            log.warning("skipping unreadable %s", p)
    return sorted(rows, key=lambda r: (r["n_train"], r["n_elements_per_uav"], r["n_uav"]))


def _fmt(x: float | None, nd: int = 3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    return f"{x:.{nd}g}"


def _sweep_command(sweep_dir: Path) -> str | None:
    """The command line of the multirun that made ``sweep_dir`` (from its multirun.yaml)."""
    path = Path(sweep_dir) / "multirun.yaml"
    if not path.is_file():
        return None
    try:
        from omegaconf import OmegaConf

        ov = OmegaConf.load(path).hydra.overrides
        task = list(ov.task)
        hyd = [
            o
            for o in ov.hydra
            if o.startswith(("hydra.sweep.", "hydra/launcher", "hydra.launcher"))
        ]
    except Exception:  # noqa: BLE001 - provenance only
        return None
    return " ".join(["python eval/scaling.py -m", *task, *hyd])


def table(rows: list[dict]) -> str:
    from marl_irs.evaluation.report import fmt_rate

    head = (
        "| UAVs | trains | elements/UAV | learned Σ R̄ | static | greedy | oracle | learned / best "
        "| env-steps/s | assign fast [ms] | assign exact [ms] (certified) | train frames "
        "| train wall [s] | time to target [s] |"
    )
    lines = [head, "|" + " --- |" * 14]
    for r in rows:
        o = r["objective_bps"]
        oracle = fmt_rate(o["oracle"]) if "oracle" in o else "–"
        certified = 100 * r["exact_certified_fraction"]
        lines.append(
            f"| {r['n_uav']} | {r['n_train']} | {r['n_elements_per_uav']} | "
            f"{fmt_rate(o['learned'])} | {fmt_rate(o['static'])} | {fmt_rate(o['greedy'])} | "
            f"{oracle} | {_fmt(r['learned_over_best'])} ({r['best_controller']}) | "
            f"{r['env_steps_per_s']:.0f} | {r['assign_ms']['fast']:.2f} | "
            f"{r['assign_ms']['exact']:.2f} ({certified:.0f} %) | {r['train_frames']} | "
            f"{r['train_wall_s']:.0f} | {_fmt(r['time_to_target_s'])} |"
        )
    return "\n".join(lines)


def aggregate(
    sweep_dir: str | Path,
    command: str = "",
    publish: bool = False,
    prefix: str = "scaling_",
    wandb: bool = True,
) -> dict:
    """Collect every ``point.json`` under ``sweep_dir``: ``scaling.json``, ``scaling.md``, the
    figure and ``marl_eval.json``; with ``publish`` also docs/figures/ and docs/results.md."""
    from marl_irs.evaluation import figures as F
    from marl_irs.evaluation.docs import update_block
    from marl_irs.evaluation.report import log_wandb, marl_eval_json

    sweep_dir = Path(sweep_dir)
    sweep_cmd = _sweep_command(sweep_dir) or command
    rows = _rows(sweep_dir)
    if not rows:
        raise FileNotFoundError(f"{sweep_dir}: no point.json found")
    info = machine_info()
    fig = F.scaling_figure(sweep_dir / "scaling_study.png", rows)
    frac = rows[0].get("target_fraction", 0.9)
    total_s = sum(r.get("point_wall_s", 0.0) for r in rows)
    md = "\n".join(
        [
            f"Generated by `{sweep_cmd or 'python eval/scaling.py -m'}`"
            + (f" (aggregated by `{command}`)" if command and command != sweep_cmd else "")
            + f" on {info['date']}; machine: {info['cpu']}, "
            f"{info['cores']} cores, {info['torch_threads']} torch thread(s), "
            f"torch {info['torch']}; "
            f"{len(rows)} points, {total_s / 60:.1f} min of job time in all.",
            "",
            f"![scaling](figures/{fig.name})",
            "",
            table(rows),
            "",
            "Σ R̄ = Σ_k R̄(k) on the paper layout (one episode, `fast` assignment for every "
            "method); learned / best = learned over the best of static and greedy; oracle only "
            "where computed (DP, 1 UAV). env-steps/s: Simulator, batch 64, random actions, fast "
            "assignment. Assignment time: median per slot of the paper scenario's instances (all "
            "elements of all UAVs jointly); exact = marl_irs.assignment.solve with the env's "
            "rel_gap (certified share in brackets). Time to target: first training evaluation "
            f"at ≥ {frac:.0%} of the best controller, as wall time at the run's average rate; "
            "– = not reached in the budget.",
        ]
    )
    (sweep_dir / "scaling.md").write_text(md + "\n")
    (sweep_dir / "scaling.json").write_text(
        json.dumps({"command": sweep_cmd, "machine": info, "rows": rows}, indent=1)
    )
    tasks: dict = {}
    for r in rows:  # marl-eval: one task per point, one algorithm per method
        task = f"{r['n_uav']}uav_{r['n_train']}trains_{r['n_elements_per_uav']}el"
        tasks[task] = {alg: [[v]] for alg, v in r["objective_bps"].items()}
    marl_eval_json(sweep_dir / "marl_eval.json", "marl-irs-scaling", tasks)
    if wandb:  # one offline run with the table and the figure (skipped if wandb fails)
        cols = [
            "n_uav",
            "n_train",
            "n_elements_per_uav",
            "learned_bps",
            "static_bps",
            "greedy_bps",
            "learned_over_best",
            "env_steps_per_s",
            "assign_fast_ms",
            "assign_exact_ms",
            "train_wall_s",
            "time_to_target_s",
        ]
        trows = [
            [
                r["n_uav"],
                r["n_train"],
                r["n_elements_per_uav"],
                r["objective_bps"]["learned"],
                r["objective_bps"]["static"],
                r["objective_bps"]["greedy"],
                r["learned_over_best"],
                r["env_steps_per_s"],
                r["assign_ms"]["fast"],
                r["assign_ms"]["exact"],
                r["train_wall_s"],
                r["time_to_target_s"],
            ]
            for r in rows
        ]
        log_wandb(
            sweep_dir,
            "scaling-study",
            {"command": sweep_cmd},
            {"points": len(rows)},
            {"scaling": (cols, trows)},
            {"scaling_study": fig},
            job_type="scaling",
        )
    if publish:
        dst = ROOT / "docs" / "figures"
        dst.mkdir(parents=True, exist_ok=True)
        shutil.copy2(fig, dst / f"{prefix}study.png")
        update_block(
            ROOT / "docs" / "results.md",
            "scaling",
            md.replace(f"figures/{fig.name}", f"figures/{prefix}study.png"),
        )
    return {"rows": rows, "figure": str(fig), "markdown": md}


try:  # Hydra callback: aggregate once every job of a multirun has finished
    from hydra.experimental.callback import Callback
except ImportError:  # pragma: no cover - hydra-core is a dependency
    Callback = object  # type: ignore[misc,assignment]


class AggregateCallback(Callback):  # type: ignore[misc]
    """``hydra.callbacks`` entry of configs/eval/scaling.yaml: runs :func:`aggregate` on the sweep
    directory at the end of a multirun (locally, or in the submitit launcher's process)."""

    def on_multirun_end(self, config, **kwargs) -> None:  # noqa: ANN001
        sweep = Path(config.hydra.sweep.dir)
        overrides = list(config.hydra.overrides.task)
        command = " ".join(["python eval/scaling.py -m", *overrides])
        try:
            aggregate(sweep, command, publish=bool(config.get("publish", False)))
        except Exception as e:  # noqa: BLE001 - a failed aggregation must not hide the jobs' results
            log.error("scaling aggregation failed: %s", e)
