"""Resume that does what it records, run directories that never collide or mix, pre-emption
(issue 16, findings 4, 5, 6): ``resume=`` continues in place, a finished run is left alone,
run-changing overrides are refused with their list, a used directory is refused, two runs
started together get two directories, and a SIGTERM'd run resumes to the uninterrupted one."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

from marl_irs.training import checkpoint as ckpt
from marl_irs.training.checkpoint import CheckpointMismatch
from marl_irs.training.launch import train_composed
from marl_irs.training.rundir import RunDirInUse, claim_run_dir
from marl_irs.training.signals import StopOnSignal

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "train" / "sac.py"
QUICK = ("preset=quick", "logger=none", "seed=3")
CLI_ENV = {**os.environ, "WANDB_MODE": "offline", "PYTHONUNBUFFERED": "1", "OMP_NUM_THREADS": "1"}


def run_train(run_dir: Path, *overrides: str) -> dict:
    with initialize_config_dir(str(ROOT / "configs"), version_base="1.3"):
        raw = compose("sac", overrides=[*QUICK, *overrides])
    return train_composed(raw, run_dir)


def params(run: Path) -> dict[str, torch.Tensor]:
    return ckpt.load_checkpoint(run)[0]["loss"]


def assert_same(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), f"parameter {k} differs"


def files(run: Path) -> dict[str, tuple[int, int]]:
    return {
        str(p.relative_to(run)): (p.stat().st_size, p.stat().st_mtime_ns)
        for p in run.rglob("*")
        if p.is_file()
    }


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("resume")
    run_train(base / "full")
    run_train(base / "part", "stop_after_batches=2")
    return {"full": base / "full", "part": base / "part", "base": base}


def test_resume_continues_in_its_own_directory(runs: dict, tmp_path: Path) -> None:
    run = tmp_path / "run"
    shutil.copytree(runs["part"], run)
    elsewhere = tmp_path / "elsewhere"
    summary = run_train(elsewhere, f"resume={run}")
    assert not elsewhere.exists()
    assert summary["finished"] is True and summary["batches"] == 4
    assert json.loads((run / "summary.json").read_text()) == summary
    assert summary["resumes"][0]["changed"] == {"stop_after_batches": [2, None]}
    assert_same(params(run), params(runs["full"]))


def test_finished_run_is_left_as_it_is(runs: dict, tmp_path: Path) -> None:
    run = tmp_path / "run"
    shutil.copytree(runs["full"], run)
    before = files(run)
    summary = run_train(run, f"resume={run}")
    assert summary == json.loads((runs["full"] / "summary.json").read_text())
    assert files(run) == before  # nothing trained, nothing written


def test_run_changing_overrides_are_refused_with_their_list(runs: dict, tmp_path: Path) -> None:
    run = tmp_path / "run"
    shutil.copytree(runs["part"], run)
    before = files(run)
    with pytest.raises(CheckpointMismatch) as e:
        run_train(
            run, f"resume={run}", "seed=5", "network.hidden=16", "collector.init_random_frames=64"
        )
    msg = str(e.value)
    for line in ("seed: checkpoint 3, now 5", "network.hidden: checkpoint 32, now 16"):
        assert line in msg
    assert "collector.init_random_frames: checkpoint 32, now 64" in msg
    assert "env." not in msg  # no list-vs-tuple noise from the JSON round trip
    assert files(run) == before


def test_total_frames_may_grow_and_is_recorded(runs: dict, tmp_path: Path) -> None:
    run = tmp_path / "run"
    shutil.copytree(runs["full"], run)
    summary = run_train(run, f"resume={run}", "collector.total_frames=192")
    assert summary["finished"] is True and summary["frames"] == 192 and summary["batches"] == 6
    assert summary["resumes"][-1]["changed"] == {"collector.total_frames": [128, 192]}
    assert json.loads((run / "config.json").read_text())["collector"]["total_frames"] == 192


def test_a_used_directory_is_refused_unless_overwrite(runs: dict, tmp_path: Path) -> None:
    run = tmp_path / "run"
    shutil.copytree(runs["part"], run)
    stale = run / "figures" / "stale.png"
    stale.write_bytes(b"old")
    with pytest.raises(RunDirInUse, match="already holds another run's results"):
        run_train(run, "seed=4")
    assert json.loads((run / "config.json").read_text())["seed"] == 3  # untouched
    summary = run_train(run, "seed=4", "overwrite=true", "collector.total_frames=32")
    assert summary["seed"] == 4 and not stale.exists()
    assert json.loads((run / "config.json").read_text())["seed"] == 4


def test_claiming_a_directory_is_exclusive(tmp_path: Path) -> None:
    claim_run_dir(tmp_path / "d", "{}", overwrite=False)
    with pytest.raises(RunDirInUse):
        claim_run_dir(tmp_path / "d", "{}", overwrite=False)


def test_two_runs_started_together_get_two_directories(tmp_path: Path) -> None:
    tiny = ["collector.total_frames=32", "eval.every_batches=0", "checkpoint.every_batches=0"]
    procs = [
        subprocess.Popen(
            [sys.executable, str(SCRIPT), *QUICK[:2], f"seed={k}", *tiny],
            cwd=tmp_path,
            env=CLI_ENV,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        for k in (1, 2)
    ]
    for p in procs:
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err[-3000:]
    dirs = sorted(p.parent for p in (tmp_path / "outputs").rglob("summary.json"))
    assert len(dirs) == 2
    seeds = sorted(json.loads((d / "config.json").read_text())["seed"] for d in dirs)
    assert seeds == [1, 2]
    for d in dirs:  # each directory's summary and config are the same run's
        s = json.loads((d / "summary.json").read_text())
        assert s["seed"] == json.loads((d / "config.json").read_text())["seed"]


def test_stop_on_signal_records_it_and_restores_the_handler() -> None:
    before = signal.getsignal(signal.SIGINT)
    with StopOnSignal() as stop:
        os.kill(os.getpid(), signal.SIGINT)  # no KeyboardInterrupt
        time.sleep(0.05)
        assert stop.name == "SIGINT"
    assert signal.getsignal(signal.SIGINT) is before


def test_sigterm_checkpoints_and_the_resumed_run_equals_the_uninterrupted(tmp_path: Path) -> None:
    long = [
        "collector.total_frames=1280",  # 40 batches
        "checkpoint.every_batches=0",  # finding 6: Ctrl-C / SIGTERM lost the whole run
        "eval.every_batches=0",
        "eval.figure=false",
    ]
    full = tmp_path / "full"
    run_train(full, *long)
    run = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, str(SCRIPT), *QUICK, *long, f"hydra.run.dir={run}"],
        cwd=tmp_path,
        env=CLI_ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    lines = []
    for line in proc.stdout:  # wait for the loop to start, then pre-empt it
        lines.append(line)
        if "frames done, batches of" in line:
            proc.send_signal(signal.SIGTERM)
            break
    out, _ = proc.communicate(timeout=300)
    log = "".join(lines) + out
    assert proc.returncode == 128 + signal.SIGTERM, log[-3000:]
    assert "Traceback" not in log
    summary = json.loads((run / "summary.json").read_text())
    assert summary["finished"] is False and summary["interrupted"] == "SIGTERM"
    assert 1 <= summary["batches"] < 40
    resumed = run_train(run, *long, f"resume={run}")
    assert resumed["finished"] is True and resumed["batches"] == 40
    assert_same(params(run), params(full))
    ref = json.loads((full / "summary.json").read_text())
    assert {k: v for k, v in resumed["eval"].items() if k != "eval/wall_s"} == {
        k: v for k, v in ref["eval"].items() if k != "eval/wall_s"
    }
