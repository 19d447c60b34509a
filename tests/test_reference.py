"""The reference planner: >= greedy (1-3 UAVs, paper and random layouts), = the strengthened
DP with one UAV, deterministic, its value = a rollout of its positions; the refinement's tube
DP against brute force and its constraints (speed C6, band C7, separation)."""

from __future__ import annotations

import itertools
import math

import pytest
import torch

from marl_irs.channel import ChannelParams
from marl_irs.config import EnvConfig, UAVConfig
from marl_irs.controllers import (
    GreedyController,
    ReferenceController,
    feasible_path,
    plan_oracle,
    plan_reference,
    plan_strong_dp,
    refine_path,
    replay_value,
    rollout,
)
from marl_irs.evaluation.reference_study import format_tables, reference_study
from marl_irs.sim import Simulator, slot_rates

SMALL = ChannelParams(nx=2, ny=2)
GRID = {"xy_step_m": 55.0, "z_step_m": 100.0}
REFINE = {"scales": (1 / 2, 1 / 8), "max_iters": 2}
KW = {"grid_kw": GRID, "refine_kw": REFINE, "polish": False}


def _sim(layout: str, n_uav: int, seed: int = 0, horizon: int = 5, **kw) -> Simulator:
    """A tiny case (2 x 2 elements per UAV, 3 trains) evaluated with ``exact`` for one UAV and
    ``fast`` for several (``exact``'s class stage costs ~15 ms an instance at 3 UAVs, and the
    greedy lookahead alone needs 27 U of them per slot)."""
    cfg = EnvConfig(
        layout=layout,
        n_uav=n_uav,
        n_train=3,
        channel=SMALL,
        horizon=horizon,
        assignment="exact" if n_uav == 1 else "fast",
        **kw,
    )
    sim = Simulator(cfg, 1, seed=seed)
    sim.reset(seed=seed)
    return sim


def _greedy(sim: Simulator) -> float:
    return float(rollout(sim, GreedyController(), reset=False).objective[0])


def _check_constraints(cfg: EnvConfig, pos: torch.Tensor, rtol: float = 1e-9) -> None:
    """Steps <= v_max dt (C6) and altitudes in the band (C7), to a relative ``rtol``."""
    step_m = cfg.uav.v_max_mps * cfg.dt_s
    steps = torch.linalg.vector_norm(pos[1:] - pos[:-1], dim=-1)
    assert float(steps.max()) <= step_m * (1 + rtol)
    assert float(pos[..., 2].min()) >= cfg.uav.l_min_m * (1 - rtol)
    assert float(pos[..., 2].max()) <= cfg.uav.l_max_m * (1 + rtol)


@pytest.mark.parametrize("n_uav", [1, 2, 3])
@pytest.mark.parametrize("layout,seed", [("paper", 0), ("random", 3), ("random", 11)])
def test_reference_at_least_greedy_and_equal_to_its_rollout(layout, seed, n_uav):
    sim = _sim(layout, n_uav, seed)
    plan = plan_reference(sim, 0, **KW)
    greedy = _greedy(sim)  # the greedy controller flown on the simulator itself
    sim.reset(seed=seed)
    assert plan.value >= greedy * (1 - 1e-6) and greedy > 0
    assert plan.candidates["greedy"] == pytest.approx(greedy, rel=1e-6)
    assert plan.value == max(plan.candidates.values())
    assert plan.candidates[plan.source] == plan.value
    # (greedy's positions are the float32 simulator's own: steps within its rounding)
    _check_constraints(sim.cfg, plan.positions, rtol=1e-6)
    # the reported value is what a rollout of the controller gives, slot by slot
    res = rollout(sim, ReferenceController(**KW), reset=False)
    assert float(res.objective[0]) == pytest.approx(plan.value, rel=1e-6)
    torch.testing.assert_close(res.min_rate_bps[:, 0], plan.min_rate, rtol=1e-6, atol=0)
    assert plan.positions.shape == (sim.horizon + 1, n_uav, 3)
    if n_uav > 1:  # best response from three starts, then one refinement of the best
        assert {"br:hover", "br:su", "br:greedy", "greedy"} <= set(plan.candidates)
        assert sum(k.endswith("+refine") for k in plan.candidates) == 1


@pytest.mark.parametrize("layout,seed", [("paper", 0), ("random", 3), ("random", 5)])
def test_one_uav_reference_is_the_strengthened_dp(layout, seed):
    """The strengthened DP (grid DP + refinement + polish) beats greedy here, so the reference
    is exactly it. On this coarse grid (55 m, 100 m) the DP alone is far below greedy (it
    cannot climb and move in one slot); the refinement lifts it above."""
    sim = _sim(layout, 1, seed, horizon=8)
    strong = plan_strong_dp(sim, 0, grid_kw=GRID)  # the default refinement
    ref = plan_reference(sim, 0, grid_kw=GRID)
    greedy = _greedy(sim)
    assert strong.value >= greedy
    assert ref.source == strong.source != "greedy"
    assert ref.value == strong.value
    assert torch.equal(ref.positions, strong.positions)
    assert set(strong.candidates) == {"dp", "dp+refine", "dp+refine+polish"}
    assert strong.candidates["dp+refine"] >= strong.candidates["dp"] * (1 - 1e-6)
    assert strong.value > strong.candidates["dp"] * 1.01


def test_reference_is_deterministic():
    plans = [plan_reference(_sim("random", 2, 7), 0, **KW) for _ in range(2)]
    assert torch.equal(plans[0].positions, plans[1].positions)
    assert plans[0].value == plans[1].value
    assert plans[0].candidates == plans[1].candidates


def test_tube_dp_matches_brute_force():
    """One tube DP (2 slots, 27 offsets per slot) equals the best of all 729 offset pairs
    that keep steps <= v_max dt and the band, each scored by slot_rates directly."""
    sim = _sim("random", 1, 4, horizon=2)
    cfg = sim.cfg
    step_m = cfg.uav.v_max_mps * cfg.dt_s
    start = sim.uav[0].double()
    path = torch.stack([start, start + torch.tensor([[30.0, 0.0, 0.0]]), start], 0)
    h = 0.5
    refined, hist = refine_path(
        sim, 0, path, method="exact", scales=(h,), half_width=1, max_iters=1
    )
    trains, tr = [], sim.trains
    for _ in range(2):
        tr = tr.advanced(cfg.dt_s)
        trains.append(sim.train_positions(tr.s_m)[0][0])
    offs = torch.tensor(list(itertools.product((-1, 0, 1), repeat=3)), dtype=torch.float64)

    def f(k: int, q: torch.Tensor) -> torch.Tensor:
        n = q.shape[0]
        r, _ = slot_rates(
            cfg,
            sim.bs[0].expand(n, 3),
            q[:, None].to(sim.dtype),
            trains[k].expand(n, -1, -1),
            method="exact",
        )
        return r.amin(-1).double()

    q1 = path[1, 0] + h * step_m * offs
    q2 = path[2, 0] + h * step_m * offs
    f1, f2 = f(0, q1), f(1, q2)
    best = -math.inf
    for i, j in itertools.product(range(27), range(27)):
        ok = float(torch.linalg.vector_norm(q1[i] - start[0])) <= step_m
        ok &= float(torch.linalg.vector_norm(q2[j] - q1[i])) <= step_m
        ok &= all(cfg.uav.l_min_m <= float(q[2]) <= cfg.uav.l_max_m for q in (q1[i], q2[j]))
        if ok:
            best = max(best, float(f1[i] + f2[j]))
    assert hist[0] == pytest.approx(float(f(0, path[1:2, 0])[0] + f(1, path[2:3, 0])[0]))
    assert hist[-1] == pytest.approx(best, rel=1e-9) and best > hist[0]
    got = float(f(0, refined[1:2, 0])[0] + f(1, refined[2:3, 0])[0])
    assert got == pytest.approx(best, rel=1e-9)


def test_refinement_keeps_speed_band_and_separation():
    """From a path hugging the band's top at full speed and two UAVs 25 m apart (separation
    20 m): every step <= v_max dt, altitudes in the band, no pair closer than 20 m, row 0
    unchanged, the objective never falls (history and replay)."""
    uav = UAVConfig(start_m=((500.0, 150.0, 345.0), (525.0, 150.0, 345.0)), separation="hard")
    sim = _sim("paper", 2, 0, horizon=6, uav=uav)
    cfg = sim.cfg
    step_m = cfg.uav.v_max_mps * cfg.dt_s
    k = torch.arange(cfg.horizon + 1, dtype=torch.float64)
    path = sim.uav[0].double().expand(cfg.horizon + 1, 2, 3).clone()
    path[:, :, 0] += step_m * k[:, None]  # full speed along x
    refined, hist = refine_path(sim, 0, path, scales=(1 / 2, 1 / 4, 1 / 16), max_iters=3)
    _check_constraints(cfg, refined)
    assert torch.equal(refined[0], path[0])
    d = torch.linalg.vector_norm(refined[:, 0] - refined[:, 1], dim=-1)
    assert float(d.min()) >= cfg.uav.min_separation_m
    assert all(b >= a for a, b in itertools.pairwise(hist)) and hist[-1] > hist[0]
    before, _ = replay_value(sim, 0, path)
    after, _ = replay_value(sim, 0, refined)
    assert after == pytest.approx(hist[-1], rel=1e-5) and after > before
    # feasible_path: a 2 v_max dt step is halved, an altitude above the band clamped
    bad = path.clone()
    bad[1, 0, 0] += step_m
    bad[2, 1, 2] = cfg.uav.l_max_m + 40.0
    fixed = feasible_path(cfg, bad)
    _check_constraints(cfg, fixed)
    assert float(torch.linalg.vector_norm(fixed[1, 0] - fixed[0, 0])) == pytest.approx(step_m)


def test_plan_oracle_init_m():
    """Best response from the greedy trajectory never ends below it (the DP of a UAV replaces
    its row only if it raises the objective); bad init_m is refused."""
    sim = _sim("random", 2, 2)
    gpos = rollout(sim, GreedyController(), reset=False).positions[:, 0].double()
    sim.reset(seed=2)
    plan = plan_oracle(sim, 0, grid_kw=GRID, method="exact", init_m=gpos, rounds=5)
    assert plan.history[0] <= plan.history[-1] == plan.value
    assert all(b >= a for a, b in itertools.pairwise(plan.history))
    with pytest.raises(ValueError, match="init_m has shape"):
        plan_oracle(sim, 0, grid_kw=GRID, init_m=gpos[:-1])
    with pytest.raises(ValueError, match="altitude_m"):
        plan_oracle(sim, 0, grid_kw=GRID, init_m=gpos, altitude_m=100.0)
    with pytest.raises(ValueError, match="starts"):
        plan_reference(sim, 0, starts=("nowhere",))


def test_reference_study_rows_and_tables():
    rows = reference_study(
        1,
        5,
        grid_kw=GRID,
        fine_grids={"fine": {"xy_step_m": 27.5}},
        channel=SMALL,
        n_train=3,
        horizon=4,
    )
    assert [r["layout"] for r in rows] == ["paper", "random:5"]
    for r in rows:
        g = r["values"]["greedy"]
        assert r["ratio"]["dp"] == pytest.approx(r["values"]["dp"] / g)
        assert r["reference"] == max(
            r["values"][k] for k in r["values"] if not k.startswith("fine ")
        )
        assert {"fine dp", "fine dp+refine"} <= set(r["values"]) and r["seconds"]["dp"] >= 0
    text = format_tables(rows)
    assert "| random:5 |" in text and "fine dp / greedy" in text
    # rows with different candidates: one column per name, "-" where a row has none
    two = [
        {"values": {"greedy": 2.0, "a": 3.0}, "seconds": {"greedy": 1.0, "a": 2.0}},
        {"values": {"greedy": 4.0, "b": 2.0}, "seconds": {"greedy": 1.0, "b": 2.0}},
    ]
    for r, name in zip(two, ("x", "y")):
        best = max(r["values"], key=r["values"].get)
        r.update(layout=name, ratio={k: v / r["values"]["greedy"] for k, v in r["values"].items()})
        r.update(reference=r["values"][best], source=best)
    lines = format_tables(two).splitlines()
    assert lines[0].startswith("| layout | greedy Σ R̄ [bit/s] | a / greedy | b / greedy |")
    assert lines[2] == "| x | 2 | 1.5000 | - | 1.5000 (a) |"
    assert lines[3] == "| y | 4 | - | 0.5000 | 1.0000 (greedy) |"
    with pytest.raises(ValueError, match="n_layouts"):
        reference_study(-1)


def test_reference_script_plans_greedy_with_another_assignment(tmp_path, greedy_methods):
    """``eval/reference.py --greedy-method fast``: greedy's lookahead plans with ``fast``
    (every lookahead call), its candidate is still scored with ``--assignment``."""
    import importlib.util
    import json
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "eval" / "reference.py"
    spec = importlib.util.spec_from_file_location("reference_script", path)
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    out = tmp_path / "rows.json"
    args = "--layouts 1 --no-paper --uavs 2 --trains 3 --horizon 3 --elements 2 --rel-gap 1e-3"
    script.main([*args.split(), "--greedy-method", "fast", "--no-polish", "--out", str(out)])
    rows = json.loads(out.read_text())
    assert greedy_methods and set(greedy_methods) == {"fast"}
    assert rows[0]["n_uav"] == 2 and rows[0]["reference"] >= rows[0]["values"]["greedy"]
