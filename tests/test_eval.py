"""eval/paper.py (quick preset) and eval/scaling.py (one tiny point) end to end, plus the pieces
they are built from: t-intervals, the replay controller, scenario jitter, marl-eval JSON and the
docs block helpers. The end-to-end checks recompute the report's numbers from its per-slot data."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from marl_irs.config import EnvConfig
from marl_irs.controllers import OracleController, StaticController, rollout
from marl_irs.evaluation.docs import include_fragments, update_block
from marl_irs.evaluation.methods import ReplayController, ScenarioSet, score_positions
from marl_irs.evaluation.report import marl_eval_json
from marl_irs.evaluation.stats import mean_ci, ratio_ci, t_quantile
from marl_irs.sim import Simulator

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "WANDB_MODE": "offline", "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}


# ----------------------------------------------------------------------------------------
# units
# ----------------------------------------------------------------------------------------
def test_t_quantile_and_interval() -> None:
    assert t_quantile(1) == pytest.approx(12.7062, abs=1e-4)
    assert t_quantile(4) == pytest.approx(2.7764, abs=1e-4)
    assert t_quantile(31) == pytest.approx(2.0395, abs=2e-4)
    assert t_quantile(120) == pytest.approx(1.9799, abs=2e-4)
    ci = mean_ci([1.0, 2.0, 3.0, 4.0, 5.0])
    half = 2.7764 * math.sqrt(2.5) / math.sqrt(5)
    assert ci.mean == pytest.approx(3.0) and ci.hi - ci.mean == pytest.approx(half, rel=1e-4)
    one = mean_ci([7.0])
    assert one.lo == one.hi == 7.0 and one.n == 1
    assert ratio_ci([2.0, 3.0], [1.0, 2.0]).mean == pytest.approx(0.75)
    with pytest.raises(ValueError):
        mean_ci([1.0, float("nan")])


def test_scenario_seed_zero_is_the_paper_scenario_and_jitter_is_seeded() -> None:
    cfg = EnvConfig(horizon=8)
    sc = ScenarioSet((0, 1, 2), 150.0, 20.0)
    assert sc.config(cfg, 0) == cfg
    a, b = sc.config(cfg, 1), sc.config(cfg, 1)
    assert a == b and a != cfg and a != sc.config(cfg, 2)
    assert max(abs(x - y) for x, y in zip(a.bs_m, cfg.bs_m)) <= 20.0


def test_replay_reproduces_a_rollout() -> None:
    cfg = EnvConfig(horizon=8, assignment="exact")
    sim = Simulator(cfg, 1, seed=0, dtype=torch.float64)
    ref = rollout(
        sim, OracleController(method="fast", grid_kw={"xy_step_m": 55.0, "z_step_m": 100.0}), seed=0
    )
    again = rollout(sim, ReplayController(ref.positions[:, 0]), seed=0)
    assert torch.allclose(again.positions, ref.positions, atol=1e-9)
    assert torch.allclose(again.min_rate_bps, ref.min_rate_bps, rtol=1e-9)
    mr, _ = score_positions(cfg, ref.positions[:, 0].numpy(), "exact", 0)
    np.testing.assert_allclose(mr, ref.min_rate_bps[:, 0].numpy(), rtol=1e-9)
    static = rollout(sim, StaticController(), seed=0)
    mr_eq, _ = score_positions(cfg, static.positions[:, 0].numpy(), "equal", 0)
    assert np.all(
        mr_eq <= static.min_rate_bps[:, 0].numpy() * (1 + 1e-9)
    )  # OI >= SI on the same path


def test_marl_eval_json_format(tmp_path: Path) -> None:
    p = marl_eval_json(
        tmp_path / "m.json",
        "env",
        {"task": {"alg": [[1.0, 2.0]], "ctl": [[3.0]]}},
        {"task": {"alg": [([0, 10], [0.5, 1.0])]}},
    )
    d = json.loads(p.read_text())
    run = d["env"]["task"]["alg"]["run_0"]
    assert run["step_1"] == {"step_count": 10, "return": [1.0]}
    assert run["absolute_metrics"]["return"] == [1.0, 2.0]
    assert d["env"]["task"]["ctl"]["run_0"]["step_0"]["return"] == [3.0]


def test_docs_blocks(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import marl_irs.evaluation.docs as docs

    monkeypatch.setattr(docs, "ROOT", tmp_path)
    (tmp_path / "frag.md").write_text("# Frag\n\ntext\n```\n# not a heading\n```\n")
    res = tmp_path / "results.md"
    res.write_text(
        "# R\n\n<!-- BEGIN include:frag.md -->\nold\n<!-- END include:frag.md -->\ntail\n"
    )
    assert include_fragments(res) == ["frag.md"]
    text = res.read_text()
    assert (
        "### Frag" in text
        and "# not a heading" in text
        and "old" not in text
        and text.endswith("tail\n")
    )
    update_block(res, "scaling", "table 1")
    update_block(res, "scaling", "table 2")
    text = res.read_text()
    assert text.count("<!-- BEGIN scaling -->") == 1 and "table 2" in text and "table 1" not in text
    fresh = tmp_path / "new.md"  # a report written for the first time: the block alone
    update_block(fresh, "hillclimb", "table")
    assert fresh.read_text() == "<!-- BEGIN hillclimb -->\ntable\n<!-- END hillclimb -->\n"


# ----------------------------------------------------------------------------------------
# eval/paper.py, quick preset
# ----------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def quick_paper(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("paper") / "run"
    cmd = [sys.executable, str(ROOT / "eval" / "paper.py"), "preset=quick", f"hydra.run.dir={out}"]
    proc = subprocess.run(cmd, cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, (
        f"eval/paper.py failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-5000:]}"
    )
    return out


def test_quick_paper_writes_every_figure_and_table(quick_paper: Path) -> None:
    for name in (
        "fig7_training",
        "fig8_trajectories",
        "fig9_rbar_methods",
        "fig10_rbar_altitude",
        "beyond_rate_models",
    ):
        f = quick_paper / "figures" / f"{name}.png"
        assert f.is_file() and f.stat().st_size > 10_000, f
    md = (quick_paper / "results_paper.md").read_text()
    for needle in (
        "SU-OI",
        "OU-RI",
        "OU-SI",
        "OU-OI (oracle)",
        "fixed altitude 300 m",
        "+19.9 %",
        "ordering",
        "coherent",
    ):
        assert needle in md, needle
    assert (quick_paper / "marl_eval.json").is_file()
    assert list((quick_paper / "wandb").glob("offline-run-*")), "no offline wandb run"


def test_quick_paper_numbers_are_finite_and_match_the_per_slot_data(quick_paper: Path) -> None:
    d = json.loads((quick_paper / "paper_eval.json").read_text())
    n_seeds = len(d["policies"])
    n_scen = len(d["scenarios"]["seeds"])
    horizon = d["env"]["horizon"]
    assert n_seeds == 2 and n_scen == 2
    for key, s in d["summary"].items():
        mr = np.asarray(d["min_rate_bps"][key])  # [R, S, K]
        assert mr.shape[1:] == (n_scen, horizon) and np.all(np.isfinite(mr)) and np.all(mr >= 0)
        obj = mr.sum(-1)
        np.testing.assert_allclose(obj, np.asarray(s["objective_bps"]), rtol=1e-12)
        np.testing.assert_allclose(s["all"]["mean"], obj.mean(), rtol=1e-12)
        np.testing.assert_allclose(s["paper"]["mean"], obj[:, 0].mean(), rtol=1e-12)
        assert s["all"]["lo"] <= s["all"]["mean"] <= s["all"]["hi"]
        assert all(math.isfinite(s[w][k]) for w in ("paper", "all") for k in ("mean", "lo", "hi"))
    obj = {k: np.asarray(d["min_rate_bps"][k]).sum(-1) for k in d["summary"]}
    g = d["gains"]["ou_oi_oracle/su_oi"]["all"]["mean"]
    np.testing.assert_allclose(g, np.mean(obj["ou_oi_oracle"][0] / obj["su_oi"][0] - 1), rtol=1e-9)
    frac = d["learned_over_oracle"]["paper"]["mean"]
    np.testing.assert_allclose(
        frac, np.mean(obj["ou_oi_learned"][:, 0] / obj["ou_oi_oracle"][0, 0]), rtol=1e-9
    )
    # OI is optimal per slot: on the same trajectory it is never below SI or RI
    mr = {
        k: np.asarray(d["min_rate_bps"][k])
        for k in ("ou_oi_learned", "ou_si_learned", "ou_ri_learned")
    }
    assert np.all(mr["ou_oi_learned"] >= mr["ou_si_learned"] * (1 - 1e-6))
    assert np.all(mr["ou_oi_learned"] >= mr["ou_ri_learned"] * (1 - 1e-6))
    for o in d["ordering"].values():
        assert set(o["paper"]["observed_order"]) == set(o["paper"]["chain"])
    for b in d["beyond"]:
        for s in b["summary"].values():
            assert math.isfinite(s["all"]["mean"]) and s["all"]["mean"] >= 0


def test_quick_paper_learned_replay_equals_the_closed_loop_policy(quick_paper: Path) -> None:
    from marl_irs.training import load_policy
    from marl_irs.training.evaluation import PolicyController

    d = json.loads((quick_paper / "paper_eval.json").read_text())
    actor, tcfg = load_policy(d["policies"][0]["run"])
    cfg = tcfg.env.replace(assignment="exact", reward="minrate", layout="paper")
    res = rollout(Simulator(cfg, 1, seed=10_000), PolicyController(actor), seed=10_000)
    np.testing.assert_allclose(
        np.asarray(d["min_rate_bps"]["ou_oi_learned"])[0, 0],
        res.min_rate_bps[:, 0].numpy(),
        rtol=2e-3,
    )


# ----------------------------------------------------------------------------------------
# eval/scaling.py, one tiny point, then aggregation
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("preset", "uavs", "trains", "sides", "frames", "block"),
    [
        ("small", "1,2,4", "4,8", "10", 20_480, "scaling"),
        ("learn", "1,2,4", "4,8", "10", 200_000, "scaling_learn"),
        ("elements", "1,4", "4", "6,10,20", 200_000, "scaling_elements"),
    ],
)
def test_scaling_presets_sweep_the_points_the_docs_name(
    preset: str, uavs: str, trains: str, sides: str, frames: int, block: str
) -> None:
    """The presets of the documented sweeps (README, docs/results.md) compose to their grids,
    budgets and docs blocks."""
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(ROOT / "eval" / "configs"), version_base="1.3"):
        cfg = compose("scaling", overrides=[f"preset={preset}"], return_hydra_config=True)
    params = cfg.hydra.sweeper.params
    assert (str(params["point.n_uav"]), str(params["point.n_train"])) == (uavs, trains)
    assert str(params["point.side"]) == sides
    assert cfg.train.total_frames == frames and cfg.publish_block == block


def test_scaling_tiny_multirun_and_aggregate(tmp_path: Path) -> None:
    sweep = tmp_path / "sweep"
    tiny = (
        "train.overrides=['env.num_envs=4','collector.init_random_frames=160',"
        "'network.hidden=32','optim.batch_size=32']"
    )
    cmd = [
        sys.executable,
        str(ROOT / "eval" / "scaling.py"),
        "-m",
        "point.n_uav=1,2",
        "point.n_train=4",
        "point.side=4",
        "train.total_frames=320",
        tiny,
        "train.eval_every_batches=1",
        "eval.assign_slots=1",
        "eval.assign_repeats=1",
        "eval.exact_time_limit_s=1",
        "eval.env_batch=8",
        f"hydra.sweep.dir={sweep}",
    ]
    proc = subprocess.run(cmd, cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, (
        f"eval/scaling.py failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-5000:]}"
    )
    assert (sweep / "scaling_study.png").is_file() and (sweep / "scaling.md").is_file()
    rows = json.loads((sweep / "scaling.json").read_text())["rows"]
    assert sorted(r["n_uav"] for r in rows) == [1, 2]
    for r in rows:
        assert r["n_elements_per_uav"] == 16 and r["n_train"] == 4
        for k, v in r["objective_bps"].items():
            assert math.isfinite(v) and v >= 0, k
            np.testing.assert_allclose(v, sum(r["min_rate_bps"][k]), rtol=1e-9)
        assert r["env_steps_per_s"] > 0 and r["assign_ms"]["fast"] > 0
    assert "oracle" in rows[0]["objective_bps"] or rows[0]["n_uav"] != 1
    me = json.loads((sweep / "marl_eval.json").read_text())
    assert set(me["marl-irs-scaling"]) == {"1uav_4trains_16el", "2uav_4trains_16el"}
    # re-aggregation of the finished sweep, without publishing
    proc = subprocess.run(
        [
            sys.executable,
            str(ROOT / "eval" / "scaling.py"),
            f"aggregate={sweep}",
            f"hydra.run.dir={tmp_path / 'agg'}",
        ],
        cwd=ROOT,
        env=ENV,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
