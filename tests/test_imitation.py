"""``optim.action_l2_levels``: the action penalty's target is the finer lookahead's move
(:mod:`marl_irs.training.imitation`): the target itself, the env transform that carries it,
the penalty against it, a tiny training run, and the refusals."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from torchrl.envs.utils import check_env_specs

from marl_irs.config import build_config
from marl_irs.config.validate import ConfigError
from marl_irs.envs import GROUP
from marl_irs.sim import Simulator, greedy_moves, observation_extra
from marl_irs.sim.residual import compose
from marl_irs.training.config import train_config_from_dict
from marl_irs.training.envs import make_env, observation_dim
from marl_irs.training.imitation import TARGET_KEY, lookahead_target
from marl_irs.training.modules import action_l2, make_actor, make_critic, make_loss
from marl_irs.training.policy import load_policy
from tests.test_training import run_train


def _sim(n_uav: int, power: float = 1.0, b: int = 6) -> Simulator:
    cfg = build_config(
        n_uav=n_uav,
        n_train=4,
        layout="random",
        action_base="greedy",
        reward_scale_of="greedy",
        residual_power=power,
    )
    return Simulator(cfg, b, seed=3)


def _next_tpos(sim: Simulator) -> torch.Tensor:
    return sim.train_positions(sim.trains.advanced(sim.cfg.dt_s).s_m)[0]


@pytest.mark.parametrize("n_uav", [1, 2])
def test_three_levels_is_greedy_itself(n_uav: int) -> None:
    """The lookahead over {-1, 0, 1}^3 is the base: its residual is exactly 0."""
    sim = _sim(n_uav)
    sim.step(torch.zeros(sim.batch_size, n_uav, 3))
    assert torch.equal(lookahead_target(sim, 3), torch.zeros(sim.batch_size, n_uav, 3))


@pytest.mark.parametrize("n_uav, power", [(1, 1.0), (2, 1.0), (2, 3.0)])
def test_target_flies_the_finer_lookahead(n_uav: int, power: float) -> None:
    """compose(base, target) is the 5-level lookahead's move; with one UAV that move scores at
    least greedy's on the next slot (its candidates include all 27) and more somewhere."""
    sim = _sim(n_uav, power)
    target = lookahead_target(sim, 5)
    assert target.shape == (sim.batch_size, n_uav, 3)
    assert float(target.abs().max()) <= 1.0
    fine, fine_rates = greedy_moves(
        sim.cfg, sim.bs, sim.uav, _next_tpos(sim), sim.scale_bps, method="fast", levels=5
    )
    torch.testing.assert_close(compose(sim.base_action, target, power), fine)
    assert not torch.equal(fine, sim.base_action)  # a finer move somewhere in the batch
    if n_uav == 1:
        _, coarse_rates = greedy_moves(
            sim.cfg, sim.bs, sim.uav, _next_tpos(sim), sim.scale_bps, method="fast"
        )
        assert bool((fine_rates.amin(-1) >= coarse_rates.amin(-1) * (1 - 1e-6)).all())
        assert bool((fine_rates.amin(-1) > coarse_rates.amin(-1) * (1 + 1e-4)).any())


def test_target_needs_residual_actions() -> None:
    cfg = build_config(n_uav=1, n_train=4, layout="random")
    with pytest.raises(ValueError, match="action_base"):
        lookahead_target(Simulator(cfg, 2, seed=0), 5)


def _train_cfg():
    return train_config_from_dict(
        {
            "env": {
                "n_uav": 2,
                "n_train": 4,
                "layout": "random",
                "action_base": "greedy",
                "horizon": 6,
                "num_envs": 3,
            },
            "optim": {"action_l2": 1.0, "action_l2_levels": 5},
            "logger": {"backend": "none"},
        }
    )


def test_training_env_carries_the_target_of_its_state() -> None:
    """Reset and step outputs hold TARGET_KEY: the target of the simulator's state then."""
    cfg = _train_cfg()
    env = make_env(cfg, seed=1)
    sim = env.base_env.sim
    assert env.observation_spec[TARGET_KEY].shape == (3, 2, 3)
    td = env.reset()
    torch.testing.assert_close(td[TARGET_KEY], lookahead_target(sim, 5))
    td[GROUP, "action"] = torch.rand(3, 2, 3) * 2 - 1
    nxt = env.step(td)["next"]
    torch.testing.assert_close(nxt[TARGET_KEY], lookahead_target(sim, 5))
    assert not torch.equal(td[TARGET_KEY], nxt[TARGET_KEY])  # the state moved on
    check_env_specs(env, seed=2)


def test_penalty_is_the_distance_to_the_target() -> None:
    """action_l2(loss, batch, target) = mean over batch and UAVs of ||tanh(loc) - target||^2,
    computed here by hand from the actor's own distribution parameters."""
    cfg = _train_cfg()
    env = make_env(cfg, seed=1)
    extra = observation_extra(cfg.env)
    obs_dim = observation_dim(env)
    actor = make_actor(obs_dim, 2, cfg.network, extra)
    critic = make_critic(obs_dim, 2, cfg.network, extra)
    loss, _ = make_loss(actor, critic, 2, cfg.optim)
    td = env.rollout(4)
    flat = td.reshape(-1)
    target = flat.get(TARGET_KEY)
    loc = actor.get_dist_params(flat.select(*actor.in_keys))[GROUP, "loc"]
    by_hand = (torch.tanh(loc) - target).pow(2).sum(-1).mean()
    torch.testing.assert_close(action_l2(loss, flat, target), by_hand)
    torch.testing.assert_close(action_l2(loss, flat), torch.tanh(loc).pow(2).sum(-1).mean())
    assert float((action_l2(loss, flat, target) - action_l2(loss, flat)).abs().detach()) > 1e-6


def test_training_pulls_the_actor_towards_the_target(tmp_path: Path) -> None:
    """A strong penalty towards the 5-level target leaves the actor's deterministic action
    closer to that target, on fresh states, than the same penalty towards 0 (greedy's move)
    on the same seed; and the logged distance falls."""
    common = ("logger=csv", "env=random", "env.action_base=greedy", "env.base_scores=true")
    common += ("optim.action_l2=1000",)
    common += ("optim.lr_actor=0.003", "collector.total_frames=1024", "optim.updates_per_frame=0.5")
    run_train(tmp_path / "fine", *common, "optim.action_l2_levels=5")
    run_train(tmp_path / "zero", *common)
    f = next((tmp_path / "fine" / "logs").rglob("action_l2.csv"))
    vals = [float(r.split(",")[1]) for r in f.read_text().splitlines() if r.strip()]
    assert len(vals) >= 3 and vals[-1] < vals[0], vals

    cfg = train_config_from_dict(
        {
            "env": {
                "layout": "random",
                "action_base": "greedy",
                "base_scores": True,
                "horizon": 8,
                "num_envs": 16,
            },
            "optim": {"action_l2": 1.0, "action_l2_levels": 5},
        }
    )
    states = make_env(cfg, seed=99).rollout(8).reshape(-1)  # random actions, unseen seed
    dist = {}
    for name in ("fine", "zero"):
        actor, _ = load_policy(tmp_path / name)
        with torch.no_grad():
            loc = actor.get_dist_params(states.select(*actor.in_keys))[GROUP, "loc"]
        dist[name] = float((torch.tanh(loc) - states[TARGET_KEY]).pow(2).sum(-1).mean())
    assert dist["fine"] < 0.8 * dist["zero"], dist


@pytest.mark.parametrize(
    "optim, env, match",
    [
        ({"action_l2_levels": 4}, {}, "optim.action_l2_levels"),
        ({"action_l2_levels": 3}, {}, "optim.action_l2_levels"),
        ({"action_l2_levels": 5.0}, {}, "optim.action_l2_levels"),
        ({"action_l2_levels": True}, {}, "optim.action_l2_levels"),
        ({"action_l2_levels": 5, "action_l2": 0.0}, {}, "optim.action_l2"),
        ({}, {"action_base": "none"}, "env.action_base"),
        ({}, {"backend": "pettingzoo", "num_envs": 1}, "env.backend"),
    ],
)
def test_bad_values_are_refused(optim: dict, env: dict, match: str) -> None:
    data = {
        "env": {"action_base": "greedy", **env},
        "optim": {"action_l2": 1.0, "action_l2_levels": 5, **optim},
    }
    with pytest.raises(ConfigError, match=match):
        train_config_from_dict(data)


def test_finer_base_run_reloads_and_runs_at_another_size(tmp_path: Path) -> None:
    """``env.base_levels = 5`` with its 125 scores on a set policy: a tiny run saves a policy
    that reloads, reads the 3 + 125 extra values at its size and at another one, and whose
    zero residual would fly the 5-level lookahead; a config with another base is refused."""
    from marl_irs.training.evaluation import PolicyController

    over = ("logger=none", "env=random", "env.action_base=greedy", "env.base_levels=5")
    over += ("env.base_scores=true", "env.observation=relative", "network.arch=set")
    run_train(tmp_path / "run", *over, "collector.total_frames=512", "env.n_train=3")
    actor, cfg = load_policy(tmp_path / "run")
    assert cfg.env.base_levels == 5 and observation_extra(cfg.env) == 128
    other = cfg.env.replace(n_uav=2, n_train=4)
    actor2, _ = load_policy(tmp_path / "run", other)
    sim = Simulator(other, 3, seed=7)
    sim.reset(seed=7)
    move = PolicyController(actor2).act(sim)
    assert move.shape == (3, 2, 3) and bool(torch.isfinite(move).all())
    for bad in (other.replace(base_levels=3), other.replace(base_scores=False)):
        with pytest.raises(ValueError, match="env.base_"):
            load_policy(tmp_path / "run", bad)
