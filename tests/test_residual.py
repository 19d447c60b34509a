"""Residual actions over the greedy lookahead (``env.action_base = "greedy"``,
marl_irs.sim.residual)."""

from __future__ import annotations

import pytest
import torch

from marl_irs.channel import ChannelParams
from marl_irs.config import ConfigError, EnvConfig
from marl_irs.controllers import GreedyController, StaticController, rollout
from marl_irs.sim import Simulator, greedy_moves
from marl_irs.sim.residual import RESIDUAL_GAIN, compose, residual_for

SMALL = ChannelParams(nx=4, ny=4)


def test_compose_and_its_inverse_reach_every_move_from_every_base() -> None:
    g = torch.Generator().manual_seed(0)
    base = torch.randint(-1, 2, (500, 2, 3), generator=g).double()
    move = 2 * torch.rand(500, 2, 3, generator=g, dtype=torch.float64) - 1
    a = residual_for(base, move)
    assert a.abs().max() <= 1.0  # a residual in the action box reaches any move in [-1, 1]^3
    torch.testing.assert_close(compose(base, a), move, rtol=0, atol=1e-15)
    torch.testing.assert_close(compose(base, torch.zeros_like(a)), base, rtol=0, atol=0)
    # by hand: g = (1, 0, -1), a = (-1, 0.25, 0.2) -> clip((1 - 2, 0.5, -1 + 0.4)) = (-1, 0.5, -0.6)
    out = compose(torch.tensor([1.0, 0.0, -1.0]), torch.tensor([-1.0, 0.25, 0.2]))
    torch.testing.assert_close(out, torch.tensor([-1.0, 0.5, -0.6]))
    assert RESIDUAL_GAIN == 2.0
    # power 3: the same moves reachable, small actions move little: a = 0.1 -> 2e-3 off g
    a3 = residual_for(base, move, 3.0)
    assert a3.abs().max() <= 1.0
    torch.testing.assert_close(compose(base, a3, 3.0), move, rtol=0, atol=1e-12)
    small = compose(torch.zeros(3), torch.tensor([0.1, -0.1, 1.0]), 3.0)
    torch.testing.assert_close(small, torch.tensor([2e-3, -2e-3, 1.0]))
    # NaN residuals count as 0, out-of-box ones are clipped first
    nan = compose(torch.zeros(3), torch.tensor([float("nan"), 5.0, -5.0]))
    torch.testing.assert_close(nan, torch.tensor([0.0, 1.0, -1.0]))


@pytest.mark.parametrize(("layout", "n_uav"), [("paper", 1), ("random", 2), ("random", 3)])
def test_zero_residual_flies_greedy_and_controllers_keep_their_moves(layout, n_uav) -> None:
    plain = EnvConfig(layout=layout, n_uav=n_uav, channel=SMALL, horizon=8)
    res = plain.replace(action_base="greedy", residual_power=1.0 if n_uav < 3 else 3.0)
    sim = Simulator(res, 3, seed=4)
    assert sim.obs_dim == Simulator(plain, 3, seed=4).obs_dim + 3
    for ctrl in (GreedyController(), StaticController()):  # moves mapped to residuals exactly
        a = rollout(Simulator(plain, 3, seed=4), ctrl, seed=4)
        b = rollout(sim, ctrl, seed=4)
        torch.testing.assert_close(a.positions, b.positions, rtol=0, atol=1e-4)
        torch.testing.assert_close(a.objective, b.objective, rtol=1e-5, atol=0)
    greedy = rollout(Simulator(plain, 3, seed=4), GreedyController(method="fast"), seed=4)
    obs = sim.reset(seed=4)
    path = [sim.uav.clone()]
    for _ in range(sim.horizon):
        # the observation ends with the greedy move of the coming slot
        tpos, _ = sim.train_positions(sim.trains.advanced(res.dt_s).s_m)
        g = greedy_moves(res, sim.bs, sim.uav, tpos, sim.scale_bps, method="fast")[0]
        torch.testing.assert_close(obs[..., -3:], g.to(obs.dtype), rtol=0, atol=0)
        obs = sim.step(torch.zeros(3, n_uav, 3)).obs
        path.append(sim.uav.clone())
    torch.testing.assert_close(torch.stack(path), greedy.positions.to(sim.dtype), rtol=0, atol=0)


def test_one_environment_numpy_path_takes_residuals_too() -> None:
    cfg = EnvConfig(action_base="greedy")
    sim = Simulator(cfg, 1, seed=0)
    assert sim.executor == "numpy" and sim.observation().shape == (1, 1, sim.obs_dim)
    a = rollout(sim, GreedyController(), seed=0)
    b = rollout(Simulator(EnvConfig(), 1, seed=0), GreedyController(), seed=0)
    torch.testing.assert_close(a.positions, b.positions, rtol=0, atol=0)
    # a full residual (+1 in x) over the greedy move g moves along clip(g + (2, 0, 0)) =
    # (1, g_y, g_z), scaled by v_max dt and norm-clipped to it (C6)
    sim.reset(seed=0)
    start, g = sim.uav.clone().double(), sim.base_action[0, 0].double()
    sim.step_arrays(torch.tensor([[[1.0, 0.0, 0.0]]]).numpy())
    d = torch.tensor([1.0, float(g[1]), float(g[2])], dtype=torch.float64)
    want = start[0, 0] + cfg.uav.v_max_mps * cfg.dt_s * d / max(1.0, float(d.norm()))
    torch.testing.assert_close(sim.uav[0, 0].double(), want, rtol=0, atol=1e-3)


def test_bad_action_base_is_refused() -> None:
    with pytest.raises(ConfigError, match=r"env.action_base = 'residual' is not allowed"):
        EnvConfig(action_base="residual")
    with pytest.raises(ConfigError, match="env.residual_power"):
        EnvConfig(action_base="greedy", residual_power=0.5)


@pytest.mark.parametrize("n_uav", [1, 2])
def test_base_scores_end_the_observation_with_the_candidates_relative_scores(n_uav) -> None:
    """``base_scores``: after the greedy move, the 27 candidates' scores relative to the best,
    computed by hand from :func:`greedy_moves`' scores; the chosen move's is 0, all lie in
    [-1, 0]; on the batched and the one-environment path; a set policy reads them."""
    from marl_irs.sim.lookahead import greedy_directions
    from marl_irs.sim.rules import observation_layout

    cfg = EnvConfig(
        layout="random",
        n_uav=n_uav,
        n_train=3,
        horizon=4,
        action_base="greedy",
        observation="relative",
        base_scores=True,
    )
    sim = Simulator(cfg, 3, seed=5)
    obs = sim.reset(seed=5)
    lay = observation_layout(cfg)
    assert obs.shape[-1] == sim.obs_dim == lay["greedy_scores"].stop
    assert lay["greedy_scores"].stop - lay["greedy_scores"].start == 27
    tpos_m, _ = sim.train_positions(sim.trains.advanced(cfg.dt_s).s_m)
    g, _, score = greedy_moves(cfg, sim.bs, sim.uav, tpos_m, sim.scale_bps, "fast", scores=True)
    best = score.amax(-1, keepdim=True)
    want = ((score - best) / best.abs().clamp_min(0.01)).clamp_min(-1.0)
    torch.testing.assert_close(obs[..., lay["greedy_move"]].double(), g.double())
    torch.testing.assert_close(obs[..., lay["greedy_scores"]].double(), want.double())
    rel = obs[..., lay["greedy_scores"]]
    assert bool((rel <= 0).all() and (rel >= -1).all())
    cand = greedy_directions(torch.float64, "cpu")
    chosen = (cand[None, None] == g.double()[:, :, None]).all(-1).float().argmax(-1)  # [B, U]
    assert torch.equal(rel.gather(-1, chosen.unsqueeze(-1)), torch.zeros(3, n_uav, 1))
    assert sim.step(torch.zeros(3, n_uav, 3)).obs.shape == obs.shape
    one = Simulator(cfg, 1, seed=5)
    assert one.reset(seed=5).shape == (1, n_uav, sim.obs_dim)
    # a set actor built for these observations reads them
    from marl_irs.training.config import NetworkConfig
    from marl_irs.training.set_modules import SetActorNet

    net = SetActorNet(NetworkConfig(arch="set"), 3, extra=30)
    assert net(obs.float()).shape == (3, n_uav, 6)
    with pytest.raises(ConfigError, match="env.base_scores"):
        EnvConfig(base_scores=True)
    with pytest.raises(ConfigError, match="env.base_scores"):
        EnvConfig(action_base="greedy", base_scores=1)


@pytest.mark.parametrize("n_uav", [1, 2])
def test_finer_base_flies_the_five_level_lookahead_with_its_125_scores(n_uav) -> None:
    """``base_levels = 5``: the base is the one-step lookahead over 5 values per axis, so a
    zero residual flies ``GreedyController(levels=5)`` exactly; with ``base_scores`` the
    observation ends with the move and its 125 candidates' relative scores (by hand from
    :func:`greedy_moves`), and the chosen candidate's score is 0."""
    from marl_irs.sim.lookahead import greedy_directions
    from marl_irs.sim.rules import observation_extra, observation_layout

    plain = EnvConfig(layout="random", n_uav=n_uav, n_train=3, channel=SMALL, horizon=6)
    cfg = plain.replace(action_base="greedy", base_levels=5, base_scores=True)
    assert observation_extra(cfg) == 3 + 125
    lay = observation_layout(cfg)
    assert lay["greedy_scores"].stop - lay["greedy_scores"].start == 125
    sim = Simulator(cfg, 3, seed=2)
    obs = sim.reset(seed=2)
    assert obs.shape[-1] == sim.obs_dim == Simulator(plain, 3, seed=2).obs_dim + 128
    tpos_m, _ = sim.train_positions(sim.trains.advanced(cfg.dt_s).s_m)
    g, _, score = greedy_moves(
        cfg, sim.bs, sim.uav, tpos_m, sim.scale_bps, "fast", levels=5, scores=True
    )
    best = score.amax(-1, keepdim=True)
    want = ((score - best) / best.abs().clamp_min(0.01)).clamp_min(-1.0)
    torch.testing.assert_close(obs[..., lay["greedy_move"]].double(), g.double())
    torch.testing.assert_close(obs[..., lay["greedy_scores"]].double(), want.double())
    cand = greedy_directions(torch.float64, "cpu", levels=5)
    chosen = (cand[None, None] == g.double()[:, :, None]).all(-1).float().argmax(-1)
    assert torch.equal(
        obs[..., lay["greedy_scores"]].gather(-1, chosen.unsqueeze(-1)), torch.zeros(3, n_uav, 1)
    )
    # a zero residual flies the 5-level lookahead; the 5-level controller's moves map back
    five = rollout(Simulator(plain, 3, seed=2), GreedyController(method="fast", levels=5), seed=2)
    sim.reset(seed=2)
    path = [sim.uav.clone()]
    for _ in range(sim.horizon):
        sim.step(torch.zeros(3, n_uav, 3))
        path.append(sim.uav.clone())
    torch.testing.assert_close(torch.stack(path), five.positions.to(sim.dtype), rtol=0, atol=0)
    # ... and it is not greedy's 27-move path on these layouts (the test can fail)
    three = rollout(Simulator(plain, 3, seed=2), GreedyController(method="fast"), seed=2)
    assert not torch.equal(three.positions, five.positions)
    # without the scores only the move is appended
    assert Simulator(cfg.replace(base_scores=False), 3, seed=2).obs_dim == sim.obs_dim - 125


def test_bad_base_levels_are_refused() -> None:
    for bad, msg in ((4, "must be odd"), (11, "out of range"), (1, "out of range")):
        with pytest.raises(ConfigError, match=f"env.base_levels.*{msg}"):
            EnvConfig(action_base="greedy", base_levels=bad)
    with pytest.raises(ConfigError, match="env.base_levels"):
        EnvConfig(action_base="greedy", base_levels=True)
    with pytest.raises(ConfigError, match="env.base_levels = 5 needs env.action_base"):
        EnvConfig(base_levels=5)
    assert EnvConfig(action_base="greedy", base_levels=9).base_levels == 9
