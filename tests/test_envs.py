"""PettingZoo and TorchRL front-ends: official API checkers, key parity, agreement, resets,
render."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch

from marl_irs.envs import IRSUAVBatchedEnv, IRSUAVParallelEnv

pytest.importorskip("pettingzoo")
from pettingzoo.test import parallel_api_test, parallel_seed_test  # noqa: E402
from torchrl.envs.libs.pettingzoo import PettingZooWrapper  # noqa: E402
from torchrl.envs.utils import check_env_specs, step_mdp  # noqa: E402

SMALL = {"nx": 4, "ny": 4}


def _wrap(env):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return PettingZooWrapper(env, categorical_actions=False, use_mask=False)


# ---------------------------------------------------------------------------- PettingZoo
@pytest.mark.parametrize("kw", [{}, {"n_uav": 3, "n_train": 8, "layout": "random"}])
def test_parallel_api(kw):
    env = IRSUAVParallelEnv(**kw)
    parallel_api_test(env, num_cycles=100)
    # an episode ends by truncation at the horizon and empties agents
    env.reset(seed=0)
    for _ in range(env.cfg.horizon):
        _, _, term, trunc, _ = env.step({a: env.action_space(a).sample() for a in env.agents})
    assert env.agents == [] and all(trunc.values()) and not any(term.values())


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
