"""Policies that generalise (issue 14, item 3): the relative observation
(``env.observation = "relative"``) and the set networks (``network.arch = "set"``).

The observation is checked against values computed by hand and across the two executors; the
networks for their invariances (permuting the trains changes no UAV's output, permuting the UAVs
permutes the outputs) and for running at sizes they were not built for; a tiny training with
both runs end to end, resumes and is reloaded at other sizes.
"""

from __future__ import annotations

import dataclasses
import json
import math
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, check_env_specs, set_exploration_type

from marl_irs.arrays import namespace
from marl_irs.config import ConfigError, EnvConfig, build_config
from marl_irs.controllers import StaticController, rollout
from marl_irs.envs import GROUP, IRSUAVBatchedEnv, IRSUAVParallelEnv
from marl_irs.sim import Simulator
from marl_irs.sim.rules import (
    RELATIVE_TOKENS,
    observation,
    observation_frame,
    observation_layout,
)
from marl_irs.training import checkpoint as ckpt
from marl_irs.training.config import NetworkConfig, TrainConfig, train_config_from_dict
from marl_irs.training.evaluation import PolicyController
from marl_irs.training.launch import train_composed
from marl_irs.training.modules import make_actor, make_critic, make_loss
from marl_irs.training.policy import load_policy
from marl_irs.training.set_modules import pool_others, set_sizes, split_tokens

ROOT = Path(__file__).resolve().parents[1]
SMALL = {"nx": 4, "ny": 4}
NET = NetworkConfig(hidden=32, arch="set")


def rel(**kw) -> EnvConfig:
    return build_config(observation="relative", channel=SMALL, **kw)


def group_td(obs: torch.Tensor, action: torch.Tensor | None = None) -> TensorDict:
    b, u = obs.shape[:2]
    fields = {"observation": obs} if action is None else {"observation": obs, "action": action}
    return TensorDict({GROUP: TensorDict(fields, batch_size=(b, u))}, batch_size=(b,))


def loc_of(actor, obs: torch.Tensor) -> torch.Tensor:
    """The deterministic action (tanh of the mean) per UAV ``[B, U, 3]``."""
    td = group_td(obs)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        actor(td)
    return td.get((GROUP, "action"))


def q_of(critic, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
    td = group_td(obs, action)
    with torch.no_grad():
        critic(td)
    return td.get((GROUP, "state_action_value"))


# ---------------------------------------------------------------------------- observation
#: a fixed 2-UAV, 2-train scene: trains at x = -450 (track 0, y = 0, +x) and x = 1550
#: (track 1, y = -10, -x) at reset; UAVs at (550, 200, 100) and (570, 200, 100)
SCENE = {
    "n_uav": 2,
    "n_train": 2,
    "uav": {"start_m": [[550.0, 200.0, 100.0], [570.0, 200.0, 100.0]]},
    "train": {"track": [0, 1], "start_s_m": [2000.0, 4000.0], "direction": [1, -1]},
}


def test_relative_observation_by_hand():
    """Area 1100 x 700 m (centre (550, 350), L = 550 m), band 50-350 m (centre 200 m, z scale
    2/300), trains at 100 m/s (velocity scale 1/100): UAV 0's observation at reset, and after
    one slot without moving (trains 100 m further, one slot fewer to go)."""
    sim = Simulator(rel(**SCENE), 1, seed=0)
    tpos, tvel = sim.train_kinematics()
    torch.testing.assert_close(tpos[0], torch.tensor([[-450.0, 0, 0], [1550.0, -10.0, 0]]))
    torch.testing.assert_close(tvel[0], torch.tensor([[100.0, 0, 0], [-100.0, 0, 0]]))
    L, zs = 550.0, 2.0 / 300.0
    rate = math.log1p(float(sim.min_rate_bps[0]) / float(sim.scale_bps[0]))
    want = [
        *(0.0, -150.0 / L, -100.0 * zs),  # own position
        *(0.0, 150.0 / L, -100.0 * zs, math.hypot(150.0, 100.0) / L),  # BS - own, |BS - own|
        *(-1000.0 / L, -200.0 / L, -100.0 * zs, 1.0, 0.0, math.sqrt(1000**2 + 200**2 + 100**2) / L),
        *(1000.0 / L, -210.0 / L, -100.0 * zs, -1.0, 0.0, math.sqrt(1000**2 + 210**2 + 100**2) / L),
        *(20.0 / L, 0.0, 0.0, 20.0 / L),  # the other UAV
        *(1.0, rate),  # 1 - t/H at t = 0, log(1 + R̄(0)/scale)
    ]
    obs = sim.observation()
    assert obs.shape == (1, 2, 7 + 6 * 2 + 4 + 2) == (1, 2, sim.obs_dim)
    torch.testing.assert_close(obs[0, 0], torch.tensor(want), rtol=1e-6, atol=1e-6)
    # UAV 1 sees UAV 0 20 m to its west
    torch.testing.assert_close(obs[0, 1, 19:23], torch.tensor([-20.0 / L, 0, 0, 20.0 / L]))
    out = sim.step(torch.zeros(1, 2, 3))
    o = out.obs[0, 0]
    assert o[7].item() == pytest.approx(-900.0 / L, rel=1e-6)  # train 0 100 m closer
    assert o[13].item() == pytest.approx(900.0 / L, rel=1e-6)  # train 1 100 m closer
    assert o[-2].item() == pytest.approx(1.0 - 1.0 / 40.0, rel=1e-6)
    assert o[-1].item() == pytest.approx(
        math.log1p(float(out.min_rate_bps[0]) / float(sim.scale_bps[0])), rel=1e-5
    )


def test_layouts_absolute_default_and_relative_tokens():
    """The absolute layout (the default) is the paper-layout one, unchanged; the relative
    layout's slices tile ``[0, obs_dim)`` in the token sizes of RELATIVE_TOKENS."""
    assert EnvConfig().observation == "absolute"
    for u, m in ((1, 4), (2, 4), (4, 8)):
        a = Simulator(build_config(n_uav=u, n_train=m, channel=SMALL), 1, seed=0)
        assert a.obs_dim == 3 + 3 + 4 * m + 3 * (u - 1) + 2
        assert list(a.obs_layout()) == [
            "own_position", "bs", "train_xy", "train_vxy", "other_uavs", "time", "min_rate"
        ]  # fmt: skip
        cfg = rel(n_uav=u, n_train=m)
        lay = observation_layout(cfg)
        k = RELATIVE_TOKENS
        assert lay["trains"].stop - lay["trains"].start == k.train_dim * m
        assert lay["other_uavs"].stop - lay["other_uavs"].start == k.other_dim * (u - 1)
        dim = k.self_dim + k.train_dim * m + k.other_dim * (u - 1) + k.tail_dim
        assert lay["trains"].start == k.self_dim
        assert lay["min_rate"].stop == Simulator(cfg, 1, seed=0).obs_dim == dim
        stops = [s.start for s in lay.values()][1:]
        assert stops == [s.stop for s in lay.values()][:-1]  # contiguous
        assert set_sizes(lay["min_rate"].stop, u) == m
    with pytest.raises(ConfigError, match="env.observation = 'polar'"):
        EnvConfig(observation="polar")


def test_relative_observation_numpy_equals_torch():
    """The one function run on numpy arrays and on torch tensors of the same state gives the
    same observation; so do the two executors over a rollout (positions agree to 2e-4 m)."""
    cfg = rel(n_uav=3, n_train=5, layout="random")
    g = np.random.default_rng(0)
    state = [g.uniform(-500, 1500, s) for s in ((2, 3, 3), (2, 3), (2, 5, 3), (2, 5, 3))]
    t, rate, scale = np.array([3, 7]), g.uniform(0, 2, 2), np.array([0.3, 0.5])
    ft = observation_frame(cfg, torch.float64, torch.device("cpu"))
    fn = dataclasses.replace(
        ft, centre=ft.centre.numpy(), inv=ft.inv.numpy(), others=ft.others.numpy(), dtype=np.float64
    )
    on = observation(namespace(np.empty(0)), fn, *state, t, rate, scale)
    tt = [torch.from_numpy(x) for x in (*state, t, rate, scale)]
    ot = observation(namespace(torch.empty(0)), ft, *tt)
    assert isinstance(on, np.ndarray) and on.shape == (2, 3, 7 + 30 + 8 + 2)
    np.testing.assert_allclose(on, ot.numpy(), rtol=1e-12, atol=1e-12)
    for u in (1, 2):
        cfg = rel(n_uav=u, n_train=4, layout="random", horizon=10)
        a = Simulator(cfg, 1, seed=2, executor="torch")
        b = Simulator(cfg, 1, seed=2, executor="numpy")
        gen = torch.Generator().manual_seed(1)
        torch.testing.assert_close(b.observation(), a.observation())
        for _ in range(10):
            act = 2 * torch.rand(1, u, 3, generator=gen) - 1
            torch.testing.assert_close(b.step(act).obs, a.step(act).obs, rtol=1e-4, atol=1e-5)


def test_front_ends_pass_their_api_checks_with_the_relative_observation():
    from pettingzoo.test import parallel_api_test
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper

    kw = {"n_uav": 3, "n_train": 5, "layout": "random", "channel": SMALL}
    env = IRSUAVParallelEnv(observation="relative", **kw)
    assert env.observation_space("uav_0").shape == (7 + 30 + 8 + 2,)
    parallel_api_test(env, num_cycles=30)
    check_env_specs(IRSUAVBatchedEnv(4, observation="relative", seed=0, **kw))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        wrapped = PettingZooWrapper(
            IRSUAVParallelEnv(observation="relative", **kw),
            categorical_actions=False,
            use_mask=False,
        )
    check_env_specs(wrapped)


# ---------------------------------------------------------------------------- invariances
def _trains(order: list[int]) -> dict:
    """Three trains of the paper layout, listed in ``order``."""
    track, start, direction = [0, 1, 0], [2000.0, 4000.0, 2600.0], [1, -1, 1]
    return {
        "track": [track[i] for i in order],
        "start_s_m": [start[i] for i in order],
        "direction": [direction[i] for i in order],
    }


UAVS = [[500.0, 250.0, 120.0], [650.0, 150.0, 200.0], [420.0, 90.0, 300.0]]


def test_permuting_the_trains_changes_no_output():
    """The same scene with its trains listed in another order: the observations differ (train
    tokens permuted), every UAV's deterministic action and Q value do not. An MLP over the same
    observation does change: the check can fail."""
    base = {"n_uav": 3, "n_train": 3, "uav": {"start_m": UAVS}}
    a = Simulator(rel(**base, train=_trains([0, 1, 2])), 1, seed=0)
    b = Simulator(rel(**base, train=_trains([2, 0, 1])), 1, seed=0)
    oa, ob = a.observation(), b.observation()
    assert not torch.allclose(oa, ob)
    tr = observation_layout(a.cfg)["trains"]
    tok = oa[..., tr].reshape(1, 3, 3, 6)
    torch.testing.assert_close(ob[..., tr], tok[:, :, [2, 0, 1]].reshape(1, 3, 18))
    torch.manual_seed(0)
    actor, critic = make_actor(a.obs_dim, 3, NET), make_critic(a.obs_dim, 3, NET)
    act = torch.rand(1, 3, 3) * 2 - 1
    la, lb = loc_of(actor, oa), loc_of(actor, ob)
    torch.testing.assert_close(la, lb, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(q_of(critic, oa, act), q_of(critic, ob, act), rtol=1e-5, atol=1e-6)
    # sensitive to the trains: moving one changes the actions
    moved = oa.clone()
    moved[..., tr.start] += 0.5
    assert (loc_of(actor, moved) - la).abs().max() > 1e-4
    mlp = make_actor(a.obs_dim, 3, dataclasses.replace(NET, arch="mlp"))
    assert (loc_of(mlp, oa) - loc_of(mlp, ob)).abs().max() > 1e-4


@pytest.mark.parametrize("centralised", [True, False])
def test_permuting_the_uavs_permutes_the_outputs(centralised: bool):
    """UAVs listed in another order (B's UAV i is A's UAV perm[i]): each UAV's action and Q
    value move with it, although its other-UAV tokens come in another order."""
    perm = [2, 0, 1]
    base = {"n_uav": 3, "n_train": 3, "train": _trains([0, 1, 2])}
    a = Simulator(rel(**base, uav={"start_m": UAVS}), 1, seed=0)
    b = Simulator(rel(**base, uav={"start_m": [UAVS[i] for i in perm]}), 1, seed=0)
    oa, ob = a.observation(), b.observation()
    assert not torch.allclose(ob, oa[:, perm])  # the other-UAV tokens are reordered
    torch.manual_seed(1)
    net = dataclasses.replace(NET, centralised_critic=centralised)
    actor, critic = make_actor(a.obs_dim, 3, net), make_critic(a.obs_dim, 3, net)
    torch.testing.assert_close(loc_of(actor, ob), loc_of(actor, oa)[:, perm], rtol=1e-5, atol=1e-6)
    act = torch.rand(1, 3, 3) * 2 - 1
    qa, qb = q_of(critic, oa, act), q_of(critic, ob, act[:, perm])
    torch.testing.assert_close(qb, qa[:, perm], rtol=1e-5, atol=1e-6)
    # the centralised critic hears the others' actions, the decentralised one does not
    other = act.clone()
    other[:, 1] = -other[:, 1]
    changed = (q_of(critic, oa, other)[:, 0] - qa[:, 0]).abs().item()
    assert changed > 1e-6 if centralised else changed == 0.0


def test_pool_others_by_brute_force():
    x = torch.randn(2, 4, 5)
    got = pool_others(x)
    for u in range(4):
        rest = x[:, [j for j in range(4) if j != u]]
        want = torch.cat([rest.mean(1), rest.amax(1)], -1)
        torch.testing.assert_close(got[:, u], want)
    assert torch.equal(pool_others(x[:, :1]), torch.zeros(2, 1, 10))


# ---------------------------------------------------------------------------- sizes
def test_a_policy_built_for_one_size_runs_at_another():
    """Built at 2 UAVs x 4 trains, the same actor and critic run at 4 x 8 and 1 x 4: finite
    actions in [-1, 1] and values of the right shape; a token layout that does not fit is a
    clear error."""
    dim = Simulator(rel(n_uav=2, n_train=4), 1, seed=0).obs_dim
    actor, critic = make_actor(dim, 2, NET), make_critic(dim, 2, NET)
    for u, m in ((4, 8), (1, 4), (2, 4)):
        sim = Simulator(rel(n_uav=u, n_train=m, layout="random"), 3, seed=0)
        obs = sim.observation()
        for mode in (ExplorationType.DETERMINISTIC, ExplorationType.RANDOM):
            td = group_td(obs)
            with torch.no_grad(), set_exploration_type(mode):
                actor(td)
            a = td.get((GROUP, "action"))
            assert a.shape == (3, u, 3) and torch.isfinite(a).all() and a.abs().max() <= 1.0
        q = q_of(critic, obs, a)
        assert q.shape == (3, u, 1) and torch.isfinite(q).all()
        assert sim.step(a).obs.shape == obs.shape  # the actions drive the simulator
    _, trains, others = split_tokens(obs)
    assert trains.shape == (3, 2, 4, 6) and others.shape == (3, 2, 1, 4)
    with pytest.raises(ValueError, match="not the relative layout"):
        split_tokens(torch.zeros(3, 2, dim + 1))
    with pytest.raises(ValueError, match="env.observation = 'relative'"):
        make_actor(Simulator(build_config(n_uav=2, channel=SMALL), 1).obs_dim, 2, NET)


def test_set_policy_reads_the_greedy_move_and_runs_at_other_sizes():
    """With ``env.action_base = greedy`` the observation ends with the greedy move: the set
    networks take it as own features (``obs_extra = 3``), run at other sizes, and the move
    changes their output; read without it, the layout is refused."""
    from marl_irs.sim import observation_extra

    cfg = rel(n_uav=2, n_train=4, action_base="greedy")
    extra = observation_extra(cfg)
    assert extra == 3
    dim = Simulator(cfg, 1, seed=0).obs_dim
    torch.manual_seed(0)
    actor, critic = make_actor(dim, 2, NET, extra), make_critic(dim, 2, NET, extra)
    for u, m in ((1, 4), (3, 6)):
        sim = Simulator(cfg.replace(n_uav=u, n_train=m, layout="random"), 3, seed=0)
        obs = sim.observation()
        la = loc_of(actor, obs)
        assert la.shape == (3, u, 3) and torch.isfinite(la).all()
        other = obs.clone()
        other[..., -3:] = -other[..., -3:] + 0.5
        assert (loc_of(actor, other) - la).abs().max() > 1e-4
        q = q_of(critic, obs, torch.zeros(3, u, 3))
        assert q.shape == (3, u, 1) and torch.isfinite(q).all()
    with pytest.raises(ValueError, match="not the relative layout"):
        make_actor(dim, 2, NET)  # 3 values too many for the plain relative layout


def test_set_arch_config_checks(tmp_path: Path):
    with pytest.raises(ConfigError, match="network.arch = 'set' needs env.observation"):
        train_config_from_dict({"network": {"arch": "set"}})
    with pytest.raises(ConfigError, match="network.share_params = true"):
        train_config_from_dict({"network": {"arch": "set", "share_params": False}})
    with pytest.raises(ConfigError, match="network.arch"):
        train_config_from_dict({"network": {"arch": "transformer"}})
    base = TrainConfig()
    both = {"env": {"observation": "relative"}, "network": {"arch": "set"}}
    assert train_config_from_dict(both).fingerprint() != base.fingerprint()
    assert train_config_from_dict({"network": {"arch": "mlp"}}).fingerprint() == base.fingerprint()
    # an MLP run's policy is refused at another size, before its weights are read
    (tmp_path / "config.json").write_text(json.dumps(base.to_dict(), default=str))
    with pytest.raises(ValueError, match="runs only at its run's size"):
        load_policy(tmp_path, env=EnvConfig(n_uav=2))


# ---------------------------------------------------------------------------- training
def test_tiny_set_training_runs_resumes_and_transfers(tmp_path: Path):
    """A tiny SAC run with arch=set at 2 UAVs x 4 trains finishes; its checkpoint loads into
    freshly built modules (whose actor is the saved policy) and resumes; the saved policy runs
    at 4 x 8 and 1 x 4 through load_policy, beside the static controller."""
    run = tmp_path / "run"
    overrides = [
        "preset=quick",
        "logger=none",
        "env=random",
        "env.n_uav=2",
        "env.observation=relative",
        "network.arch=set",
        "eval.figure=false",
        "env.channel.nx=4",
        "env.channel.ny=4",
    ]
    with initialize_config_dir(str(ROOT / "configs"), version_base="1.3"):
        raw = compose("sac", overrides=overrides)
        more = compose("sac", overrides=[*overrides, "collector.total_frames=192", f"resume={run}"])
    summary = train_composed(raw, run)
    assert summary["finished"] and summary["updates"] > 0
    assert math.isfinite(summary["eval"]["eval/heldout/policy/sum_min_rate_bps"])
    state, where = ckpt.load_checkpoint(run)
    cfg = train_config_from_dict(state["config"])
    assert (cfg.network.arch, cfg.env.observation) == ("set", "relative")
    dim = Simulator(cfg.env, 1, seed=0).obs_dim
    actor = make_actor(dim, 2, cfg.network)
    loss, _ = make_loss(actor, make_critic(dim, 2, cfg.network), 2, cfg.optim)
    ckpt.load_state_dict_checked(loss, state["loss"], "networks", where)
    saved, _ = load_policy(run)
    obs = Simulator(cfg.env, 3, seed=9).observation()
    torch.testing.assert_close(loc_of(actor, obs), loc_of(saved, obs))
    resumed = train_composed(more, run)
    assert resumed["finished"] and resumed["frames"] > summary["frames"]
    for u, m in ((4, 8), (1, 4)):
        env = cfg.env.replace(n_uav=u, n_train=m)
        policy, run_cfg = load_policy(run, env=env)
        assert run_cfg.env.n_uav == 2
        for c in (PolicyController(policy), StaticController()):
            r = rollout(Simulator(env, 2, seed=5), c)
            assert r.positions.shape[2] == u and torch.isfinite(r.objective).all()
    with pytest.raises(ValueError, match="observation"):
        load_policy(run, env=cfg.env.replace(observation="absolute"))
    with pytest.raises(ValueError, match="env.action_base = 'greedy' differs from the run's"):
        load_policy(run, env=cfg.env.replace(action_base="greedy"))
