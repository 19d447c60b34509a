"""eval/sweep_report.py on a synthetic sweep: groups, intervals over seeds, curves, marl-eval."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from marl_irs.evaluation.sweep import DEFAULT_METRIC, find_runs, group_runs, sweep_report

ROOT = Path(__file__).resolve().parents[1]


def _run(root: Path, job: int, n_uav: int, seed: int, final: float | None, curve=None) -> None:
    d = root / str(job)
    d.mkdir(parents=True)
    cfg = {"env": {"n_uav": n_uav, "n_train": 4}, "seed": seed, "logger": {"backend": "csv"}}
    (d / "config.json").write_text(json.dumps(cfg))
    if final is not None:
        summary = {"finished": True, "eval": {DEFAULT_METRIC: final}}
        (d / "summary.json").write_text(json.dumps(summary))
    if curve is not None:
        sc = d / "logs" / "exp" / "scalars" / Path(DEFAULT_METRIC).parent
        sc.mkdir(parents=True)
        rows = "".join(f"{s},{v}\n" for s, v in curve)
        (sc / f"{Path(DEFAULT_METRIC).name}.csv").write_text(rows)


@pytest.fixture
def sweep(tmp_path: Path) -> Path:
    root = tmp_path / "multirun"
    _run(root, 0, 1, 0, 10.0, [(100, 1.0), (200, 4.0)])
    _run(root, 1, 1, 1, 12.0, [(100, 3.0), (200, 6.0)])
    _run(root, 2, 1, 2, 14.0, [(100, 2.0), (200, 5.0)])
    _run(root, 3, 2, 0, 30.0)
    _run(root, 4, 2, 1, None)  # unfinished
    return root


def test_groups_are_the_config_without_the_seed(sweep: Path) -> None:
    groups = group_runs(find_runs(sweep))
    assert list(groups) == ["env.n_uav=1", "env.n_uav=2"]
    assert [r.seed for r in groups["env.n_uav=1"]] == [0, 1, 2]
    assert len(groups["env.n_uav=2"]) == 2


def test_report_means_intervals_curves_and_marl_eval(sweep: Path) -> None:
    res = sweep_report(sweep)
    one, two = res["rows"]
    # mean 12, sample std 2, t(0.975, 2) = 4.3027: half-width 4.3027 * 2 / sqrt(3)
    assert one["ci"].mean == pytest.approx(12.0)
    assert one["ci"].hi - one["ci"].mean == pytest.approx(4.302653 * 2 / math.sqrt(3), rel=1e-4)
    assert (two["finished"], two["runs"], two["values"]) == (1, 2, [30.0])
    md = (sweep / "sweep.md").read_text()
    assert "| env.n_uav=1 | 3 / 3 |" in md and "0: 10.00, 1: 12.00, 2: 14.00" in md
    assert (sweep / "sweep_curves.png").stat().st_size > 0
    data = json.loads((sweep / "marl_eval.json").read_text())["irs_uav"]
    runs = data["env.n_uav=1"]["sac"]
    assert runs["run_1"]["step_1"] == {"step_count": 200, DEFAULT_METRIC: [6.0]}
    assert runs["run_2"]["absolute_metrics"] == {DEFAULT_METRIC: [14.0]}
    assert data["env.n_uav=2"]["sac"]["run_0"]["step_0"]["step_count"] == 0  # no curve logged


def test_curve_band_is_the_mean_over_seeds(sweep: Path) -> None:
    from marl_irs.evaluation.logs import read_scalar
    from marl_irs.evaluation.sweep import curve_band

    curves = [read_scalar(sweep / str(j), DEFAULT_METRIC) for j in range(3)]
    steps, cis = curve_band(curves)
    assert steps.tolist() == [100, 200]
    assert [c.mean for c in cis] == pytest.approx([2.0, 5.0])


def test_command_line_runs(sweep: Path, tmp_path: Path) -> None:
    out = tmp_path / "report"
    proc = subprocess.run(
        [sys.executable, str(ROOT / "eval" / "sweep_report.py"), str(sweep), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert (out / "sweep.md").is_file() and (out / "marl_eval.json").is_file()


def test_empty_directory_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="no run directory"):
        sweep_report(tmp_path)
