"""train/sac.py's command line: --help lists every option with its description (and only the
training's config groups), starts without torch, and --cfg job shows the whole composed
configuration, scenario defaults included; the eval scripts' configs live in eval/configs."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from marl_irs.config import ChannelParams, EnvConfig, env_config_from_dict
from marl_irs.training.cli_help import UNDOCUMENTED, yaml_comments
from marl_irs.training.config import train_config_from_dict
from marl_irs.training.launch import CONFIG_DIR

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "train" / "sac.py"
ENV = {**os.environ, "WANDB_MODE": "offline", "OMP_NUM_THREADS": "1"}
ENV_GROUPS = sorted(p.stem for p in (CONFIG_DIR / "env").glob("*.yaml"))


def cli(*args: str) -> str:
    proc = subprocess.run(
        [sys.executable, str(SCRIPT), *args],
        cwd=ROOT,
        env=ENV,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc.stdout


def composed(*overrides: str):  # noqa: ANN201 - a DictConfig
    with initialize_config_dir(str(CONFIG_DIR), version_base="1.3"):
        return compose("sac", overrides=list(overrides))


def leaves(node: dict, prefix: str = "") -> list[str]:
    out = []
    for k, v in node.items():
        out += leaves(v, f"{prefix}{k}.") if isinstance(v, dict) else [f"{prefix}{k}"]
    return out


@pytest.fixture(scope="module")
def help_multi() -> str:
    return cli("env=multi", "logger=csv", "--help")


def test_help_describes_every_option_with_its_composed_value(help_multi: str) -> None:
    lines = help_multi.splitlines()
    keys = leaves(OmegaConf.to_container(composed("env=multi", "logger=csv")))
    assert len(keys) > 80  # 89: 51 env keys, 38 training keys
    for key in keys:
        i = next((i for i, ln in enumerate(lines) if ln.startswith(f"{key}=")), None)
        assert i is not None, f"--help does not list {key}"
        desc = lines[i].split("  ", 1)[1] if "  " in lines[i] else lines[i + 1]
        assert desc.strip() and UNDOCUMENTED not in desc, f"{key} has no description"
    # the values are the composed ones (env=multi), with the descriptions of the YAML comments
    assert any(ln.startswith("env.n_uav=4 ") and "UAV-IRS agents" in ln for ln in lines)
    assert any(ln.startswith("logger.backend=csv ") and "tensorboard" in ln for ln in lines)
    assert any(ln.startswith("env.channel.nx=10 ") and "elements along x" in ln for ln in lines)
    # a comment continued on the next lines is one description
    resume = next(ln for ln in lines if ln.startswith("resume="))
    assert "refused with the list" in resume and resume.rstrip().endswith("left as it is.")


def test_help_lists_only_the_training_config_groups(help_multi: str) -> None:
    groups = help_multi.split("== Config groups (group=option) ==")[1].split("== Options")[0]
    assert f"env: {', '.join(ENV_GROUPS)}" in groups
    assert "logger: csv, none, tensorboard, wandb" in groups and "preset: quick" in groups
    assert "eval" not in groups  # eval/paper.py's and eval/scaling.py's groups
    assert not (CONFIG_DIR / "eval").exists()


def test_help_imports_neither_torch_nor_the_training_code() -> None:
    code = (
        "import runpy, sys\n"
        f"sys.argv = [{str(SCRIPT)!r}, '--help']\n"
        "try:\n"
        f"    runpy.run_path({str(SCRIPT)!r}, run_name='__main__')\n"
        "except SystemExit:\n"
        "    pass\n"
        "heavy = ('torch', 'torchrl', 'tensordict', 'ortools', 'matplotlib', 'wandb',\n"
        "         'marl_irs.training.loop', 'marl_irs.channel')\n"
        "print('LOADED', sorted(m for m in heavy if m in sys.modules))\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, env=ENV, capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "== Options" in proc.stdout
    assert proc.stdout.strip().splitlines()[-1] == "LOADED []"


@pytest.mark.parametrize("group", ENV_GROUPS)
def test_composed_env_lists_every_scenario_key_and_equals_its_file(group: str) -> None:
    node = OmegaConf.to_container(composed(f"env={group}").env)
    for name, cls in (("", EnvConfig), ("uav", None), ("train", None), ("channel", ChannelParams)):
        sub = node[name] if name else node
        want = {f.name for f in dataclasses.fields(cls or type(getattr(EnvConfig(), name)))}
        assert want <= set(sub), f"env={group}: {name or 'env'} lacks {want - set(sub)}"
    scenario = {k: v for k, v in node.items() if k not in ("backend", "num_envs")}
    # the same scenario as the group's file alone on the defaults (config.json unchanged)
    alone = env_config_from_dict(OmegaConf.load(CONFIG_DIR / "env" / f"{group}.yaml"))
    assert env_config_from_dict(scenario) == alone


def test_cfg_job_shows_the_scenario_defaults() -> None:
    cfg = yaml.safe_load(cli("env=multi", "env.channel.nx=4", "--cfg", "job"))
    assert cfg["env"]["n_uav"] == 4 and cfg["env"]["channel"]["nx"] == 4
    assert cfg["env"]["channel"]["delta_bu"] == 2.6 and cfg["env"]["reward"] == "minrate"
    assert len(cfg["env"]["tracks"]) == 2 and cfg["env"]["backend"] == "batched"
    cfg.pop("hydra", None)
    assert train_config_from_dict(cfg) == train_config_from_dict(
        composed("env=multi", "env.channel.nx=4")
    )


def test_yaml_comments_follow_nesting_continuations_and_skip_lists() -> None:
    text = (
        "defaults:\n"
        "  - env: paper   # the scenario\n"
        "a: 1             # one\n"
        "                 # and more\n"
        "b:\n"
        "  c: x           # nested\n"
        "  d:             # a list\n"
        "    - e: 2       # not an option\n"
        "  f: 3\n"
        "hydra:\n"
        "  run: {dir: x}  # not an option\n"
    )
    keys, groups = yaml_comments(text, "p.")
    assert keys == {"p.a": "one and more", "p.b.c": "nested", "p.b.d": "a list"}
    assert groups == {"env": "the scenario"}


@pytest.mark.parametrize(
    ("name", "overrides", "key"),
    [("paper", ["preset=quick"], "train_jobs"), ("scaling", ["preset=small"], "point")],
)
def test_eval_configs_compose_from_eval_configs(name: str, overrides: list, key: str) -> None:
    with initialize_config_dir(str(ROOT / "eval" / "configs"), version_base="1.3"):
        cfg = compose(name, overrides=overrides)
    assert key in cfg
