"""Deterministic evaluation (issue 13, deliverable 3): no wall-clock limit by default in the
training's evaluation and the scaling study, the exact solver's work budget in the configs, and
the count of slot assignments that ``exact`` left uncertified."""

from __future__ import annotations

import dataclasses
import math
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

import marl_irs.assignment as A
import marl_irs.sim.slot as slot
from marl_irs.config import ConfigError, EnvConfig, env_config_from_dict
from marl_irs.controllers import StaticController, rollout
from marl_irs.evaluation.scaling import exact_limits_of
from marl_irs.evaluation.timing import exact_limits, instance_slots
from marl_irs.sim import Simulator
from marl_irs.training.config import EvalConfig, TrainConfig, train_config_from_dict
from marl_irs.training.evaluation import (
    Evaluator,
    eval_config,
    rollout_counted,
    uncertified_count,
)
from marl_irs.training.launch import CONFIG_DIR

ROOT = Path(__file__).resolve().parents[1]
EVAL_CONFIGS = ROOT / "eval" / "configs"
RANGE = r"is out of range: must be > 0 and <= 1e\+06"
BAD = [
    (0.0, RANGE),
    (-1.0, RANGE),
    (2e6, RANGE),
    (math.nan, "must be finite"),
    (math.inf, "must be finite"),
    (True, r"must be a real number > 0 and <= 1e\+06 \(got bool\)"),
    ("5", r"must be a real number > 0 and <= 1e\+06 \(got str\)"),
]


def tiny_env(**changes) -> EnvConfig:
    """1 UAV of 3 x 3 elements, 4 trains, 4 slots: an episode costs milliseconds."""
    base = EnvConfig()
    ch = dataclasses.replace(base.channel, nx=3, ny=3)
    return base.replace(channel=ch, horizon=4, **changes)


# ----------------------------------------------------------------------------------------
# EnvConfig: assignment_work_limit beside assignment_time_limit_s
# ----------------------------------------------------------------------------------------
def test_env_assignment_limits_default_to_none_and_store_plain_floats() -> None:
    c = EnvConfig()
    assert c.assignment_time_limit_s is None and c.assignment_work_limit is None
    d = EnvConfig(assignment_work_limit=np.float32(2.5), assignment_time_limit_s=np.int64(3))
    assert type(d.assignment_work_limit) is float and d.assignment_work_limit == 2.5
    assert type(d.assignment_time_limit_s) is int and d.assignment_time_limit_s == 3
    assert EnvConfig(assignment_work_limit=1e6).assignment_work_limit == 1e6  # the upper end
    yaml = OmegaConf.load(ROOT / "configs" / "env" / "paper.yaml")
    assert yaml.assignment_work_limit is None and yaml.assignment_time_limit_s is None


@pytest.mark.parametrize("name", ["assignment_work_limit", "assignment_time_limit_s"])
@pytest.mark.parametrize(("value", "pattern"), BAD)
def test_env_assignment_limits_reject_bad_values(name: str, value, pattern: str) -> None:
    with pytest.raises(ConfigError, match=rf"^env\.{name} = .*{pattern}") as direct:
        EnvConfig(**{name: value})
    with pytest.raises(ConfigError, match=rf"^env\.{name} = ") as yaml:
        env_config_from_dict({name: value})
    assert str(direct.value) == str(yaml.value)  # one message, whichever way it comes in


# ----------------------------------------------------------------------------------------
# the training's evaluation: no wall-clock limit by default, a work_limit option
# ----------------------------------------------------------------------------------------
def test_default_training_evaluation_sets_no_wall_clock_limit() -> None:
    assert EvalConfig().time_limit_s is None and EvalConfig().work_limit is None
    with initialize_config_dir(str(CONFIG_DIR), version_base="1.3"):
        node = compose("sac")
    assert node.eval.time_limit_s is None and node.eval.work_limit is None
    cfg = train_config_from_dict(node)
    assert cfg.eval == EvalConfig()
    for layout in ("paper", "random"):
        ecfg = eval_config(cfg.env, cfg.eval, layout)
        assert ecfg.assignment == "exact" and ecfg.assignment_rel_gap == 1e-3
        assert ecfg.assignment_time_limit_s is None and ecfg.assignment_work_limit is None


def test_eval_work_limit_and_time_limit_reach_the_eval_env() -> None:
    ev = TrainConfig(eval=EvalConfig(work_limit=np.float64(7.5), time_limit_s=3)).eval
    assert type(ev.work_limit) is float
    ecfg = eval_config(EnvConfig(), ev, "paper")
    assert (ecfg.assignment_work_limit, ecfg.assignment_time_limit_s) == (7.5, 3)


@pytest.mark.parametrize("name", ["work_limit", "time_limit_s"])
@pytest.mark.parametrize(("value", "pattern"), BAD)
def test_eval_limits_reject_bad_values(name: str, value, pattern: str) -> None:
    with pytest.raises(ConfigError, match=rf"^eval\.{name} = .*{pattern}"):
        train_config_from_dict({"eval": {name: value}})


def test_fingerprint_counts_a_set_work_limit_and_ignores_the_default() -> None:
    base = TrainConfig()
    assert "assignment_work_limit" in base.env.to_dict()  # the dict has it; the hash leaves it out
    capped = TrainConfig(env=EnvConfig(assignment_work_limit=5.0))
    assert capped.fingerprint() != base.fingerprint()
    assert TrainConfig(env=EnvConfig(assignment_work_limit=None)).fingerprint() == (
        base.fingerprint()
    )


# ----------------------------------------------------------------------------------------
# the scaling study: no wall-clock limit by default
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("overrides", [[], ["preset=small"]])
def test_scaling_config_has_no_wall_clock_limit_by_default(overrides: list[str]) -> None:
    with initialize_config_dir(str(EVAL_CONFIGS), version_base="1.3"):
        node = compose("scaling", overrides=overrides)
    ev = OmegaConf.to_container(node.eval)
    assert ev["exact_time_limit_s"] is None and ev["exact_work_limit"] is None
    limits = exact_limits_of(ev)
    assert limits == {"assignment_time_limit_s": None, "assignment_work_limit": None}
    EnvConfig().replace(**limits)  # the fields exist and accept the values


def test_scaling_limits_are_read_and_checked() -> None:
    assert exact_limits_of({"exact_work_limit": 4, "exact_time_limit_s": 0.5}) == {
        "assignment_time_limit_s": 0.5,
        "assignment_work_limit": 4,
    }
    assert exact_limits_of({}) == {"assignment_time_limit_s": None, "assignment_work_limit": None}
    for key in ("exact_work_limit", "exact_time_limit_s"):
        for value, pattern in BAD:
            with pytest.raises(ConfigError, match=rf"^eval\.{key} = .*{pattern}"):
                exact_limits_of({key: value})


def test_solver_keywords_pass_work_limit_only_when_set() -> None:
    assert exact_limits(None, None) == {"time_limit_s": None}
    assert exact_limits(None, 2.0) == {"time_limit_s": None, "work_limit": 2.0}
    assert exact_limits(0.5, None) == {"time_limit_s": 0.5}


def test_instance_slots_spread_over_the_episode() -> None:
    assert instance_slots(40, 5) == [4, 12, 20, 28, 36]  # 40 (i + 0.5) / 5
    assert instance_slots(40, 1) == [20]
    assert instance_slots(2, 5) == [1, 2]  # 0.2, 0.6, 1, 1.4, 1.8 -> max(1, round) -> {1, 2}


# ----------------------------------------------------------------------------------------
# uncertified slot assignments
# ----------------------------------------------------------------------------------------
def _caught(*items: tuple[type[Warning], str]) -> list[warnings.WarningMessage]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for category, text in items:
            warnings.warn(text, category, stacklevel=1)
    return caught


def test_uncertified_count_reads_the_instances_of_each_warning() -> None:
    caught = _caught(
        (A.AssignmentTimeLimitWarning, "time limit 0.2 s reached on 3 of 4 instance(s) before"),
        (A.AssignmentNotProvenWarning, "rel_gap=0.001 not proven on 2 of 64 instance(s) (too"),
        (A.AssignmentNotProvenWarning, "not proven"),  # no count: one instance at least
        (UserWarning, "on 9 of 9 instance(s)"),  # not the solver's: ignored
    )
    assert uncertified_count(caught) == 3 + 2 + 1
    w = A.AssignmentNotProvenWarning("work limit reached on 1 of 8 instance(s)")
    w.n_uncertified = 5  # a structured count wins over the text
    structured = warnings.WarningMessage(w, A.AssignmentNotProvenWarning, __file__, 1)
    assert uncertified_count([structured]) == 5
    assert uncertified_count([]) == 0


def test_uncertified_count_matches_the_solvers_own_warning() -> None:
    # the instance tests/test_assignment.py stops with a time limit, three times in one batch
    w = np.random.default_rng(5).random((3, 150, 5))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        a = A.solve(w, time_limit_s=0.02)
    assert uncertified_count(caught) == int((~np.asarray(a.optimal)).sum())


def _warning_solve(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """Make every exact solve of the simulator warn that all its instances are uncertified
    (as the solver does when its budget runs out); returns the batch sizes it saw."""
    real, seen = slot.solve, []

    def solve(w, method="exact", **kw):
        a = real(w, method, **kw)
        if method == "exact":
            b = w.shape[0] if w.dim() == 3 else 1
            seen.append(b)
            warnings.warn(
                f"assignment.solve(method='exact'): rel_gap not proven on {b} of {b} instance(s)",
                A.AssignmentNotProvenWarning,
                stacklevel=2,
            )
        return a

    monkeypatch.setattr(slot, "solve", solve)
    return seen


def test_rollout_counted_counts_every_uncertified_slot(monkeypatch: pytest.MonkeyPatch) -> None:
    cfg = tiny_env(assignment="exact", assignment_rel_gap=1e-3)
    ref = rollout(Simulator(cfg, 2, seed=1), StaticController(), seed=1)
    r, n = rollout_counted(Simulator(cfg, 2, seed=1), StaticController(), 1)
    assert n == 0  # 1 UAV: exact certifies every slot
    torch.testing.assert_close(r.min_rate_bps, ref.min_rate_bps, rtol=0, atol=0)
    seen = _warning_solve(monkeypatch)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", A.AssignmentNotProvenWarning)
        sim = Simulator(cfg, 2, seed=1)  # its first slot, before the episode
    seen.clear()
    with warnings.catch_warnings():
        warnings.simplefilter("error", A.AssignmentNotProvenWarning)  # none may leak out
        r2, n2 = rollout_counted(sim, StaticController(), 1)
    # 2 environments x 4 slots, and the reset's slot where the reset computes one
    assert n2 == sum(seen) and 2 * cfg.horizon <= n2 <= 2 * (cfg.horizon + 1)
    torch.testing.assert_close(r2.min_rate_bps, ref.min_rate_bps, rtol=0, atol=0)


def test_evaluator_reports_uncertified_slots_per_set_and_controller(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    ev = {"random_scenarios": 2, "oracle": False, "figure": False}
    cfg = TrainConfig(env=tiny_env(), eval=EvalConfig(**ev))
    clean = Evaluator(cfg)
    m0 = clean._summarise("static", clean.baselines["static"])
    assert m0["eval/paper/static/uncertified_slots"] == 0.0
    assert m0["eval/heldout/static/uncertified_slots"] == 0.0
    _warning_solve(monkeypatch)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", A.AssignmentNotProvenWarning)  # the sims' first slots
        flagged = Evaluator(cfg)
    assert set(flagged.uncertified) == {"static", "random"}
    k = cfg.env.horizon
    for name in ("static", "random"):
        m = flagged._summarise(name, flagged.baselines[name])
        # one slot assignment per environment and slot (and the reset's, where computed)
        assert k <= m[f"eval/paper/{name}/uncertified_slots"] <= k + 1
        assert 2 * k <= m[f"eval/heldout/{name}/uncertified_slots"] <= 2 * (k + 1)
        # the rates do not change: only the count does
        for key, value in clean._summarise(name, clean.baselines[name]).items():
            if not key.endswith("uncertified_slots"):
                assert m[key] == value, key
