"""PettingZoo and TorchRL front-ends: official API checkers, key parity, agreement, resets,
render."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch

from marl_irs.config import ConfigError
from marl_irs.envs import IRSUAVBatchedEnv, IRSUAVParallelEnv

pytest.importorskip("pettingzoo")
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test  # noqa: E402
from torchrl.envs.libs.pettingzoo import PettingZooWrapper  # noqa: E402
from torchrl.envs.utils import check_env_specs, step_mdp  # noqa: E402

SMALL = {"nx": 4, "ny": 4}


def _wrap(env):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return PettingZooWrapper(env, categorical_actions=False, use_mask=False)


# ---------------------------------------------------------------------------- PettingZoo
@pytest.mark.parametrize(
    "kw",
    [
        {},
        {"n_uav": 3, "n_train": 8, "layout": "random"},
        {"n_uav": 2, "layout": "random", "action_base": "greedy", "channel": SMALL},
    ],
)
def test_parallel_api(kw):
    env = IRSUAVParallelEnv(**kw)
    parallel_api_test(env, num_cycles=100)
    # an episode ends by truncation at the horizon and empties agents
    env.reset(seed=0)
    for _ in range(env.cfg.horizon):
        _, _, term, trunc, _ = env.step({a: env.action_space(a).sample() for a in env.agents})
    assert env.agents == [] and all(trunc.values()) and not any(term.values())


def test_pettingzoo_factories_and_the_aec_api():
    """The module-level factories of PettingZoo's convention: ``parallel_env`` (the
    ParallelEnv), ``raw_env`` / ``env`` (its AEC version), which PettingZoo's AEC API test
    accepts; an AEC cycle of all agents advances one slot."""
    from pettingzoo import AECEnv

    from marl_irs.envs import pettingzoo_env as P

    kw = {"n_uav": 2, "channel": SMALL, "horizon": 12}
    par = P.parallel_env(**kw)
    assert isinstance(par, IRSUAVParallelEnv) and par.possible_agents == ["uav_0", "uav_1"]
    aec = P.env(**kw)
    assert isinstance(aec, AECEnv) and isinstance(P.raw_env(**kw), AECEnv)
    api_test(aec, num_cycles=30)
    aec.reset(seed=0)
    sim = aec.unwrapped.sim
    for agent in aec.agents[:]:
        assert int(sim.t[0]) == 0
        aec.step(aec.action_space(agent).sample())
    assert int(sim.t[0]) == 1


def test_batched_group_map_is_the_wrappers():
    kw = {"n_uav": 3, "channel": SMALL}
    assert IRSUAVBatchedEnv(2, **kw).group_map == _wrap(IRSUAVParallelEnv(**kw)).group_map


@pytest.mark.parametrize("kw", [{}, {"n_uav": 3, "n_train": 8, "layout": "random"}])
def test_parallel_seed(kw):
    parallel_seed_test(lambda: IRSUAVParallelEnv(**kw))


def test_keyword_overrides_and_spaces():
    env = IRSUAVParallelEnv(n_uav=3, n_train=8, uav={"v_max_mps": 30.0}, channel=SMALL, horizon=7)
    assert env.cfg.n_uav == 3 and env.cfg.n_train == 8 and env.cfg.uav.v_max_mps == 30.0
    assert env.cfg.uav.l_max_m == 350.0 and env.cfg.channel.nx == 4 and env.cfg.horizon == 7
    assert env.possible_agents == ["uav_0", "uav_1", "uav_2"]
    d = 3 + 3 + 4 * 8 + 3 * 2 + 2
    assert env.observation_space("uav_1").shape == (d,) and env.action_space("uav_1").shape == (3,)
    assert env.observation_space("uav_1") is env.observation_space("uav_1")
    paper = IRSUAVParallelEnv()
    assert paper.cfg.n_uav == 1 and paper.cfg.n_train == 4 and paper.cfg.layout == "paper"
    obs, infos = env.reset(seed=1)
    assert all(o.dtype == np.float32 and o.shape == (d,) for o in obs.values())
    st = env.state()
    assert st.dtype == np.float32 and env.state_space.contains(st)
    _, rew, _, _, infos = env.step({a: np.ones(3, np.float32) for a in env.agents})
    assert len(set(rew.values())) == 1  # shared reward
    inf = infos["uav_2"]
    assert inf["rates"].shape == (8,) and float(inf["min_rate"]) == pytest.approx(
        float(inf["rates"].min())
    )
    # each UAV's 16 elements are split over the trains
    assert sum(float(infos[a]["elements_per_train"].sum()) for a in env.possible_agents) == 3 * 16


def test_train_labels_never_share_a_height_when_close():
    """Label heights of the rendered frame: trains within the gap get distinct heights (the
    paper's four trains meet and pass each other), trains far apart all go above."""
    from marl_irs.envs.render import label_levels

    close = label_levels(np.array([300.0, 301.0, 305.0, 299.0, 302.0]), 50.0)
    assert len(set(close)) == 5
    assert label_levels(np.array([0.0, 500.0, 1000.0]), 50.0) == [1.0, 1.0, 1.0]
    pairs = label_levels(np.array([0.0, 10.0, 500.0, 505.0]), 50.0)
    assert pairs[0] != pairs[1] and pairs[2] != pairs[3] and pairs[0] == pairs[2]


def test_render_rgb_and_human():
    env = IRSUAVParallelEnv(render_mode="rgb_array", n_uav=2, channel=SMALL)
    env.reset(seed=0)
    for _ in range(5):
        env.step({a: np.array([0.5, -0.2, 0.3], np.float32) for a in env.agents})
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.shape[0] > 200 and frame.shape[1] > 400
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 20  # something was drawn
    import matplotlib

    matplotlib.use("Agg")
    human = IRSUAVParallelEnv(render_mode="human", channel=SMALL)
    human.reset(seed=0)
    human.step({"uav_0": np.zeros(3, np.float32)})
    assert human.render() is None
    human.close()
    with pytest.raises(ValueError):
        IRSUAVParallelEnv(render_mode="ansi")


# ---------------------------------------------------------------------------- TorchRL
@pytest.mark.parametrize("b", [1, 64])
def test_check_env_specs_batched(b):
    check_env_specs(IRSUAVBatchedEnv(b, seed=0))
    check_env_specs(IRSUAVBatchedEnv(b, n_uav=3, n_train=8, layout="random", channel=SMALL, seed=0))
    check_env_specs(IRSUAVBatchedEnv(b, n_uav=2, action_base="greedy", channel=SMALL, seed=0))


def test_check_env_specs_wrapper():
    check_env_specs(_wrap(IRSUAVParallelEnv()))
    check_env_specs(_wrap(IRSUAVParallelEnv(n_uav=3, n_train=8, channel=SMALL)))


def test_batched_keys_match_wrapper():
    kw = {"n_uav": 3, "n_train": 5, "channel": SMALL}
    w = _wrap(IRSUAVParallelEnv(**kw))
    bt = IRSUAVBatchedEnv(4, **kw)
    tw, tb = w.rollout(3), bt.rollout(3)
    kw_keys, kb_keys = set(tw.keys(True, True)), set(tb.keys(True, True))
    assert kw_keys <= kb_keys, kw_keys - kb_keys
    for k in kw_keys:
        # wrapper rollout [T, ...]; batched rollout [B, T, ...]
        assert tw[k].shape[1:] == tb[k].shape[2:], k
        assert tw[k].dtype == tb[k].dtype, k
    assert tb["uav"].batch_size == torch.Size([4, 3, 3])
    for key in [
        ("uav", "done"),
        ("uav", "terminated"),
        ("uav", "truncated"),
        "done",
        "terminated",
        "truncated",
    ]:
        assert key in bt.done_keys
    assert ("uav", "reward") in bt.reward_keys and ("uav", "action") in bt.action_keys


def _random_actions(n: int, b: int, u: int, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.rand(n, b, u, 3, generator=g) * 2.4 - 1.2


def test_front_ends_agree():
    """Same seed and actions: PettingZoo env, PettingZooWrapper(PettingZoo env) and the batched
    env (B = 1) give the same observations, rewards, rates and flags."""
    kw = {"n_uav": 2, "n_train": 3, "layout": "random", "channel": SMALL, "horizon": 15}
    acts = _random_actions(15, 1, 2, seed=4)
    pz = IRSUAVParallelEnv(**kw)
    pz.reset(seed=7)
    obs, info = (
        pz.reset()
    )  # set_seed(7) + reset() on the TorchRL side: the second episode of seed 7
    pz_obs, pz_rew, pz_rate, pz_done = [np.stack([obs[a] for a in pz.possible_agents])], [], [], []
    for k in range(15):
        obs, rew, term, trunc, info = pz.step(
            {a: acts[k, 0, i].numpy() for i, a in enumerate(pz.possible_agents)}
        )
        pz_obs.append(np.stack([obs[a] for a in obs]))
        pz_rew.append(rew["uav_0"])
        pz_rate.append(info["uav_0"]["rates"])
        pz_done.append(term["uav_0"] or trunc["uav_0"])
    assert pz_done[-1] and not any(pz_done[:-1])

    def run_torchrl(env):
        env.set_seed(7)
        td = env.reset()
        if env.batch_size == torch.Size([]):  # the wrapper: no batch dimension
            td = td.unsqueeze(0)

        def first(x):
            return x.unsqueeze(0) if env.batch_size == torch.Size([]) else x

        out_obs, out_rew, out_rate, out_done = [td["uav", "observation"][0].numpy()], [], [], []
        for k in range(15):
            td["uav", "action"] = acts[k]
            td = first(env.step(td.squeeze(0) if env.batch_size == torch.Size([]) else td))
            nxt = td["next"]
            out_obs.append(nxt["uav", "observation"][0].numpy())
            out_rew.append(float(nxt["uav", "reward"][0, 0, 0]))
            out_rate.append(nxt["uav", "info", "rates"][0, 0].numpy())
            out_done.append(bool(nxt["done"][0, 0]))
            td = step_mdp(td)
        return out_obs, out_rew, out_rate, out_done

    for env in (IRSUAVBatchedEnv(1, **kw), _wrap(IRSUAVParallelEnv(**kw))):
        o, r, rt, d = run_torchrl(env)
        np.testing.assert_array_equal(np.stack(o), np.stack(pz_obs))
        np.testing.assert_allclose(r, pz_rew, rtol=1e-6)
        np.testing.assert_array_equal(np.stack(rt), np.stack(pz_rate))
        assert d == pz_done


def test_batch_does_not_mix_environments():
    """B = 3 on the paper layout with different actions per env = three separate B = 1 runs."""
    kw = {"n_uav": 2, "channel": SMALL, "horizon": 8}
    acts = _random_actions(8, 3, 2, seed=9)
    bt = IRSUAVBatchedEnv(3, **kw)
    td = bt.reset()
    rew, mr = [], []
    for k in range(8):
        td["uav", "action"] = acts[k]
        td = bt.step(td)
        rew.append(td["next", "uav", "reward"][:, 0, 0].clone())
        mr.append(td["next", "min_rate"][:, 0].clone())
        td = step_mdp(td)
    for b in range(3):
        pz = IRSUAVParallelEnv(**kw)
        pz.reset(seed=0)
        for k in range(8):
            _, r, _, _, info = pz.step(
                {a: acts[k, b, i].numpy() for i, a in enumerate(pz.possible_agents)}
            )
            assert r["uav_0"] == pytest.approx(float(rew[k][b]), rel=1e-5)
            assert float(info["uav_0"]["min_rate"]) == pytest.approx(float(mr[k][b]), rel=1e-5)


def test_partial_resets_batched():
    env = IRSUAVBatchedEnv(4, layout="random", channel=SMALL, horizon=5, seed=0)
    td = env.reset()
    for _ in range(3):
        td["uav", "action"] = torch.zeros(4, 1, 3)
        td = step_mdp(env.step(td))
    assert env.sim.t.tolist() == [3, 3, 3, 3]
    keep = env.sim.uav.clone()
    reset = torch.tensor([[True], [False], [True], [False]])
    out = env.reset(td.set("_reset", reset))
    assert env.sim.t.tolist() == [0, 3, 0, 3]
    torch.testing.assert_close(env.sim.uav[1::2], keep[1::2])
    assert not out["done"].any()
    # group-level reset key works too
    td2 = out.clone()
    td2.set(("uav", "_reset"), torch.tensor([False, True, False, False]).view(4, 1, 1))
    env.reset(td2)
    assert env.sim.t.tolist() == [0, 0, 0, 3]
    # auto-reset inside rollout: the horizon-5 episodes restart without breaking
    env2 = IRSUAVBatchedEnv(4, layout="random", channel=SMALL, horizon=5, seed=1)
    ro = env2.rollout(12, break_when_any_done=False)
    assert ro["next", "truncated"].sum() == 4 * 2
    assert env2.sim.t.tolist() == [2, 2, 2, 2]
    assert env2.sim.episode.tolist() == [3, 3, 3, 3]  # construction, rollout start, 2 auto-resets


# ----------------------------------------------------------------------------------------
# strict input (issue 16, finding 9): actions, seeds, the end of an episode, the horizon
# ----------------------------------------------------------------------------------------
def _pz(**kw) -> IRSUAVParallelEnv:
    env = IRSUAVParallelEnv(n_uav=2, n_train=3, channel=SMALL, horizon=4, **kw)
    env.reset(seed=0)
    return env


@pytest.mark.parametrize(
    "actions,error,pattern",
    [
        ({"uav_0": np.zeros(3)}, ValueError, r"no action for agent\(s\) \['uav_1'\]"),
        ({}, ValueError, r"no action for agent\(s\) \['uav_0', 'uav_1'\]"),
        (
            {"uav_0": np.zeros(3), "uav_1": np.zeros(3), "uav_9": np.zeros(3)},
            ValueError,
            r"unknown agent\(s\) 'uav_9'",
        ),
        ({"uav_0": np.zeros(3), 7: np.zeros(3)}, ValueError, r"no action .*'uav_1'.*unknown .*7"),
        (np.zeros((2, 3)), TypeError, r"actions must be a dict \{agent: action\}.*got ndarray"),
        ([np.zeros(3)] * 2, TypeError, r"actions must be a dict.*got list"),
        ({"uav_0": np.zeros(3), "uav_1": np.zeros(2)}, ValueError, r"actions\['uav_1'\] = "),
        ({"uav_0": np.zeros((1, 3)), "uav_1": np.zeros((1, 3))}, ValueError, r"'uav_0'.*\(3,\)"),
        ({"uav_0": np.zeros(3), "uav_1": np.zeros(4)}, ValueError, r"actions\['uav_1'\]"),
        ({"uav_0": ["a", "b", "c"], "uav_1": np.zeros(3)}, ValueError, r"actions\['uav_0'\]"),
        ({"uav_0": np.zeros(3, complex), "uav_1": np.zeros(3)}, ValueError, r"'uav_0'.*real"),
        ({"uav_0": None, "uav_1": np.zeros(3)}, ValueError, r"actions\['uav_0'\] = None"),
        ({"uav_0": 0.5, "uav_1": np.zeros(3)}, ValueError, r"actions\['uav_0'\] = 0\.5"),
    ],
)
def test_bad_actions_give_one_clear_error(actions, error, pattern):
    env = _pz()
    before = env.sim.uav.clone(), env.sim.t.clone()
    with pytest.raises(error, match=pattern):
        env.step(actions)
    torch.testing.assert_close(env.sim.uav, before[0], rtol=0, atol=0)  # nothing moved
    assert env.sim.t.tolist() == before[1].tolist()


def test_single_agent_actions_are_checked_too():
    env = IRSUAVParallelEnv(channel=SMALL, horizon=3)
    env.reset(seed=0)
    for bad in (np.zeros(2), np.zeros((3, 1)), np.array(["1", "0", "0"]), np.zeros(3, complex)):
        with pytest.raises(ValueError, match=r"actions\['uav_0'\]"):
            env.step({"uav_0": bad})
    with pytest.raises(ValueError, match=r"no action for agent\(s\) \['uav_0'\]"):
        env.step({})
    # valid kinds: float32/float64/int arrays, lists and CPU tensors of shape (3,)
    for ok in (np.zeros(3, np.float32), [0.1, 0.0, -0.1]):
        env.step({"uav_0": ok})
    env.step({"uav_0": torch.zeros(3)})
    assert env.agents == []


def test_stepping_after_the_end_raises_until_reset():
    env = _pz()
    acts = {a: np.zeros(3, np.float32) for a in env.possible_agents}
    for _ in range(4):
        env.step(acts)
    assert env.agents == []
    with pytest.raises(RuntimeError, match=r"after the end of the episode.*call reset\(\)"):
        env.step(acts)
    env.reset()
    env.step(acts)


@pytest.mark.parametrize("seed", [1.5, True, False, -1, "3", 2**64, np.float64(2.0)], ids=repr)
def test_bad_seeds_are_refused(seed):
    env = _pz()
    with pytest.raises(ConfigError, match=r"^seed = .* must be an integer >= 0|^seed = .* range"):
        env.reset(seed=seed)
    with pytest.raises(ConfigError, match=r"^seed = "):
        IRSUAVParallelEnv(channel=SMALL, seed=seed)
    bt = IRSUAVBatchedEnv(2, channel=SMALL, horizon=3)
    with pytest.raises(ConfigError, match=r"^seed = "):
        bt.set_seed(seed)


def test_numpy_integer_seeds_equal_python_ones():
    kw = {"n_uav": 2, "n_train": 3, "layout": "random", "channel": SMALL, "horizon": 4}
    a, b = IRSUAVParallelEnv(**kw), IRSUAVParallelEnv(**kw)
    oa, _ = a.reset(seed=np.int64(5))
    ob, _ = b.reset(seed=5)
    for k in oa:
        np.testing.assert_array_equal(oa[k], ob[k])
    with pytest.raises(TypeError, match=r"options must be a dict or None, got str"):
        a.reset(options="scenario")


# ----------------------------------------------------------------------------------------
# finding 9: the batched TorchRL environment and the simulator
# ----------------------------------------------------------------------------------------
def test_batched_env_does_not_run_past_its_horizon():
    env = IRSUAVBatchedEnv(3, channel=SMALL, horizon=4, seed=0)
    td = env.reset()
    for k in range(4):
        td["uav", "action"] = torch.zeros(3, 1, 3)
        td = env.step(td)
        assert bool(td["next", "truncated"].all()) == (k == 3)
        td = step_mdp(td)
    assert env.sim.t.tolist() == [4, 4, 4]
    with pytest.raises(RuntimeError, match=r"3 environment\(s\) \[0, 1, 2\] that reached the "):
        env.step(td)
    assert env.sim.t.tolist() == [4, 4, 4]  # nothing ran
    # a partial reset of some: the others still refuse
    td.set("_reset", torch.tensor([[True], [False], [True]]))
    td = env.reset(td)
    td["uav", "action"] = torch.zeros(3, 1, 3)
    with pytest.raises(RuntimeError, match=r"1 environment\(s\) \[1\]"):
        env.step(td)


def test_step_and_maybe_reset_runs_across_horizons():
    env = IRSUAVBatchedEnv(2, channel=SMALL, horizon=3, seed=0, layout="random")
    td = env.reset()
    ts = []
    for _ in range(10):
        td["uav", "action"] = torch.zeros(2, 1, 3)
        out, td = env.step_and_maybe_reset(td)
        ts.append(env.sim.t.tolist())
    assert ts == [[k % 3 + 1] * 2 if k % 3 < 2 else [0, 0] for k in range(10)]
    assert env.sim.episode.tolist() == [4, 4]  # construction, reset(), three auto-resets
