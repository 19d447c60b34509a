"""Scaling study: one sweep point per job (``eval/scaling.py``), aggregated after the sweep.

A point is ``(n_uav, n_train, side)`` with ``side x side`` elements per UAV on the paper
layout. Per point (:func:`run_point`):

* simulator throughput: env-steps/s of :class:`~marl_irs.sim.Simulator` (``env_batch`` envs,
  random actions, the ``fast`` assignment that training uses);
* assignment time of one slot (all UAVs' elements jointly), ``exact`` and ``fast``, on the
  paper scenario's instances (:func:`marl_irs.evaluation.timing.assignment_times`), with the
  share of ``exact`` instances certified and the slots of those that were not
  (``exact_certified_fraction``, ``exact_uncertified_slots``);
* a SAC policy trained as ``train/sac.py`` does (:func:`marl_irs.training.launch.train_runs`,
  ``logger=csv``; budget ``train.total_frames``);
* ``Σ_k R̄(k)`` on the paper scenario of the learned policy and the controllers (static SU,
  greedy lookahead, random, and the DP oracle up to ``oracle_max_uav`` UAVs), all with
  ``eval.assignment`` (``fast`` by default: ``exact`` CP-SAT on 800 x 16 instances would
  dominate the study's time), and per controller the slot assignments ``exact`` left
  uncertified (``uncertified_slots``; 0 for the other methods);
* training time to ``target_fraction`` of the best non-oracle controller: the first training
  evaluation (eval/paper/policy/sum_min_rate_bps) at or above the target, converted to wall
  time as ``wall_time_s * frames / total_frames`` (the run's average rate; evaluations and
  start-up included).

``exact`` everywhere (timing, evaluation, the training's evaluations) uses
``eval.exact_time_limit_s`` (default ``None``: no wall-clock cap, so the results do not depend
on the machine) and ``eval.exact_work_limit`` (the deterministic budget; ``None`` = the solver's
default).

Each job writes ``point.json`` into its Hydra job directory;
:func:`marl_irs.evaluation.scaling_report.aggregate` collects them after the sweep.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

from marl_irs.config import EnvConfig, check_number
from marl_irs.evaluation.logs import read_scalar, read_summary
from marl_irs.evaluation.runs import is_finished, resume_overrides

log = logging.getLogger(__name__)

__all__ = ["exact_limits_of", "point_config", "run_point"]

#: the study's exact-solver limit keys under ``eval`` -> the EnvConfig fields they set
LIMIT_KEYS = {
    "exact_time_limit_s": "assignment_time_limit_s",
    "exact_work_limit": "assignment_work_limit",
}


def exact_limits_of(ev: Mapping) -> dict[str, float | None]:
    """The study's ``exact`` limits from its ``eval`` options, as EnvConfig fields
    (``assignment_time_limit_s``, ``assignment_work_limit``); a missing or null key is
    ``None`` (no wall-clock cap / the solver's default budget). Raises
    :class:`~marl_irs.config.ConfigError` naming the key for a value that is not a real
    number in (0, 1e6]."""
    out: dict[str, float | None] = {}
    for key, field in LIMIT_KEYS.items():
        v = ev.get(key)
        out[field] = (
            None if v is None else check_number(f"eval.{key}", v, lo=0.0, hi=1e6, lo_open=True)
        )
    return out


def point_config(n_uav: int, n_train: int, side: int, base: EnvConfig | None = None) -> EnvConfig:
    """The paper layout with ``n_uav`` UAVs of ``side x side`` elements and ``n_train`` trains."""
    base = base or EnvConfig()
    ch = dataclasses.replace(base.channel, nx=int(side), ny=int(side))
    return base.replace(
        n_uav=int(n_uav), n_train=int(n_train), channel=ch, layout="paper", reward="minrate"
    )


def _train(point: Mapping, opts: Mapping, run_dir: Path, threads: int) -> dict:
    """The point's training run: reused when finished, continued exactly from its newest
    checkpoint when an earlier attempt was cut off (``resume=``), else trained; returns its
    summary."""
    if is_finished(run_dir):
        return read_summary(run_dir)
    from marl_irs.training.launch import train_runs

    t = opts.get("train") or {}
    side = point["side"]
    limits = exact_limits_of(opts.get("eval") or {})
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
        f"checkpoint.every_batches={int(t.get('checkpoint_every_batches', 0))}",
        "logger=csv",
        "logger.progress=false",
        f"threads={threads}",
        *[
            f"eval.{name}={limits[field]!r}"
            for name, field in (
                ("time_limit_s", "assignment_time_limit_s"),
                ("work_limit", "assignment_work_limit"),
            )
            if limits[field] is not None
        ],
        *list(t.get("overrides") or []),
    ]
    ov += resume_overrides(run_dir)
    return train_runs([(run_dir, ov)], jobs=1, threads=threads)[0]


def _objective(cfg: EnvConfig, controller, seed: int = 0) -> tuple[float, list[float], int]:
    """``Σ_k R̄(k)``, ``R̄(k)`` per slot and the uncertified slot assignments of one episode."""
    from marl_irs.sim import Simulator
    from marl_irs.training.evaluation import rollout_counted

    sim = Simulator(cfg, 1, seed=seed)
    r, uncertified = rollout_counted(sim, controller, seed)
    return float(r.objective[0]), r.min_rate_bps[:, 0].tolist(), uncertified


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
    from marl_irs.training.evaluation import PolicyController, reference_controller

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    done = out / "point.json"
    if done.is_file():  # a finished point of an earlier (cut-off) sweep: kept as it is
        kept = json.loads(done.read_text())
        if all(kept.get(k) == int(point[k]) for k in ("n_uav", "n_train", "side")):
            log.info("point %s: kept from %s", dict(point), done)
            return kept
    threads = int(opts.get("threads", 1) or 0)
    if threads:
        torch.set_num_threads(threads)
    ev = opts.get("eval") or {}
    limits = exact_limits_of(ev)
    cfg = point_config(point["n_uav"], point["n_train"], point["side"]).replace(**limits)
    t_all = time.perf_counter()
    from marl_irs.evaluation.machine import code_commit

    res: dict[str, Any] = {
        "commit": code_commit(),  # the code this point was measured with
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
        time_limit_s=limits["assignment_time_limit_s"],
        work_limit=limits["assignment_work_limit"],
    )
    res["assign_ms"] = {m: 1e3 * v[0] for m, v in at["seconds"].items()}
    res["assign_max_ms"] = {m: 1e3 * v[0] for m, v in at["max_seconds"].items()}
    res["exact_certified_fraction"] = at["optimal_fraction"][0]
    res["exact_uncertified_slots"] = at["uncertified_slots"][0]
    res["exact_limits"] = limits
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
    if cfg.n_uav <= int(ev.get("reference_max_uav", 4)):
        ctrl["reference"] = reference_controller()
    scores: dict[str, float] = {}
    per_slot: dict[str, list[float]] = {}
    uncertified: dict[str, int] = {}
    ctrl_s: dict[str, float] = {}
    for name, c in {"learned": PolicyController(actor), **ctrl}.items():
        t1 = time.perf_counter()
        scores[name], per_slot[name], uncertified[name] = _objective(ecfg, c)
        ctrl_s[name] = time.perf_counter() - t1
        if uncertified[name]:
            log.warning(
                "point %s: %d slot assignment(s) of %s not certified within rel_gap = %g",
                dict(point),
                uncertified[name],
                name,
                ecfg.assignment_rel_gap,
            )
    res["objective_bps"] = scores
    res["min_rate_bps"] = per_slot
    res["uncertified_slots"] = uncertified
    res["controller_eval_s"] = ctrl_s
    best_name = max(
        (k for k in scores if k not in ("learned", "oracle", "random", "reference")),
        key=lambda k: scores[k],
    )
    best = scores[best_name]
    res["best_controller"] = best_name
    res["learned_over_best"] = scores["learned"] / best if best > 0 else math.nan
    res["learned_over_oracle"] = (
        scores["learned"] / scores["oracle"] if scores.get("oracle", 0) > 0 else None
    )
    ref = scores.get("reference", 0.0)
    res["learned_over_reference"] = scores["learned"] / ref if ref > 0 else None
    # the target: a fraction of the reference where there is one, else of the best controller
    target_of = "reference" if ref > 0 else best_name
    frac = float(ev.get("target_fraction", 0.9))
    res["target_fraction"] = frac
    res["target_of"] = target_of
    best = scores[target_of]
    try:
        steps, vals = read_scalar(run_dir, "eval/paper/policy/sum_min_rate_bps")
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
