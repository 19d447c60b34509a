"""Checkpoints that cannot run code and cannot be silently corrupt (issue 16, findings 1, 2, 6,
7): a pickled payload in a checkpoint never runs, changed bytes are refused naming the file,
NaN parameters or buffer entries stop the run with an error (non-zero exit), a full disk keeps
the last good checkpoint, and only ``checkpoint.keep_last`` checkpoints stay on disk."""

from __future__ import annotations

import errno
import json
import os
import pickle
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

from marl_irs.training import checkpoint as ckpt
from marl_irs.training import safe_io
from marl_irs.training.launch import train_composed
from marl_irs.training.safe_io import IntegrityError, NonFiniteError

ROOT = Path(__file__).resolve().parents[1]
QUICK = ("preset=quick", "logger=none", "seed=3")


def run_train(run_dir: Path, *overrides: str) -> dict:
    with initialize_config_dir(str(ROOT / "configs"), version_base="1.3"):
        raw = compose("sac", overrides=[*QUICK, *overrides])
    return train_composed(raw, run_dir)


class Payload:
    """Unpickling this writes a marker file: the proof that a pickle ran code."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):  # noqa: ANN204 - the pickle protocol
        return (Path.write_text, (self.marker, "code ran"))


@pytest.fixture(scope="module")
def part(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A run stopped after 2 of its 4 batches (checkpoints with the replay buffer)."""
    d = tmp_path_factory.mktemp("ckpt") / "part"
    run_train(d, "stop_after_batches=2")
    return d


def copy_run(src: Path, dst: Path) -> tuple[Path, Path]:
    shutil.copytree(src, dst)
    return dst, ckpt.resolve_checkpoint(dst)


def test_checkpoint_files_are_safetensors_json_and_a_manifest(part: Path) -> None:
    c = ckpt.resolve_checkpoint(part)
    names = {p.relative_to(c).as_posix() for p in c.rglob("*") if p.is_file()}
    assert names == {
        "manifest.json",
        ckpt.STATE_TENSORS,
        ckpt.STATE_JSON,
        ckpt.BUFFER_TENSORS,
        ckpt.BUFFER_JSON,
    }
    manifest = json.loads((c / "manifest.json").read_text())
    assert set(manifest["files"]) == names - {"manifest.json"}
    state, _ = ckpt.load_checkpoint(part)
    assert state["counters"]["batches"] == 2
    td, meta = state["buffer"]
    assert meta["len"] == td.shape[0] == 64  # 2 batches of 4 envs x 8 steps


def test_pickled_payload_in_the_buffer_folder_never_runs(part: Path, tmp_path: Path) -> None:
    run, c = copy_run(part, tmp_path / "run")
    marker = tmp_path / "marker.txt"
    (c / "buffer" / "prefetch.pkl").write_bytes(pickle.dumps(Payload(marker)))
    # the payload is real: unpickling it does write the marker
    probe = tmp_path / "probe.txt"
    pickle.loads(pickle.dumps(Payload(probe)))
    assert probe.read_text() == "code ran"

    with pytest.raises(IntegrityError, match="prefetch.pkl") as e:
        run_train(run, f"resume={run}")
    assert "manifest does not list" in str(e.value)
    assert not marker.exists(), "the checkpoint's pickle ran"
    assert not (run / "summary.json").exists() or not json.loads(
        (run / "summary.json").read_text()
    ).get("finished")


def test_old_pickle_format_is_refused_unread(tmp_path: Path) -> None:
    c = tmp_path / "run" / "checkpoints" / "step_000001"
    c.mkdir(parents=True)
    marker = tmp_path / "marker.txt"
    (c / "state.pt").write_bytes(pickle.dumps(Payload(marker)))
    (c.parent / "last").write_text(c.name)
    with pytest.raises(IntegrityError, match="old pickle-based format"):
        ckpt.load_checkpoint(tmp_path / "run")
    assert not marker.exists()


@pytest.mark.parametrize("name", [ckpt.STATE_TENSORS, ckpt.BUFFER_TENSORS, ckpt.STATE_JSON])
def test_flipped_bytes_are_refused_naming_the_file(part: Path, tmp_path: Path, name: str) -> None:
    run, c = copy_run(part, tmp_path / "run")
    raw = bytearray((c / name).read_bytes())
    i = len(raw) // 2
    raw[i : i + 64] = bytes(b ^ 0xFF for b in raw[i : i + 64])
    (c / name).write_bytes(bytes(raw))
    with pytest.raises(IntegrityError) as e:
        run_train(run, f"resume={run}")
    assert name.split("/")[-1] in str(e.value) and "does not match its manifest" in str(e.value)


class StoredBuffer:
    """What :func:`buffer_io.buffer_payload` reads of a replay buffer, over stored data."""

    def __init__(self, td, meta: dict) -> None:  # noqa: ANN001
        self.storage = td
        cursor = {"_cursor": meta["cursor"], "_write_count": meta["write_count"]}
        self.writer = type("Writer", (), {"state_dict": lambda _self: cursor})()

    def __len__(self) -> int:
        return self.storage.shape[0]


def rewrite_checkpoint(run: Path, edit) -> None:  # noqa: ANN001
    """Load the run's checkpoint, ``edit(state, transitions)`` it and save it again as a user
    could (a valid manifest: only the finiteness checks can refuse it)."""
    state, c = ckpt.load_checkpoint(run)
    td, meta = state.pop("buffer")
    edit(state, td)
    ckpt.save_checkpoint(run, c.name, state=state, buffer=StoredBuffer(td, meta))


def test_nan_parameters_in_a_checkpoint_fail_the_run_nonzero(part: Path, tmp_path: Path) -> None:
    run, _ = copy_run(part, tmp_path / "run")

    def poison(state: dict, td) -> None:  # noqa: ANN001
        next(iter(state["loss"].values())).view(-1)[0] = float("nan")

    rewrite_checkpoint(run, poison)
    with pytest.raises(NonFiniteError, match="NaN"):
        ckpt.load_checkpoint(run)
    env = {**os.environ, "WANDB_MODE": "offline", "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(
        [sys.executable, str(ROOT / "train" / "sac.py"), *QUICK, f"resume={run}"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode != 0
    assert "NonFiniteError" in proc.stderr + proc.stdout
    summary = json.loads((run / "summary.json").read_text())  # the part run's, unchanged
    assert summary["finished"] is False and summary["batches"] == 2


def test_nan_in_the_buffer_is_refused(part: Path, tmp_path: Path) -> None:
    run, _ = copy_run(part, tmp_path / "run")

    def poison(state: dict, td) -> None:  # noqa: ANN001
        obs = [k for k in td.keys(True, True) if "observation" in k][0]
        td.get(obs).view(-1)[5] = float("inf")

    rewrite_checkpoint(run, poison)
    with pytest.raises(NonFiniteError, match="replay buffer"):
        run_train(run, f"resume={run}")


def test_nan_during_training_stops_the_run(tmp_path: Path, monkeypatch) -> None:  # noqa: ANN001
    import marl_irs.training.loop as loop

    real = loop.make_loss

    def poisoned(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
        loss, update = real(*args, **kwargs)
        with torch.no_grad():
            loss.log_alpha.fill_(float("nan"))
        return loss, update

    monkeypatch.setattr(loop, "make_loss", poisoned)
    run = tmp_path / "run"
    with pytest.raises(NonFiniteError, match="loss"):
        run_train(run)
    assert not (run / "summary.json").exists()
    assert not (run / "checkpoints").exists() or not list((run / "checkpoints").glob("step_*"))


def test_full_disk_keeps_the_last_good_checkpoint(tmp_path: Path, monkeypatch) -> None:  # noqa: ANN001
    real = safe_io.write_file
    calls = {"n": 0}

    def full_after_first_checkpoint(path: Path, data: bytes) -> None:
        if path.parent.name.endswith(".tmp") and "step_000001" not in path.parent.name:
            calls["n"] += 1
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        real(path, data)

    monkeypatch.setattr(safe_io, "write_file", full_after_first_checkpoint)
    run = tmp_path / "run"
    with pytest.raises(ckpt.CheckpointWriteError) as e:
        run_train(run)
    msg = str(e.value)
    assert "No space left on device" in msg and "step_000001 is intact" in msg
    assert calls["n"] == 1
    monkeypatch.undo()
    state, c = ckpt.load_checkpoint(run)  # verified against its manifest
    assert c.name == "step_000001" and state["counters"]["batches"] == 1
    assert not list((run / "checkpoints").glob("*.tmp"))


def test_keep_last_prunes_old_checkpoints(tmp_path: Path) -> None:
    run = tmp_path / "run"
    run_train(run, "checkpoint.keep_last=2", "buffer.in_checkpoint=false")
    kept = sorted(p.name for p in (run / "checkpoints").iterdir() if p.is_dir())
    assert kept == ["final", "step_000004"], kept  # 4 batches, one checkpoint each, + final
    assert (run / "checkpoints" / "last").read_text() == "final"
    state, c = ckpt.load_checkpoint(run)
    assert state["buffer"] is None and not (c / "buffer").exists()


def test_keys_added_later_keep_old_checkpoints_resumable():
    """Config keys added after checkpoints were written (ADDED_LATER) at their defaults leave
    the fingerprint as it was (the values below are 08ea85b's, before those keys existed), and
    a checkpoint config without them reads as the defaults; another value is still refused."""
    from marl_irs.training.checkpoint import config_changes
    from marl_irs.training.config import ADDED_LATER, train_config_from_dict

    assert train_config_from_dict({}).fingerprint() == "a1fa9b3cbe072d35"
    assert train_config_from_dict({"env": {"n_uav": 2}}).fingerprint() == "b70b0ffea919ccb3"
    new = train_config_from_dict({}).to_dict()
    old = json.loads(json.dumps(new, default=str))
    for key in ADDED_LATER:
        node = old
        *parents, leaf = key.split(".")
        for p in parents:
            node = node[p]
        node.pop(leaf)
    refused, _ = config_changes(old, new)
    assert refused == []
    changed = train_config_from_dict({"env": {"channel": {"multiuser": "orthogonal"}}}).to_dict()
    refused, _ = config_changes(old, changed)
    assert any("multiuser" in r for r in refused)
