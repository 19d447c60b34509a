"""Generalisation (issue 14): held-out layouts, per-layout reference scoring in evaluation."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

from marl_irs.config import ConfigError
from marl_irs.sim import Simulator
from marl_irs.training.config import train_config_from_dict
from marl_irs.training.evaluation import Evaluator, eval_config, layout_ratios
from marl_irs.training.launch import train_composed

ROOT = Path(__file__).resolve().parents[1]


def _layouts(sim: Simulator) -> torch.Tensor:
    """``[B, 3 + 3]``: the BS and the first track vertex of each env, after a reset."""
    return torch.cat([sim.bs, sim.trains.vertices[:, 0, 0]], dim=-1).double()


def _tiny(**eval_kw) -> dict:
    return {
        "env": {"layout": "random", "horizon": 4, "num_envs": 4},
        "eval": {"random_scenarios": 3, "oracle": False, "figure": False, **eval_kw},
    }


def test_heldout_layouts_are_identical_across_runs_and_disjoint_from_training() -> None:
    cfg = train_config_from_dict(_tiny(random_scenarios=20))
    ev = cfg.eval
    rcfg = eval_config(cfg.env, ev, "random")
    a = Simulator(rcfg, ev.random_scenarios, seed=ev.scenario_seed)
    b = Simulator(rcfg, ev.random_scenarios, seed=ev.scenario_seed)
    held = _layouts(a)
    assert held.shape[0] == 20 and torch.equal(held, _layouts(b))  # identical across runs
    # the training stream of several seeds over many episodes never draws a held-out layout
    for seed in range(4):
        train = Simulator(cfg.env, cfg.env_runtime.num_envs, seed=seed)
        for _ in range(25):
            seen = _layouts(train)
            gap = torch.cdist(seen, held).min()
            assert gap > 1e-3, f"seed {seed}: a held-out layout was drawn in training"
            train.reset()
    # and training may not use the held-out stream's seed
    with pytest.raises(ConfigError, match="eval.scenario_seed"):
        train_config_from_dict({"seed": 7, "eval": {"scenario_seed": 7}})


def test_layout_ratios_are_per_layout_means() -> None:
    table = {
        "heldout": {"policy": [1.0, 3.0], "reference": [2.0, 4.0], "greedy": [1.0, 2.0]},
        "paper": {"policy": [5.0], "reference": [10.0]},
    }
    m = layout_ratios(table)
    assert m["eval/heldout/reference_fraction"] == pytest.approx((0.5 + 0.75) / 2)
    assert m["eval/heldout/reference_fraction_min"] == pytest.approx(0.5)
    assert m["eval/heldout/over_greedy"] == pytest.approx((1.0 + 1.5) / 2)
    assert m["eval/paper/reference_fraction"] == pytest.approx(0.5)
    assert "eval/paper/over_greedy" not in m


def test_evaluator_scores_each_layout_against_its_reference() -> None:
    cfg = train_config_from_dict(_tiny(reference=True, assignment="fast"))
    evaluator = Evaluator(cfg)
    ref = evaluator.baselines["reference"]
    greedy = evaluator.baselines["greedy"]
    assert set(ref) == {"paper", "random"} and ref["random"].objective.shape == (3,)
    # the reference is never below the greedy controller on any layout (it includes greedy)
    for k in ref:
        assert torch.all(ref[k].objective >= greedy[k].objective * (1 - 1e-9))
    static = evaluator.baselines["static"]
    # a fixed policy (hover): its per-layout ratios to the reference, averaged over layouts
    metrics, _ = evaluator.run(_HoverActor())
    table = evaluator.per_layout["heldout"]
    assert len(table["policy"]) == 3 and len(table["reference"]) == 3
    assert metrics["eval/heldout/reference_fraction"] == pytest.approx(
        sum(p / r for p, r in zip(table["policy"], table["reference"])) / 3
    )
    assert table["static"] == pytest.approx(static["random"].objective.tolist())


def test_baseline_cache_replays_the_reference_without_planning_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The greedy and reference rollouts come back from the cache bit for bit (and with their
    uncertified counts) without the reference planner running; another config or other code
    is another entry."""
    from marl_irs.training import baseline_cache, evaluation

    cfg = train_config_from_dict(_tiny(reference=True, assignment="fast"))
    first = Evaluator(cfg, tmp_path)
    assert len(list(tmp_path.glob("*.npz"))) == 1

    def no_planning():
        raise AssertionError("the reference was planned again")

    monkeypatch.setattr(evaluation, "reference_controller", no_planning)
    again = Evaluator(cfg, tmp_path)
    for name in ("greedy", "reference"):
        assert again.uncertified[name] == first.uncertified[name]
        for where, r in first.baselines[name].items():
            for field in ("min_rate_bps", "rates_bps", "reward", "positions", "alive"):
                a, b = getattr(r, field), getattr(again.baselines[name][where], field)
                assert a.dtype == b.dtype and torch.equal(a.nan_to_num(-1.0), b.nan_to_num(-1.0))
    m1, _ = first.run(_HoverActor())
    m2, _ = again.run(_HoverActor())
    assert m1 == m2
    other = train_config_from_dict(_tiny(reference=True, assignment="fast", random_scenarios=2))
    assert baseline_cache.cache_key(other) != baseline_cache.cache_key(cfg)
    same = train_config_from_dict(_tiny(reference=True, assignment="fast", every_batches=3))
    assert baseline_cache.cache_key(same) == baseline_cache.cache_key(cfg)  # no schedule field
    monkeypatch.setattr(baseline_cache, "source_digest", lambda: "other code")
    assert baseline_cache.load_baselines(tmp_path, baseline_cache.cache_key(cfg)) is None


def test_baselines_ignore_the_policys_action_and_observation_parametrisation(
    tmp_path: Path,
) -> None:
    """A residual, relative-observation run is scored against the baselines of the plain
    config, bit for bit and from the same cache entry; its policy still flies the residual env
    (a zero residual is greedy's move: it scores what the greedy baseline does). Physics is
    part of the key."""
    from marl_irs.training import baseline_cache

    kw = {"reference": True, "assignment": "fast", "random_scenarios": 2}
    plain = train_config_from_dict(_tiny(**kw))
    raw = _tiny(**kw)
    raw["env"].update(
        action_base="greedy", residual_power=3.0, base_scores=True, observation="relative"
    )
    residual = train_config_from_dict(raw)
    assert baseline_cache.cache_key(residual) == baseline_cache.cache_key(plain)
    finer = _tiny(**kw)
    finer["env"].update(action_base="greedy", base_levels=5)  # a finer base: the same entry
    assert baseline_cache.cache_key(train_config_from_dict(finer)) == baseline_cache.cache_key(
        plain
    )
    raw["env"]["n_train"] = 2
    assert baseline_cache.cache_key(train_config_from_dict(raw)) != baseline_cache.cache_key(plain)
    first = Evaluator(plain, tmp_path)
    second = Evaluator(residual)  # planned again, without the cache
    for name in ("static", "random", "greedy", "reference"):
        for where, r in first.baselines[name].items():
            assert torch.equal(r.positions, second.baselines[name][where].positions), name
            assert torch.equal(r.objective, second.baselines[name][where].objective), name
    assert second.sims["paper"].cfg.action_base == "greedy"
    metrics, _ = second.run(_HoverActor())  # zero residuals: greedy's (fast) moves
    table = second.per_layout["heldout"]
    assert table["policy"] == pytest.approx(table["greedy"], rel=1e-6)
    assert metrics["eval/heldout/over_greedy"] == pytest.approx(1.0, rel=1e-6)


def test_baseline_cache_keys_on_the_code_the_baselines_run_through(tmp_path: Path) -> None:
    """The source digest changes with the physics, the controllers and the evaluation's
    modules, not with the trainer, the front-ends or the reports."""
    from marl_irs.training.baseline_cache import source_digest

    files = [
        "__init__.py",
        "channel/rates.py",
        "controllers/reference.py",
        "training/evaluation.py",
        "training/config.py",
        "training/loop.py",
        "envs/pettingzoo_env.py",
        "evaluation/generalise.py",
    ]
    for f in files:
        (tmp_path / f).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / f).write_text(f"# {f}\n")
    base = source_digest(tmp_path)
    for f in files:
        (tmp_path / f).write_text(f"# {f}, edited\n")
        runs_baselines = not f.startswith(("envs/", "evaluation/", "training/loop"))
        assert (source_digest(tmp_path) != base) == runs_baselines, f
        (tmp_path / f).write_text(f"# {f}\n")
    assert source_digest(tmp_path) == base


def test_greedy_planned_with_fast_is_scored_with_the_eval_assignment(
    greedy_methods: list,
) -> None:
    """``eval.greedy_assignment = "fast"``: the greedy baseline flies the moves the fast
    lookahead chooses, its R̄(k) are the evaluation assignment's (``exact``) on those
    positions, and the reference (whose greedy candidate plans the same way) stays >= greedy
    on every layout; the option is its own cache entry and a bad value is refused."""
    import dataclasses

    from marl_irs.controllers import GreedyController, replay_value, rollout
    from marl_irs.training import baseline_cache

    kw = {"reference": True, "assignment": "exact", "random_scenarios": 2}
    cfg = train_config_from_dict(_tiny(greedy_assignment="fast", **kw))
    cfg = dataclasses.replace(cfg, env=cfg.env.replace(n_uav=2))
    evaluator = Evaluator(cfg)
    # every lookahead of the baseline's and the reference's greedy
    assert greedy_methods and set(greedy_methods) == {"fast"}
    greedy, ref = evaluator.baselines["greedy"], evaluator.baselines["reference"]
    seed = cfg.eval.scenario_seed
    for where, sim in evaluator.sims.items():
        n = sim.bs.shape[0]
        # the moves of the greedy controller on a fast-assignment copy of the set
        fast = Simulator(sim.cfg.replace(assignment="fast"), n, seed=seed)
        planned = rollout(fast, GreedyController(), seed=seed)
        assert torch.equal(greedy[where].positions, planned.positions)
        # scored with exact: each layout's value is an exact replay of those positions
        again = Simulator(sim.cfg, n, seed=seed)
        again.reset(seed=seed)
        for b in range(n):
            value, _ = replay_value(again, b, planned.positions[:, b].double())
            assert float(greedy[where].objective[b]) == pytest.approx(value, rel=1e-6)
        assert torch.all(ref[where].objective >= greedy[where].objective * (1 - 1e-9))
    plain = dataclasses.replace(train_config_from_dict(_tiny(**kw)), env=cfg.env)
    assert baseline_cache.cache_key(plain) != baseline_cache.cache_key(cfg)
    with pytest.raises(ConfigError, match="eval.greedy_assignment"):
        train_config_from_dict(_tiny(greedy_assignment="equal"))


def test_reference_from_greedy_only_starts_best_response_from_greedy() -> None:
    """``eval.reference_starts = "greedy"``: the several-UAV reference tries best response from
    greedy's trajectory only (no hover / SU candidates), still >= greedy; its own cache entry."""
    import dataclasses

    from marl_irs.controllers import GreedyController, rollout
    from marl_irs.training import baseline_cache
    from marl_irs.training.config import REFERENCE_STARTS
    from marl_irs.training.evaluation import reference_controller

    cfg = train_config_from_dict(_tiny(reference=True, assignment="fast"))
    cfg = dataclasses.replace(cfg, env=cfg.env.replace(n_uav=2))
    rcfg = eval_config(cfg.env, cfg.eval, "random")
    seed = cfg.eval.scenario_seed
    runs = {}
    for starts in ("all", "greedy"):
        ctrl = reference_controller(None, REFERENCE_STARTS[starts])
        runs[starts] = rollout(Simulator(rcfg, 2, seed=seed), ctrl, seed=seed)
        tried = {n.split("+")[0] for plan in ctrl.plans.values() for n in plan.candidates}
        want = {"greedy", "br:greedy"} | ({"br:hover", "br:su"} if starts == "all" else set())
        assert tried == want
    greedy = rollout(Simulator(rcfg, 2, seed=seed), GreedyController(), seed=seed)
    assert torch.all(runs["greedy"].objective >= greedy.objective * (1 - 1e-9))
    other = dataclasses.replace(cfg, eval=dataclasses.replace(cfg.eval, reference_starts="greedy"))
    assert baseline_cache.cache_key(other) != baseline_cache.cache_key(cfg)
    with pytest.raises(ConfigError, match="eval.reference_starts"):
        train_config_from_dict(_tiny(reference_starts="hover"))


class _HoverActor(torch.nn.Module):
    """A stand-in actor that outputs zeros (hover): a fixed policy to score."""

    def forward(self, td):
        obs = td.get(("uav", "observation"))
        td.set(("uav", "action"), torch.zeros(*obs.shape[:-1], 3))
        return td


def test_training_with_reference_records_per_layout_values(tmp_path: Path) -> None:
    with initialize_config_dir(str(ROOT / "configs"), version_base="1.3"):
        raw = compose(
            "sac",
            overrides=[
                "preset=quick",
                "env=random",
                "env.horizon=4",
                "logger=none",
                "eval.reference=true",
                "eval.random_scenarios=2",
                "eval.assignment=fast",
                "eval.figure=false",
            ],
        )
    summary = train_composed(raw, tmp_path / "run")
    on_disk = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert on_disk["finished"] and on_disk["layouts"] == summary["layouts"]
    held = summary["layouts"]["heldout"]
    assert {"policy", "reference", "greedy", "static", "random"} <= set(held)
    assert all(len(v) == 2 for v in held.values())
    assert 0 < summary["eval"]["eval/heldout/reference_fraction"] <= 1.5


def test_report_counts_the_policys_uncertified_slots_apart_from_the_baselines() -> None:
    """The table's uncertified column is the policy's own count, the baselines' in brackets
    (a sum of both read as the policy's: 48 where the policy had 0)."""
    from marl_irs.evaluation.generalise import aggregate, generalise_report

    lay = {"policy": [2.0, 3.0], "reference": [4.0, 4.0], "greedy": [2.0, 2.0]}
    row = {
        "run": "r",
        "seed": 0,
        "train_size": [2, 4],
        "eval_size": [2, 4],
        "layouts": {"heldout": lay, "paper": {k: v[:1] for k, v in lay.items()}},
        "uncertified": {"policy": 2, "greedy": 14, "reference": 24, "static": 10},
    }
    md = generalise_report(aggregate([row]), "cmd", "# h")
    assert "| 62.5 [" in md and "| 1.250 [" in md and "| 2/2 | 2 (48) |" in md


def test_generalise_script_trains_evaluates_and_reports(tmp_path: Path) -> None:
    """``eval/generalise.py`` end to end with a tiny budget (one quick training, 2 layouts);
    ``publish`` replaces the report's generated block and keeps the hand-written text."""
    import subprocess
    import sys

    out = tmp_path / "gen"
    doc = tmp_path / "published.md"  # an absolute report path: published here, not in docs/
    doc.write_text("<!-- BEGIN generalise -->\nold\n<!-- END generalise -->\n\n## Reading\nkept\n")
    cmd = [
        sys.executable,
        str(ROOT / "eval" / "generalise.py"),
        "seeds=1",
        'train_overrides=["env=random","preset=quick","env.horizon=4"]',
        "heldout.layouts=2",
        "heldout.assignment=fast",
        f"heldout.baseline_cache={tmp_path / 'baselines'}",
        f"hydra.run.dir={out}",
        "publish=true",
        f"report={doc}",
    ]
    env = {**os.environ, "WANDB_MODE": "offline", "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    data = json.loads((out / "generalise.json").read_text())
    assert len(list((tmp_path / "baselines").glob("*.npz"))) == 1  # the reference, kept
    (row,) = data["rows"]
    held = row["layouts"]["heldout"]
    assert len(held["policy"]) == 2 and len(held["reference"]) == 2
    (group,) = data["table"]
    seed = group["seeds"][0]
    ratio = [p / r for p, r in zip(held["policy"], held["reference"])]
    assert seed["heldout"]["mean"] == pytest.approx(sum(ratio) / 2)
    assert seed["heldout"]["n"] == 2  # the layout is the unit
    md = (out / "results_generalise.md").read_text()
    assert "python eval/generalise.py" in md and "| 1 x 4 | 1 x 4 | 0 |" in md
    published = doc.read_text()
    assert "| 1 x 4 | 1 x 4 | 0 |" in published and "\nold\n" not in published
    assert published.endswith("<!-- END generalise -->\n\n## Reading\nkept\n")


# ---------------------------------------------------------------- the scaling study resumes
TINY = [
    "env.num_envs=4",
    "env.horizon=4",
    "collector.init_random_frames=16",
    "network.hidden=32",
    "optim.batch_size=16",
]


def test_scaling_point_continues_a_cut_off_training_and_keeps_finished_points(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from marl_irs.evaluation import scaling

    point = {"n_uav": 1, "n_train": 4, "side": 4}
    train = {"total_frames": 64, "eval_every_batches": 1, "checkpoint_every_batches": 1}
    run_dir = tmp_path / "u1" / "train"
    cut = {"train": {**train, "overrides": [*TINY, "stop_after_batches=1"]}, "eval": {}}
    first = scaling._train(point, cut, run_dir, threads=1)
    assert not first["finished"] and first["frames"] == 16  # cut off after one batch of 4 x 4
    full = {"train": {**train, "overrides": TINY}, "eval": {}}
    second = scaling._train(point, full, run_dir, threads=1)
    assert second["finished"] and second["frames"] == 64
    assert len(second["resumes"]) == 1  # continued from the checkpoint, not trained afresh
    # a finished point (point.json) is kept as it is: nothing is measured or trained again
    kept = {**point, "objective_bps": {"learned": 1.0}}
    (tmp_path / "u1" / "point.json").write_text(json.dumps(kept))

    def boom(*a, **k):
        raise AssertionError("a kept point was measured again")

    monkeypatch.setattr(scaling, "_train", boom)
    monkeypatch.setattr("marl_irs.evaluation.timing.env_steps_per_s", boom)
    assert scaling.run_point(point, full, tmp_path / "u1") == kept


# ---------------------------------------------------------------- per-layout reward scale
def test_layout_reward_scale_is_each_layouts_static_su_rate() -> None:
    """``reward_scale_of="layout"``: each episode's scale is the mean R̄(k) of UAVs hovering at
    that layout's SU positions (replayed here through a second simulator); partial resets
    rescale only the environments reset; the default keeps the paper layout's constant."""
    import dataclasses

    from marl_irs.config import build_config
    from marl_irs.geometry import TrainState
    from marl_irs.scenario import Scenario, su_start_m
    from marl_irs.sim import reward_scale

    cfg = build_config(layout="random", reward_scale_of="layout", horizon=6, n_uav=2)
    sim = Simulator(cfg, 3, seed=5, dtype=torch.float64)
    trains = TrainState(
        *(getattr(sim.trains, f.name).clone() for f in dataclasses.fields(TrainState))
    )
    su = su_start_m(cfg, sim.bs, sim.trains.vertices[:, 0])
    replay = Simulator(cfg.replace(reward_scale_of="paper"), 3, seed=0, dtype=torch.float64)
    replay.reset(scenario=Scenario(sim.bs.clone(), su, trains))
    rates = []
    for _ in range(cfg.horizon):
        replay.step(torch.zeros(3, 2, 3, dtype=torch.float64))  # hover
        rates.append(replay.min_rate_bps.clone())
    want = torch.stack(rates).mean(0)
    torch.testing.assert_close(sim.scale_bps, want, rtol=1e-9, atol=0)
    assert float(want.max() / want.min()) > 2  # random layouts differ: one scale would not fit
    before = sim.scale_bps.clone()
    sim.reset(mask=torch.tensor([True, False, False]))
    assert torch.equal(sim.scale_bps[1:], before[1:]) and sim.scale_bps[0] != before[0]
    const = Simulator(cfg.replace(reward_scale_of="paper"), 3, seed=5, dtype=torch.float64)
    assert torch.all(const.scale_bps == reward_scale(cfg))
    with pytest.raises(ConfigError, match="reward_scale_of"):
        build_config(reward_scale_of="episode")


@pytest.mark.parametrize("n_uav", [1, 2])
def test_greedy_reward_scale_is_each_layouts_greedy_rate(n_uav: int) -> None:
    """``reward_scale_of="greedy"``: each episode's scale is the mean R̄(k) of the greedy
    controller flown on that layout from its start (replayed through a second simulator whose
    scores use the static-SU scale, as the greedy scale's rollout does), so greedy's rewards
    average exactly 1 per slot; on the paper layout it is the constant, above the static SU's."""
    import dataclasses

    from marl_irs.config import build_config
    from marl_irs.controllers import GreedyController
    from marl_irs.geometry import TrainState
    from marl_irs.scenario import Scenario
    from marl_irs.sim import reward_scale

    cfg = build_config(layout="random", reward_scale_of="greedy", horizon=6, n_uav=n_uav)
    sim = Simulator(cfg, 3, seed=7, dtype=torch.float64)
    trains = TrainState(
        *(getattr(sim.trains, f.name).clone() for f in dataclasses.fields(TrainState))
    )
    replay = Simulator(cfg.replace(reward_scale_of="layout"), 3, seed=0, dtype=torch.float64)
    replay.reset(scenario=Scenario(sim.bs.clone(), sim.uav.clone(), trains))
    greedy = GreedyController(method="fast")
    rates, rewards = [], []
    for _ in range(cfg.horizon):
        replay.step(greedy.act(replay))
        rates.append(replay.min_rate_bps.clone())
        rewards.append(replay.min_rate_bps / sim.scale_bps)
    want = torch.stack(rates).mean(0)
    torch.testing.assert_close(sim.scale_bps, want, rtol=1e-9, atol=0)
    torch.testing.assert_close(torch.stack(rewards).mean(0), torch.ones(3, dtype=torch.float64))
    paper = build_config(reward_scale_of="greedy", horizon=6, n_uav=n_uav)
    const = Simulator(paper, 2, seed=1, dtype=torch.float64)
    assert torch.all(const.scale_bps == reward_scale(paper))
    assert reward_scale(paper) > reward_scale(paper.replace(reward_scale_of="paper"))


def test_tiny_training_on_random_layouts_beats_the_random_policy_on_heldout(
    tmp_path: Path,
) -> None:
    """Issue 14: a tiny budget (12,800 env-steps, 64-unit networks) on random layouts, with the
    relative observation and the greedy reward scale, already flies 20-slot episodes of six
    held-out layouts (never trained on) well above the random policy (measured: ~10x)."""
    with initialize_config_dir(str(ROOT / "configs"), version_base="1.3"):
        raw = compose(
            "sac",
            overrides=[
                "preset=quick",
                "logger=none",
                "env=random",
                "env.reward_scale_of=greedy",
                "env.observation=relative",
                "env.num_envs=16",
                "env.horizon=20",
                "collector.total_frames=12800",
                "collector.init_random_frames=1280",
                "buffer.capacity=20000",
                "network.hidden=64",
                "optim.batch_size=128",
                "optim.updates_per_frame=0.25",
                "optim.reward_scale=1.0",
                "eval.every_batches=0",
                "eval.random_scenarios=6",
                "eval.assignment=fast",
                "eval.figure=false",
                "checkpoint.every_batches=0",
            ],
        )
    ev = train_composed(raw, tmp_path / "run")["eval"]
    learned = ev["eval/heldout/policy/sum_min_rate_bps"]
    rand = ev["eval/heldout/random/sum_min_rate_bps"]
    assert learned > 3.0 * rand, (learned, rand)


def test_meeting_layouts_mark_the_retimed_heldout_layouts_and_split_the_ratios() -> None:
    import dataclasses

    from marl_irs.config import EnvConfig
    from marl_irs.evaluation.generalise import _by_timing, meeting_layouts
    from marl_irs.scenario import sample_scenarios

    base = EnvConfig(layout="random")
    mixed = base.replace(train=dataclasses.replace(base.train, random_schedule="mixed"))
    assert meeting_layouts(base, 20, 4242) is None
    meet = meeting_layouts(mixed, 20, 4242)
    sc = sample_scenarios(mixed, 20, torch.Generator().manual_seed(4242), torch.float64)
    mid_s = sc.trains.cum_len[:, :, -1].gather(1, sc.trains.track_of) / 2.0
    cross_m = (mid_s - sc.trains.s_m) * torch.sign(sc.trains.v_mps)
    spread_m = (cross_m.max(-1).values - cross_m.min(-1).values).tolist()
    assert 0 < sum(meet) < 20 and all(s <= 1200 + 1e-6 for s, m in zip(spread_m, meet) if m)
    split = _by_timing([1.0, 0.5, 0.7, 0.9], [True, False, True, False])
    assert split["heldout_meeting"]["mean"] == pytest.approx(0.85)
    assert split["heldout_other"]["mean"] == pytest.approx(0.7)
    assert _by_timing([1.0, 0.5], None) == {} and _by_timing([1.0, 0.5], [True, True]) == {}
