"""Pickle-free, verified files for checkpoints: tensors in safetensors, everything else in JSON,
and a manifest of size + sha256 per file that loading checks before decoding anything.

:func:`encode` splits a nested state (dicts, lists, tuples, numbers, strings, tensors) into a
JSON tree, in which each tensor is a ``{"__tensor__": name}`` reference, and a flat
``{name: tensor}`` dict for safetensors; :func:`decode` reverses it. Neither format can hold
code: safetensors is a JSON header plus raw bytes, and JSON decodes to plain values only.
:func:`write_verified_dir` writes files and ``manifest.json``; :func:`read_verified_dir`
refuses a directory whose files differ from the manifest in any way (a changed, missing or
extra file), naming the file.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
import warnings
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import torch

MANIFEST = "manifest.json"
FORMAT = "marl-irs-checkpoint/2"
_TENSOR = "__tensor__"
_PAIRS = "__pairs__"  # a dict with non-string keys (optimiser state: parameter indices)


class IntegrityError(ValueError):
    """A checkpoint file does not match its manifest (changed, truncated, missing or extra)."""


class NonFiniteError(FloatingPointError):
    """A parameter, loss or stored value is NaN or infinite: the run cannot be trusted."""


def encode(obj: Any, tensors: dict[str, torch.Tensor], prefix: str = "") -> Any:
    """``obj`` as JSON-able values; its tensors are added to ``tensors`` (copied, contiguous)."""
    if isinstance(obj, torch.Tensor):
        name = prefix or f"t{len(tensors)}"
        if name in tensors:
            name = f"{name}#{len(tensors)}"
        tensors[name] = obj.detach().cpu().contiguous().clone()
        return {_TENSOR: name}
    if isinstance(obj, Mapping):
        if all(isinstance(k, str) for k in obj):
            return {k: encode(v, tensors, f"{prefix}/{k}") for k, v in obj.items()}
        pairs = []
        for k, v in obj.items():
            if not isinstance(k, (int, str)) or isinstance(k, bool):
                raise TypeError(f"{prefix}: cannot store the dict key {k!r} in a checkpoint")
            pairs.append([k, encode(v, tensors, f"{prefix}/{k}")])
        return {_PAIRS: pairs}
    if isinstance(obj, (list, tuple)):
        return [encode(v, tensors, f"{prefix}/{i}") for i, v in enumerate(obj)]
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    raise TypeError(f"{prefix}: cannot store a {type(obj).__name__} in a checkpoint")


def decode(obj: Any, tensors: Mapping[str, torch.Tensor]) -> Any:
    """The inverse of :func:`encode` (tuples come back as lists)."""
    if isinstance(obj, dict):
        if set(obj) == {_TENSOR}:
            name = obj[_TENSOR]
            if not isinstance(name, str) or name not in tensors:
                raise IntegrityError(f"the JSON names a tensor {name!r} that is not stored")
            return tensors[name]
        if set(obj) == {_PAIRS}:
            return {k: decode(v, tensors) for k, v in obj[_PAIRS]}
        return {k: decode(v, tensors) for k, v in obj.items()}
    if isinstance(obj, list):
        return [decode(v, tensors) for v in obj]
    return obj


def tensor_bytes(
    tensors: Mapping[str, torch.Tensor], meta: Mapping[str, str] | None = None
) -> bytes:
    """``tensors`` in the safetensors format (bytes)."""
    from safetensors.torch import save

    return save(dict(tensors), metadata=dict(meta) if meta else None)


def tensors_from_bytes(data: bytes, name: str) -> dict[str, torch.Tensor]:
    """The tensors of a safetensors file's bytes (``name`` for the error message)."""
    from safetensors.torch import load

    try:
        with warnings.catch_warnings():  # frombuffer over immutable bytes: copied just below
            warnings.simplefilter("ignore", UserWarning)
            return {k: v.clone() for k, v in load(data).items()}
    except Exception as e:  # noqa: BLE001 - safetensors raises its own error types
        raise IntegrityError(f"{name} is not a valid safetensors file: {e}") from None


def json_bytes(obj: Any) -> bytes:
    """``obj`` as UTF-8 JSON (NaN/inf kept as JSON extensions: the finiteness check reads them)."""
    return json.dumps(obj, indent=1, sort_keys=False).encode()


def json_from_bytes(data: bytes, name: str) -> Any:
    """The JSON value of ``data`` (``name`` for the error message)."""
    try:
        return json.loads(data.decode())
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise IntegrityError(f"{name} is not valid JSON: {e}") from None


def write_file(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` and flush it to disk (the one place checkpoint bytes are
    written: a full disk raises :class:`OSError` here)."""
    with open(path, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())


def write_verified_dir(directory: Path, files: Mapping[str, bytes]) -> dict:
    """Write ``files`` (relative path -> bytes) under ``directory`` and their manifest."""
    entries = {}
    for rel, data in files.items():
        path = directory / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        write_file(path, data)
        entries[rel] = {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}
    manifest = {"format": FORMAT, "written_ns": time.time_ns(), "files": entries}
    write_file(directory / MANIFEST, json_bytes(manifest))
    return manifest


def read_manifest(directory: Path) -> dict:
    """``manifest.json`` of ``directory``, checked for shape."""
    path = directory / MANIFEST
    if not path.is_file():
        raise IntegrityError(f"{directory}: no {MANIFEST} (not a checkpoint of this version)")
    manifest = json_from_bytes(path.read_bytes(), str(path))
    files = manifest.get("files") if isinstance(manifest, dict) else None
    if not isinstance(files, dict) or manifest.get("format") != FORMAT:
        raise IntegrityError(f"{path}: not a {FORMAT} manifest")
    return manifest


def _listed(directory: Path) -> Iterable[str]:
    for p in sorted(directory.rglob("*")):
        if p.is_file() or p.is_symlink():
            yield p.relative_to(directory).as_posix()


def read_verified_dir(directory: Path) -> dict[str, bytes]:
    """Every file of ``directory``'s manifest, as verified bytes (size and sha256).

    Raises :class:`IntegrityError` naming the file on any mismatch, on a listed file that is
    missing and on a file that the manifest does not list (nothing of the directory is decoded
    before every file has passed).
    """
    manifest = read_manifest(directory)
    files: dict = manifest["files"]
    extra = [rel for rel in _listed(directory) if rel != MANIFEST and rel not in files]
    if extra:
        raise IntegrityError(
            f"checkpoint {directory} holds file(s) its manifest does not list: {extra}; "
            "someone added them after it was written: refusing the checkpoint (nothing of it "
            "was loaded)"
        )
    out = {}
    for rel, entry in files.items():
        path = directory / rel
        unsafe = Path(rel).is_absolute() or ".." in Path(rel).parts or path.is_symlink()
        if unsafe or not isinstance(entry, dict):
            raise IntegrityError(f"{directory}: the manifest has a bad entry for {rel!r}")
        if not path.is_file():
            raise IntegrityError(f"checkpoint file {path} is missing")
        data = path.read_bytes()
        if len(data) != entry.get("bytes") or hashlib.sha256(data).hexdigest() != entry.get(
            "sha256"
        ):
            raise IntegrityError(
                f"checkpoint file {path} does not match its manifest (size or sha256): it "
                "was changed or damaged after it was written; refusing the checkpoint"
            )
        out[rel] = data
    return out


def first_non_finite(tree: Any, prefix: str = "") -> str | None:
    """The path of the first floating tensor (or float) in ``tree`` holding NaN/inf, or None."""
    if isinstance(tree, torch.Tensor):
        if (tree.is_floating_point() or tree.is_complex()) and not bool(torch.isfinite(tree).all()):
            return prefix or "<tensor>"
        return None
    if isinstance(tree, float):
        return None if tree == tree and abs(tree) != float("inf") else prefix
    items: Iterable = ()
    if isinstance(tree, Mapping):
        items = tree.items()
    elif isinstance(tree, (list, tuple)):
        items = enumerate(tree)
    for k, v in items:
        bad = first_non_finite(v, f"{prefix}.{k}" if prefix else str(k))
        if bad is not None:
            return bad
    return None


def check_finite(tree: Any, what: str) -> None:
    """Raise :class:`NonFiniteError` if ``tree`` holds a NaN or infinite value."""
    bad = first_non_finite(tree)
    if bad is not None:
        raise NonFiniteError(f"{what}: {bad} holds NaN or infinite values")
