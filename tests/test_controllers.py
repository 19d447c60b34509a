"""Controllers: SU, greedy, fixed altitude and the DP oracle (exhaustive check, replay, bound)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import torch

from marl_irs.channel import ChannelParams
from marl_irs.config import EnvConfig, UAVConfig
from marl_irs.controllers import (
    ControllerPolicy,
    FixedAltitudeController,
    GreedyController,
    OracleController,
    StaticController,
    dp_max_path,
    make_grid,
    plan_oracle,
    rollout,
    su_positions,
)
from marl_irs.envs import IRSUAVBatchedEnv, IRSUAVParallelEnv
from marl_irs.sim import Simulator

SMALL = ChannelParams(nx=2, ny=2)


def test_dp_on_a_hand_made_table():
    # a line of 3 cells, moves -1/0/+1; rewards favour going right then back
    nb = torch.tensor([[-1, 0, 1], [0, 1, 2], [1, 2, -1]])
    r = torch.tensor([[0.0, 1.0, 0.0], [0.0, 0.0, 5.0], [0.0, 2.0, 0.0]], dtype=torch.float64)
    val, cells = dp_max_path(r, nb, start=0)
    assert val == 8.0 and cells.tolist() == [1, 2, 1]
    r[1, 2] = -math.inf  # forbidden: best is to stay in the middle
    r[1, 1] = 0.5
    val, cells = dp_max_path(r, nb, start=0)
    assert val == 3.5 and cells.tolist() == [1, 1, 1]


def test_oracle_matches_exhaustive_search_on_tiny_grid():
    """Every grid path of 4 slots simulated in one batched Simulator: the best return equals the
    DP value, and the DP trajectory replays to it."""
    cfg = EnvConfig(
        n_train=2,
        channel=SMALL,
        horizon=4,
        area_m=(480.0, 620.0, 200.0, 300.0),
        uav=UAVConfig(start_m=((550.0, 250.0, 100.0),)),
    )
    grid_kw = {"xy_step_m": 27.5, "z_levels": (100.0, 150.0)}
    sim = Simulator(cfg, 1, seed=0)
    plan = plan_oracle(sim, 0, grid_kw=grid_kw)
    g = make_grid(cfg, sim.uav[0, 0].double(), **grid_kw)
    assert g.shape == (5, 3, 2) and g.neighbours.shape[1] == 15  # 13 horizontal + 2 vertical moves
    # all paths on the grid (by the neighbour lists)
    paths = [[g.start]]
    for _ in range(cfg.horizon):
        paths = [p + [int(c)] for p in paths for c in g.neighbours[p[-1]] if c >= 0]
    n = len(paths)
    assert n > 5000
    pts = g.points[torch.tensor(paths)]  # [n, K+1, 3]
    step = cfg.uav.v_max_mps * cfg.dt_s
    brute = Simulator(cfg, n, seed=0)
    ret = torch.zeros(n, dtype=torch.float64)
    for k in range(cfg.horizon):
        out = brute.step(((pts[:, k + 1] - pts[:, k]) / step).float().unsqueeze(1))
        ret += out.reward.double()
    torch.testing.assert_close(brute.uav[:, 0].double(), pts[:, -1], atol=1e-3, rtol=0)
    best = float(ret.max()) * sim.reward_scale_bps
    assert plan.value == pytest.approx(best, rel=1e-5)
    # replay of the plan in the environment gives the DP value
    res = rollout(sim, OracleController(grid_kw=grid_kw))
    assert float(res.objective[0]) == pytest.approx(plan.value, rel=1e-5)
    assert float(res.episode_return[0]) * sim.reward_scale_bps == pytest.approx(
        plan.value, rel=1e-5
    )


def test_multi_uav_coordinate_ascent():
    cfg = EnvConfig(
        n_uav=2,
        n_train=3,
        channel=SMALL,
        horizon=10,
        area_m=(350.0, 750.0, 50.0, 350.0),
        uav=UAVConfig(separation="penalty", min_separation_m=30.0),
    )
    sim = Simulator(cfg, 1, seed=0)
    grid_kw = {"xy_step_m": 55.0, "z_step_m": 50.0}
    plan = plan_oracle(sim, 0, grid_kw=grid_kw, rounds=3)
    assert all(b >= a for a, b in itertools.pairwise(plan.history))  # ascent never decreases
    res_o = rollout(sim, OracleController(grid_kw=grid_kw, rounds=3))
    assert float(res_o.episode_return[0]) * sim.reward_scale_bps == pytest.approx(
        plan.value, rel=1e-5
    )
    res_s = rollout(sim, StaticController())
    assert float(res_o.objective[0]) > float(res_s.objective[0])
    # the oracle keeps the UAVs apart (no separation penalty was paid)
    d = torch.linalg.vector_norm(res_o.positions[:, 0, 0] - res_o.positions[:, 0, 1], dim=-1)
    assert float(d.min()) >= 30.0


def test_static_and_fixed_altitude():
    cfg = EnvConfig(layout="random", channel=SMALL, horizon=30)
    sim = Simulator(cfg, 3, seed=2)
    su = su_positions(sim)
    # by hand for env 0: nearest point of track 0's polyline to the BS, midpoint, 100 m
    v = sim.trains.vertices[0, 0].double().numpy()
    q = sim.bs[0].double().numpy()
    best = min(
        (
            np.linalg.norm(
                (a + np.clip(np.dot(q - a, b - a) / np.dot(b - a, b - a), 0, 1) * (b - a) - q)[:2]
            ),
            tuple(a + np.clip(np.dot(q - a, b - a) / np.dot(b - a, b - a), 0, 1) * (b - a)),
        )
        for a, b in zip(v[:-1], v[1:])
        if np.dot(b - a, b - a) > 0
    )[1]
    np.testing.assert_allclose(
        su[0, 0, :2].double().numpy(), 0.5 * (q[:2] + np.array(best[:2])), atol=0.05
    )
    assert float(su[0, 0, 2]) == 100.0
    res = rollout(sim, StaticController(), reset=False)
    # flies there at full speed, then hovers
    torch.testing.assert_close(res.positions[-1, :, 0], su[:, 0], atol=1e-2, rtol=0)
    step = cfg.uav.v_max_mps * cfg.dt_s
    assert float(
        torch.linalg.vector_norm(res.positions[1:] - res.positions[:-1], dim=-1).max()
    ) <= step * (1 + 1e-6)
    # fixed altitude 200 m from 100 m (paper layout): 2 slots of climbing, then 200 m throughout
    cfg = EnvConfig(channel=SMALL, horizon=8)
    sim = Simulator(cfg, 1)
    res = rollout(sim, FixedAltitudeController(200.0, grid_kw={"xy_step_m": 55.0}))
    z = res.positions[:, 0, 0, 2]
    assert z.tolist()[:3] == pytest.approx([100.0, 155.0, 200.0])
    assert torch.allclose(z[2:], torch.tensor(200.0))


def test_controllers_on_every_front_end():
    """Greedy on the Simulator, the PettingZoo env, the batched env and through env.rollout
    with ControllerPolicy: the same per-slot R̄."""
    kw = {"n_uav": 2, "n_train": 3, "channel": {"nx": 2, "ny": 2}, "horizon": 6}
    ref = rollout(Simulator(IRSUAVParallelEnv(**kw).cfg, 1), GreedyController())
    for env in (IRSUAVParallelEnv(**kw), IRSUAVBatchedEnv(1, **kw)):
        res = rollout(env, GreedyController())
        torch.testing.assert_close(res.min_rate_bps, ref.min_rate_bps, rtol=1e-5, atol=0)
    env = IRSUAVBatchedEnv(1, **kw)
    td = env.rollout(6, ControllerPolicy(GreedyController(), env))
    torch.testing.assert_close(
        td["next", "min_rate"][0, :, 0].double(), ref.min_rate_bps[:, 0], rtol=1e-5, atol=0
    )
    assert float(ref.objective[0]) > float(
        rollout(Simulator(IRSUAVParallelEnv(**kw).cfg, 1), StaticController()).objective[0]
    )


@pytest.mark.slow
def test_oracle_bounds_every_controller_on_paper_scenario():
    """The paper's case (1 UAV, 10 x 10 elements, 4 trains, 40 slots): the oracle's
    sum_k R̄(k) is at least that of SU, greedy and the fixed altitudes 100/200/300 m."""
    cfg = EnvConfig()
    sim = Simulator(cfg, 1)
    oracle = OracleController()
    res_o = rollout(sim, oracle)
    best = float(res_o.objective[0])
    assert best == pytest.approx(oracle.plans[0].value, rel=1e-5)
    others = {"static": StaticController(), "greedy": GreedyController()}
    others.update({f"fixed_{h}": FixedAltitudeController(float(h)) for h in (100, 200, 300)})
    vals = {k: float(rollout(sim, c).objective[0]) for k, c in others.items()}
    for k, v in vals.items():
        assert best >= v * (1 - 1e-6), (k, v, best)
    assert best > 5 * vals["static"]


def test_best_per_env_takes_each_environments_better_episode():
    """Two rollouts of 3 environments: per environment every field comes from the one with
    the higher sum_k R̄(k) (the first on ties)."""
    from marl_irs.controllers import RolloutResult, best_per_env

    k, b, m, u = 2, 3, 4, 2

    def result(rbar: list[list[float]], mark: float) -> RolloutResult:
        rbar_t = torch.tensor(rbar, dtype=torch.float64)  # [K, B]
        return RolloutResult(
            min_rate_bps=rbar_t,
            rates_bps=torch.full((k, b, m), mark),
            reward=torch.full((k, b), mark),
            positions=torch.full((k + 1, b, u, 3), mark),
            alive=torch.ones(k, b, dtype=torch.bool),
        )

    first = result([[1.0, 5.0, 2.0], [1.0, 0.0, 2.0]], 1.0)  # sums 2, 5, 4
    second = result([[3.0, 1.0, 2.0], [0.0, 1.0, 2.0]], 2.0)  # sums 3, 2, 4
    best = best_per_env(first, second)
    assert best.objective.tolist() == [3.0, 5.0, 4.0]
    for name in ("rates_bps", "reward", "positions"):
        per_env = getattr(best, name).transpose(0, 1).reshape(b, -1)
        assert per_env.amin(1).tolist() == per_env.amax(1).tolist() == [2.0, 1.0, 1.0]
