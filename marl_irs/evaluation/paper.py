"""The paper's evaluation, end to end (``eval/paper.py`` is a thin Hydra app over :func:`run`).

Stages (:mod:`marl_irs.evaluation.paper_stages`, :mod:`~marl_irs.evaluation.beyond`): policies
(given run directories, or trainings started here, :mod:`~marl_irs.evaluation.runs`) ->
trajectories of every method on every scenario seed -> per-slot scores -> table, gains, the
paper's ordering -> fig. 7-10 -> beyond the paper (coherent model, b-bit phases, the realistic
preset) -> the paper's other readings (:mod:`~marl_irs.evaluation.readings_stage`: random-phase
OU-RI, the fixed-IRS squares, gains against an SNR offset) -> ``paper_eval.json`` (all per-slot
data), ``marl_eval.json``, an offline wandb run and the markdown report ``results_paper.md``
(:mod:`~marl_irs.evaluation.paper_report`). The
numbers in the report are computed from the per-slot data in ``paper_eval.json`` only
(tests/test_eval.py recomputes them).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import shutil
import time
from collections.abc import Mapping
from pathlib import Path

import torch

from marl_irs.config import EnvConfig
from marl_irs.evaluation import figures as F
from marl_irs.evaluation.beyond import beyond_figure, beyond_stage, env_yaml_config
from marl_irs.evaluation.layout_stats import layout_statistics, layout_summary
from marl_irs.evaluation.machine import ROOT, machine_info
from marl_irs.evaluation.magnitude import magnitude_figure
from marl_irs.evaluation.methods import EvalResult, MethodSpec, ScenarioSet
from marl_irs.evaluation.paper_report import render_markdown
from marl_irs.evaluation.paper_stages import (
    altitudes_of,
    fig7_stage,
    methods_of,
    oracle_grid,
    paper_methods_stage,
    pathloss_stage,
    rbar_stage,
    scenario_set,
)
from marl_irs.evaluation.readings_report import render_readings
from marl_irs.evaluation.readings_stage import readings_stage
from marl_irs.evaluation.report import PAPER_GAINS, log_wandb, marl_eval_json
from marl_irs.evaluation.runs import load_policies, policy_runs, training_info

log = logging.getLogger(__name__)

__all__ = ["publish", "run"]


def _prepare(out: str | Path, opts: dict) -> tuple[Path, Path, int]:
    """The output folder and its ``figures/`` (created), and ``opts["threads"]`` torch threads
    set (default 1; 0 leaves torch's setting), which it returns."""
    out = Path(out)
    fig_dir = out / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    threads = int(opts.get("threads", 1) or 0)
    if threads:
        torch.set_num_threads(threads)
    return out, fig_dir, threads


def _timed(timings: dict[str, float], name: str, t0: float) -> None:
    timings[name] = time.perf_counter() - t0


def run(opts: Mapping, out: Path, command: str) -> dict:
    """Run the whole evaluation with options ``opts`` (eval/configs/paper.yaml) into ``out``;
    with ``readings_only`` only :func:`run_readings` (no policies, no training)."""
    if opts.get("readings_only", False):
        return run_readings(opts, out, command)
    t_start = time.perf_counter()
    out, fig_dir, threads = _prepare(out, opts)
    timings: dict[str, float] = {}

    # ------------------------------------------------------------ policies
    t0 = time.perf_counter()
    run_dirs, trained_here = policy_runs(opts, out, threads)
    _timed(timings, "training_s", t0)
    actors, tcfgs = load_policies(run_dirs)
    base = tcfgs[0].env.replace(reward="minrate", layout="paper")
    scen, grid_kw = scenario_set(opts), oracle_grid(opts)
    methods = methods_of(opts)
    labels = {m.key: m.label for m in methods}
    ri_plan = str((opts.get("oracle") or {}).get("ri_plan", "equal"))

    # ------------------------------------------------------------ the paper's methods
    t0 = time.perf_counter()
    trajs, res = paper_methods_stage(base, scen, methods, actors, grid_kw)
    _timed(timings, "paper_methods_s", t0)
    summary = layout_summary(res)  # "all" intervals: the layout (scenario seed) as the unit
    stats = layout_statistics(res)
    unit = F.rate_unit([s["all"]["mean"] for s in summary.values()])

    # ------------------------------------------------------------ figures
    t0 = time.perf_counter()
    figs: dict[str, Path] = {}
    figs["fig7"], curves, at_data, at_source = fig7_stage(run_dirs, res, base, opts, fig_dir)
    _timed(timings, "fig7_s", t0)
    t0 = time.perf_counter()
    figs["fig8"], pair_rows = pathloss_stage(
        opts,
        base,
        scen,
        trajs,
        actors,
        grid_kw,
        train_here=trained_here,
        threads=threads,
        out=out,
        fig_dir=fig_dir,
    )
    _timed(timings, "fig8_s", t0)
    figs.update(rbar_stage(res, altitudes_of(opts), fig_dir))

    # ------------------------------------------------------------ beyond the paper
    t0 = time.perf_counter()
    beyond = beyond_stage(opts, base, scen, res, trajs, actors, grid_kw, ri_plan)
    _timed(timings, "beyond_s", t0)
    if beyond:
        figs["beyond"] = beyond_figure(beyond, labels, fig_dir)

    # ------------------------------------------------------------ the paper's other readings
    t0 = time.perf_counter()
    if (opts.get("readings") or {}).get("enabled", True):
        run_readings(opts, out, command, base=base)
    _timed(timings, "readings_s", t0)

    # ------------------------------------------------------------ outputs
    _timed(timings, "total_s", t_start)
    data = {
        "command": command,
        "machine": machine_info(),
        "timings_s": timings,
        "policies": training_info(run_dirs),
        "trained_here": trained_here,
        "env": base.to_dict(),
        "scenarios": {
            "seeds": list(scen.seeds),
            "jitter_train_m": scen.jitter_train_m,
            "jitter_bs_m": scen.jitter_bs_m,
            "description": scen.describe(),
        },
        "grid_kw": grid_kw,
        "methods": [dataclasses.asdict(m) for m in methods],
        "min_rate_bps": {k: v.tolist() for k, v in res.min_rate_bps.items()},
        "summary": summary,
        **stats,
        "paper_gains": PAPER_GAINS,
        "pathloss": pair_rows,
        "beyond": beyond,
        "assignment_time": {
            "source": at_source,
            "data": {
                k: [list(map(float, n)), list(map(float, t))] for k, (n, t) in at_data.items()
            },
        },
        "trajectory_seconds": trajs.seconds,
        "positions_paper_scenario": {k: v[:, 0].tolist() for k, v in trajs.positions.items()},
    }
    write_marl_eval(out, base, methods, res, curves["conv"], beyond)
    wandb_dir = None
    if opts.get("wandb", True):
        wandb_dir = log_paper_wandb(out, command, base, scen, summary, stats, figs)
    data["wandb_dir"] = wandb_dir and _relative(Path(wandb_dir))
    data["out_dir"] = _relative(out)
    (out / "paper_eval.json").write_text(json.dumps(data, indent=1, default=float))
    md = render_markdown(data, labels, unit, figs, out)
    (out / "results_paper.md").write_text(md)
    if opts.get("publish", False):
        publish(out, figs, md, prefix=str(opts.get("figures_prefix", "paper_")))
    return data


def run_readings(opts: Mapping, out: Path, command: str, base: EnvConfig | None = None) -> dict:
    """The readings stage alone (:mod:`marl_irs.evaluation.readings_stage`): random-phase OU-RI,
    the squares layout with three fixed IRSs, the SNR-offset figure and the oracle's grid
    check; writes ``readings_eval.json``, ``results_paper_readings.md`` and
    ``figures/readings_magnitude.png`` into ``out`` (with ``publish`` also
    ``docs/results_paper_readings.md`` and ``docs/figures/<prefix>readings_magnitude.png``)."""
    t0 = time.perf_counter()
    out, fig_dir, threads = _prepare(out, opts)
    if base is None:
        base = env_yaml_config("paper") or EnvConfig()
        base = base.replace(reward="minrate", layout="paper")
    scen, grid_kw = scenario_set(opts), oracle_grid(opts)
    readings = readings_stage(
        {**opts, "readings": {**(opts.get("readings") or {}), "enabled": True}}, base, scen, grid_kw
    )
    figs: dict[str, Path] = {}
    if "magnitude" in readings:
        figs["magnitude"] = magnitude_figure(
            readings["magnitude"], fig_dir / "readings_magnitude.png"
        )
    data = {
        "command": command,
        "machine": machine_info(),
        "scenarios": scen.describe(),
        "grid_kw": grid_kw,
        "readings": readings,
        "seconds": time.perf_counter() - t0,
    }
    (out / "readings_eval.json").write_text(json.dumps(data, indent=1, default=float))
    links = {k: f"figures/{Path(p).name}" for k, p in figs.items()}
    md = render_readings(data, links)
    (out / "results_paper_readings.md").write_text(md)
    if opts.get("publish", False):
        prefix = str(opts.get("figures_prefix", "paper_"))
        publish(out, figs, md, prefix, report="results_paper_readings.md")
    return data


def _relative(p: Path) -> str:
    """``p`` relative to the working directory where it lies below it, else as given."""
    try:
        return str(p.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(p)


def write_marl_eval(
    out: Path,
    base: EnvConfig,
    methods: tuple[MethodSpec, ...],
    res: EvalResult,
    conv: list,
    beyond: list[dict],
) -> Path:
    """``marl_eval.json``: one task for the paper's methods (with the learned OU-OI training
    curves) and one per rate-model variant."""
    task = f"paper_{base.n_uav}uav_{base.n_train}trains"
    tasks = {task: {m.key: res.objective(m.key).tolist() for m in methods}}
    for b in beyond:  # one task per rate-model variant
        name = "".join(ch if ch.isalnum() else "_" for ch in b["variant"].split(" — ")[0])
        tasks["paper_" + name.strip("_")] = {k: v["objective_bps"] for k, v in b["summary"].items()}
    curves = {task: {"ou_oi_learned": [(list(c[0]), list(c[1])) for c in conv]}}
    return marl_eval_json(out / "marl_eval.json", "marl-irs", tasks, curves)


def log_paper_wandb(
    out: Path,
    command: str,
    base: EnvConfig,
    scen: ScenarioSet,
    summary: Mapping[str, dict],
    stats: Mapping,
    figs: Mapping[str, Path],
) -> str | None:
    """One offline wandb run with the methods table, the gains and the figures."""
    cols = ["method", "assignment", "paper_bps", "mean_bps", "lo_bps", "hi_bps", "n"]
    rows = [
        [s["label"], s["assignment"], s["paper"]["mean"]]
        + [s["all"][k] for k in ("mean", "lo", "hi", "n")]
        for s in summary.values()
    ]
    flat = {f"{k}/all_mean_bps": s["all"]["mean"] for k, s in summary.items()}
    flat.update({f"gain/{k}/all_mean": v["all"]["mean"] for k, v in stats["gains"].items()})
    if stats["learned_over_oracle"]:
        flat["learned_over_oracle/paper"] = stats["learned_over_oracle"]["paper"]["mean"]
    config = {"command": command, "env": base.to_dict(), "scenarios": list(scen.seeds)}
    figures = {k: str(v) for k, v in figs.items()}
    return log_wandb(out, "paper-eval", config, flat, {"methods": (cols, rows)}, figures)


def publish(
    out: Path,
    figs: Mapping[str, Path],
    md: str,
    prefix: str = "paper_",
    report: str = "results_paper.md",
) -> None:
    """Copy the figures to ``docs/figures/<prefix><name>.png`` and the report to
    ``docs/<report>`` (figure links rewritten)."""
    dst = ROOT / "docs" / "figures"
    dst.mkdir(parents=True, exist_ok=True)
    for p in figs.values():
        shutil.copy2(p, dst / f"{prefix}{Path(p).name}")
    text = md.replace("](figures/", f"](figures/{prefix}")
    (ROOT / "docs" / report).write_text(text)
