"""Tables, the paper's ordering check, marl-eval JSON and the offline wandb run.

All numbers are computed from the per-slot data of an
:class:`~marl_irs.evaluation.methods.EvalResult` (``Σ_k R̄(k)`` per trajectory seed and
scenario seed), so a table row can always be recomputed from the JSON written next to it.
"""

from __future__ import annotations

import json
import logging
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from marl_irs.evaluation.methods import EvalResult
from marl_irs.evaluation.stats import CI, mean_ci

log = logging.getLogger(__name__)

__all__ = [
    "PAPER_GAINS",
    "gain",
    "method_summary",
    "ordering",
    "result_statistics",
    "markdown_table",
    "marl_eval_json",
    "marl_eval_runs",
    "log_wandb",
    "fmt_rate",
]

#: the paper's reported gains of OU-OI (section IV)
PAPER_GAINS = {"su_oi": 0.199, "ou_si": 0.04}


def fmt_rate(x: float) -> str:
    """A rate in bit/s with a readable unit."""
    a = abs(x)
    for div, name in ((1e9, "Gbit/s"), (1e6, "Mbit/s"), (1e3, "kbit/s")):
        if a >= div:
            return f"{x / div:.3g} {name}"
    return f"{x:.4g} bit/s"


def _ci_str(ci: CI, unit_div: float = 1.0, digits: int = 1) -> str:
    if ci.n == 1 or ci.hi == ci.lo:
        return f"{ci.mean / unit_div:.{digits}f}"
    m, lo, hi = ci.mean / unit_div, ci.lo / unit_div, ci.hi / unit_div
    return f"{m:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def method_summary(res: EvalResult) -> dict[str, dict]:
    """Per method: CI on the paper scenario (over trajectory seeds) and over all (seed,
    scenario) pairs, plus the raw objectives."""
    out = {}
    for m in res.methods:
        obj = res.objective(m.key)  # [R, S]
        out[m.key] = {
            "label": m.label,
            "trajectory": m.trajectory,
            "assignment": m.assignment,
            "reading": m.reading,
            "paper": mean_ci(obj[:, 0]).to_dict(),
            "all": mean_ci(obj.ravel()).to_dict(),
            "objective_bps": obj.tolist(),
        }
    return out


def _pair(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pair ``[Ra, S]`` with ``[Rb, S]``: elementwise if equal, broadcast if one has R = 1,
    else the per-scenario means."""
    if a.shape == b.shape:
        return a, b
    if a.shape[0] == 1 or b.shape[0] == 1:
        x, y = np.broadcast_arrays(a, b)
        return x, y
    return a.mean(0, keepdims=True), b.mean(0, keepdims=True)


def gain(res: EvalResult, num: str, den: str, scenario: int | None = None) -> CI:
    """Paired gain ``num / den - 1``: per (trajectory seed, scenario seed) pair (a ``den`` with
    one trajectory is broadcast over ``num``'s seeds); ``scenario`` = an index restricts to one
    scenario (0 = the paper one)."""
    a, b = _pair(res.objective(num), res.objective(den))
    if scenario is not None:
        a, b = a[:, scenario], b[:, scenario]
    a, b = np.ravel(a), np.ravel(b)
    if np.any(b <= 0):
        return CI(math.nan, math.nan, math.nan, len(a), math.nan)
    return mean_ci(a / b - 1.0)


def _diff(res: EvalResult, a: str, b: str, scenario: int | None) -> CI:
    x, y = _pair(res.objective(a), res.objective(b))
    if scenario is not None:
        x, y = x[:, scenario], y[:, scenario]
    return mean_ci(np.ravel(x - y))


def ordering(res: EvalResult, chain: Sequence[str], scenario: int | None = None) -> dict:
    """Check ``chain[0] >= chain[1] >= ...`` (the paper: OU-OI >= OU-SI >= SU-OI >= OU-RI).

    Each link: the paired difference's mean and 95 % interval; ``holds`` if the mean is
    ``>= 0``, ``significant`` if the whole interval is ``> 0``, ``reversed`` if it is ``< 0``
    (with a single value, e.g. deterministic methods on one scenario, neither is claimed).
    """
    links = []
    for a, b in zip(chain[:-1], chain[1:]):
        ci = _diff(res, a, b, scenario)
        links.append(
            {
                "a": a,
                "b": b,
                "diff": ci.to_dict(),
                "holds": ci.mean >= 0,
                "significant": ci.n > 1 and ci.lo > 0,
                "reversed": ci.n > 1 and ci.hi < 0,
                "single_value": ci.n == 1,
            }
        )
    means = {
        k: float(
            res.objective(k)[:, scenario].mean()
            if scenario is not None
            else res.objective(k).mean()
        )
        for k in chain
    }
    observed = sorted(chain, key=lambda k: -means[k])
    return {
        "chain": list(chain),
        "links": links,
        "reproduced": all(x["holds"] for x in links),
        "observed_order": observed,
        "means": means,
    }


def _plus_one(ci: CI) -> dict:
    """A gain's interval as a fraction (``gain + 1``)."""
    return {**ci.to_dict(), "mean": ci.mean + 1, "lo": ci.lo + 1, "hi": ci.hi + 1}


def result_statistics(res: EvalResult) -> dict:
    """Gains, the paper's ordering, learned / oracle fraction and every method relative to the
    oracle OU-OI, of one evaluation (paper scenario and all scenarios)."""
    has_learned = any(m.trajectory == "learned" for m in res.methods)
    pairs = [("oracle", "ou_oi_oracle", "su_oi"), ("oracle", "ou_oi_oracle", "ou_si_oracle")]
    if has_learned:
        pairs = [
            ("learned", "ou_oi_learned", "su_oi"),
            ("learned", "ou_oi_learned", "ou_si_learned"),
            ("learned", "ou_oi_learned", "ou_si_oracle"),
        ] + pairs
    gains = {
        f"{a}/{b}": {
            "reading": reading,
            "paper": gain(res, a, b, 0).to_dict(),
            "all": gain(res, a, b).to_dict(),
        }
        for reading, a, b in pairs
    }
    chains = {"oracle": ["ou_oi_oracle", "ou_si_oracle", "su_oi", "ou_ri_oracle"]}
    if has_learned:
        chains["learned"] = ["ou_oi_learned", "ou_si_learned", "su_oi", "ou_ri_learned"]
    orders = {
        reading: {"paper": ordering(res, chain, 0), "all": ordering(res, chain)}
        for reading, chain in chains.items()
    }
    frac = {}
    if has_learned:  # gain -> fraction
        frac = {
            "paper": _plus_one(gain(res, "ou_oi_learned", "ou_oi_oracle", 0)),
            "all": _plus_one(gain(res, "ou_oi_learned", "ou_oi_oracle")),
        }
    # paired ratio to the same scenario's oracle OU-OI
    rel = {m.key: _plus_one(gain(res, m.key, "ou_oi_oracle")) for m in res.methods}
    return {
        "gains": gains,
        "ordering": orders,
        "learned_over_oracle": frac,
        "relative_to_oracle": rel,
    }


def markdown_table(
    summary: Mapping[str, dict],
    unit: tuple[float, str],
    n_scen: int,
    extra_cols: Mapping[str, Mapping[str, str]] | None = None,
) -> str:
    """Markdown table: per method the paper-scenario value and the all-scenario mean [95 % CI]."""
    div, uname = unit
    cols = list((extra_cols or {}).keys())
    head = (
        f"| method | trajectory | assignment | Σ_k R̄(k), paper scenario [{uname}] "
        f"| Σ_k R̄(k), {n_scen} scenarios [{uname}] |"
    )
    head += "".join(f" {c} |" for c in cols)
    lines = [head, "|" + " --- |" * (5 + len(cols))]
    for key, s in summary.items():
        p = CI.from_dict(s["paper"])
        a = CI.from_dict(s["all"])
        ptxt = _ci_str(p, div, 2) + (f" (n={p.n})" if p.n > 1 else "")
        atxt = _ci_str(a, div, 2) + f" (n={a.n})"
        row = f"| {s['label']} | {s['trajectory']} | {s['assignment']} | {ptxt} | {atxt} |"
        row += "".join(f" {extra_cols[c].get(key, '')} |" for c in cols)
        lines.append(row)
    return "\n".join(lines)


# ----------------------------------------------------------------------------------------
# marl-eval JSON
# ----------------------------------------------------------------------------------------
def marl_eval_runs(
    absolute: Mapping[str, Sequence[Sequence[float]]],
    curves: Mapping[str, Sequence[tuple[Sequence[float], Sequence[float]]]] | None = None,
    metric: str = "return",
) -> dict:
    """``{algorithm: {"run_<r>": {"step_<i>": {...}, "absolute_metrics": {...}}}}`` of one task.

    ``absolute[alg][r]`` = the final evaluation values of run ``r`` (one per scenario seed);
    ``curves[alg][r]`` = ``(steps, values)`` of run ``r`` during training (evaluation points).
    Algorithms without a curve get one ``step_0`` holding their absolute values.
    """
    algs: dict = {}
    for alg, runs in absolute.items():
        out = {}
        for r, vals in enumerate(runs):
            run: dict = {}
            cv = (curves or {}).get(alg)
            if cv is not None and r < len(cv) and len(cv[r][0]):
                for i, (st, v) in enumerate(zip(*cv[r])):
                    run[f"step_{i}"] = {"step_count": int(st), metric: [float(v)]}
            else:
                run["step_0"] = {"step_count": 0, metric: [float(v) for v in vals]}
            run["absolute_metrics"] = {metric: [float(v) for v in vals]}
            out[f"run_{r}"] = run
        algs[alg] = out
    return algs


def marl_eval_json(
    path: str | Path,
    env_name: str,
    tasks: Mapping[str, Mapping[str, Sequence[Sequence[float]]]],
    curves: Mapping[str, Mapping[str, Sequence[tuple[Sequence[float], Sequence[float]]]]]
    | None = None,
    metric: str = "return",
) -> Path:
    """Write the marl-eval raw-data format::

        {env_name: {task_name: {algorithm: {"run_<r>": {"step_<i>": {"step_count": int,
         metric: [...]}, ..., "absolute_metrics": {metric: [...]}}}}}}

    ``tasks[task][alg][r]``: final values of run ``r``; ``curves[task][alg][r]``: its training
    curve (see :func:`marl_eval_runs`).
    """
    data = {
        env_name: {t: marl_eval_runs(a, (curves or {}).get(t), metric) for t, a in tasks.items()}
    }
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=1))
    return path


# ----------------------------------------------------------------------------------------
# wandb (offline)
# ----------------------------------------------------------------------------------------
def log_wandb(
    directory: str | Path,
    name: str,
    config: Mapping,
    summary: Mapping[str, float],
    tables: Mapping[str, tuple[Sequence[str], Sequence[Sequence]]],
    figures: Mapping[str, str | Path],
    project: str = "marl-irs",
    job_type: str = "eval",
) -> str | None:
    """Log one offline wandb run (summary scalars, tables, figures); returns its directory, or
    ``None`` if wandb is missing or fails (never raises)."""
    try:
        import wandb
    except Exception as e:  # noqa: BLE001 - wandb is optional here
        log.warning("wandb unavailable (%s): skipping the wandb run", e)
        return None
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    os.environ.setdefault("WANDB_SILENT", "true")
    try:
        run = wandb.init(
            project=project,
            name=name,
            job_type=job_type,
            dir=str(directory),
            mode="offline",
            config=dict(config),
            reinit=True,
        )
        for k, v in summary.items():
            run.summary[k] = v
        for tname, (cols, rows) in tables.items():
            run.log({tname: wandb.Table(columns=list(cols), data=[list(r) for r in rows])})
        for fname, p in figures.items():
            if Path(p).is_file():
                run.log({fname: wandb.Image(str(p))})
        out = run.dir
        run.finish()
        return str(Path(out).parent)
    except Exception as e:  # noqa: BLE001 - never fail the evaluation for logging
        log.warning("wandb logging failed (%s)", e)
        try:
            wandb.finish()
        except Exception:  # noqa: BLE001
            pass
        return None
