"""What a run shows and logs: metric names, the wandb dashboard of an offline run (read back from
its ``.wandb`` file), where the run is, the progress bar's total and a single final evaluation."""

from __future__ import annotations

import json
import logging
import struct
import sys
import time
from pathlib import Path

import pytest

from marl_irs.training import loop
from marl_irs.training.config import LoggerConfig, train_config_from_dict
from marl_irs.training.launch import compose_train_config
from marl_irs.training.loggers import describe, make_logger, run_identity
from marl_irs.training.progress import Progress, eval_postfix

pb = pytest.importorskip("wandb.proto.wandb_internal_pb2")


def wandb_records(path: Path) -> list:
    """The records of a ``.wandb`` file (wandb's LevelDB-style log: a 7-byte file header, 32 KiB
    blocks, records of ``crc32 | length | type`` + data, split across blocks when long)."""
    data, pos, block, buf, out = path.read_bytes(), 7, 32768, b"", []
    assert data[:4] == b":W&B"
    while pos + 7 <= len(data):
        if block - pos % block < 7:  # block trailer: zero padding
            pos += block - pos % block
            continue
        _, length, kind = struct.unpack("<IHB", data[pos : pos + 7])
        if kind == 0:
            break
        buf += data[pos + 7 : pos + 7 + length]
        pos += 7 + length
        if kind in (1, 4):  # FULL or LAST
            rec = pb.Record()
            rec.ParseFromString(buf)
            out.append(rec)
            buf = b""
    return out


def test_run_identity_names_groups_and_tags() -> None:
    cfg = train_config_from_dict(compose_train_config(["env.n_uav=2", "seed=1"]))
    ident = run_identity(cfg, ["env.n_uav=2", "seed=1", "logger=csv", "overwrite=true"])
    assert ident["name"] == "n_uav=2-seed=1"
    assert ident["group"].startswith("n_uav=2-") and ident["job_type"] == "train"
    assert {"n_uav=2", "layout=paper", "backend=batched"} <= set(ident["tags"])
    other_seed = train_config_from_dict(compose_train_config(["env.n_uav=2", "seed=5"]))
    assert run_identity(other_seed, ["env.n_uav=2", "seed=5"])["group"] == ident["group"]
    other = train_config_from_dict(compose_train_config(["env.n_uav=3", "seed=1"]))
    assert run_identity(other, ["env.n_uav=3", "seed=1"])["group"] != ident["group"]
    # no overrides given: the values that differ from the defaults
    assert run_identity(cfg)["name"] == "n_uav=2-seed=1"


def test_describe_says_where_the_files_go(tmp_path: Path) -> None:
    csv = make_logger(LoggerConfig(backend="csv"), tmp_path, "exp")
    assert describe(csv, tmp_path) == f"run directory {tmp_path}; CSVLogger in {tmp_path}/logs/exp"
    none = describe(make_logger(LoggerConfig(backend="none"), tmp_path, "exp"), tmp_path)
    assert none.startswith(f"run directory {tmp_path}; no logger")


def test_progress_postfix_and_log_redirect(monkeypatch) -> None:
    metrics = {
        "eval/paper/policy/sum_min_rate_bps": 132.553,
        "eval/paper/oracle_fraction": 0.986,
        "eval/heldout/policy/sum_min_rate_bps": 27.0,
    }
    assert eval_postfix(metrics) == {"paper": "132.6", "oracle": "98.6%", "heldout": "27"}
    assert eval_postfix(None) == {}
    torchrl_log = logging.getLogger("torchrl")
    console = logging.StreamHandler(sys.stdout)  # torchrl's own handler writes to stdout
    monkeypatch.setattr(torchrl_log, "handlers", [console])
    before = list(torchrl_log.handlers)
    bar = Progress(10, enabled=True)
    try:  # torchrl's console handler writes above the bar while it is open
        assert torchrl_log.handlers != before
        assert all("Tqdm" in type(h).__name__ for h in torchrl_log.handlers)
    finally:
        bar.close()
    assert torchrl_log.handlers == before


def test_offline_wandb_run_dashboard(tmp_path: Path, monkeypatch, caplog) -> None:
    monkeypatch.setenv("WANDB_MODE", "offline")
    totals = []

    class Recorded(Progress):
        def __init__(self, total_frames: int, *a, **k) -> None:
            totals.append(total_frames)
            super().__init__(total_frames, *a, **k)

    monkeypatch.setattr(loop, "Progress", Recorded)
    evaluated = []
    run_eval = loop.Evaluator.run

    def counted(self, actor):
        evaluated.append(1)
        return run_eval(self, actor)

    monkeypatch.setattr(loop.Evaluator, "run", counted)
    # train/sac.py's Hydra overrides (no Hydra app runs here)
    monkeypatch.setattr(loop, "hydra_overrides", lambda: ["env.n_uav=2", "seed=1"])
    over = ["preset=quick", "logger=wandb", "env.n_uav=2", "seed=1", "collector.total_frames=100"]
    cfg = train_config_from_dict(compose_train_config(over))
    run_dir = tmp_path / "run"
    with caplog.at_level(logging.INFO, logger="train.sac"):
        summary = loop.train(cfg, run_dir)
    # 4 batches of 4 envs x 8 steps: 128 frames collected, the bar's total
    assert summary["frames"] == 128 and totals == [128]
    assert len(evaluated) == 2  # batches 2 and 4; the last one is not evaluated twice
    ev = summary["eval"]
    assert {"eval/paper/policy/sum_min_rate_bps", "eval/heldout/policy/sum_min_rate_bps"} <= set(ev)
    assert not any(k.startswith("eval/policy/") for k in ev)  # the old, mixed names are gone

    (offline,) = (run_dir / "wandb").glob("offline-run-*")
    lines = [r.getMessage() for r in caplog.records]
    assert sum(f"wandb sync {offline}" in m and str(run_dir) in m for m in lines) == 2  # start, end
    assert any(m.startswith("done: paper=") and "heldout=" in m for m in lines)

    # wandb's service process may still be flushing the offline file when the run has closed
    # (seen once on a loaded machine): read it again until its run record is there
    for _ in range(40):
        records = wandb_records(next(offline.glob("*.wandb")))
        if any(r.WhichOneof("record_type") == "run" for r in records):
            break
        time.sleep(0.25)
    (run,) = [r.run for r in records if r.WhichOneof("record_type") == "run"]
    assert run.display_name == "n_uav=2-seed=1" and run.job_type == "train"
    assert run.run_group.startswith("n_uav=2-")
    assert {"n_uav=2", "n_train=4", "layout=paper", "backend=batched"} <= set(run.tags)
    # one item per key (an image: one per field, under nested keys starting with its name)
    rows = [
        {i.key or i.nested_key[0]: json.loads(i.value_json) for i in r.history.item}
        for r in records
        if r.WhichOneof("record_type") == "history"
    ]
    assert [row["frames"] for row in rows] == [32, 64, 96, 128]  # one row per logging step
    evals = [row["frames"] for row in rows if "eval/paper/policy/sum_min_rate_bps" in row]
    assert evals == [64, 128]  # every 2 batches, in the rows of those steps
    assert [row["frames"] for row in rows if "eval/trajectory" in row] == [64, 128]
    metrics = {r.metric.glob_name: r.metric.step_metric for r in records if r.HasField("metric")}
    assert metrics.get("*") == "frames"
    (art,) = [r.artifact for r in records if r.WhichOneof("record_type") == "artifact"]
    assert art.type == "model" and art.name == "n_uav_2-seed_1"
    paths = {e.path for e in art.manifest.contents}
    assert {"policy.pt", "config.yaml", "summary.json"} <= paths
