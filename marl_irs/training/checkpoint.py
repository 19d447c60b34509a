"""Checkpoints: everything needed to continue a run exactly where it stopped.

A checkpoint is a directory ``<run>/checkpoints/step_<batches>/`` holding ``state.pt`` (loss
module = actor, critics, target critics and log-alpha; optimisers; counters; torch and env RNG
states; the config and its fingerprint) and, optionally, ``buffer/`` (the replay buffer, via
``ReplayBuffer.dumps``). ``<run>/checkpoints/last`` names the newest one. Loading uses
``torch.load(weights_only=True)`` and refuses a checkpoint of another configuration.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import torch

from marl_irs.config.validate import ConfigError

STATE_FILE = "state.pt"
BUFFER_DIR = "buffer"
LAST_FILE = "last"


class CheckpointMismatch(ConfigError):
    """A checkpoint was made with another configuration than the one asked to resume it."""


def save_checkpoint(
    run_dir: Path,
    tag: str,
    *,
    state: dict[str, Any],
    buffer: Any | None = None,
) -> Path:
    """Write ``state`` (tensors, dicts, numbers, strings) and optionally the replay buffer."""
    ckpt = Path(run_dir) / "checkpoints" / tag
    tmp = ckpt.with_name(ckpt.name + ".tmp")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    torch.save(state, tmp / STATE_FILE)
    if buffer is not None:
        buffer.dumps(tmp / BUFFER_DIR)
    if ckpt.exists():
        shutil.rmtree(ckpt)
    tmp.rename(ckpt)
    (ckpt.parent / LAST_FILE).write_text(tag)
    return ckpt


def resolve_checkpoint(path: str | Path) -> Path:
    """A checkpoint directory from a run directory, a checkpoints directory, a checkpoint
    directory or its ``state.pt``."""
    p = Path(path).expanduser()
    if p.is_file() and p.name == STATE_FILE:
        return p.parent
    for base in (p / "checkpoints", p):
        last = base / LAST_FILE
        if last.is_file():
            return base / last.read_text().strip()
    if (p / STATE_FILE).is_file():
        return p
    raise FileNotFoundError(
        f"resume={str(path)!r}: no checkpoint found (expected a run directory or a checkpoint)"
    )


def load_checkpoint(path: str | Path) -> tuple[dict[str, Any], Path]:
    """Load ``state.pt`` safely (``weights_only=True``); returns ``(state, checkpoint_dir)``."""
    ckpt = resolve_checkpoint(path)
    state = torch.load(ckpt / STATE_FILE, map_location="cpu", weights_only=True)
    return state, ckpt


def _diff(a: Any, b: Any, prefix: str = "") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out: list[str] = []
        for k in sorted(set(a) | set(b)):
            out += _diff(a.get(k), b.get(k), f"{prefix}.{k}" if prefix else str(k))
        return out
    return [] if a == b else [f"{prefix}: checkpoint {a!r} vs now {b!r}"]


def check_compatible(state: dict[str, Any], fingerprint: str, config: dict, where: Path) -> None:
    """Raise :class:`CheckpointMismatch` naming the differing settings if fingerprints differ."""
    if state.get("fingerprint") == fingerprint:
        return
    old = json.loads(state.get("config_json", "{}"))
    keys = ("env", "network", "optim", "collector", "buffer")  # env holds backend, num_envs
    diffs = _diff({k: old.get(k) for k in keys}, {k: config.get(k) for k in keys})
    budgets = ("collector.total_frames", "collector.init_random_frames")
    diffs = [d for d in diffs if not d.startswith(budgets)]
    shown = "; ".join(diffs[:8]) or "unknown differences"
    raise CheckpointMismatch(
        f"checkpoint {where} was made with another configuration and cannot be resumed with "
        f"this one ({shown}). Resume with the checkpoint's own settings (see its run "
        "directory's config.yaml)."
    )


def load_state_dict_checked(module: torch.nn.Module, sd: dict, name: str, where: Path) -> None:
    """``module.load_state_dict`` with an error that names the checkpoint and the part."""
    try:
        module.load_state_dict(sd)
    except (RuntimeError, KeyError) as e:
        raise CheckpointMismatch(
            f"checkpoint {where}: the {name} does not fit this configuration: {e}"
        ) from None
