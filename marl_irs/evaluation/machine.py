"""Where the evaluation runs: the checkout (:data:`ROOT`), its commit (:func:`code_commit`) and
the machine (:func:`machine_info`, for the headers of the reports)."""

from __future__ import annotations

import datetime as _dt
import os
import platform
import subprocess
from pathlib import Path

import torch

#: the checkout: configs/, docs/, outputs/
ROOT = Path(__file__).resolve().parents[2]


def code_commit() -> str:
    """The checkout's commit for a report: ``<short rev>``, with ``+ uncommitted changes`` when
    tracked or unignored files differ from it (``unknown`` without git)."""
    try:
        rev = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain"], cwd=ROOT, capture_output=True, text=True
        ).stdout.strip()
    except OSError:  # pragma: no cover - no git
        return "unknown"
    return (rev or "unknown") + (" + uncommitted changes" if dirty else "")


def machine_info() -> dict:
    """CPU, cores, threads, library versions and the date (for the report header)."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        import torchrl

        trl = torchrl.__version__
    except Exception:  # noqa: BLE001
        trl = "?"
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "torchrl": trl,
        "platform": platform.platform(),
        "date": _dt.datetime.now().strftime("%Y-%m-%d %H:%M"),
    }
