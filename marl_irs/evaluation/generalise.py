"""Learning that generalises (issue 14): trained policies scored layout by layout against each
layout's own reference planner, on a fixed held-out set of random layouts and the paper layout,
at the training size and at other sizes (transfer).

Each policy (one ``train/sac.py`` run per seed) is flown deterministically on

* ``heldout.layouts`` random layouts drawn from ``heldout.scenario_seed`` (never a training
  seed: :class:`~marl_irs.training.config.TrainConfig` refuses ``seed == eval.scenario_seed``,
  and ``tests/test_generalise.py`` checks the training stream never draws one of them), and
* the paper layout,

with the evaluation assignment (``exact`` by default, no wall-clock limit), through the
training's own :class:`~marl_irs.training.evaluation.Evaluator` with ``eval.reference=true``:
every layout is also flown by the greedy controller and the reference planner
(:func:`marl_irs.training.evaluation.reference_controller`), planned once per size.

Statistics: the layout is the unit. Per seed, the ratio learned / reference of each layout,
then the mean and a 95 % Student-t interval over the layouts (``n`` = layouts); across seeds,
the per-layout mean over seeds first, then the interval over layouts
(:func:`~marl_irs.evaluation.stats.cluster_mean_ci`).
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from marl_irs.evaluation.stats import cluster_mean_ci, mean_ci

log = logging.getLogger(__name__)

__all__ = ["aggregate", "evaluate_runs", "generalise_report", "size_config"]


def size_config(cfg: Any, n_uav: int, n_train: int, ev: Mapping) -> Any:
    """The evaluation :class:`~marl_irs.training.config.TrainConfig` of a trained run's config
    ``cfg`` at another size ``n_uav x n_train``: random layouts, UAV starts and train schedules
    left to the layout sampler, and the held-out set and assignment of ``ev`` (with
    ``ev["random_schedule"]``, when not None, the held-out layouts' train timings)."""
    env = cfg.env
    schedule = ev.get("random_schedule")
    if schedule is not None:  # the held-out set's train timings, whatever the training's were
        env = env.replace(train=dataclasses.replace(env.train, random_schedule=str(schedule)))
    if (n_uav, n_train) != (env.n_uav, env.n_train):
        uav = dataclasses.replace(env.uav, start_m=None)
        train = dataclasses.replace(env.train, track=None, start_s_m=None, direction=None)
        env = env.replace(n_uav=n_uav, n_train=n_train, uav=uav, train=train)
    evc = dataclasses.replace(
        cfg.eval,
        random_scenarios=int(ev["layouts"]),
        scenario_seed=int(ev["scenario_seed"]),
        assignment=str(ev.get("assignment", "exact")),
        rel_gap=float(ev.get("rel_gap", 1e-3)),
        work_limit=ev.get("work_limit"),
        greedy_assignment=ev.get("greedy_assignment"),
        reference_starts=str(ev.get("reference_starts", "all")),
        time_limit_s=None,
        oracle=False,
        figure=False,
        reference=True,
    )
    seed = cfg.seed if cfg.seed != evc.scenario_seed else cfg.seed + 1
    return dataclasses.replace(cfg, env=env, eval=evc, seed=seed)


def meeting_layouts(env: Any, layouts: int, scenario_seed: int) -> list[bool] | None:
    """Which of the held-out random layouts have meeting trains: with
    ``env.train.random_schedule = "mixed"`` the layouts whose train timings differ from the
    ``uniform`` draw of the same seed (the other draws are shared), else ``None``."""
    import torch

    from marl_irs.scenario import sample_scenarios

    if env.train.random_schedule != "mixed" or layouts <= 0:
        return None
    uniform = env.replace(train=dataclasses.replace(env.train, random_schedule="uniform"))
    s_m = [
        sample_scenarios(
            e, layouts, torch.Generator().manual_seed(scenario_seed), torch.float64
        ).trains.s_m
        for e in (env, uniform)
    ]
    return (s_m[0] != s_m[1]).any(-1).tolist()


def _transferable(cfg: Any) -> bool:
    return getattr(cfg.network, "arch", "mlp") == "set"


def evaluate_runs(
    run_dirs: Sequence[Path], sizes: Sequence[Sequence[int]] | None, ev: Mapping
) -> list[dict]:
    """One row per (run, evaluation size): the per-layout ``Σ_k R̄(k)`` of the policy, the
    reference, greedy and static on the held-out set and the paper layout. ``sizes`` = list of
    ``[n_uav, n_train]`` (None: each run's training size); other sizes need a set-structured
    policy (``network.arch=set``)."""
    from marl_irs.training import load_policy
    from marl_irs.training.evaluation import Evaluator

    loaded = [(Path(d), *load_policy(d)) for d in run_dirs]
    rows: list[dict] = []
    evaluators: dict[tuple, Any] = {}
    for run_dir, actor, cfg in loaded:
        for u, m in sizes or [(cfg.env.n_uav, cfg.env.n_train)]:
            u, m = int(u), int(m)
            trained = (cfg.env.n_uav, cfg.env.n_train)
            if (u, m) != trained and not _transferable(cfg):
                raise ValueError(
                    f"{run_dir} was trained at {trained[0]} x {trained[1]} with an MLP policy,"
                    f" whose input size fixes the numbers of UAVs and trains: it cannot run at"
                    f" {u} x {m} (train with network.arch=set env.observation=relative)"
                )
            ecfg = size_config(cfg, u, m, ev)
            key = (repr(ecfg.env), repr(ecfg.eval))
            if key not in evaluators:  # baselines (greedy, reference) planned once per size
                log.info("planning the reference and greedy controllers at %d x %d", u, m)
                cache = ev.get("baseline_cache")
                evaluators[key] = (
                    Evaluator(ecfg, Path(cache) if cache else None),
                    meeting_layouts(ecfg.env, ecfg.eval.random_scenarios, ecfg.eval.scenario_seed),
                )
            evaluator, meeting = evaluators[key]
            metrics, _ = evaluator.run(actor)
            rows.append(
                {
                    "run": str(run_dir),
                    "seed": cfg.seed,
                    "train_size": list(trained),
                    "eval_size": [u, m],
                    "layouts": evaluator.per_layout,
                    "meeting": meeting,
                    "uncertified": {c: sum(v.values()) for c, v in evaluator.uncertified.items()},
                    "metrics": metrics,
                }
            )
    return rows


def _by_timing(ratio: Sequence[float], meeting: Sequence[bool] | None) -> dict:
    """The held-out mean ratio over the meeting layouts and over the others (``meeting``:
    :func:`meeting_layouts`), where the set has both."""
    if not meeting or all(meeting) or not any(meeting):
        return {}
    meet = [x for x, m in zip(ratio, meeting) if m]
    other = [x for x, m in zip(ratio, meeting) if not m]
    return {"heldout_meeting": mean_ci(meet).to_dict(), "heldout_other": mean_ci(other).to_dict()}


def _ratios(rows: Mapping[str, Sequence[float]], num: str, den: str) -> list[float]:
    return [a / max(b, 1e-30) for a, b in zip(rows[num], rows[den])]


def aggregate(rows: Sequence[dict]) -> list[dict]:
    """Per (training size, evaluation size): each seed's held-out mean ratio to the reference
    with its 95 % interval over layouts, its paper-layout ratio and its ratio to greedy, and the
    interval over layouts of the seeds' per-layout mean."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((tuple(r["train_size"]), tuple(r["eval_size"])), []).append(r)
    out = []
    for (ts, es), rs in groups.items():
        seeds = []
        for r in rs:
            held, paper = r["layouts"]["heldout"], r["layouts"]["paper"]
            ratio = _ratios(held, "policy", "reference")
            seeds.append(
                {
                    "seed": r["seed"],
                    "heldout": mean_ci(ratio).to_dict(),
                    "heldout_min": min(ratio),
                    "paper": _ratios(paper, "policy", "reference")[0],
                    "over_greedy_heldout": mean_ci(_ratios(held, "policy", "greedy")).to_dict(),
                    "over_greedy_paper": _ratios(paper, "policy", "greedy")[0],
                    "beats_greedy": sum(a >= b for a, b in zip(held["policy"], held["greedy"])),
                    "n_layouts": len(ratio),
                    "uncertified": r["uncertified"],
                    **_by_timing(ratio, r.get("meeting")),
                }
            )
        first = rs[0]["layouts"]["heldout"]
        pooled = cluster_mean_ci(
            [_ratios(r["layouts"]["heldout"], "policy", "reference") for r in rs]
        )
        out.append(
            {
                "train_size": list(ts),
                "eval_size": list(es),
                "seeds": seeds,
                "heldout_over_seeds": pooled.to_dict(),
                "greedy_over_reference": mean_ci(_ratios(first, "greedy", "reference")).to_dict(),
                "greedy_by_timing": _by_timing(
                    _ratios(first, "greedy", "reference"), rs[0].get("meeting")
                ),
            }
        )
    return out


def _ci(d: Mapping, pct: bool = True) -> str:
    if pct:
        return f"{100 * d['mean']:.1f} [{100 * d['lo']:.1f}, {100 * d['hi']:.1f}]"
    return f"{d['mean']:.3f} [{d['lo']:.3f}, {d['hi']:.3f}]"


def _uncertified(counts: Mapping[str, int]) -> str:
    """``"<policy's> (<the baselines' together>)"``: uncertified slot assignments per run."""
    own = int(counts.get("policy", 0))
    return f"{own} ({sum(counts.values()) - own})"


def generalise_report(table: Sequence[dict], command: str, header: str) -> str:
    """Markdown of :func:`aggregate`'s table, with the command and the statistics' unit."""
    lines = [
        header,
        "",
        f"Command: `{command}`",
        "",
        "Learned / reference in %: mean over held-out layouts [95 % Student-t interval, the layout"
        " is the unit, n = layouts]; paper: the paper layout alone; over greedy: learned / greedy"
        " (x, mean over layouts); beats greedy: held-out layouts where learned >= greedy;"
        " uncertified slots: slot assignments `exact` left uncertified in the policy's own"
        " rollouts (in brackets: in the baselines' on the same layouts).",
        "",
        "| trained at | run at | seed | held-out: learned / reference [%] | worst layout [%]"
        " | paper layout [%] | held-out: learned / greedy | paper: learned / greedy"
        " | beats greedy | uncertified slots |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for g in table:
        ts = "{} x {}".format(*g["train_size"])
        es = "{} x {}".format(*g["eval_size"])
        for s in g["seeds"]:
            lines.append(
                f"| {ts} | {es} | {s['seed']} | {_ci(s['heldout'])} | {100 * s['heldout_min']:.1f}"
                f" | {100 * s['paper']:.1f} | {_ci(s['over_greedy_heldout'], pct=False)}"
                f" | {s['over_greedy_paper']:.3f} | {s['beats_greedy']}/{s['n_layouts']}"
                f" | {_uncertified(s['uncertified'])} |"
            )
        lines.append(
            f"| {ts} | {es} | all (per-layout mean over seeds) | {_ci(g['heldout_over_seeds'])}"
            f" | | | | | | |"
        )
    split = [(g, s) for g in table for s in g["seeds"] if "heldout_meeting" in s]
    if split:
        lines += [
            "",
            "Held-out layouts by train timing (`random_schedule: mixed`): learned / reference"
            " in %, mean [95 % interval over the layouts of each part]:",
            "",
            "| trained at | run at | seed | meeting layouts | other layouts |",
            "|---|---|---|---|---|",
        ]
        for g, s in split:
            lines.append(
                "| {} x {} | {} x {} | {} | {} (n = {}) | {} (n = {}) |".format(
                    *g["train_size"],
                    *g["eval_size"],
                    s["seed"],
                    _ci(s["heldout_meeting"]),
                    s["heldout_meeting"]["n"],
                    _ci(s["heldout_other"]),
                    s["heldout_other"]["n"],
                )
            )
        for g in table:
            gt = g.get("greedy_by_timing") or {}
            if gt:
                lines.append(
                    "| greedy | {} x {} | | {} | {} |".format(
                        *g["eval_size"], _ci(gt["heldout_meeting"]), _ci(gt["heldout_other"])
                    )
                )
    lines += [
        "",
        "Greedy / reference on the same held-out layouts (%, mean [95 % interval over layouts]): "
        + "; ".join(
            "{} x {}: {}".format(*g["eval_size"], _ci(g["greedy_over_reference"])) for g in table
        )
        + ".",
    ]
    return "\n".join(lines) + "\n"


def run(opts: Mapping, out: Path, command: str) -> dict:
    """``eval/generalise.py``: train (or take) the runs of ``opts``, evaluate them at every
    size of ``opts["sizes"]`` on the held-out set, write ``generalise.json`` and
    ``results_generalise.md`` into ``out``; with ``publish`` also into the ``generalise``
    block of ``docs/<report>`` (:func:`marl_irs.evaluation.docs.update_block`: the
    hand-written text around it stays)."""
    import json
    import time

    from marl_irs.evaluation.docs import update_block
    from marl_irs.evaluation.machine import ROOT, code_commit, machine_info
    from marl_irs.evaluation.runs import policy_runs, training_info

    t0 = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    threads = int(opts.get("threads", 1))
    run_dirs, _ = policy_runs(opts, out, threads)
    rows = evaluate_runs(run_dirs, opts.get("sizes"), opts["heldout"])
    table = aggregate(rows)
    rev = code_commit()
    mi = machine_info()
    header = (
        "# Generalisation: held-out layouts, each scored against its own reference\n\n"
        f"Generated on {time.strftime('%Y-%m-%d %H:%M', time.gmtime())} UTC at commit {rev};"
        f" machine: {mi.get('cpu', '?')}, {mi.get('cores', '?')} cores."
        f" Evaluation wall time {time.perf_counter() - t0:.0f} s. Held-out set:"
        f" {opts['heldout']['layouts']} random layouts from scenario seed"
        f" {opts['heldout']['scenario_seed']}, assignment {opts['heldout'].get('assignment')}."
    )
    md = generalise_report(table, command, header)
    info = training_info(run_dirs)
    md += (
        "\nTraining runs: "
        + "; ".join(
            f"seed {i.get('seed')}: {i.get('frames')} env-steps,"
            f" {float(i.get('wall_time_s') or 0) / 60:.1f} min"
            for i in info
        )
        + ".\n"
    )
    data = {"rows": rows, "table": table, "training": info, "command": command, "commit": rev}
    (out / "generalise.json").write_text(json.dumps(data, indent=1))
    (out / "results_generalise.md").write_text(md)
    if opts.get("publish"):  # the generated block only: the hand-written sections stay
        doc = ROOT / "docs" / str(opts.get("report", "results_generalise.md"))
        update_block(doc, "generalise", md)
    return data
