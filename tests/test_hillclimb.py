"""Algorithm 1 read as a hill-climb per slot (issue 15, item 3): ``env.episode_mode=hillclimb``
(:mod:`marl_irs.sim.hillclimb`) and its evaluation (:mod:`marl_irs.evaluation.hillclimb`,
``eval/hillclimb.py``)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

from marl_irs.config import ChannelParams, ConfigError, EnvConfig, RailwayConfig, UAVConfig
from marl_irs.controllers import Controller
from marl_irs.evaluation.hillclimb import (
    algorithm1,
    algorithm1_config,
    feedback_metrics,
    grid_best,
)
from marl_irs.sim import Simulator, slot_rates

ROOT = Path(__file__).resolve().parents[1]
SMALL = ChannelParams(nx=4, ny=4)
#: two trains on the two default tracks (straight along x from x = -2450 m, at y = 0 and -10 m):
#: train 0 from arc length 1000 m forwards, train 1 from 4000 m backwards, 100 m/s
TRAINS = RailwayConfig(track=(0, 1), start_s_m=(1000.0, 4000.0), direction=(1, -1))
START = ((550.0, 175.0, 100.0),)


def hill_cfg(**kw) -> EnvConfig:
    base = {
        "reward": "paper",
        "episode_mode": "hillclimb",
        "hillclimb_steps": 5,
        "channel": SMALL,
        "n_train": 2,
        "train": TRAINS,
        "uav": UAVConfig(start_m=START),
    }
    return EnvConfig(**{**base, **kw})


def hand_trains(k: int) -> np.ndarray:
    """The two trains at slot ``k`` by hand: arc length s0 ± v k dt from x = -2450 m."""
    s0, s1 = 1000.0 + 100.0 * k, 4000.0 - 100.0 * k
    return np.array([[-2450.0 + s0, 0.0, 0.0], [-2450.0 + s1, -10.0, 0.0]])


# ---------------------------------------------------------------------------- the episodes
@pytest.mark.parametrize("executor", ["numpy", "torch"])
@pytest.mark.parametrize("k", [1, 7, 40])
def test_trains_stay_where_the_schedule_has_them_at_slot_k(executor, k):
    sim = Simulator(hill_cfg(), 1, seed=0, executor=executor)
    sim.reset(slot=k)
    assert int(sim.frozen_slot[0]) == k
    pos, vel = sim.train_kinematics()
    np.testing.assert_allclose(pos[0].double().numpy(), hand_trains(k), atol=1e-3)
    # the observed velocities stay the schedule's (the trains are frozen in time, not stopped)
    np.testing.assert_allclose(vel[0].numpy(), [[100.0, 0, 0], [-100.0, 0, 0]], atol=1e-4)
    before = pos.clone()
    gen = torch.Generator().manual_seed(1)
    for _ in range(3):
        sim.step(torch.rand(1, 1, 3, generator=gen) * 0.2 - 0.1)
        assert torch.equal(sim.train_kinematics()[0], before)
    # the same place as the moving-train episode after k slots
    traj = Simulator(hill_cfg(episode_mode="trajectory", reward="minrate"), 1, seed=0)
    for _ in range(k):
        traj.step(torch.zeros(1, 1, 3))
    np.testing.assert_allclose(traj.train_kinematics()[0].numpy(), pos.numpy(), atol=1e-2)


def _rbar(cfg: EnvConfig, uav_xyz, k: int) -> float:
    """R̄ of one UAV at ``uav_xyz`` with the trains at slot ``k`` (hand positions)."""
    bs = torch.tensor([cfg.bs_m], dtype=torch.float32)
    uav = torch.tensor([[uav_xyz]], dtype=torch.float32)
    tr = torch.tensor(hand_trains(k)[None], dtype=torch.float32)
    rates, _ = slot_rates(cfg, bs, uav, tr)
    return float(rates.amin(-1)[0])


@pytest.mark.parametrize("executor", ["numpy", "torch"])
def test_reward_is_the_growth_and_the_episode_ends_when_rbar_falls(executor):
    cfg = hill_cfg()
    k = 15
    sim = Simulator(cfg, 1, seed=0, executor=executor)
    sim.reset(slot=k)
    scale = sim.reward_scale_bps
    r0 = _rbar(cfg, (550.0, 175.0, 100.0), k)
    assert float(sim.min_rate_bps[0]) == pytest.approx(r0, rel=1e-5)
    # one full step towards the BS (+y, 55 m): R̄ grows, the reward is the growth / scale
    out = sim.step(torch.tensor([[[0.0, 1.0, 0.0]]]))
    r1 = _rbar(cfg, (550.0, 230.0, 100.0), k)
    assert r1 > r0  # the construction's premise
    assert float(out.min_rate_bps[0]) == pytest.approx(r1, rel=1e-5)
    assert float(out.reward[0]) == pytest.approx((r1 - r0) / scale, rel=1e-4)
    assert not bool(out.terminated[0]) and not bool(out.truncated[0])
    # and back: R̄ returns to R̄(0) < R̄(1): terminated (not truncated) with reward 0
    out = sim.step(torch.tensor([[[0.0, -1.0, 0.0]]]))
    assert float(out.min_rate_bps[0]) == pytest.approx(r0, rel=1e-5)
    assert float(out.reward[0]) == 0.0
    assert bool(out.terminated[0]) and not bool(out.truncated[0]) and int(sim.t[0]) == 2


def test_truncates_after_t_max_steps_and_band_exit_terminates():
    cfg = hill_cfg(hillclimb_steps=4)
    sim = Simulator(cfg, 1, seed=0)
    assert sim.horizon == 4
    sim.reset(slot=20)
    r0 = float(sim.min_rate_bps[0])
    for t in range(1, 5):  # hovering: R̄ equal, never a fall, reward 0
        out = sim.step(torch.zeros(1, 1, 3))
        assert float(out.min_rate_bps[0]) == r0 and float(out.reward[0]) == 0.0
        assert not bool(out.terminated[0])
        assert bool(out.truncated[0]) == (t == 4)
    # from 100 m a full step down leaves the band (l_min 50 m): -1 and terminated
    sim.reset(slot=20)
    out = sim.step(torch.tensor([[[0.0, 0.0, -1.0]]]))
    assert float(out.reward[0]) == -1.0 and bool(out.terminated[0])


def test_observation_time_is_the_frozen_slot():
    cfg = hill_cfg()
    sim = Simulator(cfg, 3, seed=0)
    sim.reset(slot=torch.tensor([1, 10, 40]))
    want = torch.tensor([1, 10, 40]) / cfg.horizon
    time = sim.obs_layout()["time"]
    for _ in range(2):
        out = sim.step(torch.zeros(3, 1, 3))
        np.testing.assert_allclose(out.obs[:, 0, time].squeeze(-1), want, rtol=1e-6)
        np.testing.assert_allclose(sim.observation()[:, 0, time].squeeze(-1), want, rtol=1e-6)
        # the global state's tail is (t / H, log(1 + R̄ / scale))
        np.testing.assert_allclose(sim.global_state()[:, -2], want, rtol=1e-6)


def test_reset_slot_is_reproducible_and_uniform():
    cfg = hill_cfg()
    a, b = Simulator(cfg, 4000, seed=3), Simulator(cfg, 4000, seed=3)
    assert torch.equal(a.frozen_slot, b.frozen_slot)
    first = a.frozen_slot.clone()
    a.reset(seed=3)
    assert torch.equal(a.frozen_slot, first)
    a.reset(seed=4)
    assert not torch.equal(a.frozen_slot, first)
    counts = torch.bincount(first, minlength=cfg.horizon + 1)
    assert counts[0] == 0 and int(first.min()) == 1 and int(first.max()) == cfg.horizon
    assert bool((counts[1:] - 100).abs().max() < 50)  # 4000 / 40 = 100 each, sd ~10
    # a partial reset draws new slots only where it resets, and puts those trains there
    c = Simulator(cfg, 4, seed=0)
    old = c.frozen_slot.clone()
    c.reset(mask=torch.tensor([False, True, False, False]), slot=33)
    assert c.frozen_slot.tolist() == [old[0], 33, old[2], old[3]]
    np.testing.assert_allclose(c.train_kinematics()[0][1].numpy(), hand_trains(33), atol=1e-3)


def test_bad_settings_are_refused_by_name():
    with pytest.raises(ConfigError, match=r"env\.reward = 'paper'"):
        hill_cfg(reward="minrate")
    with pytest.raises(ConfigError, match=r"env\.hillclimb_steps <= env\.horizon = 40, got 41"):
        hill_cfg(hillclimb_steps=41)
    with pytest.raises(ConfigError, match=r"env\.hillclimb_steps"):
        hill_cfg(hillclimb_steps=2.0)
    with pytest.raises(ConfigError, match=r"env\.hillclimb_steps"):
        hill_cfg(hillclimb_steps=0)
    with pytest.raises(ConfigError, match=r"env\.episode_mode"):
        hill_cfg(episode_mode="climb")
    with pytest.raises(ConfigError, match=r"env\.phase_update_s"):
        hill_cfg(phase_update_s=0.5)
    # the bound on hillclimb_steps applies to the hill-climb mode only (short test horizons)
    assert EnvConfig(horizon=8).hillclimb_steps == 20
    sim = Simulator(hill_cfg(), 2, seed=0)
    with pytest.raises(ValueError, match=r"must be in \[1, 40\]"):
        sim.reset(slot=0)
    with pytest.raises(ValueError, match="integers"):
        sim.reset(slot=2.0)
    with pytest.raises(ValueError, match="3 entries"):
        sim.reset(slot=[1, 2, 3])
    with pytest.raises(ValueError, match="episode_mode"):
        Simulator(EnvConfig(channel=SMALL), 1).reset(slot=3)


def test_default_mode_is_unchanged(monkeypatch):
    cfg = EnvConfig(channel=SMALL)
    assert cfg.episode_mode == "trajectory"
    # the trajectory reset never draws a slot (the generator's stream is the one it was)
    import marl_irs.sim.episodes as episodes

    def boom(*a, **k):
        raise AssertionError("a slot was drawn in trajectory mode")

    monkeypatch.setattr(episodes, "reset_slots", boom)
    sims = [Simulator(c, 1, seed=0) for c in (cfg, cfg.replace(hillclimb_steps=3))]
    assert all(s.horizon == 40 and s.frozen_slot is None for s in sims)
    s0 = sims[0].trains.s_m.clone()
    for t in range(1, 4):
        outs = [s.step(torch.tensor([[[0.3, -0.2, 0.5]]])) for s in sims]
        assert torch.equal(outs[0].obs, outs[1].obs) and torch.equal(outs[0].reward, outs[1].reward)
        # trains advance v dt per slot; the time entry is t / H
        np.testing.assert_allclose(
            sims[0].trains.s_m, s0 + sims[0].trains.v_mps * t * cfg.dt_s, atol=1e-3
        )
        assert float(outs[0].obs[0, 0, sims[0].obs_layout()["time"]]) == pytest.approx(t / 40)


# ---------------------------------------------------------------------------- front-ends
def test_pettingzoo_parallel_api_in_hillclimb_mode():
    from pettingzoo.test import parallel_api_test

    from marl_irs.envs import IRSUAVParallelEnv

    env = IRSUAVParallelEnv(config=hill_cfg())
    parallel_api_test(env, num_cycles=60)
    env.reset(seed=0)
    for t in range(1, 6):  # hovering: no fall, truncated at T_max = 5
        _, rew, term, trunc, _ = env.step({a: np.zeros(3, np.float32) for a in env.agents})
        assert not any(term.values()) and all(trunc.values()) == (t == 5)
    assert env.agents == []


def test_torchrl_check_env_specs_in_hillclimb_mode():
    from torchrl.envs.utils import check_env_specs

    from marl_irs.envs import IRSUAVBatchedEnv

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env_specs(IRSUAVBatchedEnv(4, config=hill_cfg(), seed=0))
        check_env_specs(IRSUAVBatchedEnv(4, config=hill_cfg(n_uav=2, uav=UAVConfig()), seed=0))
    env = IRSUAVBatchedEnv(4, config=hill_cfg(), seed=0)
    td = env.rollout(12, break_when_any_done=False)  # auto-resets through several episodes
    assert td.batch_size[:2] == torch.Size([4, 12])


# ---------------------------------------------------------------------------- evaluation
class _Hover(Controller):
    """Zero actions: the UAV stays where it is."""

    def act(self, sim):
        return torch.zeros(sim.batch_size, sim.n_uav, 3)


class _Up(Controller):
    """Full speed towards +y (the BS side of the SU point)."""

    def act(self, sim):
        return torch.tensor([0.0, 1.0, 0.0]).expand(sim.batch_size, sim.n_uav, 3)


def test_algorithm1_bookkeeping_against_the_static_uav():
    cfg = algorithm1_config(hill_cfg(horizon=6, hillclimb_steps=3, assignment="fast"), None, 3)
    grid = {"xy_step_m": 110.0, "z_step_m": 100.0}
    res = algorithm1(_Hover(), cfg, grid_kw=grid)
    # hovering never lowers R̄: every loop runs T_max steps and ends where it started
    assert res.steps.tolist() == [3] * 6 and not res.fell.any() and not res.left_band.any()
    assert np.all(res.moved_m == 0) and np.allclose(res.positions, START[0])
    np.testing.assert_array_equal(res.end_bps, res.start_bps)
    # ... with the static SU's R̄(k) of the moving-train episode, k = 1..6
    want = [_rbar(cfg, START[0], k) for k in range(1, 7)]
    np.testing.assert_allclose(res.end_bps, want, rtol=1e-5)
    # the grid holds the start cell: its best is at least the SU's R̄, slot by slot
    assert np.all(res.best_bps >= res.end_bps * (1 - 1e-6))
    s = res.summary(step_m=55.0)
    assert s["slots_t_max"] == 6 and s["slots_over_speed_limit"] == 0
    assert s["sum_end_bps"] == pytest.approx(sum(want), rel=1e-5)
    # moving: each slot's loop starts where the previous one ended (C6 broken between slots)
    res = algorithm1(_Up(), cfg, best=False)
    np.testing.assert_allclose(np.diff(res.positions[:, 0, 1]), res.moved_m, atol=1e-3)
    assert np.all(np.isnan(res.best_bps))
    for k in range(6):
        n = res.steps[k]
        assert 1 <= n <= 3 and bool(res.fell[k]) == (n < 3 or res.end_bps[k] < res.peak_bps[k])
        assert res.moved_m[k] == pytest.approx(55.0 * n, abs=1e-2)
        y_start = res.positions[k, 0, 1]
        assert res.start_bps[k] == pytest.approx(_rbar(cfg, (550.0, y_start, 100.0), k + 1), 1e-5)
    with pytest.raises(ValueError, match="hillclimb"):
        algorithm1(_Hover(), EnvConfig(channel=SMALL))


def test_grid_best_is_the_brute_force_maximum():
    cfg = hill_cfg(assignment="fast")
    grid = {"xy_step_m": 275.0, "z_step_m": 150.0}
    trains = torch.tensor(np.stack([hand_trains(5), hand_trains(20)]), dtype=torch.float32)
    best, cell = grid_best(
        cfg, torch.tensor(cfg.bs_m), torch.tensor(START[0]), trains, grid_kw=grid
    )
    from marl_irs.controllers.grid import make_grid

    pts = make_grid(cfg, torch.tensor(START[0], dtype=torch.float64), **grid).points
    for k, kk in enumerate((5, 20)):
        brute = max(_rbar(cfg, tuple(p.tolist()), kk) for p in pts)
        assert best[k] == pytest.approx(brute, rel=1e-5)
        assert _rbar(cfg, tuple(cell[k].tolist()), kk) == pytest.approx(brute, rel=1e-5)


def test_feedback_metrics_read_both_metric_namings():
    new = {
        "eval": {
            "eval/paper/policy/sum_min_rate_bps": 3.0,
            "eval/paper/oracle/sum_min_rate_bps": 4.0,
        }
    }
    old = {
        "eval": {
            "eval/policy/paper/sum_min_rate_bps": 3.0,
            "eval/oracle/paper/sum_min_rate_bps": 4.0,
        }
    }
    for s in (new, old):
        assert feedback_metrics(s) == {"policy": 3.0, "oracle": 4.0, "oracle_fraction": 0.75}


def test_eval_script_trains_in_hillclimb_mode_end_to_end(tmp_path):
    """``eval/hillclimb.py --quick``: a tiny SAC training on the hill-climb episodes (its
    evaluation on the moving trains) and Algorithm 1's execution, both written out; the report
    replaces its generated block and keeps the hand-written text around it."""
    env = {**os.environ, "WANDB_MODE": "offline", "OMP_NUM_THREADS": "1"}
    report = tmp_path / "results_hillclimb.md"
    report.write_text(
        "<!-- BEGIN hillclimb -->\nan old table\n<!-- END hillclimb -->\n\n## Reading\nkept\n"
    )
    proc = subprocess.run(
        [sys.executable, "eval/hillclimb.py", "--quick", "--out", str(tmp_path)],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
    summary = json.loads((tmp_path / "train" / "summary.json").read_text())
    assert summary["finished"] is True and summary["frames"] >= 128
    saved = json.loads((tmp_path / "train" / "config.json").read_text())["env"]
    assert saved["episode_mode"] == "hillclimb" and saved["reward"] == "paper"
    assert saved["hillclimb_steps"] == 4
    out = json.loads((tmp_path / "hillclimb_eval.json").read_text())["hillclimb"]
    assert out["feedback"]["policy"] > 0  # (a): the moving-train episode, Σ_k R̄(k) > 0
    a1 = out["algorithm1"]
    assert a1["slots"] == 8 and 1 <= a1["mean_steps"] <= 4 and a1["sum_best_bps"] > 0
    assert a1["sum_end_bps"] <= a1["sum_peak_bps"] + 1e-12
    doc = report.read_text()
    assert "(a) The hill-climb policy" in doc and "(b) Algorithm 1 literally" in doc
    assert "an old table" not in doc
    assert doc.endswith("<!-- END hillclimb -->\n\n## Reading\nkept\n")
