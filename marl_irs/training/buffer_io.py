"""The replay buffer in a checkpoint as plain tensors plus JSON, never through
``ReplayBuffer.dumps``/``loads`` (whose ``prefetch.pkl`` and memmap metadata are unpickled).

:func:`buffer_payload` takes the stored transitions in storage order (``storage[:len]``) as a
flat ``{name: tensor}`` dict and a JSON description (each entry's nested key, each sub-
TensorDict's batch size, the writer's cursor); :func:`restore_buffer` rebuilds the TensorDict
from them and writes it into an empty buffer at the same positions, so sampling continues
exactly as in the uninterrupted run.
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase, is_tensor_collection

from marl_irs.training.safe_io import IntegrityError


def _key(key: str | tuple) -> list[str]:
    return [key] if isinstance(key, str) else list(key)


def buffer_payload(buffer: Any) -> tuple[dict[str, torch.Tensor], dict]:
    """``(tensors, meta)`` of a ``TensorDictReplayBuffer``'s contents."""
    n = len(buffer)
    writer = buffer.writer.state_dict()
    meta: dict = {
        "len": n,
        "cursor": int(writer.get("_cursor", n)),
        "write_count": int(writer.get("_write_count", n)),
        "batch_size": [n],
        "groups": [],
        "entries": [],
    }
    tensors: dict[str, torch.Tensor] = {}
    if n == 0:
        return tensors, meta
    td: TensorDictBase = buffer.storage[:n]
    for key in td.keys(include_nested=True):
        value = td.get(key)
        if is_tensor_collection(value):
            meta["groups"].append({"key": _key(key), "batch_size": list(value.batch_size)})
        elif isinstance(value, torch.Tensor):
            name = f"t{len(tensors)}"
            tensors[name] = value.detach().cpu().contiguous().clone()
            meta["entries"].append({"key": _key(key), "tensor": name})
        else:
            raise TypeError(
                f"replay buffer entry {key!r} is a {type(value).__name__}, not a tensor: it "
                "cannot be stored in a checkpoint (set buffer.in_checkpoint=false)"
            )
    return tensors, meta


def _as_key(value: Any, where: str) -> tuple[str, ...]:
    if not (isinstance(value, list) and value and all(isinstance(k, str) for k in value)):
        raise IntegrityError(f"{where}: bad key {value!r}")
    return tuple(value)


def _as_size(value: Any, where: str) -> list[int]:
    ok = isinstance(value, list) and all(
        isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in value
    )
    if not ok:
        raise IntegrityError(f"{where}: bad batch size {value!r}")
    return value


def transitions(tensors: dict[str, torch.Tensor], meta: dict, where: str) -> TensorDict | None:
    """The stored transitions as a TensorDict (``None`` for an empty buffer)."""
    n = meta.get("len")
    if not isinstance(n, int) or n < 0:
        raise IntegrityError(f"{where}: bad buffer length {n!r}")
    if n == 0:
        return None
    try:
        td = TensorDict({}, batch_size=_as_size(meta["batch_size"], where))
        groups = sorted(meta["groups"], key=lambda g: len(g["key"]))
        for g in groups:
            td.set(_as_key(g["key"], where), TensorDict({}, _as_size(g["batch_size"], where)))
        for e in meta["entries"]:
            name = e["tensor"]
            if name not in tensors:
                raise IntegrityError(f"{where}: entry {e['key']} names a missing tensor")
            td.set(_as_key(e["key"], where), tensors[name])
    except (KeyError, TypeError, RuntimeError) as e:
        raise IntegrityError(f"{where}: the buffer layout does not fit its data: {e}") from None
    return td


def restore_buffer(buffer: Any, td: TensorDict | None, meta: dict) -> None:
    """Write the stored transitions into the empty ``buffer`` and restore the writer's cursor."""
    if td is None:
        return
    if len(buffer) != 0:
        raise ValueError("restore_buffer needs an empty replay buffer")
    if td.shape[0] > buffer.storage.max_size:
        raise IntegrityError(
            f"the checkpoint's buffer holds {td.shape[0]} transitions, more than "
            f"buffer.capacity={buffer.storage.max_size}"
        )
    buffer.extend(td)
    buffer.writer.load_state_dict(
        {"_cursor": int(meta["cursor"]), "_write_count": int(meta["write_count"])}
    )
