"""Statistics of an evaluation with the layout (scenario seed) as the unit (issue 15, item 6).

:func:`marl_irs.evaluation.report.method_summary` and ``result_statistics`` pool every
(training seed, scenario seed) pair as an independent sample in their "all scenarios" entries;
but the training seeds of one layout share that layout, so the pairs are clustered. Here every
"all" entry is recomputed on the **per-layout means** (the mean over training seeds of
``Σ_k R̄(k)`` on each scenario seed), so ``n`` is the number of layouts: methods' means, paired
gains and differences (``a / b − 1`` and ``a − b`` of the per-layout means), the ordering check
and the fractions of the oracle. "Paper scenario" entries (one layout, over training seeds) are
unchanged. Every entry carries ``unit``: ``"training seed"`` (paper) or ``"layout"`` (all).
"""

from __future__ import annotations

from collections.abc import Mapping

from marl_irs.evaluation.methods import EvalResult
from marl_irs.evaluation.report import method_summary, result_statistics

__all__ = ["UNITS", "layout_means", "layout_statistics", "layout_summary"]

#: the unit of each interval scope
UNITS = {"paper": "training seed", "all": "layout"}


def layout_means(res: EvalResult) -> EvalResult:
    """``res`` with every method's per-slot ``R̄(k)`` and rates averaged over its trajectory
    seeds (``R = 1``): one row per layout."""
    mins = {k: v.mean(0, keepdims=True) for k, v in res.min_rate_bps.items()}
    rates = {k: v.mean(0, keepdims=True) for k, v in res.rates_bps.items()}
    return EvalResult(res.cfg, res.scenarios, res.methods, mins, rates, res.trajectories)


def _tag(d: Mapping, where: str) -> dict:
    return {**d, "unit": UNITS[where]}


def layout_summary(res: EvalResult) -> dict[str, dict]:
    """:func:`~marl_irs.evaluation.report.method_summary` with ``all`` over layouts."""
    pooled, per_layout = method_summary(res), method_summary(layout_means(res))
    out = {}
    for k, s in pooled.items():
        out[k] = {
            **s,
            "paper": _tag(s["paper"], "paper"),
            "all": _tag(per_layout[k]["all"], "all"),
        }
    return out


def layout_statistics(res: EvalResult) -> dict:
    """:func:`~marl_irs.evaluation.report.result_statistics` with every ``all`` entry over
    layouts (paired per layout on the per-layout means) and ``relative_to_oracle`` likewise."""
    pooled, per_layout = result_statistics(res), result_statistics(layout_means(res))
    gains = {
        k: {
            **g,
            "paper": _tag(g["paper"], "paper"),
            "all": _tag(per_layout["gains"][k]["all"], "all"),
        }
        for k, g in pooled["gains"].items()
    }
    orders = {
        r: {
            "paper": {**o["paper"], "unit": UNITS["paper"]},
            "all": {**per_layout["ordering"][r]["all"], "unit": UNITS["all"]},
        }
        for r, o in pooled["ordering"].items()
    }
    frac = {}
    if pooled["learned_over_oracle"]:
        frac = {
            "paper": _tag(pooled["learned_over_oracle"]["paper"], "paper"),
            "all": _tag(per_layout["learned_over_oracle"]["all"], "all"),
        }
    rel = {k: _tag(v, "all") for k, v in per_layout["relative_to_oracle"].items()}
    return {
        "gains": gains,
        "ordering": orders,
        "learned_over_oracle": frac,
        "relative_to_oracle": rel,
        "interval_units": dict(UNITS),
    }
