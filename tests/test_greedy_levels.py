"""The greedy lookahead's move set (``levels``) and its study (eval/greedy_levels.py)."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import pytest
import torch

from marl_irs.config import EnvConfig
from marl_irs.controllers import GreedyController
from marl_irs.geometry import move_uavs
from marl_irs.sim import Simulator, greedy_directions, greedy_moves
from marl_irs.sim.slot import slot_rates

ROOT = Path(__file__).resolve().parents[1]


def test_move_sets_are_the_27_directions_and_their_refinements() -> None:
    old = [(0, 0, 0)] + [v for v in itertools.product((-1, 0, 1), repeat=3) if v != (0, 0, 0)]
    assert torch.equal(greedy_directions(torch.float64, "cpu"), torch.tensor(old).double())
    five = greedy_directions(torch.float64, "cpu", 5)
    assert five.shape == (125, 3) and torch.equal(five[0], torch.zeros(3, dtype=torch.float64))
    assert torch.unique(five, dim=0).shape[0] == 125
    assert set(five.unique().tolist()) == {-1.0, -0.5, 0.0, 0.5, 1.0}
    for bad in (1, 4, 3.0, True, "5"):
        with pytest.raises(ValueError, match="levels"):
            greedy_directions(torch.float64, "cpu", bad)
    with pytest.raises(ValueError, match="levels"):
        GreedyController(levels=6)


def test_a_finer_move_set_never_lowers_one_uavs_next_slot_score() -> None:
    """One UAV: the 5-level set holds the 27 moves, so its chosen move's next-slot R̄ is at
    least the 27's, computed by hand from the slot rates of both chosen positions; at the
    random layouts here it is strictly higher somewhere."""
    cfg = EnvConfig(layout="random", n_uav=1, n_train=3, horizon=6)
    sim = Simulator(cfg, 8, seed=3)
    sim.reset(seed=3)
    tpos_m, _ = sim.train_positions(sim.trains.advanced(cfg.dt_s).s_m)
    scores = {}
    for lv in (3, 5):
        move, rates = greedy_moves(cfg, sim.bs, sim.uav, tpos_m, sim.scale_bps, "fast", lv)
        assert move.shape == (8, 1, 3) and bool(((move >= -1) & (move <= 1)).all())
        # the returned rates are those of the chosen move's slot
        new_m, _, _ = move_uavs(
            sim.uav, move, cfg.uav.v_max_mps, cfg.dt_s, cfg.uav.l_min_m, cfg.uav.l_max_m
        )
        again = slot_rates(cfg, sim.bs, new_m, tpos_m, method="fast", seed=0)[0]
        assert torch.allclose(again, rates)
        scores[lv] = rates.amin(-1)
    # no band penalty is met from the start positions (inside the band), so R̄ decides
    assert bool((scores[5] >= scores[3] * (1 - 1e-9)).all())
    assert bool((scores[5] > scores[3] * (1 + 1e-6)).any())


def test_greedy_levels_script_reports_each_move_set(tmp_path: Path) -> None:
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "greedy_levels", ROOT / "eval" / "greedy_levels.py"
    )
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    study = script.main(
        [
            "--uavs",
            "1",
            "--trains",
            "2",
            "--levels",
            "3",
            "5",
            "--layouts",
            "2",
            "--out",
            str(tmp_path),
        ]
    )
    held = study["sets"]["heldout"]
    assert set(held) == {3, 5} and len(held[5]["values"]) == 2
    table = (tmp_path / "greedy_levels.md").read_text()
    assert "| heldout | 5 (125) |" in table and "| paper | 3 (27) | 1.0000 |" in table
    assert json.loads((tmp_path / "greedy_levels.json").read_text())["size"] == [1, 2]
    # the reference of a generalise result at this size: each layout's fraction of it
    ref = {k: [2.0 * v for v in held[3]["values"]] for k in ("heldout",)}
    ref["paper"] = [2.0 * study["sets"]["paper"][3]["values"][0]]
    rows = [{"eval_size": [1, 2], "layouts": {k: {"reference": v} for k, v in ref.items()}}]
    (tmp_path / "g.json").write_text(json.dumps({"rows": rows}))
    again = script.main(
        ["--uavs", "1", "--trains", "2", "--levels", "3", "--layouts", "2"]
        + ["--reference", str(tmp_path / "g.json")]
    )
    from marl_irs.evaluation.greedy_levels import format_levels

    assert "| heldout | 3 (27) | 1.0000 [1.000, 1.000] | 2/2 | 50.0 |" in format_levels(again)
    with pytest.raises(ValueError, match="no generalise row"):
        rows[0]["eval_size"] = [2, 4]
        (tmp_path / "g.json").write_text(json.dumps({"rows": rows}))
        script.main(
            ["--uavs", "1", "--trains", "2", "--levels", "3", "--layouts", "2"]
            + ["--reference", str(tmp_path / "g.json")]
        )
