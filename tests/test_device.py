"""``device=`` of the training and the device benchmark (issue 14): CPU here, CUDA where present."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

from marl_irs.config import ConfigError
from marl_irs.training.config import train_config_from_dict
from marl_irs.training.envs import resolve_device
from marl_irs.training.launch import train_composed

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize(
    "override",
    [
        {"device": "gpu"},
        {"device": 0},
        {"device": "cuda:x"},
        {"device": "cuda", "env": {"backend": "pettingzoo"}},
    ],
)
def test_bad_device_is_refused_naming_the_field(override: dict) -> None:
    with pytest.raises(ConfigError, match="device"):
        train_config_from_dict(override)


def test_device_resolution() -> None:
    assert resolve_device("cpu") == torch.device("cpu")
    want = "cuda" if torch.cuda.is_available() else "cpu"
    assert resolve_device("auto").type == want
    if not torch.cuda.is_available():
        with pytest.raises(ConfigError, match="device = 'cuda'.*0 CUDA device"):
            resolve_device("cuda")


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the refusal on a CPU-only machine")
def test_missing_gpu_fails_before_the_run_directory_is_written(tmp_path: Path) -> None:
    with initialize_config_dir(str(ROOT / "configs"), version_base="1.3"):
        raw = compose("sac", overrides=["preset=quick", "logger=none", "device=cuda"])
    with pytest.raises(ConfigError, match="device"):
        train_composed(raw, tmp_path / "run")
    assert not (tmp_path / "run").exists()


def _train(tmp_path: Path, name: str, *overrides: str) -> dict:
    with initialize_config_dir(str(ROOT / "configs"), version_base="1.3"):
        raw = compose(
            "sac", overrides=["preset=quick", "logger=none", "eval.figure=false", *overrides]
        )
    train_composed(raw, tmp_path / name)
    return torch.load(tmp_path / name / "policy.pt", weights_only=True)


@pytest.mark.skipif(torch.cuda.is_available(), reason="auto is cuda there: not bit-identical")
def test_auto_on_a_cpu_machine_trains_exactly_as_cpu(tmp_path: Path) -> None:
    a = _train(tmp_path, "cpu", "device=cpu")
    b = _train(tmp_path, "auto", "device=auto")
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_training_on_cuda_runs_and_saves_a_cpu_policy(tmp_path: Path) -> None:  # pragma: no cover
    sd = _train(tmp_path, "cuda", "device=cuda")
    assert all(v.device.type == "cpu" and torch.isfinite(v).all() for v in sd.values())


def test_device_benchmark_quick_runs() -> None:
    spec = importlib.util.spec_from_file_location("bench_device", ROOT / "eval" / "bench_device.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    report = mod.main(["--quick", "--devices", "cpu,auto"])
    kinds = {(r["what"], r["device"]) for r in report["rows"]}
    assert ("env", "cpu") in kinds and ("sac", "cpu") in kinds
    assert all(r["per_s"] > 0 for r in report["rows"])
    assert "| env | cpu | 4 x 8 |" in report["markdown"]
