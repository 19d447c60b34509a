"""Strict input below the trainer (issue 16, findings 3, 8 and 9): config fields, the
environments' actions and seeds, the simulator's action shape and overflowing weights.

Every bad value gives one clear error naming the field (or agent) and what is allowed, before
any environment is built; the valid numpy values are accepted and stored as plain Python ones.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re

import numpy as np
import pytest
import torch

import marl_irs.envs.pettingzoo_env as pz_module
import marl_irs.envs.torchrl_env as trl_module
from marl_irs import assignment as A
from marl_irs.config import (
    REL_GAP_RANGE,
    ChannelParams,
    ConfigError,
    EnvConfig,
    RailwayConfig,
    TrackConfig,
    UAVConfig,
    build_config,
    check_bool,
    check_number,
    env_config_from_dict,
)
from marl_irs.envs import IRSUAVBatchedEnv, IRSUAVParallelEnv
from marl_irs.sim import Simulator

SMALL = {"nx": 4, "ny": 4}
NOT_INTEGERS = [2.0, "4", 2.7, True, False, np.float32(10), np.bool_(True), None, [2]]
NOT_REALS = [True, np.bool_(False), "1.0", None, [1.0], 1 + 0j]


# ----------------------------------------------------------------------------------------
# the validation helpers
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("value", NOT_INTEGERS, ids=repr)
def test_check_number_integer_refuses_non_integers(value):
    with pytest.raises(ConfigError, match=r"^x\.n = .* must be an integer >= 1 and <= 10 \(got"):
        check_number("x.n", value, lo=1, hi=10, integer=True)


@pytest.mark.parametrize("value", NOT_REALS, ids=repr)
def test_check_number_real_refuses_bools_and_strings(value):
    with pytest.raises(ConfigError, match=r"^x\.r = .* must be a real number >= 0 \(got"):
        check_number("x.r", value, lo=0.0)


def test_check_number_returns_plain_python_numbers():
    for value, want in [(np.int64(2), 2), (np.int32(7), 7), (np.uint8(3), 3), (5, 5)]:
        got = check_number("n", value, lo=1, integer=True)
        assert got == want and type(got) is int
    for value, want in [(np.float32(10), 10.0), (np.float64(0.5), 0.5), (0.25, 0.25)]:
        got = check_number("r", value, lo=0.0)
        assert got == want and type(got) is float
    got = check_number("r", np.int64(3), lo=0.0)  # an integer in a real field stays an integer
    assert got == 3 and type(got) is int
    assert check_number("r", 3, lo=0.0) == 3
    with pytest.raises(ConfigError, match=r"r = nan must be finite"):
        check_number("r", np.float32("nan"))
    with pytest.raises(ConfigError, match=r"r = inf must be finite"):
        check_number("r", math.inf)
    with pytest.raises(ConfigError, match=r"n = 11 is out of range: must be >= 1 and <= 10"):
        check_number("n", np.int64(11), lo=1, hi=10, integer=True)


def test_check_bool():
    assert check_bool("b", True) is True and check_bool("b", np.bool_(False)) is False
    for bad in ("yes", "true", 1, 0, 1.0, None, "False"):
        with pytest.raises(ConfigError, match=r"^b = .* must be a boolean, true or false"):
            check_bool("b", bad)


# ----------------------------------------------------------------------------------------
# EnvConfig and its parts: every numeric field typed
# ----------------------------------------------------------------------------------------
INT_FIELDS = [
    ("n_uav", "env.n_uav"),
    ("n_train", "env.n_train"),
    ("horizon", "env.horizon"),
    ("phase_bits", "env.phase_bits"),
    ("channel.nx", "env.channel.nx"),
    ("channel.ny", "env.channel.ny"),
]


def _nested(path: str, value) -> dict:
    head, _, tail = path.partition(".")
    return {head: {tail: value}} if tail else {head: value}


@pytest.mark.parametrize("bad", [2.0, 8.0, "4", 2.7, True], ids=repr)
@pytest.mark.parametrize("path,name", INT_FIELDS, ids=[p for p, _ in INT_FIELDS])
def test_integer_fields_refuse_floats_strings_bools(path, name, bad):
    with pytest.raises(ConfigError) as err:
        env_config_from_dict(_nested(path, bad))
    msg = str(err.value)
    assert msg.startswith(f"{name} = {bad!r} must be an integer"), msg
    assert re.search(r">= \d+ and <= \d+ \(got (float|str|bool)\)$", msg), msg


@pytest.mark.parametrize(
    "change,pattern",
    [
        ({"train": {"track": [0, 1, 0, 1.0]}}, r"env\.train\.track\[3\] = 1\.0 must be an integer"),
        ({"train": {"direction": [1, -1, 1, True]}}, r"env\.train\.direction\[3\] = True"),
        ({"train": {"direction": [1, -1, 1, 1.0]}}, r"env\.train\.direction\[3\] = 1\.0 must be"),
        ({"dt_s": True}, r"env\.dt_s = True must be a real number > 0 and <= 60"),
        ({"dt_s": "1"}, r"env\.dt_s = '1' must be a real number"),
        ({"uav": {"v_max_mps": "55"}}, r"env\.uav\.v_max_mps = '55' must be a real number"),
        ({"train": {"speed_mps": False}}, r"env\.train\.speed_mps = False must be a real"),
        ({"channel": {"dx_m": "0.01"}}, r"env\.channel\.dx_m = '0\.01' must be a real number"),
        ({"channel": {"far_field": "yes"}}, r"env\.channel\.far_field = 'yes' must be a boolean"),
        ({"channel": {"far_field": 1}}, r"env\.channel\.far_field = 1 must be a boolean"),
        ({"bs_m": [550, 350, "0"]}, r"env\.bs_m = .* must be a list of 3 real numbers"),
        ({"bs_m": [550, 350, True]}, r"env\.bs_m = .* must be a list of 3 real numbers"),
        ({"bs_m": "550"}, r"env\.bs_m = '550' must be a list of 3 numbers"),
        ({"assignment_rel_gap": 1.0}, r"env\.assignment_rel_gap = 1\.0 is out of range: .* < 1"),
        ({"assignment_time_limit_s": "10"}, r"env\.assignment_time_limit_s = '10' must be a"),
        ({"reward_scale_bps": True}, r"env\.reward_scale_bps = True must be a real number"),
        ({"uav": {"start_m": [[550, 175, "100"]]}}, r"env\.uav\.start_m\[0\] = .* real numbers"),
        ({"uav": {"start_m": "here"}}, r"env\.uav\.start_m = 'here' must be a list"),
        ({"tracks": [{"kind": "straight", "radius_m": "big"}]}, r"env\.tracks\[0\]\.radius_m"),
        ({"layout": 1}, r"env\.layout = 1 is not allowed"),
    ],
)
def test_other_fields_are_typed(change, pattern):
    with pytest.raises(ConfigError, match=pattern):
        env_config_from_dict(change)


def test_numpy_values_are_accepted_and_stored_as_python_numbers():
    cfg = EnvConfig(
        n_uav=np.int64(2),
        n_train=np.int32(4),
        horizon=np.int64(8),
        dt_s=np.float32(1.0),
        bs_m=np.array([550.0, 350.0, 0.0]),
        phase_bits=np.int64(3),
        assignment_rel_gap=np.float32(0.01),
        uav=UAVConfig(v_max_mps=np.float32(30.0), start_m=None),
        train=RailwayConfig(track=[np.int64(0), 1, 0, 1], direction=(1, np.int64(-1), 1, -1)),
        channel=ChannelParams(nx=np.int64(10), dx_m=np.float32(0.01), far_field=np.bool_(True)),
    )
    plain = build_config(
        n_uav=2,
        horizon=8,
        phase_bits=3,
        assignment_rel_gap=float(np.float32(0.01)),
        bs_m=(550.0, 350.0, 0.0),
        uav={"v_max_mps": 30.0},
        train={"track": (0, 1, 0, 1), "direction": (1, -1, 1, -1)},
        channel={"dx_m": float(np.float32(0.01)), "far_field": True},
    )
    assert cfg == plain and hash(cfg) == hash(plain)
    for value in (cfg.n_uav, cfg.n_train, cfg.horizon, cfg.phase_bits, cfg.channel.nx):
        assert type(value) is int
    assert type(cfg.dt_s) is float and type(cfg.assignment_rel_gap) is float
    assert type(cfg.channel.dx_m) is float and type(cfg.uav.v_max_mps) is float
    assert cfg.channel.far_field is True
    assert isinstance(cfg.bs_m, tuple) and all(type(v) is float for v in cfg.bs_m)
    assert cfg.train.track == (0, 1, 0, 1) and all(type(v) is int for v in cfg.train.track)
    assert cfg.train.direction == (1, -1, 1, -1)
    json.dumps(cfg.to_dict())  # serialisable: no numpy scalars left
    assert env_config_from_dict(cfg.to_dict()) == cfg
    # and through the YAML path
    d = env_config_from_dict({"n_uav": np.int64(2), "channel": {"nx": np.int16(6)}})
    assert (d.n_uav, d.channel.nx) == (2, 6) and type(d.channel.nx) is int


def test_python_values_keep_their_type_and_lists_become_tuples():
    cfg = EnvConfig(bs_m=[550, 350, 0], area_m=[0, 1100, 0, 700])
    assert cfg.bs_m == (550, 350, 0) and type(cfg.bs_m[0]) is int  # the YAML's own numbers
    assert isinstance(cfg.area_m, tuple)
    hash(cfg)
    tracks = [TrackConfig(start_xy_m=[-2450, 0], end_xy_m=[3550, 0])]
    assert isinstance(EnvConfig(tracks=tracks).tracks, tuple)
    assert EnvConfig(uav=UAVConfig(start_m=[[550, 175, 100]])).uav.start_m == ((550, 175, 100),)


@pytest.mark.parametrize(
    "name,value",
    [("uav", {"v_max_mps": 30.0}), ("train", {"speed_mps": 80.0}), ("channel", {"nx": 4})],
)
def test_a_dict_where_a_section_belongs_is_refused_by_the_constructor(name, value):
    """``EnvConfig(uav={...})``: one ConfigError naming the field and the way that takes dicts
    (``env_config_from_dict`` / ``build_config``, documented in marl_irs.config)."""
    with pytest.raises(ConfigError, match=rf"^env\.{name} must be a \w+, got dict .*build_config"):
        EnvConfig(**{name: value})
    cfg = build_config(**{name: value})  # the documented way to pass a dict
    assert getattr(getattr(cfg, name), next(iter(value))) == next(iter(value.values()))
    assert env_config_from_dict({name: value}) == cfg


def test_rel_gap_range_agrees_between_config_and_solver():
    w = np.ones((4, 2))
    for gap in (-0.1, 0.0, 1e-4, 0.5, 0.999999, 1.0, 1.5, math.nan, np.float32(0.01), True):
        try:
            EnvConfig(assignment_rel_gap=gap)
            config_ok = True
        except ConfigError:
            config_ok = False
        try:
            A.solve(w, rel_gap=gap)
            solver_ok = True
        except ValueError as e:
            assert "rel_gap" in str(e)
            solver_ok = False
        assert config_ok == solver_ok, gap
        assert config_ok == (not isinstance(gap, bool) and 0.0 <= gap < 1.0), gap
    assert REL_GAP_RANGE == {"lo": 0.0, "hi": 1.0, "hi_open": True}


def test_solver_arguments_are_typed():
    w = np.ones((4, 2))
    with pytest.raises(ValueError, match=r"time_limit_s = '5' must be a real number > 0"):
        A.solve(w, time_limit_s="5")
    with pytest.raises(ValueError, match=r"seed = 1\.5 must be an integer >= 0"):
        A.solve(w, "random", seed=1.5)
    with pytest.raises(ValueError, match=r"seed = -1 is out of range"):
        A.solve(w, "random", seed=-1)
    a = A.solve(w, "random", seed=np.int64(3))
    np.testing.assert_array_equal(a.train_of, A.solve(w, "random", seed=3).train_of)


# ----------------------------------------------------------------------------------------
# finding 3: overflowing weights
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("method", ["exact", "fast", "equal", "random"])
@pytest.mark.parametrize("kind", ["numpy", "torch", "torch-batched", "stride0"])
def test_overflowing_weights_are_refused(method, kind):
    w = np.full((6, 3), 1.5e308)
    if kind == "numpy":
        x = w
    elif kind == "torch":
        x = torch.from_numpy(w)
    elif kind == "torch-batched":
        x = torch.ones(3, 6, 3, dtype=torch.float64)
        x[1] = 1.5e308  # one bad instance among good ones
    else:  # far-field weights: every element shares one row (stride 0)
        x = torch.full((1, 3), 1.5e308, dtype=torch.float64).expand(6, 3)
    with pytest.raises(ValueError, match=r"weights are too large: an instance's 18 weights"):
        A.solve(x, method)


def test_float32_overflow_is_judged_in_float32():
    w = torch.full((8, 2), 1e38, dtype=torch.float32)  # finite, but the sums are not
    with pytest.raises(ValueError, match=r"too large.*float32 maximum / 1024"):
        A.solve(w, "fast")
    a = A.solve(w.double(), "fast")  # the same values in float64 are fine
    assert math.isfinite(float(a.objective)) and math.isfinite(float(a.bound))


@pytest.mark.parametrize("method", ["exact", "fast", "equal"])
def test_large_but_safe_weights_give_true_statements(method):
    rng = np.random.default_rng(0)
    w = rng.uniform(0.5, 1.0, (6, 3)) * 1e300  # sums ~1e301, far from overflow
    a = A.solve(w, method)
    obj, bound = float(a.objective), float(a.bound)
    assert math.isfinite(obj) and obj > 0
    assert obj == pytest.approx(float(A.objective_of(w, a.train_of)), rel=1e-12)
    if method == "equal":  # the fixed schemes compute no bound (NaN) and claim nothing
        assert math.isnan(bound) and not bool(a.optimal)
    else:
        assert math.isfinite(bound) and obj <= bound
        assert bool(a.optimal) == (obj >= bound * (1 - 1e-9))
    ref = A.solve(w / 1e300, method)  # scale-free: the same assignment
    np.testing.assert_array_equal(a.train_of, ref.train_of)


# ----------------------------------------------------------------------------------------
# finding 8/9: nothing is built before the config is valid
# ----------------------------------------------------------------------------------------
def test_bad_values_fail_before_any_simulator_is_built(monkeypatch):
    built = []

    class Spy:
        def __init__(self, *a, **k):
            built.append(a)
            raise AssertionError("a simulator was built")

    monkeypatch.setattr(pz_module, "Simulator", Spy)
    monkeypatch.setattr(trl_module, "Simulator", Spy)
    bad = [
        ({"n_uav": 2.0}, r"env\.n_uav = 2\.0 must be an integer"),
        ({"horizon": 8.0}, r"env\.horizon = 8\.0 must be an integer"),
        ({"channel": {"nx": 10.0}}, r"env\.channel\.nx = 10\.0 must be an integer"),
        ({"n_train": "4"}, r"env\.n_train = '4' must be an integer"),
    ]
    for kw, pattern in bad:
        with pytest.raises(ConfigError, match=pattern):
            IRSUAVParallelEnv(**kw)
        with pytest.raises(ConfigError, match=pattern):
            IRSUAVBatchedEnv(2, **kw)
    for n in (2.7, "4", 4.0, True, 0):
        with pytest.raises(ConfigError, match=r"^num_envs = "):
            IRSUAVBatchedEnv(n)
    assert built == []


# ----------------------------------------------------------------------------------------
# finding 9: the simulator (the front-ends' action, seed and horizon checks: tests/test_envs.py)
# ----------------------------------------------------------------------------------------
def test_simulator_refuses_wrong_action_shapes_and_complex_actions():
    cfg = build_config(n_uav=2, n_train=3, channel=SMALL, horizon=4)
    for executor, b in (("torch", 4), ("torch", 1), ("numpy", 1)):
        sim = Simulator(cfg, b, seed=0, executor=executor)
        sim.step(torch.zeros(b, 2, 3))  # [B, U, 3]
        if b == 1:
            sim.step(torch.zeros(2, 3))  # size-1 dimensions may be left out
            sim.step(np.zeros((2, 1, 3)))
        else:
            with pytest.raises(ValueError, match=r"action has shape \[2, 4, 3\], must be"):
                sim.step(torch.zeros(2, 4, 3))  # [U, B, 3]: would mix agents and environments
        for shape in ((b, 6), (b * 6,), (b, 3, 2), (3, b, 2)):
            with pytest.raises(ValueError, match=r"action has shape .* \[B, U, 3\]"):
                sim.step(torch.zeros(shape))
        with pytest.raises(TypeError, match=r"action must be real.*'c'"):
            sim.step(torch.zeros(b, 2, 3, dtype=torch.complex64))
        with pytest.raises(TypeError, match=r"action must be real.*'c'"):
            sim.step(np.zeros((b, 2, 3), complex))
    with pytest.raises(TypeError, match=r"action must be real"):
        Simulator(cfg, 1).step(np.full((1, 2, 3), "0.1"))
    with pytest.raises(ConfigError, match=r"^batch_size = 2\.5 must be an integer"):
        Simulator(cfg, 2.5)


def test_valid_trajectories_are_unchanged_by_the_checks():
    """float64, float32 and int actions, lists and tensors: one trajectory, bit for bit."""
    kw = {"n_uav": 2, "n_train": 3, "layout": "random", "channel": SMALL, "horizon": 5}
    g = np.random.default_rng(1)
    acts = g.uniform(-1.2, 1.2, (5, 2, 3))
    runs = []
    for conv in (
        lambda a: a.astype(np.float32),
        lambda a: a.astype(np.float32).astype(np.float64),
        lambda a: torch.from_numpy(a.astype(np.float32)),
        lambda a: a.astype(np.float32).tolist(),
    ):
        env = IRSUAVParallelEnv(**kw)
        obs, _ = env.reset(seed=3)
        traj = [np.stack(list(obs.values()))]
        for k in range(5):
            step = {a: conv(acts[k, i]) for i, a in enumerate(env.possible_agents)}
            obs, rew, *_ = env.step(step)
            traj.append(np.stack(list(obs.values())))
            traj.append(np.float64(rew["uav_0"]))
        runs.append(traj)
    for other in runs[1:]:
        for x, y in zip(runs[0], other):
            np.testing.assert_array_equal(x, y)


def test_config_fields_cover_every_dataclass_field():
    """Every numeric field of the config dataclasses is type-checked: setting each one to a
    string gives a ConfigError naming it."""
    sections = {
        "": EnvConfig,
        "uav.": UAVConfig,
        "train.": RailwayConfig,
        "channel.": ChannelParams,
    }
    skip = {"tracks", "uav", "train", "channel"}
    for prefix, cls in sections.items():
        for f in dataclasses.fields(cls):
            if f.name in skip:
                continue
            path = prefix + f.name
            with pytest.raises(ConfigError, match=rf"env\.{re.escape(path)}"):
                env_config_from_dict(_nested(path, "bad"))
