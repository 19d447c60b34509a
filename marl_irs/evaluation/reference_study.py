"""The reference planner against greedy and the grid DP on the paper and random layouts
(``eval/reference.py``; docs/results_reference.md).

Per layout (the paper layout, then ``n_layouts`` random ones: a one-environment
:class:`~marl_irs.sim.Simulator` of ``layout="random"`` reset with seed ``seed + i``), every
candidate of :func:`~marl_irs.controllers.reference.plan_reference` (greedy, the grid DP or
the best responses, their refinements) with its replayed ``Σ_k R̄(k)`` (scored with the
config's assignment, ``exact`` by default, as the paper's OI evaluation), its ratio to greedy
and the seconds it took; for one UAV also the DP and its refinement on finer grids
(``fine_grids``, default :data:`FINE_GRIDS`: 13.75 m horizontal or 25 m vertical steps, no
polish). Deterministic up to the seconds.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

from marl_irs.config import EnvConfig, check_number
from marl_irs.controllers.reference import plan_reference, plan_strong_dp
from marl_irs.sim import Simulator

log = logging.getLogger(__name__)

__all__ = ["FINE_GRIDS", "format_tables", "reference_study"]

#: the finer grids measured with one UAV (label -> make_grid options over the default grid)
FINE_GRIDS = {"xy13.75": {"xy_step_m": 13.75}, "z25": {"z_step_m": 25.0}}


def reference_study(
    n_layouts: int = 8,
    seed: int = 777,
    *,
    n_uav: int = 1,
    paper: bool = True,
    assignment: str = "exact",
    fine_grids: dict[str, dict] | None = None,
    grid_kw: dict | None = None,
    polish: bool = True,
    greedy_method: str | None = None,
    on_progress: Callable[[str], None] | None = None,
    **overrides: Any,
) -> list[dict]:
    """One row per layout: ``layout``, ``n_uav``, ``values`` (replayed ``Σ_k R̄(k)`` in
    bit/s per candidate), ``ratio`` (each over greedy), ``seconds`` (per candidate),
    ``reference`` and ``source`` (the winner); the finer grids' candidates are labelled
    ``"<label> dp"``, ``"<label> dp+refine"``. ``polish`` and ``greedy_method`` (the
    assignment greedy's lookahead plans with; None: ``assignment``) as in :func:`plan_reference`;
    ``overrides`` go to :class:`EnvConfig` (e.g. ``horizon=6``,
    ``channel=ChannelParams(nx=2, ny=2)``)."""
    n_layouts = check_number("n_layouts", n_layouts, lo=0, hi=10_000, integer=True)
    seed = check_number("seed", seed, lo=0, hi=2**62, integer=True)
    fine_grids = FINE_GRIDS if fine_grids is None else fine_grids
    say = on_progress or log.info
    grid_kw = dict(grid_kw or {})
    layouts = (["paper"] if paper else []) + [f"random:{seed + i}" for i in range(n_layouts)]
    rows = []
    for name in layouts:
        cfg = EnvConfig(layout=name.split(":")[0], n_uav=n_uav, assignment=assignment, **overrides)
        sim = Simulator(cfg, 1, seed=seed)
        sim.reset(seed=int(name.split(":")[1]) if ":" in name else None)
        ref = plan_reference(sim, 0, grid_kw=grid_kw, polish=polish, greedy_method=greedy_method)
        values, seconds = dict(ref.candidates), dict(ref.seconds)
        for label, kw in fine_grids.items() if n_uav == 1 else ():
            fine = plan_strong_dp(sim, 0, grid_kw={**grid_kw, **kw}, polish=False)
            for key, val in fine.candidates.items():
                values[f"{label} {key}"] = val
                seconds[f"{label} {key}"] = fine.seconds[key]
        greedy = values["greedy"]
        ratio = {k: v / greedy if greedy > 0 else float("nan") for k, v in values.items()}
        rows.append(
            {
                "layout": name,
                "n_uav": n_uav,
                "values": values,
                "ratio": ratio,
                "seconds": seconds,
                "reference": ref.value,
                "source": ref.source,
            }
        )
        say(
            f"{name}: greedy {greedy:.4g} bit/s, reference {ref.value:.4g} "
            f"({ref.value / greedy if greedy > 0 else float('nan'):.4f}x, {ref.source})"
        )
    return rows


def format_tables(rows: list[dict]) -> str:
    """Two markdown tables: ``Σ_k R̄(k)`` of greedy and each candidate over greedy, and each
    candidate's seconds (columns: every row's candidates, in the order first seen; ``-``
    where a row has none of that name)."""
    if not rows:
        return ""
    keys = list(dict.fromkeys(k for r in rows for k in r["values"]))
    others = [k for k in keys if k != "greedy"]
    head = "| layout | greedy Σ R̄ [bit/s] | " + " | ".join(f"{k} / greedy" for k in others)
    lines = [head + " | reference (source) |", "|---" * (len(others) + 3) + "|"]
    for r in rows:
        cells = [f"{r['ratio'][k]:.4f}" if k in r["ratio"] else "-" for k in others]
        lines.append(
            f"| {r['layout']} | {r['values']['greedy']:.4g} | "
            + " | ".join(cells)
            + f" | {r['reference'] / r['values']['greedy']:.4f} ({r['source']}) |"
        )
    lines += ["", "| layout | " + " | ".join(f"{k} [s]" for k in keys) + " |"]
    lines.append("|---" * (len(keys) + 1) + "|")
    for r in rows:
        cells = [f"{r['seconds'][k]:.1f}" if k in r["seconds"] else "-" for k in keys]
        lines.append(f"| {r['layout']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
