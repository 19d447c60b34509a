"""Every command of README.md's ```bash blocks runs as written, with a tiny budget appended
(``preset=quick`` and friends; a sweep's value lists cut to their first two values), so that a
documented command cannot break unnoticed. A command that cannot run here (a cluster, the
suite itself, the full default training) is listed in :data:`SKIPPED` with the reason; an entry
that matches no README command fails, and so does a README command that is neither runnable
nor listed. The Ray commands run where ``hydra-ray-launcher`` is installed (the ``ray``
extra)."""

from __future__ import annotations

import importlib.util
import json
import os
import re
import shlex
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
ENV = {**os.environ, "WANDB_MODE": "offline", "PYTHONUNBUFFERED": "1", "OMP_NUM_THREADS": "1"}

#: README commands not run here: a substring of the command -> why
SKIPPED = {
    "make test": "runs this test suite itself (CI runs it)",
    "make train": "the full default training (minutes); it is `python train/sac.py env.n_uav=1`,"
    " which runs below with the tiny budget",
    "hydra/launcher=submitit_slurm": "needs a SLURM cluster",
    "hydra.launcher.ray.init.address=": "needs a running Ray cluster",
    "+hydra.launcher.ray.init.num_cpus=": "runs in test_ray_launcher_sweeps_on_a_local_instance"
    " (skipped there, with the reason, when the ray extra is not installed)",
}
#: appended to every train/sac.py command: a run of seconds (``logger=none`` unless it sets one)
TRAIN_BUDGET = [
    "preset=quick",
    "eval.figure=false",
    "eval.every_batches=0",
    "eval.assignment=fast",
    "checkpoint.every_batches=0",
]
#: placeholders of the README and what stands for them (filled in as the commands run)
RUN_DIR, SWEEP_DIR = "outputs/<date>/<time>", "multirun/<date>/<time>"


def readme_commands() -> list[str]:
    """The commands of README.md's ```bash blocks, one a line (``\\`` continuations joined,
    comments dropped), in order."""
    out = []
    for block in re.findall(r"```bash\n(.*?)```", README.read_text(), re.S):
        for line in block.replace("\\\n", " ").splitlines():
            line = re.sub(r"(^|\s)#.*$", "", line).strip()
            if line:
                out.append(" ".join(line.split()))
    return out


def skip_reason(cmd: str) -> str | None:
    return next((why for key, why in SKIPPED.items() if key in cmd), None)


def test_every_skip_entry_matches_a_readme_command() -> None:
    commands = readme_commands()
    assert any(c.startswith("python train/sac.py") for c in commands)
    unused = [key for key in SKIPPED if not any(key in c for c in commands)]
    assert not unused, f"SKIPPED entries that match no README command: {unused}"


def budgeted(cmd: str, tmp: Path, k: int, state: dict) -> list[str]:
    """``cmd`` as argv with its tiny budget and its placeholders filled in."""
    if RUN_DIR in cmd:
        assert "run" in state, f"{cmd}: no run directory yet for {RUN_DIR}"
        cmd = cmd.replace(RUN_DIR, str(state["run"]))
    if SWEEP_DIR in cmd:
        assert "sweep" in state, f"{cmd}: no sweep directory yet for {SWEEP_DIR}"
        cmd = cmd.replace(SWEEP_DIR, str(state["sweep"]))
    assert "<" not in cmd, f"README command with an unknown placeholder: {cmd} (list it?)"
    argv = shlex.split(cmd)
    if "-m" in argv:  # argparse takes the overrides after the options; two points per list
        sweep = (re.sub(r"^([\w.]+)=([^,]+,[^,]+),.*$", r"\1=\2", a) for a in argv[2:])
        argv = [*argv[:2], "-m", *(a for a in sweep if a != "-m")]
    assert argv[0] == "python", f"README command neither runnable nor in SKIPPED: {cmd}"
    argv[0] = sys.executable
    if argv[1] == "train/sac.py" and not {"--help", "--cfg"} & set(argv):  # those run as written
        sets_logger = any(a.startswith("logger=") for a in argv)
        argv += TRAIN_BUDGET + ([] if sets_logger else ["logger=none"])
        if "-m" in argv:
            argv.append(f"hydra.sweep.dir={tmp / f'sweep{k}'}")
        elif not any(a.startswith("resume=") for a in argv):
            argv.append(f"hydra.run.dir={tmp / f'run{k}'}")
    elif argv[1] == "train/sac.py":
        pass
    elif argv[1] != "eval/sweep_report.py":  # its only argument is the sweep directory
        raise AssertionError(f"no tiny budget known for {cmd}: add one here or list it")
    return argv


def test_readme_commands_run_with_a_tiny_budget(tmp_path: Path) -> None:
    state: dict = {}
    ran, skipped = [], []
    t0 = time.perf_counter()
    for k, cmd in enumerate(readme_commands()):
        why = skip_reason(cmd)
        if why:
            skipped.append(f"{cmd}: {why}")
            continue
        argv = budgeted(cmd, tmp_path, k, state)
        t1 = time.perf_counter()
        proc = subprocess.run(argv, cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, (
            f"README command failed ({proc.returncode}): {cmd}\nrun as: {shlex.join(argv)}\n"
            f"{proc.stdout[-2000:]}\n{proc.stderr[-4000:]}"
        )
        ran.append(f"{cmd}  ({time.perf_counter() - t1:.1f} s)")
        if "--help" in argv:
            assert "== Options" in proc.stdout, f"{cmd}: no option list"
        if "--cfg" in argv:
            assert "collector:" in proc.stdout and "channel:" in proc.stdout, proc.stdout
        if argv[1] == "train/sac.py" and "-m" in argv:
            state["sweep"] = tmp_path / f"sweep{k}"
            assert any(state["sweep"].rglob("summary.json")), f"{cmd}: no run finished"
        elif argv[1] == "train/sac.py" and not {"--help", "--cfg"} & set(argv):
            if "resume" in cmd:
                assert "has already finished" in proc.stdout + proc.stderr, f"{cmd}: not resumed"
            else:
                assert (tmp_path / f"run{k}" / "summary.json").is_file(), f"{cmd}: no summary"
                # config.yaml: the whole composed config, the scenario defaults included
                saved = (tmp_path / f"run{k}" / "config.yaml").read_text()
                assert "delta_bu: 2.6" in saved and "min_dist_m:" in saved, saved
                # resume=outputs/<date>/<time>: the first run, whose overrides are the defaults
                state.setdefault("run", tmp_path / f"run{k}")
    print(f"ran {len(ran)} README commands in {time.perf_counter() - t0:.0f} s:")
    print("\n".join([*ran, "skipped:", *skipped]))
    assert len(ran) >= 6, ran


def test_ray_launcher_sweeps_on_a_local_instance(tmp_path: Path) -> None:
    """README's local Ray sweep (two seeds, ``hydra/launcher=ray`` on a local Ray instance of
    2 CPUs) with the tiny budget: both runs finish, each with its own seed."""
    if importlib.util.find_spec("hydra_plugins.hydra_ray_launcher") is None:
        pytest.skip('hydra-ray-launcher is not installed (the ray extra: pip install -e ".[ray]")')
    (cmd,) = [c for c in readme_commands() if "+hydra.launcher.ray.init.num_cpus=" in c]
    argv = budgeted(cmd, tmp_path, 0, {})
    proc = subprocess.run(argv, cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=300)
    log = proc.stdout + proc.stderr
    assert proc.returncode == 0, f"{shlex.join(argv)}\n{log[-5000:]}"
    assert "Ray Launcher is launching 2 jobs" in log and "Started a local Ray instance" in log
    seeds = []
    for run in sorted((tmp_path / "sweep0").iterdir()):
        if run.is_dir() and (run / "summary.json").is_file():
            assert json.loads((run / "summary.json").read_text())["finished"] is True
            seeds.append(json.loads((run / "config.json").read_text())["seed"])
    assert seeds == [0, 1], seeds
