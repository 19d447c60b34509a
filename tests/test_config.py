"""marl_irs.config and configs/env/*.yaml: defaults, YAML round trips, and rejected values."""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf

from marl_irs.channel import ChannelParams, train_rates
from marl_irs.config import (
    ConfigError,
    EnvConfig,
    RailwayConfig,
    TrackConfig,
    UAVConfig,
    env_config_from_dict,
)

ENV_DIR = Path(__file__).resolve().parents[1] / "configs" / "env"
PRESETS = ["paper", "random", "multi", "realistic"]


def load(name: str) -> EnvConfig:
    return env_config_from_dict(OmegaConf.load(ENV_DIR / f"{name}.yaml"))


# ----------------------------------------------------------------------------------------
# defaults: the paper's table 1 and DESIGN.md
# ----------------------------------------------------------------------------------------
def test_defaults_are_the_paper_case():
    c = EnvConfig()
    assert (c.n_uav, c.n_train, c.dt_s) == (1, 4, 1.0)
    assert c.bs_m == (550.0, 350.0, 0.0)  # the paper's (550, 0, 350) in z-up coordinates
    assert (c.uav.v_max_mps, c.uav.l_min_m, c.uav.l_max_m) == (55.0, 50.0, 350.0)
    assert c.train.speed_mps == 100.0
    ch = c.channel
    assert (ch.nx, ch.ny, ch.dx_m, ch.dy_m) == (10, 10, 0.01, 0.01)
    assert (ch.tx_power_dbm, ch.noise_power_dbm, ch.bandwidth_hz) == (10.0, -100.0, 20e6)
    assert (ch.rho0_db, ch.d0_m, ch.delta_bu, ch.delta_ut, ch.alpha) == (-20.0, 1.0, 2.6, 2.8, 1.0)
    assert ch.pattern_exponent == 3.0 and ch.pathloss == "paper"
    assert ch.snr_scale == pytest.approx(1e11)  # 10 dBm / -100 dBm
    assert c.rate_model == "additive" and c.r0_bps == 0.0 and c.n_elements == 100


# ----------------------------------------------------------------------------------------
# YAML presets
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", PRESETS)
def test_presets_load_into_valid_configs(name):
    cfg = load(name)
    assert isinstance(cfg, EnvConfig)
    cfg.validate()
    # and through Hydra's composition of the env group
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(ENV_DIR.parent), version_base=None):
        node = compose(overrides=[f"+env={name}"])
    assert env_config_from_dict(node.env) == cfg


def test_paper_yaml_equals_the_defaults_and_lists_every_field():
    assert load("paper") == EnvConfig()
    raw = OmegaConf.to_container(OmegaConf.load(ENV_DIR / "paper.yaml"))
    missing = {f.name for f in dataclasses.fields(EnvConfig)} - set(raw)
    assert not missing, f"configs/env/paper.yaml lacks EnvConfig fields {sorted(missing)}"
    for key, cls in (("uav", UAVConfig), ("train", RailwayConfig), ("channel", ChannelParams)):
        missing = {f.name for f in dataclasses.fields(cls)} - set(raw[key])
        assert not missing, f"configs/env/paper.yaml lacks {key} fields {sorted(missing)}"


def test_every_paper_yaml_option_is_commented():
    for line in (ENV_DIR / "paper.yaml").read_text().splitlines():
        if re.match(r"^\s*[a-z_0-9]+:\s*\S", line):  # a key with a value on the line
            assert "#" in line, f"undocumented option: {line.strip()}"


def test_presets_differ_as_documented():
    assert load("random").replace(layout="paper") == EnvConfig()
    multi = load("multi")
    assert (multi.n_uav, multi.n_train, multi.layout, multi.n_elements) == (4, 8, "random", 400)
    # a non-paper preset: rho0 derived from lambda (free space at d0), -55.96 dB at 2 cm
    assert multi.channel.rho0_db is None
    free_space_db = 20 * math.log10(0.02 / (4 * math.pi))
    assert multi.channel.rho0_db_used == pytest.approx(free_space_db, abs=1e-9)
    real = load("realistic")
    assert real.channel.pathloss == "tang" and real.rate_model == "coherent"
    assert real.channel.n_elements == 1024
    assert real.channel.wavelength_m == pytest.approx(299_792_458 / 3.5e9, rel=1e-4)
    assert real.channel.dx_m == pytest.approx(real.channel.wavelength_m / 2, rel=2e-3)


def test_realistic_preset_gives_mbit_rates():
    cfg = load("realistic")
    t = lambda x: torch.tensor(x, dtype=torch.float64)  # noqa: E731
    bs = t(cfg.bs_m)
    uav = t([[550.0, 175.0, 100.0]])  # the SU position
    trains = t([[300.0, 0, 0], [800.0, -10, 0], [700.0, 0, 0], [400.0, -10, 0]])  # slot 15
    assign = torch.arange(cfg.n_elements) % cfg.n_train  # equal split
    r = train_rates(bs, uav, trains, assign, cfg.channel, cfg.rate_model, cfg.phase_bits)
    assert (r > 10e6).all() and (r < 200e6).all(), r  # tens of Mbit/s per train
    # the paper's preset gives bit/s on the same geometry (docs/model.md, worked example)
    rp = train_rates(t(EnvConfig().bs_m), uav, trains, torch.arange(100) % 4, EnvConfig().channel)
    assert (rp < 20).all()


# ----------------------------------------------------------------------------------------
# rejected values: each names the field and its allowed range
# ----------------------------------------------------------------------------------------
def paper_dict() -> dict:
    return OmegaConf.to_container(OmegaConf.load(ENV_DIR / "paper.yaml"))


def with_change(path: str, value) -> dict:
    d = paper_dict()
    node = d
    keys = path.split(".")
    for k in keys[:-1]:
        node = node[int(k)] if isinstance(node, list) else node[k]
    last = keys[-1]
    if isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value
    return d


BAD = [
    # (dotted path in the YAML, bad value, regexes the message must contain)
    ("uav.l_min_m", 400.0, [r"env\.uav\.l_min_m = 400\.0", r"< env\.uav\.l_max_m = 350\.0"]),
    ("uav.v_max_mps", -3.0, [r"env\.uav\.v_max_mps = -3\.0", r"must be > 0"]),
    ("train.speed_mps", -100.0, [r"env\.train\.speed_mps = -100\.0", r"must be >= 0 and <= 1000"]),
    (
        "assignment",
        "hungarian",
        [r"env\.assignment = 'hungarian'", r"\['exact', 'fast', 'equal', 'random'\]"],
    ),
    ("rate_model", "shannon", [r"env\.rate_model = 'shannon'", r"\['additive', 'coherent'\]"]),
    ("channel.nx", 0, [r"env\.channel\.nx = 0", r"must be >= 1 and <= 1024"]),
    ("channel.bandwidth_hz", -20e6, [r"env\.channel\.bandwidth_hz = -20000000\.0", r"must be > 0"]),
    ("channel.pathloss", "friis", [r"env\.channel\.pathloss = 'friis'", r"\['paper', 'tang'\]"]),
    ("channel.alpha", 1.5, [r"env\.channel\.alpha = 1\.5", r"must be > 0 and <= 1"]),
    ("channel.delta_ut", 0.5, [r"env\.channel\.delta_ut = 0\.5", r"must be >= 1 and <= 6"]),
    ("horizon", 0, [r"env\.horizon = 0", r"must be >= 1"]),
    ("horizon", 2.5, [r"env\.horizon = 2\.5", r"must be an integer"]),
    ("dt_s", 0.0, [r"env\.dt_s = 0\.0", r"must be > 0 and <= 60"]),
    ("n_uav", 0, [r"env\.n_uav = 0", r"must be >= 1 and <= 256"]),
    ("layout", "grid", [r"env\.layout = 'grid'", r"\['paper', 'random'\]"]),
    ("phase_bits", 0, [r"env\.phase_bits = 0", r"must be >= 1 and <= 16"]),
    ("r0_bps", -1.0, [r"env\.r0_bps = -1\.0", r"must be >= 0"]),
    (
        "uav.separation",
        "soft",
        [r"env\.uav\.separation = 'soft'", r"\['penalty', 'hard', 'none'\]"],
    ),
    (
        "uav.start_m",
        [[550.0, 175.0, 20.0]],
        [r"env\.uav\.start_m\[0\] altitude 20\.0", r"\[l_min_m, l_max_m\] = \[50\.0, 350\.0\]"],
    ),
    (
        "uav.start_m",
        [[550.0, 175.0, 100.0], [0, 0, 100]],
        [r"env\.uav\.start_m has 2 positions", r"n_uav = 1"],
    ),
    ("bs_m", [550.0, 350.0, 60.0], [r"env\.bs_m altitude 60\.0", r"< uav\.l_min_m = 50\.0"]),
    ("tracks.0.kind", "zigzag", [r"env\.tracks\[0\]\.kind = 'zigzag'", r"\['straight', 'arc'\]"]),
    (
        "tracks.1.end_xy_m",
        [-2450.0, -10.0],
        [r"env\.tracks\[1\]\.start_xy_m and env\.tracks\[1\]\.end_xy_m must differ"],
    ),
    (
        "tracks.0.start_xy_m",
        [0.0, 1.0, 2.0],
        [r"env\.tracks\[0\]\.start_xy_m", r"must have 2 entries"],
    ),
    ("train.direction", [1, -1, 1, 0], [r"env\.train\.direction\[3\] = 0", r"\[1, -1\]"]),
    ("train.track", [0, 1, 0, 2], [r"env\.train\.track\[3\] = 2", r"must be >= 0 and <= 1"]),
    ("area_m", [100.0, 0.0, 0.0, 700.0], [r"env\.area_m", r"x_min < x_max"]),
]


@pytest.mark.parametrize("path,value,patterns", BAD, ids=[f"{p}={v}" for p, v, _ in BAD])
def test_bad_values_are_rejected_with_field_and_range(path, value, patterns):
    with pytest.raises(ConfigError) as err:
        env_config_from_dict(with_change(path, value))
    msg = str(err.value)
    for pat in patterns:
        assert re.search(pat, msg), f"{pat!r} not in {msg!r}"


def test_more_trains_than_elements_is_rejected():
    d = paper_dict()
    d["channel"].update(nx=1, ny=2)
    with pytest.raises(
        ConfigError, match=r"env\.n_train = 4 is out of range: must be <= n_uav \* nx \* ny = 2"
    ):
        env_config_from_dict(d)


@pytest.mark.parametrize(
    "change,pattern",
    [
        ({"colour": "red"}, r"env has unknown key\(s\) \['colour'\]: allowed keys are \["),
        ({"channel": {"nx": 10, "n_x": 3}}, r"env\.channel has unknown key\(s\) \['n_x'\]"),
        ({"uav": {"vmax": 3}}, r"env\.uav has unknown key\(s\) \['vmax'\]"),
        (
            {"tracks": [{"kind": "straight", "length": 3}]},
            r"env\.tracks\[0\] has unknown key\(s\) \['length'\]",
        ),
        ({"tracks": "straight"}, r"env\.tracks must be a list"),
        ({"channel": 3}, r"env\.channel must be a mapping"),
    ],
)
def test_unknown_yaml_keys_and_bad_shapes_are_rejected(change, pattern):
    d = paper_dict()
    d.update(change)
    with pytest.raises(ConfigError, match=pattern):
        env_config_from_dict(d)


def test_direct_construction_validates_too():
    with pytest.raises(ConfigError, match=r"channel\.dx_m = 0\.0 is out of range: must be > 0"):
        ChannelParams(dx_m=0.0)
    with pytest.raises(ConfigError, match=r"env\.uav\.l_min_m"):
        EnvConfig(uav=UAVConfig(l_min_m=300.0, l_max_m=200.0))
    with pytest.raises(ConfigError, match=r"env\.tracks\[0\]\.radius_m = 0\.5"):
        EnvConfig(tracks=(TrackConfig(kind="arc", radius_m=0.5),))
    with pytest.raises(ConfigError, match=r"env\.channel\.nx = 2\.5 must be an integer"):
        env_config_from_dict({"channel": {"nx": 2.5}})
    with pytest.raises(ConfigError, match=r"must be finite"):
        env_config_from_dict({"dt_s": math.inf})
    with pytest.raises(ConfigError, match=r"env\.horizon = True must be an integer"):
        env_config_from_dict({"horizon": True})


def test_replace_and_to_dict_round_trip():
    c = EnvConfig()
    assert env_config_from_dict(c.to_dict()) == c
    c2 = c.replace(n_train=2, rate_model="coherent")
    assert (c2.n_train, c2.rate_model) == (2, "coherent")
    with pytest.raises(ConfigError, match=r"env\.n_train = 0"):
        c.replace(n_train=0)
