"""How much of greedy's gap to the reference is its coarse move set: the one-step lookahead
over ``L^3`` moves (``L`` values per axis, :func:`marl_irs.sim.lookahead.greedy_directions`)
against the greedy controller's 27, on the held-out layouts of the generalisation study
(``eval/greedy_levels.py``).

Every controller plans its lookahead with ``plan`` (``fast``, as the residual action base and
``eval.greedy_assignment=fast`` do) and is scored with ``exact`` (``rel_gap``); the layouts are
the Evaluator's held-out set (:func:`marl_irs.training.evaluation.scenario_sims`: ``layouts``
random layouts of ``scenario_seed`` with uniform train timings, plus the paper layout), on the
env the baselines fly on (:func:`~marl_irs.training.evaluation.baseline_env`; reward scale of
the residual recipe, ``reward_scale_of = "greedy"``, which weighs the lookahead's penalties).
"""

from __future__ import annotations

import time
from collections.abc import Sequence

from marl_irs.controllers import GreedyController
from marl_irs.evaluation.stats import mean_ci, ratio_ci
from marl_irs.training.config import train_config_from_dict
from marl_irs.training.evaluation import (
    SETS,
    baseline_env,
    per_layout,
    rollout_counted,
    scenario_sims,
)

__all__ = ["add_reference", "format_levels", "greedy_levels_study"]


def greedy_levels_study(
    n_uav: int,
    n_train: int,
    levels: Sequence[int] = (3, 5),
    layouts: int = 20,
    scenario_seed: int = 4242,
    plan: str = "fast",
    rel_gap: float = 1e-3,
) -> dict:
    """Per set (``paper``, ``heldout``) and per ``L`` in ``levels``: each layout's ``Σ_k R̄(k)``
    (bit/s), the slots left uncertified and the seconds; the first of ``levels`` is the
    comparison (3: the greedy controller)."""
    cfg = train_config_from_dict(
        {
            "env": {
                "layout": "random",
                "n_uav": n_uav,
                "n_train": n_train,
                "reward_scale_of": "greedy",
                "train": {"random_schedule": "uniform"},
            },
            "eval": {
                "random_scenarios": layouts,
                "scenario_seed": scenario_seed,
                "assignment": "exact",
                "rel_gap": rel_gap,
                "oracle": False,
                "figure": False,
            },
            "logger": {"backend": "none"},
        }
    )
    sims = scenario_sims(baseline_env(cfg.env), cfg.eval)
    rows: dict[str, dict] = {SETS[k]: {} for k in sims}
    for lv in levels:
        controller = GreedyController(plan, levels=int(lv))
        for k, sim in sims.items():
            t0 = time.perf_counter()
            run, uncertified = rollout_counted(sim, controller, scenario_seed)
            rows[SETS[k]][int(lv)] = {
                "values": per_layout(run),
                "uncertified": uncertified,
                "seconds": time.perf_counter() - t0,
            }
    return {
        "size": [n_uav, n_train],
        "plan": plan,
        "rel_gap": rel_gap,
        "scenario_seed": scenario_seed,
        "sets": rows,
    }


def add_reference(study: dict, generalise_rows: Sequence[dict]) -> dict:
    """``study`` with each set's per-layout reference values (``"reference"``) taken from an
    ``eval/generalise.py`` result at the same size and held-out set (its ``rows``); a
    ``ValueError`` if no row is at this size or its layouts are not these."""
    size = list(study["size"])
    row = next((r for r in generalise_rows if list(r["eval_size"]) == size), None)
    if row is None:
        raise ValueError(f"no generalise row at {size[0]} x {size[1]}")
    for where, by_level in study["sets"].items():
        ref = row["layouts"][where]["reference"]
        if len(ref) != len(next(iter(by_level.values()))["values"]):
            raise ValueError(f"{where}: {len(ref)} reference layouts, not this study's")
        study.setdefault("reference", {})[where] = ref
    return study


def format_levels(study: dict) -> str:
    """A markdown table: per set and ``L``, the mean per-layout ratio to the first ``L`` with
    its 95 % interval over layouts (the layout is the unit), the layouts at or above it, the
    mean per-layout fraction of the reference (where :func:`add_reference` added one), the
    uncertified slots and the seconds."""
    u, m = study["size"]
    lines = [
        f"{u} x {m}, lookahead planned with `{study['plan']}`, scored with `exact` "
        f"(rel_gap {study['rel_gap']:g}); ratio: per-layout Σ R̄ over the first row's, mean "
        "[95 % Student-t interval over layouts]",
        "",
        "| set | moves per axis (candidates) | ratio to the first row | layouts >= first row "
        "| of the reference [%] | uncertified slots | seconds |",
        "|---|---|---|---|---|---|---|",
    ]
    refs = study.get("reference", {})
    for where, by_level in study["sets"].items():
        first = next(iter(by_level.values()))["values"]
        ref = refs.get(where)
        for lv, r in by_level.items():
            vals = r["values"]
            ci = ratio_ci(vals, first, minus_one=False)
            interval = f" [{ci.lo:.3f}, {ci.hi:.3f}]" if ci.n > 1 else ""
            wins = sum(v >= f * (1 - 1e-12) for v, f in zip(vals, first))
            of_ref = (
                ""
                if ref is None
                else f"{100 * mean_ci([v / x for v, x in zip(vals, ref)]).mean:.1f}"
            )
            lines.append(
                f"| {where} | {lv} ({lv**3}) | {ci.mean:.4f}{interval} | {wins}/{len(vals)} "
                f"| {of_ref} | {r['uncertified']} | {r['seconds']:.1f} |"
            )
    return "\n".join(lines) + "\n"
