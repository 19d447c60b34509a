"""train/sac.py end to end with the `quick` preset: runs, resume, determinism, refusals, loggers,
multirun with submitit_local; plus the config validation of the trainer."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

from marl_irs.config.validate import ConfigError
from marl_irs.training.checkpoint import CheckpointMismatch, load_checkpoint
from marl_irs.training.config import train_config_from_dict
from marl_irs.training.launch import train_composed

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "train" / "sac.py"


def run_train(run_dir: Path, *overrides: str) -> dict:
    """Run train/sac.py's training (:func:`train_composed`) in-process on the composed config
    (``preset=quick``)."""
    with initialize_config_dir(str(ROOT / "configs"), version_base="1.3"):
        raw = compose("sac", overrides=["preset=quick", *overrides])
    return train_composed(raw, run_dir)


def run_cli(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "WANDB_MODE": "offline", "PYTHONUNBUFFERED": "1", "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(
        [sys.executable, str(SCRIPT), *args],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    if proc.returncode != 0:
        raise AssertionError(
            f"train/sac.py failed ({proc.returncode}):\n"
            f"{proc.stdout[-3000:]}\n{proc.stderr[-6000:]}"
        )
    return proc


def final_state(run_dir: Path) -> dict:
    """The newest checkpoint's state (verified against its manifest, no pickle)."""
    return load_checkpoint(run_dir)[0]


def assert_same_params(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), f"parameter {k} differs"


@pytest.fixture(scope="module")
def batched_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("batched") / "run"
    run_train(d, "logger=none", "seed=3")
    return d


def test_batched_run_writes_summary_and_checkpoints(batched_run: Path) -> None:
    summary = json.loads((batched_run / "summary.json").read_text())
    assert summary["finished"] is True
    assert summary["frames"] >= 128 and summary["seed"] == 3
    assert summary["updates"] > 0
    ev = summary["eval"]
    for method in ("policy", "static", "random"):
        v = ev[f"eval/paper/{method}/sum_min_rate_bps"]
        assert v == v and v >= 0.0  # finite, non-negative
    assert (batched_run / "config.yaml").is_file() and (batched_run / "policy.pt").is_file()
    assert (batched_run / "checkpoints" / "final" / "manifest.json").is_file()
    assert (batched_run / "checkpoints" / "final" / "state.safetensors").is_file()
    assert list((batched_run / "figures").glob("eval_*.png"))


def test_same_seed_gives_identical_results(batched_run: Path, tmp_path: Path) -> None:
    again = tmp_path / "again"
    run_train(again, "logger=none", "seed=3")
    assert_same_params(final_state(batched_run)["loss"], final_state(again)["loss"])
    s1 = json.loads((batched_run / "summary.json").read_text())
    s2 = json.loads((again / "summary.json").read_text())
    timing = {"eval/wall_s"}
    assert {k: v for k, v in s1["eval"].items() if k not in timing} == {
        k: v for k, v in s2["eval"].items() if k not in timing
    }
    other = tmp_path / "other"
    run_train(other, "logger=none", "seed=4")
    a, b = final_state(batched_run)["loss"], final_state(other)["loss"]
    assert any(not torch.equal(a[k], b[k]) for k in a), "a different seed should change the result"


def test_killed_and_resumed_equals_uninterrupted(batched_run: Path, tmp_path: Path) -> None:
    part = tmp_path / "part"
    run_train(part, "logger=none", "seed=3", "stop_after_batches=2")
    state = final_state(part)
    assert state["counters"]["batches"] == 2
    resumed = tmp_path / "resumed"
    run_train(resumed, "logger=none", "seed=3", f"resume={part}", "resume_to_new_dir=true")
    full, res = final_state(batched_run), final_state(resumed)
    assert full["counters"]["frames"] == res["counters"]["frames"]
    assert full["counters"]["updates"] == res["counters"]["updates"]
    assert full["counters"]["batches"] == res["counters"]["batches"]
    assert_same_params(full["loss"], res["loss"])
    for a, b in zip(full["optimizer"]["state"].values(), res["optimizer"]["state"].values()):
        assert torch.equal(a["exp_avg"], b["exp_avg"])


def test_checkpoint_of_another_config_is_refused(batched_run: Path, tmp_path: Path) -> None:
    with pytest.raises(CheckpointMismatch) as e:
        run_train(tmp_path / "x", "logger=none", "network.hidden=16", f"resume={batched_run}")
    assert "another configuration" in str(e.value) and "network.hidden" in str(e.value)
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        run_train(tmp_path / "y", "logger=none", f"resume={tmp_path / 'missing'}")


def test_pettingzoo_backend_and_wandb_offline(tmp_path: Path) -> None:
    d = tmp_path / "pz"
    run_train(
        d,
        "env.backend=pettingzoo",
        "env.num_envs=1",
        "logger=wandb",
        "collector.total_frames=32",
        "collector.init_random_frames=8",
        "eval.every_batches=0",
    )
    summary = json.loads((d / "summary.json").read_text())
    assert summary["finished"] and summary["frames"] >= 32
    assert list((d / "wandb").glob("offline-run-*")), "wandb offline run directory missing"


def test_pettingzoo_backend_with_several_envs_checkpoints_and_resumes(tmp_path: Path) -> None:
    """``env.backend=pettingzoo env.num_envs=4`` (a SerialEnv of wrapped ParallelEnvs; the
    README's command crashed at its first checkpoint before) saves, stops and resumes to a
    finished run."""
    d = tmp_path / "pz4"
    opts = ("env.backend=pettingzoo", "env.num_envs=4", "logger=none", "eval.every_batches=0")
    part = run_train(d, *opts, "checkpoint.every_batches=1", "stop_after_batches=1")
    assert not part["finished"] and part["batches"] == 1
    assert (d / "checkpoints" / "last").is_file()
    done = run_train(tmp_path / "unused", *opts, "checkpoint.every_batches=1", f"resume={d}")
    assert done["finished"] and done["batches"] > 1 and done["frames"] >= part["frames"]


def test_csv_logger_writes_scalars(tmp_path: Path) -> None:
    d = tmp_path / "csv"
    run_train(d, "logger=csv")
    rewards = [p for p in (d / "logs").rglob("reward.csv") if p.parent.name == "train"]
    assert rewards, f"no train/reward.csv under {d / 'logs'}"
    rows = [r for r in rewards[0].read_text().splitlines() if r.strip()]
    assert len(rows) >= 2  # one row per batch


def test_action_l2_pulls_the_deterministic_action_towards_zero(tmp_path: Path) -> None:
    """``optim.action_l2``: the logged mean ||tanh(loc)||^2 falls under a strong penalty and
    ends well below the unpenalised actor's on the same seed (residual actions: greedy's move)."""

    def logged(d: Path) -> list[float]:
        f = next((d / "logs").rglob("action_l2.csv"))
        return [float(r.split(",")[1]) for r in f.read_text().splitlines() if r.strip()]

    run_train(
        tmp_path / "pen",
        "logger=csv",
        "env.action_base=greedy",
        "optim.action_l2=50",
        "optim.lr_actor=0.01",
    )
    # a negligible penalty logs the same quantity without changing the learning
    run_train(
        tmp_path / "off",
        "logger=csv",
        "env.action_base=greedy",
        "optim.action_l2=1e-9",
        "optim.lr_actor=0.01",
    )
    pen, off = logged(tmp_path / "pen"), logged(tmp_path / "off")
    assert len(pen) == len(off) >= 3
    assert pen[-1] < 0.5 * pen[0] and pen[-1] < 0.3 * off[-1], (pen, off)


def test_tensorboard_logger_writes_events(tmp_path: Path) -> None:
    d = tmp_path / "tb"
    run_train(d, "logger=tensorboard", "collector.total_frames=64")
    assert list((d / "tensorboard").rglob("events.out.tfevents.*"))


def test_multirun_submitit_local(tmp_path: Path) -> None:
    d = tmp_path / "multi"
    run_cli(
        "-m",
        "preset=quick",
        f"hydra.sweep.dir={d}",
        "logger=none",
        "seed=0,1",
        "hydra/launcher=submitit_local",
        "hydra.launcher.timeout_min=10",
        "collector.total_frames=32",
        "eval.every_batches=0",
    )
    summaries = sorted(d.rglob("summary.json"))
    assert len(summaries) == 2
    seeds = sorted(json.loads(p.read_text())["seed"] for p in summaries)
    assert seeds == [0, 1]


def test_load_policy_gives_actions_in_range(batched_run: Path) -> None:
    from marl_irs.sim import Simulator
    from marl_irs.training import load_policy
    from marl_irs.training.evaluation import PolicyController

    actor, cfg = load_policy(batched_run)
    sim = Simulator(cfg.env, 3, seed=0)
    a = PolicyController(actor)(sim)
    assert a.shape == (3, cfg.env.n_uav, 3)
    assert torch.isfinite(a).all() and a.abs().max() <= 1.0


def test_load_policy_reads_runs_saved_with_the_old_config_shape(
    batched_run: Path, tmp_path: Path
) -> None:
    """Runs written before ``env.backend`` / ``env.num_envs`` moved under ``env`` (top-level
    keys in config.json) still load, to the same config."""
    import json
    import shutil

    from marl_irs.training import load_policy

    old = tmp_path / "old_run"
    shutil.copytree(batched_run, old)
    data = json.loads((old / "config.json").read_text())
    for key in ("backend", "num_envs"):
        data[key] = data["env"].pop(key)
    (old / "config.json").write_text(json.dumps(data))
    assert load_policy(old)[1] == load_policy(batched_run)[1]


@pytest.mark.parametrize(
    "override, field",
    [
        ({"env": {"backend": "gym"}}, "env.backend"),
        ({"env": {"num_envs": 0}}, "env.num_envs"),
        ({"optim": {"gamma": 1.5}}, "optim.gamma"),
        ({"optim": {"lr_actor": -1.0}}, "optim.lr_actor"),
        ({"optim": {"action_l2": -0.5}}, "optim.action_l2"),
        ({"network": {"activation": "gelu"}}, "network.activation"),
        ({"logger": {"backend": "mlflow"}}, "logger.backend"),
        ({"eval": {"assignment": "greedy"}}, "eval.assignment"),
        ({"buffer": {"capacity": 0}}, "buffer.capacity"),
        ({"optim": {"typo": 1}}, "optim"),
        ({"env": {"uav": {"l_min_m": 400.0}}}, "env.uav.l_min_m"),
        # issue 16, finding 8: integers are integers, yes/no fields booleans, ranges agree
        ({"env": {"num_envs": 4.0}}, "env.num_envs"),
        ({"env": {"num_envs": 2.7}}, "env.num_envs"),
        ({"env": {"num_envs": "4"}}, "env.num_envs"),
        ({"env": {"num_envs": True}}, "env.num_envs"),
        ({"network": {"hidden": 32.0}}, "network.hidden"),
        ({"network": {"share_params": "yes"}}, "network.share_params"),
        ({"seed": 0.0}, "seed"),
        ({"seed": True}, "seed"),
        ({"optim": {"batch_size": 2.0}}, "optim.batch_size"),
        ({"collector": {"total_frames": "128"}}, "collector.total_frames"),
        ({"buffer": {"in_checkpoint": "no"}}, "buffer.in_checkpoint"),
        ({"buffer": {"in_checkpoint": 1}}, "buffer.in_checkpoint"),
        ({"logger": {"progress": "false"}}, "logger.progress"),
        ({"eval": {"oracle": "true"}}, "eval.oracle"),
        ({"eval": {"figure": 0}}, "eval.figure"),
        ({"eval": {"rel_gap": 1.0}}, "eval.rel_gap"),
        ({"eval": {"rel_gap": "0.01"}}, "eval.rel_gap"),
        ({"checkpoint": {"keep_last": 0}}, "checkpoint.keep_last"),
        ({"checkpoint": {"every_batches": 1.5}}, "checkpoint.every_batches"),
        ({"resume": 123}, "resume"),
        ({"resume": True}, "resume"),
        ({"overwrite": "yes"}, "overwrite"),
        ({"resume_to_new_dir": 1}, "resume_to_new_dir"),
        ({"stop_after_batches": 2.0}, "stop_after_batches"),
        ({"network": 5}, "network"),
    ],
)
def test_train_config_rejects_bad_values(override: dict, field: str) -> None:
    with pytest.raises(ConfigError) as e:
        train_config_from_dict(override)
    assert field in str(e.value)


def test_train_config_takes_numpy_numbers_as_plain_values() -> None:
    import numpy as np

    from marl_irs.assignment import solve

    cfg = train_config_from_dict(
        {
            "env": {"num_envs": np.int64(4)},
            "seed": np.int32(2),
            "network": {"hidden": np.int64(32)},
            "eval": {"rel_gap": np.float32(0.01), "oracle": np.bool_(False)},
        }
    )
    assert cfg.env_runtime.num_envs == 4 and type(cfg.env_runtime.num_envs) is int
    assert type(cfg.seed) is int and type(cfg.network.hidden) is int
    assert type(cfg.eval.rel_gap) is float and cfg.eval.oracle is False
    assert json.loads(json.dumps(cfg.to_dict()))["network"]["hidden"] == 32
    assert train_config_from_dict(cfg.to_dict()) == cfg
    # the largest rel_gap the config takes is one the solver takes
    big = train_config_from_dict({"eval": {"rel_gap": 0.999}}).eval.rel_gap
    solve(np.ones((4, 2)), method="exact", rel_gap=big)


@pytest.mark.parametrize(
    "override", ["env.num_envs=2.7", "network.hidden=32.0", "resume=123", "logger.progress=maybe"]
)
def test_bad_override_fails_before_anything_is_built(tmp_path: Path, override: str) -> None:
    """One ConfigError naming the field, and no run directory (nothing was started)."""
    with pytest.raises(ConfigError) as e:
        run_train(tmp_path / "run", "logger=none", override)
    assert override.split("=")[0] in str(e.value)
    assert not (tmp_path / "run").exists()


def test_fingerprint_ignores_budgets_but_not_shapes() -> None:
    a = train_config_from_dict({})
    b = train_config_from_dict({"collector": {"total_frames": 5}, "eval": {"every_batches": 3}})
    c = train_config_from_dict({"network": {"hidden": 64}})
    assert a.fingerprint() == b.fingerprint() != c.fingerprint()
