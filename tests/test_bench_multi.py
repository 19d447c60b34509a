"""The several-UAV benchmark paths (issue 13) on tiny budgets: ``eval/bench_assignment.py
--multi`` (eval/bench_assignment_multi.py), ``eval/bench_env.py --uavs-matrix``
(eval/bench_env_cases.py) and ``eval/fast_gap_uavs.py``: the rows and columns they promise,
and values that hold by construction (brute-force optimum, valid bounds, positive times)."""

from __future__ import annotations

import csv
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

EVAL = Path(__file__).resolve().parents[1] / "eval"
sys.path.insert(0, str(EVAL))

import bench_assignment_multi as BM  # noqa: E402
from bench_assignment_common import multi_weights  # noqa: E402

from tests.brute_force import eq9_optimum  # noqa: E402

REL_GAP = 1e-3


def test_multi_weights_shape_and_independent_uavs():
    """[U * nx^2, M] float64, elements UAV by UAV: within one UAV the rows are nearly equal,
    across UAVs (independent positions) they differ; the same seed gives the same instance."""
    w = multi_weights(3, 2, 4, seed=5)
    assert w.shape == (12, 4) and w.dtype == np.float64 and (w > 0).all()
    assert np.array_equal(w, multi_weights(3, 2, 4, seed=5))
    blocks = w.reshape(3, 4, 4)  # [UAV, element, train]
    within = np.abs(blocks - blocks[:, :1]).max() / w.max()
    across = np.abs(blocks[0, 0] - blocks[1, 0]).max() / w.max()
    assert within < 1e-2 < across
    with pytest.raises(ValueError, match="nx"):
        multi_weights(2, 0, 4, 0)


def test_multi_instance_against_brute_force():
    """2 UAVs x 4 elements x 3 trains: exact (rel_gap 0) is the brute-force optimum and
    certified; fast and plain CP-SAT are at most it; ratios to the best exact in (0, 1]."""
    case = BM.MultiCase(2, 2, 3, (0.0, REL_GAP))
    rows = BM.run_instance(case, seed=1, cpsat_limit_s=5.0, repeats=1)
    opt = eq9_optimum(multi_weights(2, 2, 3, 1))
    by = {(r["method"], r["rel_gap"]): r for r in rows if r["method"] != "fast"}
    fast = next(r for r in rows if r["method"] == "fast")
    assert [r["method"] for r in rows] == ["exact", "exact", "fast", "cpsat_plain"]
    e0 = by[("exact", 0.0)]
    assert e0["certified"] and e0["status"] == "optimal"
    assert e0["objective"] == pytest.approx(opt, rel=1e-12)
    assert e0["objective"] <= e0["bound"] * (1 + 1e-9)
    assert by[("exact", REL_GAP)]["objective"] >= opt * (1 - REL_GAP)
    cp = by[("cpsat_plain", 0.0)]
    assert cp["certified"] and cp["status"] == "optimal"  # 24 booleans: CP-SAT finishes
    assert cp["objective"] <= opt * (1 + 1e-12) and cp["objective"] >= opt * (1 - 1e-6)
    assert 0 < fast["over_best_exact"] <= 1 + 1e-9 and fast["objective"] <= opt * (1 + 1e-12)
    assert fast["certified"] is None  # a heuristic is never counted as certified
    for r in rows:
        assert r["time_s"] > 0 and r["n"] == 8 and r["m"] == 3 and r["case"] == "2 x 4 x 3"
    assert math.isfinite(e0["speedup_vs_cpsat"]) and e0["speedup_vs_cpsat"] > 0


@pytest.mark.parametrize("seed", [2, 11])
def test_subclass_starts_certify_large_spread_irss(seed, monkeypatch):
    """Instances 2 and 11 of the benchmark's 4 x 1,024 x 8 row (4 UAVs of 32 x 32 elements,
    8 trains): the realisation of the class counts stops 1.1-1.3e-3 below the element LP
    bound; the starts from sub-class counts (``exact.SUBCLASS_START_DEPTHS``) certify 1e-3.
    Without them (and without the count search, which since issue 13's count search certifies
    instance 11 on its own, at 9.98e-4) the same call is not certified (what the benchmark
    measured before); on instance 11 the count relaxation (run at any ``N`` since 3f63055)
    certifies it after the class stage as well, so it is switched off there too."""
    import warnings

    from marl_irs import assignment as A
    from marl_irs.assignment import exact as E

    w = multi_weights(4, 32, 8, seed)
    a = A.solve(w, "exact", rel_gap=REL_GAP)
    assert float(a.gap) <= REL_GAP and a.status == "gap", (a.gap, a.status)
    assert float(A.objective_of(w, a.train_of)) == pytest.approx(float(a.objective), rel=1e-12)
    monkeypatch.setattr(E, "SUBCLASS_START_DEPTHS", ())
    if seed == 11:
        c = A.solve(w, "exact", rel_gap=REL_GAP)
        assert float(c.gap) <= REL_GAP and c.info["class_status"] == "search"

        def no_search(ci, di, sizes, k0, kicks, seed):  # the start's counts, unchanged
            return k0, int((ci + di * k0).sum(0).min())

        monkeypatch.setattr(E, "class_count_search", no_search)
    if seed == 11:  # the count relaxation and its realisation certify it on their own
        p = A.solve(w, "exact", rel_gap=REL_GAP, work_limit=2.0)
        assert float(p.gap) <= REL_GAP and p.info["stage"] == "prefix", (p.gap, p.info)
    monkeypatch.setattr(E, "prefix_stage", lambda w, starts, t, lb, ub, lim, info: (t, lb, ub))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", A.AssignmentNotProvenWarning)
        b = A.solve(w, "exact", rel_gap=REL_GAP)
    assert float(b.gap) > REL_GAP and float(b.objective) < float(a.objective)
    assert float(b.bound) == pytest.approx(float(a.bound), rel=1e-9)  # the same bound


def test_bench_assignment_multi_cli(tmp_path, monkeypatch, capsys):
    """``bench_assignment.py --multi --quick`` (cases and budget shrunk): the markdown's rows
    and the two CSVs' columns; fast / exact within the certified gap of exact."""
    import bench_assignment

    cases = (BM.MultiCase(1, 3, 2, (0.0, REL_GAP)), BM.MultiCase(2, 2, 2))
    monkeypatch.setattr(BM, "CASES", cases)
    monkeypatch.setattr(BM, "QUICK_BUDGET", (2, 0.5))
    argv = ["bench_assignment.py", "--multi", "--quick", "--out", str(tmp_path)]
    monkeypatch.setattr(sys, "argv", argv)
    threads = torch.get_num_threads()
    try:
        bench_assignment.main()
    finally:
        torch.set_num_threads(threads)
    md = capsys.readouterr().out
    table = [ln for ln in md.splitlines() if ln.startswith("| 1 x 9") or ln.startswith("| 2 x 4")]
    # 1 x 9 x 2: exact at 0 and 1e-3, fast, CP-SAT; 2 x 4 x 2: exact at 1e-3, fast, CP-SAT
    assert len(table) == 7 and "cpsat_plain (0.5 s cap)" in md
    with (tmp_path / "assignment_multi_quick.csv").open() as f:
        summary = list(csv.DictReader(f))
    with (tmp_path / "assignment_multi_instances_quick.csv").open() as f:
        inst = list(csv.DictReader(f))
    assert [(s["case"], s["method"], s["rel_gap"]) for s in summary] == [
        ("1 x 9 x 2", "exact", "0"),
        ("1 x 9 x 2", "exact", "0.001"),
        ("1 x 9 x 2", "fast", "nan"),
        ("1 x 9 x 2", "cpsat_plain", "0"),
        ("2 x 4 x 2", "exact", "0.001"),
        ("2 x 4 x 2", "fast", "nan"),
        ("2 x 4 x 2", "cpsat_plain", "0"),
    ]
    for s in summary:
        assert int(s["instances"]) == 2
        assert 0 < float(s["median_ms"]) <= float(s["max_ms"])
        if s["method"] == "exact":
            assert int(s["certified"]) == 2  # 9 and 8 elements: certified at once
    assert len(inst) == 2 * 7
    for r in inst:
        assert float(r["time_s"]) > 0 and r["status"]
        if r["method"] == "fast":
            assert 0 < float(r["over_best_exact"]) <= 1 / (1 - REL_GAP) + 1e-9
        if r["method"] == "fast" and r["case"] == "1 x 9 x 2":  # best exact is proven optimal
            assert float(r["over_best_exact"]) <= 1 + 1e-9


def test_bench_env_uavs_matrix_cli(tmp_path, monkeypatch, capsys):
    """``bench_env.py --uavs-matrix --quick`` (two small cases): one batched row (B = 256) and
    one ParallelEnv row per (UAVs, trains), positive rates, the JSON's rows."""
    import bench_env
    import bench_env_cases

    monkeypatch.setattr(bench_env_cases, "UAV_MATRIX", ((1, 2), (2, 3)))
    out = tmp_path / "env.json"
    argv = ["bench_env.py", "--uavs-matrix", "--quick", "--min-s", "0.05", "--json", str(out)]
    monkeypatch.setattr(sys, "argv", argv)
    threads = torch.get_num_threads()
    bench_env.main()
    assert torch.get_num_threads() == threads  # the matrix's one thread is not left behind
    printed = capsys.readouterr().out.splitlines()
    assert len([ln for ln in printed if ln.startswith(("| 1 x 2 |", "| 2 x 3 |"))]) == 4
    data = json.loads(out.read_text())
    assert data["rows"] == [] and data["breakdown"] == []
    got = [(r["U"], r["M"], r["B"], r["front_end"]) for r in data["uav_matrix"]]
    assert got == [
        (1, 2, 256, "IRSUAVBatchedEnv"),
        (1, 2, 1, "IRSUAVParallelEnv (raw loop)"),
        (2, 3, 256, "IRSUAVBatchedEnv"),
        (2, 3, 1, "IRSUAVParallelEnv (raw loop)"),
    ]
    for r in data["uav_matrix"]:
        assert r["assignment"] == "fast" and not r["far_field"] and r["steps_timed"] >= 1
        assert r["env_steps_per_s"] > 0 and r["best_env_steps_per_s"] >= r["env_steps_per_s"]
        assert r["env_steps_per_s"] == pytest.approx(r["B"] * 1e3 / r["ms_per_step"])
    table = bench_env_cases.uav_matrix_table(data["uav_matrix"])
    assert len(table.splitlines()) == 2 + 4
    with pytest.raises(ValueError, match="cases"):
        bench_env_cases.uav_matrix(((0, 4),), (8,), 0.01)


def test_fast_gap_uavs_rows():
    """fast / exact on 2 random-action states of 2 UAVs x 9 elements x 3 trains: exact
    certifies (rel_gap 1e-3, no time limit), so each ratio is in (0, 1 / (1 - 1e-3)]; the
    markdown row has the header's columns."""
    import fast_gap_uavs as F

    recs = F.fast_over_exact(2, 3, slots=1, batch=4, every=2, channel={"nx": 3, "ny": 3})
    assert len(recs) == 2
    for r in recs:
        assert r["certified"] and r["status"] in ("optimal", "gap") and r["exact_s"] > 0
        assert 0 < r["ratio"] <= 1 / (1 - F.REL_GAP) + 1e-9
    row = F.table_row(2, 3, recs)
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert len(cells) == F.HEADER.splitlines()[0].count("|") - 1
    assert cells[:3] == ["2", "3", "2"] and cells[5] == "2/2"
    assert cells[3] == f"{np.median([r['ratio'] for r in recs]):.4f}"
    assert cells[4] == f"{min(r['ratio'] for r in recs):.4f}"
    with pytest.raises(ValueError, match="every"):
        F.fast_over_exact(2, every=0)


def test_class_primal_probe_on_a_small_instance(tmp_path):
    """``eval/class_primal_probe.py`` (why 8 x 100 x 16 is slow) on 3 UAVs x 16 elements x 6
    trains, instance 0, whose class stage reaches CP-SAT: the model's optimum is at least what
    ``exact``'s own CP-SAT call found (to the optimum solve's gap), the proven bound hinted with
    the optimal counts is at least that optimum, and neither the realised optimal counts nor
    ``exact``'s assignment exceed it (the class model is a relaxation of eq. 9); the solver
    is left unwrapped afterwards; the CLI writes the same row to its CSV."""
    import class_primal_probe as CP

    import marl_irs.assignment.exact as exact_mod

    inner = exact_mod.class_bound_cpsat
    r = CP.probe(3, 4, 6, 0, REL_GAP)
    assert exact_mod.class_bound_cpsat is inner
    assert r is not None and r["own_solutions"] >= 1
    assert r["own_status"] == r["opt_status"] == r["hinted_status"] == "OPTIMAL"
    assert r["class_opt_rel"] >= r["own_objective_rel"] - CP.OPT_GAP * (1 + r["class_opt_rel"])
    # this instance: the warm start lay > 1e-2 below the model's optimum (before the count
    # search); the count search's counts, realised, reach it
    assert r["class_opt_rel"] < 1e-5
    assert r["hinted_bound_rel"] >= r["class_opt_rel"] - 1e-12
    assert r["opt_realised_rel"] <= r["class_opt_rel"] + 1e-9
    assert r["exact_objective_rel"] <= r["hinted_bound_rel"] + 1e-9
    assert r["exact_s"] > 0 and r["own_s"] > 0 and r["hinted_s"] > 0
    assert CP.probe(1, 3, 4, 0, REL_GAP) is None  # one UAV: one class, no class stage
    out = tmp_path / "probe.csv"
    CP.main(["--uavs", "3", "--nx", "4", "--trains", "6", "--instances", "1", "--out", str(out)])
    (row,) = list(csv.DictReader(out.open()))
    assert float(row["class_opt_rel"]) == pytest.approx(r["class_opt_rel"], rel=1e-12)
