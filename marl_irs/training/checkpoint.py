"""Checkpoints: everything needed to continue a run exactly where it stopped, in files that
cannot run code and cannot be silently damaged.

A checkpoint is a directory ``<run>/checkpoints/<tag>/`` (``step_<batches>`` or ``final``):

* ``state.safetensors`` + ``state.json``: the loss module (actor, critics, target critics,
  log-alpha), the optimiser, the torch and env RNG states (tensors), the counters, the
  config and its fingerprint (JSON; :mod:`marl_irs.training.safe_io`);
* ``buffer/data.safetensors`` + ``buffer/meta.json`` (when ``buffer.in_checkpoint``): the
  replay buffer's transitions and layout (:mod:`marl_irs.training.buffer_io`);
* ``manifest.json``: size and sha256 of each file.

Loading verifies every file against the manifest (a changed, missing or unlisted file is
refused, naming it) before decoding, never unpickles anything, and refuses NaN/inf values.
Saving writes a temporary directory and renames it, then points ``<run>/checkpoints/last`` at
it (atomically) and deletes all but the newest ``keep_last`` checkpoints: a failed write (full
disk) leaves the previous checkpoint as it was.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

import torch

from marl_irs.config.validate import ConfigError
from marl_irs.training import buffer_io, safe_io
from marl_irs.training.config import ADDED_LATER
from marl_irs.training.safe_io import IntegrityError, NonFiniteError

STATE_TENSORS = "state.safetensors"
STATE_JSON = "state.json"
BUFFER_DIR = "buffer"
BUFFER_TENSORS = f"{BUFFER_DIR}/data.safetensors"
BUFFER_JSON = f"{BUFFER_DIR}/meta.json"
LAST_FILE = "last"
OLD_STATE_FILE = "state.pt"  # the pickle-based format before this one: refused, never loaded

#: settings that may differ on resume (they do not change what the run computes); recorded
SAFE_ON_RESUME = (
    "collector.total_frames",
    "logger",
    "checkpoint",
    "buffer.in_checkpoint",
    "threads",
    "device",
    "stop_after_batches",
)
#: how this process was started, not what the run is: neither compared nor recorded
INVOCATION = ("resume", "resume_to_new_dir", "overwrite")


class CheckpointMismatch(ConfigError):
    """A checkpoint was made with another configuration than the one asked to resume it."""


class CheckpointWriteError(OSError):
    """A checkpoint could not be written (e.g. a full disk); the previous one is intact."""


__all__ = [
    "CheckpointMismatch",
    "CheckpointWriteError",
    "IntegrityError",
    "NonFiniteError",
    "load_checkpoint",
    "resolve_checkpoint",
    "run_dir_of",
    "save_checkpoint",
]


def _replace_text(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    safe_io.write_file(tmp, text.encode())
    os.replace(tmp, path)


def _checkpoints(root: Path) -> list[tuple[int, Path]]:
    """``(written_ns, dir)`` of the complete checkpoints under ``root``, oldest first."""
    out = []
    for d in root.iterdir() if root.is_dir() else ():
        if d.is_dir() and not d.name.endswith((".tmp", ".old")):
            try:
                out.append((int(safe_io.read_manifest(d)["written_ns"]), d))
            except (IntegrityError, KeyError, TypeError, ValueError):
                continue
    return sorted(out)


def prune(root: Path, keep_last: int) -> list[Path]:
    """Delete all but the newest ``keep_last`` checkpoints under ``root`` (never ``last``)."""
    last = (root / LAST_FILE).read_text().strip() if (root / LAST_FILE).is_file() else None
    ckpts = [d for _, d in _checkpoints(root)]
    doomed = [d for d in ckpts[: max(0, len(ckpts) - keep_last)] if d.name != last]
    for d in doomed:
        shutil.rmtree(d, ignore_errors=True)
    return doomed


def save_checkpoint(
    run_dir: Path,
    tag: str,
    *,
    state: dict[str, Any],
    buffer: Any | None = None,
    keep_last: int | None = None,
) -> Path:
    """Write ``state`` (tensors, dicts, lists, numbers, strings) and optionally the replay
    buffer as checkpoint ``tag``; returns its directory.

    Raises :class:`CheckpointWriteError` (the previous checkpoint untouched) when the disk
    refuses the write.
    """
    root = Path(run_dir) / "checkpoints"
    ckpt = root / tag
    tmp = ckpt.with_name(ckpt.name + ".tmp")
    old = ckpt.with_name(ckpt.name + ".old")
    try:
        root.mkdir(parents=True, exist_ok=True)
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir()
        tensors: dict[str, torch.Tensor] = {}
        tree = safe_io.encode(state, tensors)
        files = {STATE_TENSORS: safe_io.tensor_bytes(tensors), STATE_JSON: safe_io.json_bytes(tree)}
        if buffer is not None:
            b_tensors, b_meta = buffer_io.buffer_payload(buffer)
            files[BUFFER_TENSORS] = safe_io.tensor_bytes(b_tensors)
            files[BUFFER_JSON] = safe_io.json_bytes(b_meta)
        del tensors
        safe_io.write_verified_dir(tmp, files)
        del files
        shutil.rmtree(old, ignore_errors=True)
        if ckpt.exists():
            ckpt.rename(old)
        tmp.rename(ckpt)
        _replace_text(root / LAST_FILE, tag)
    except OSError as e:
        shutil.rmtree(tmp, ignore_errors=True)
        last = root / LAST_FILE
        kept = last.read_text().strip() if last.is_file() else None
        if old.exists() and not ckpt.exists():
            old.rename(ckpt)
        intact = f"the last good checkpoint {root / kept} is intact" if kept else "none was kept"
        raise CheckpointWriteError(
            e.errno, f"could not write checkpoint {ckpt} ({e.strerror or e}); {intact}"
        ) from None
    shutil.rmtree(old, ignore_errors=True)
    if keep_last is not None:
        prune(root, keep_last)
    return ckpt


def resolve_checkpoint(path: str | Path) -> Path:
    """A checkpoint directory from a run directory, a checkpoints directory, a checkpoint
    directory or its ``manifest.json``."""
    p = Path(path).expanduser()
    if p.is_file() and p.name in (safe_io.MANIFEST, OLD_STATE_FILE):
        p = p.parent
    for base in (p / "checkpoints", p):
        last = base / LAST_FILE
        if last.is_file():
            return base / last.read_text().strip()
    if (p / safe_io.MANIFEST).is_file() or (p / OLD_STATE_FILE).is_file():
        return p
    raise FileNotFoundError(
        f"resume={str(path)!r}: no checkpoint found (expected a run directory or a checkpoint)"
    )


def run_dir_of(path: str | Path) -> Path:
    """The run directory a checkpoint (or run directory) belongs to."""
    ckpt = resolve_checkpoint(path)
    if ckpt.parent.name != "checkpoints":
        raise FileNotFoundError(f"resume={str(path)!r}: {ckpt} is not inside a run's checkpoints/")
    return ckpt.parent.parent


def load_checkpoint(path: str | Path) -> tuple[dict[str, Any], Path]:
    """Verify and load a checkpoint; returns ``(state, checkpoint_dir)``.

    ``state["buffer"]`` is ``None`` or ``(transitions, meta)`` for
    :func:`marl_irs.training.buffer_io.restore_buffer`. Raises :class:`IntegrityError`
    (a file naming it) and :class:`NonFiniteError` (NaN/inf in the networks, optimiser or
    buffer); a checkpoint of the old pickle format is refused unread.
    """
    ckpt = resolve_checkpoint(path)
    if not (ckpt / safe_io.MANIFEST).is_file():
        if (ckpt / OLD_STATE_FILE).is_file():
            raise IntegrityError(
                f"checkpoint {ckpt} is in the old pickle-based format (state.pt + a pickled "
                "buffer), which can run code when loaded: it is not loaded. Start a new run."
            )
        raise IntegrityError(f"checkpoint {ckpt}: no {safe_io.MANIFEST}")
    files = safe_io.read_verified_dir(ckpt)
    for need in (STATE_TENSORS, STATE_JSON):
        if need not in files:
            raise IntegrityError(f"checkpoint {ckpt}: the manifest does not list {need}")
    tensors = safe_io.tensors_from_bytes(files[STATE_TENSORS], str(ckpt / STATE_TENSORS))
    tree = safe_io.json_from_bytes(files[STATE_JSON], str(ckpt / STATE_JSON))
    state = safe_io.decode(tree, tensors)
    if not isinstance(state, dict) or not {"loss", "optimizer", "counters"} <= set(state):
        raise IntegrityError(f"{ckpt / STATE_JSON}: not a training state")
    for part in ("loss", "optimizer", "counters"):
        safe_io.check_finite(state[part], f"checkpoint {ckpt / STATE_TENSORS} ({part})")
    state["buffer"] = None
    if BUFFER_TENSORS in files and BUFFER_JSON in files:
        where = str(ckpt / BUFFER_TENSORS)
        b_tensors = safe_io.tensors_from_bytes(files[BUFFER_TENSORS], where)
        safe_io.check_finite(b_tensors, f"checkpoint {where} (replay buffer)")
        meta = safe_io.json_from_bytes(files[BUFFER_JSON], str(ckpt / BUFFER_JSON))
        state["buffer"] = (buffer_io.transitions(b_tensors, meta, where), meta)
    return state, ckpt


def _flat(tree: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(tree, dict):
        out: dict[str, Any] = {}
        for k, v in tree.items():
            out.update(_flat(v, f"{prefix}.{k}" if prefix else str(k)))
        return out
    return {prefix: tree}


def _safe(key: str) -> bool:
    return any(key == p or key.startswith(p + ".") for p in SAFE_ON_RESUME)


def config_changes(old: dict, new: dict) -> tuple[list[str], dict[str, list]]:
    """``(refused, allowed)`` differences between a checkpoint's config and a new one:
    ``refused`` as ``"key: checkpoint X, now Y"`` lines, ``allowed`` as ``{key: [X, Y]}``.
    Both are compared as JSON (a list and a tuple of the same values are equal)."""
    a = _flat(json.loads(json.dumps(old, default=str)))
    b = _flat(json.loads(json.dumps(new, default=str)))
    for k, v in ADDED_LATER.items():  # a key the checkpoint predates: its old behaviour
        if k in b and k not in a:
            a[k] = v
    refused, allowed = [], {}
    for k in sorted(set(a) | set(b)):
        if a.get(k) == b.get(k) or k in INVOCATION:
            continue
        if _safe(k):
            allowed[k] = [a.get(k), b.get(k)]
        else:
            refused.append(f"{k}: checkpoint {a.get(k)!r}, now {b.get(k)!r}")
    return refused, allowed


def check_compatible(
    state: dict[str, Any], fingerprint: str, config: dict, where: Path
) -> dict[str, list]:
    """The allowed changes of ``config`` against the checkpoint's; raises
    :class:`CheckpointMismatch` listing every change that would alter the run."""
    old = state.get("config")
    if not isinstance(old, dict):
        raise IntegrityError(f"checkpoint {where}: no config in {STATE_JSON}")
    refused, allowed = config_changes(old, config)
    if not refused and state.get("fingerprint") != fingerprint:
        refused = ["the configuration's fingerprint (a setting this version derives differently)"]
    if refused:
        raise CheckpointMismatch(
            f"checkpoint {where} was made with another configuration and cannot be resumed "
            f"with this one, which would change the run: {'; '.join(refused)}. Resume with "
            "the run's own settings (see its config.yaml); only "
            f"{', '.join(SAFE_ON_RESUME[:5])} may change."
        )
    return allowed


def load_state_dict_checked(module: Any, sd: dict, name: str, where: Path) -> None:
    """``module.load_state_dict`` with an error that names the checkpoint and the part."""
    try:
        module.load_state_dict(sd)
    except (RuntimeError, KeyError, ValueError, TypeError) as e:
        raise CheckpointMismatch(
            f"checkpoint {where}: the {name} does not fit this configuration: {e}"
        ) from None
