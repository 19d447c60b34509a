"""Read the scalars a ``train/sac.py`` run logged with ``logger=csv``.

torchrl's CSVLogger writes ``<run>/logs/<exp>/scalars/<name>.csv`` with rows ``step,value``
(``<name>`` may contain ``/``, e.g. ``train/reward`` or ``eval/paper/policy/sum_min_rate_bps``).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

__all__ = ["read_scalar", "read_summary", "scalar_dir"]


def scalar_dir(run_dir: str | Path) -> Path:
    """``<run>/logs/<exp>/scalars`` (the first experiment found)."""
    logs = Path(run_dir) / "logs"
    found = sorted(logs.glob("*/scalars")) if logs.is_dir() else []
    if not found:
        raise FileNotFoundError(
            f"{run_dir}: no CSV scalars under logs/*/scalars (train with logger=csv)"
        )
    return found[0]


def read_scalar(run_dir: str | Path, name: str) -> tuple[np.ndarray, np.ndarray]:
    """``(steps, values)`` of scalar ``name`` (steps = collected frames), sorted by step."""
    path = scalar_dir(run_dir) / f"{name}.csv"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: scalar {name!r} was not logged by this run")
    steps, vals = [], []
    with path.open() as f:
        for row in csv.reader(f):
            if len(row) < 2:
                continue
            try:
                steps.append(float(row[0]))
                vals.append(float(row[1]))
            except ValueError:  # a header line
                continue
    order = np.argsort(np.asarray(steps), kind="stable")
    return np.asarray(steps)[order], np.asarray(vals)[order]


def read_summary(run_dir: str | Path) -> dict:
    """The run's ``summary.json``."""
    path = Path(run_dir) / "summary.json"
    if not path.is_file():
        raise FileNotFoundError(f"{run_dir}: no summary.json (the run did not finish)")
    return json.loads(path.read_text())
