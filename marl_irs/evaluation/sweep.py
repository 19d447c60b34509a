"""A training sweep, read without a server: learning curves and final metrics over seeds.

:func:`sweep_report` reads every ``train/sac.py`` run under a directory (a Hydra multirun
directory, or any folder of run directories: each holds ``config.json`` and, once finished,
``summary.json``), groups the runs by their configuration without the seed, and writes

* ``sweep.md``: per group, the final value of ``metric`` (``summary.json``'s ``eval``) as the
  mean and 95 % Student-t interval over seeds (the unit: one training seed) and the seeds'
  values;
* ``sweep_curves.png``: the learning curve of ``metric`` (runs logged with ``logger=csv``)
  against collected frames, mean and 95 % t-interval over seeds at each evaluation step;
* ``marl_eval.json``: the marl-eval raw-data format (:func:`marl_irs.evaluation.report.
  marl_eval_json`), one task per group, for marl-eval's aggregate tools.

marl-eval's aggregate tools (IQM, performance profiles) are not run here: ``id-marl-eval``
0.0.4 does not install with this stack (it pins ``pandas==1.4.4``, which has no wheel for
Python 3.11 and fails to build), and ``rliable`` 1.2.0, which those tools use, installs but fails
to import (its ``arch`` dependency breaks on the installed pandas: ``deprecate_kwarg() missing
1 required positional argument``). The JSON is their input format, for a machine that has them.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from marl_irs.evaluation.logs import read_scalar
from marl_irs.evaluation.report import marl_eval_json
from marl_irs.evaluation.stats import CI, mean_ci

__all__ = ["DEFAULT_METRIC", "SweepRun", "find_runs", "group_runs", "sweep_report"]

#: the training evaluation's value on the paper layout (bit/s)
DEFAULT_METRIC = "eval/paper/policy/sum_min_rate_bps"
#: configuration keys that do not make a different experiment
NOT_THE_EXPERIMENT = ("seed", "resume", "logger", "threads", "stop_after_batches", "checkpoint")


@dataclass
class SweepRun:
    """One run directory: its config (``config.json``), summary (``None`` if unfinished)."""

    path: Path
    config: dict
    summary: dict | None

    @property
    def seed(self) -> int:
        return int(self.config.get("seed", 0))

    @property
    def finished(self) -> bool:
        return bool(self.summary and self.summary.get("finished"))


def find_runs(sweep_dir: str | Path) -> list[SweepRun]:
    """Every run directory under ``sweep_dir`` (those holding a ``config.json``), sorted."""
    runs = []
    for cfg_path in sorted(Path(sweep_dir).rglob("config.json")):
        run = cfg_path.parent
        summary = run / "summary.json"
        runs.append(
            SweepRun(
                run,
                json.loads(cfg_path.read_text()),
                json.loads(summary.read_text()) if summary.is_file() else None,
            )
        )
    return runs


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        out.update(_flat(v, key + ".") if isinstance(v, dict) else {key: v})
    return out


def group_runs(runs: list[SweepRun]) -> dict[str, list[SweepRun]]:
    """Runs grouped by configuration without the seed (and other settings that do not change
    the experiment). A group's name lists the settings in which the groups differ
    (``env.n_uav=2``), or ``all`` if there is one group."""
    keyed: dict[str, tuple[dict, list[SweepRun]]] = {}
    for r in runs:
        cfg = {k: v for k, v in r.config.items() if k not in NOT_THE_EXPERIMENT}
        flat = _flat(cfg)
        key = json.dumps(flat, sort_keys=True, default=str)
        keyed.setdefault(key, (flat, []))[1].append(r)
    flats = [f for f, _ in keyed.values()]
    varying = sorted(
        k for k in set().union(*flats) if len({json.dumps(f.get(k)) for f in flats}) > 1
    )
    groups = {}
    for flat, members in keyed.values():
        name = "-".join(f"{k}={flat.get(k)}" for k in varying) or "all"
        groups[name] = sorted(members, key=lambda r: r.seed)
    return dict(sorted(groups.items()))


def _final(run: SweepRun, metric: str) -> float | None:
    value = (run.summary or {}).get("eval", {}).get(metric)
    return float(value) if value is not None and math.isfinite(float(value)) else None


def _curves(members: list[SweepRun], metric: str) -> list[tuple[np.ndarray, np.ndarray] | None]:
    """Each run's ``(frames, values)`` of ``metric`` (``None`` where it was not logged with
    ``logger=csv``), in the order of ``members``."""
    curves: list[tuple[np.ndarray, np.ndarray] | None] = []
    for r in members:
        try:
            curves.append(read_scalar(r.path, metric))
        except FileNotFoundError:
            curves.append(None)
    return curves


def curve_band(curves: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, list[CI]]:
    """Steps that every curve has, and the mean / 95 % t-interval over curves at each."""
    common = sorted(set.intersection(*(set(s.tolist()) for s, _ in curves)))
    at = [dict(zip(s.tolist(), v.tolist())) for s, v in curves]
    return np.asarray(common), [mean_ci([c[step] for c in at]) for step in common]


def sweep_report(
    sweep_dir: str | Path, metric: str = DEFAULT_METRIC, out: str | Path | None = None
) -> dict:
    """Write ``sweep.md``, ``sweep_curves.png`` and ``marl_eval.json`` for the runs under
    ``sweep_dir`` (into ``out``, default ``sweep_dir``); returns the table rows."""
    runs = find_runs(sweep_dir)
    if not runs:
        raise FileNotFoundError(f"{sweep_dir}: no run directory (config.json) found")
    out = Path(out or sweep_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows, bands, tasks, curves_me = [], {}, {}, {}
    for name, members in group_runs(runs).items():
        done = [r for r in members if r.finished and _final(r, metric) is not None]
        values = [_final(r, metric) for r in done]
        row = {
            "group": name,
            "runs": len(members),
            "finished": len(done),
            "seeds": [r.seed for r in done],
            "values": values,
            "ci": mean_ci(values) if values else None,
        }
        rows.append(row)
        curves = _curves(done, metric)
        logged = [c for c in curves if c is not None]
        if logged:
            bands[name] = curve_band(logged)
        empty: tuple[list, list] = ([], [])
        curves_me[name] = {
            "sac": [empty if c is None else (c[0].tolist(), c[1].tolist()) for c in curves]
        }
        tasks[name] = {"sac": [[v] for v in values]}
    (out / "sweep.md").write_text(_markdown(rows, metric, sweep_dir))
    marl_eval_json(out / "marl_eval.json", "irs_uav", tasks, curves_me, metric=metric)
    if bands:
        _figure(out / "sweep_curves.png", bands, metric)
    return {"rows": rows, "markdown": str(out / "sweep.md")}


def _markdown(rows: list[dict], metric: str, sweep_dir: str | Path) -> str:
    lines = [
        f"# Sweep `{sweep_dir}`: `{metric}`",
        "",
        "Final value per group: mean and 95 % t-interval over training seeds (the unit: one seed).",
        "",
        "| group | finished / runs | mean [95 % CI] | per seed |",
        "|---|---:|---:|---|",
    ]
    for r in rows:
        ci: CI | None = r["ci"]
        mean = ci.fmt() if ci else "n/a"
        seeds = ", ".join(f"{s}: {v:.2f}" for s, v in zip(r["seeds"], r["values"]))
        lines.append(f"| {r['group']} | {r['finished']} / {r['runs']} | {mean} | {seeds} |")
    return "\n".join(lines) + "\n"


def _figure(path: Path, bands: dict, metric: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for name, (steps, cis) in bands.items():
        mean = [c.mean for c in cis]
        ax.plot(steps, mean, label=f"{name} (n={cis[0].n})" if cis else name)
        ax.fill_between(steps, [c.lo for c in cis], [c.hi for c in cis], alpha=0.25)
    ax.set_xlabel("frames collected")
    ax.set_ylabel(metric)
    ax.set_title("mean and 95 % t-interval over seeds")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
