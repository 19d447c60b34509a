"""The stages of the paper's evaluation (:func:`marl_irs.evaluation.paper.run` calls them in
order): the options it reads, the paper's methods on every scenario seed, fig. 7 (training
curves, assignment time), fig. 8 (path-loss pairs) and fig. 9 / 10 (R̄(k) per method)."""

from __future__ import annotations

import csv
import dataclasses
import logging
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import torch

from marl_irs.config import EnvConfig
from marl_irs.evaluation import figures as F
from marl_irs.evaluation.logs import read_scalar
from marl_irs.evaluation.machine import ROOT
from marl_irs.evaluation.methods import (
    EvalResult,
    MethodSpec,
    ScenarioSet,
    TrajectorySet,
    build_trajectories,
    method_table,
    score_methods,
)
from marl_irs.evaluation.runs import load_policies, train_policies

log = logging.getLogger(__name__)

#: fig. 7's curves: name -> the CSV scalar of the training runs
CURVES = {
    "conv": "eval/paper/policy/sum_min_rate_bps",
    "reward": "train/reward",
    "loss_actor": "train/loss_actor",
    "loss_qvalue": "train/loss_qvalue",
    "loss_alpha": "train/loss_alpha",
}


# ----------------------------------------------------------------------------------------
# options
# ----------------------------------------------------------------------------------------
def scenario_set(opts: Mapping) -> ScenarioSet:
    """The ``scenario`` options as a :class:`ScenarioSet`."""
    sc = opts.get("scenario") or {}
    return ScenarioSet(
        tuple(range(int(sc.get("seeds", 5)))),
        float(sc.get("jitter_train_m", 150.0)),
        float(sc.get("jitter_bs_m", 20.0)),
    )


def oracle_grid(opts: Mapping) -> dict:
    """The oracle's DP grid keywords (``oracle.xy_step_m``, ``oracle.z_step_m``)."""
    o = opts.get("oracle") or {}
    grid_kw = {k: o[k] for k in ("xy_step_m", "z_step_m") if o.get(k) is not None}
    if o.get("z_step_m", 50.0) is None:
        grid_kw["z_step_m"] = 50.0
    return grid_kw


def altitudes_of(opts: Mapping) -> list[float]:
    """Fig. 10's fixed altitudes (``altitudes``)."""
    return [float(h) for h in (opts.get("altitudes") or (100.0, 200.0, 300.0))]


def methods_of(opts: Mapping) -> tuple[MethodSpec, ...]:
    """The methods table of the report (learned methods included)."""
    o = opts.get("oracle") or {}
    return method_table(
        altitudes_of(opts),
        learned=True,
        ri_plan=str(o.get("ri_plan", "equal")),
        ri_draw_row=bool(o.get("ri_draw_row", True)),
    )


def trajectory_kinds(methods: Sequence[MethodSpec]) -> list[str]:
    """The distinct trajectories the methods fly, in order of first use."""
    out: list[str] = []
    for m in methods:
        if m.trajectory not in out:
            out.append(m.trajectory)
    return out


# ----------------------------------------------------------------------------------------
# the paper's methods
# ----------------------------------------------------------------------------------------
def paper_methods_stage(
    base: EnvConfig,
    scen: ScenarioSet,
    methods: Sequence[MethodSpec],
    actors: Sequence,
    grid_kw: dict,
) -> tuple[TrajectorySet, EvalResult]:
    """Every method's trajectory on every scenario seed, and their per-slot scores."""
    trajs = build_trajectories(
        base, scen, trajectory_kinds(methods), actors=actors, grid_kw=grid_kw
    )
    return trajs, score_methods(base, scen, methods, trajs)


# ----------------------------------------------------------------------------------------
# fig. 7
# ----------------------------------------------------------------------------------------
def training_curves(run_dirs: Sequence[Path]) -> dict[str, list]:
    """The :data:`CURVES` of every run, ``(steps, values)`` each (CSV logs)."""
    curves: dict[str, list] = {name: [] for name in CURVES}
    for d in run_dirs:
        for k, name in CURVES.items():
            try:
                curves[k].append(read_scalar(d, name))
            except FileNotFoundError:
                log.warning("%s: no CSV scalar %s (train with logger=csv for fig. 7)", d, name)
    return curves


def assignment_time_data(cfg: EnvConfig, opts: Mapping) -> tuple[dict, str]:
    """Fig. 7(b) data ``{method: (N list, seconds list)}``: from eval/bench_assignment.py's CSV
    (paper-geometry instances, M = 4, median per N) if present, else measured here."""
    cands = opts.get("bench_csv") or []
    cands = [cands] if isinstance(cands, str) else list(cands)
    for path in cands:
        if not (ROOT / path).is_file():
            continue
        rows = list(csv.DictReader((ROOT / path).open()))
        data: dict[str, dict[int, list[float]]] = {}
        for r in rows:
            if r.get("kind") != "paper" or str(r.get("m")) != "4":
                continue
            try:
                per_n = data.setdefault(r["method"], {})
                per_n.setdefault(int(r["n"]), []).append(float(r["time_s"]))
            except (KeyError, ValueError):
                continue
        if data:
            out = {
                m: (sorted(v), [float(np.median(v[n])) for n in sorted(v)]) for m, v in data.items()
            }
            src = f"from eval/bench_assignment.py ({path}), paper-geometry instances, M = 4, median"
            return out, src
    from marl_irs.evaluation.timing import assignment_times

    r = assignment_times(
        cfg,
        sides=tuple(opts.get("sides", (4, 10))),
        n_slots=int(opts.get("slots", 3)),
        repeats=int(opts.get("repeats", 1)),
    )
    out = {m: (r["n_elements"], r["seconds"][m]) for m in r["seconds"]}
    return (
        out,
        "measured by marl_irs.evaluation.timing (paper scenario, SU position, median of slots)",
    )


def fig7_stage(
    run_dirs: Sequence[Path], res: EvalResult, base: EnvConfig, opts: Mapping, fig_dir: Path
) -> tuple[Path, dict[str, list], dict, str]:
    """Fig. 7: training curves against the references, and the assignment time; returns the
    figure, the curves and the assignment-time data and its source."""
    curves = training_curves(run_dirs)
    refs = {
        "OU-OI (oracle)": float(res.objective("ou_oi_oracle")[0, 0]),
        "OU-SI (oracle traj.)": float(res.objective("ou_si_oracle")[0, 0]),
        "SU-OI": float(res.objective("su_oi")[0, 0]),
    }
    at_data, at_source = assignment_time_data(base, opts.get("assignment_time") or {})
    losses = {
        "actor": curves["loss_actor"],
        "critic (Q)": curves["loss_qvalue"],
        "entropy temperature": curves["loss_alpha"],
    }
    fig = F.fig7(
        fig_dir / "fig7_training.png",
        convergence=curves["conv"],
        references=refs,
        assignment_time=at_data,
        reward=curves["reward"],
        losses=losses,
        assignment_source=at_source,
    )
    return fig, curves, at_data, at_source


# ----------------------------------------------------------------------------------------
# fig. 8
# ----------------------------------------------------------------------------------------
def with_exponents(cfg: EnvConfig, bu: float, ut: float) -> EnvConfig:
    """``cfg`` with the path-loss exponents ``(delta_bu, delta_ut)``."""
    ch = dataclasses.replace(cfg.channel, delta_bu=float(bu), delta_ut=float(ut))
    return cfg.replace(channel=ch)


def train_positions(cfg: EnvConfig) -> np.ndarray:
    """Train positions ``[K+1, M, 3]`` of ``cfg``'s paper scenario."""
    from marl_irs.sim import Simulator

    sim = Simulator(cfg.replace(layout="paper", assignment="equal"), 1, seed=0)
    out = [sim.train_kinematics()[0][0].double().numpy()]
    for _ in range(cfg.horizon):
        sim.step(torch.zeros(1, cfg.n_uav, 3))
        out.append(sim.train_kinematics()[0][0].double().numpy())
    return np.stack(out)


def track_vertices(cfg: EnvConfig) -> np.ndarray:
    """The vertices of ``cfg``'s paper-scenario tracks."""
    from marl_irs.scenario import paper_scenario

    return paper_scenario(cfg, 1, torch.float64).trains.vertices[0].numpy()


def _pair_actors(
    opts: Mapping, base: EnvConfig, pairs: Sequence[tuple[float, float]], out: Path, threads: int
) -> dict:
    """``pathloss.train``: one policy (seed 0) per pair other than the trained one."""
    own = (base.channel.delta_bu, base.channel.delta_ut)
    pair_actor = {}
    for a, b in pairs:
        if (a, b) == own:
            continue
        d = Path(opts.get("train_dir") or out) / f"train_pathloss_{a:g}_{b:g}"
        ov = list(opts.get("train_overrides") or [])
        ov += [f"env.channel.delta_bu={a}", f"env.channel.delta_ut={b}"]
        train_policies([d], [0], ov, threads)  # one at a time (they follow the main runs)
        pair_actor[(a, b)] = load_policies([d])[0][0]
    return pair_actor


def pathloss_stage(
    opts: Mapping,
    base: EnvConfig,
    scen: ScenarioSet,
    trajs: TrajectorySet,
    actors: Sequence,
    grid_kw: dict,
    *,
    train_here: bool,
    threads: int,
    out: Path,
    fig_dir: Path,
) -> tuple[Path, list[dict]]:
    """Fig. 8: learned, oracle and SU trajectories for every ``pathloss.pairs`` entry (the
    trained policy flown on the others unless ``pathloss.train``); returns the figure and one
    row per pair."""
    pl = opts.get("pathloss") or {}
    pairs = [tuple(float(x) for x in p) for p in (pl.get("pairs") or [(2.6, 2.8)])]
    pair_actor = (
        _pair_actors(opts, base, pairs, out, threads) if pl.get("train") and train_here else {}
    )
    one = ScenarioSet((0,), scen.jitter_train_m, scen.jitter_bs_m)
    kinds = ["su", "learned", "oracle:fast"]
    ms = (
        MethodSpec("su_oi", "SU-OI", "su", "OI", "baseline"),
        MethodSpec("ou_oi_learned", "OU-OI (learned)", "learned", "OI", "learned"),
        MethodSpec("ou_oi_oracle", "OU-OI (oracle)", "oracle:fast", "OI", "oracle"),
    )
    trained_on = f"({base.channel.delta_bu:g}, {base.channel.delta_ut:g})"
    panels, rows = [], []
    for a, b in pairs:
        cfg_p = with_exponents(base, a, b)
        own = (a, b) == (base.channel.delta_bu, base.channel.delta_ut)
        actor = actors[0] if own else pair_actor.get((a, b), actors[0])
        lab = "learned" if own or (a, b) in pair_actor else f"learned on {trained_on}, flown here"
        if own:
            tp = TrajectorySet({k: trajs.positions[k][:1, :1] for k in kinds})
        else:
            tp = build_trajectories(cfg_p, one, kinds, actors=[actor], grid_kw=grid_kw)
        rp = score_methods(cfg_p, one, ms, tp)
        path = {k: tp.positions[k][0, 0, :, 0] for k in kinds}  # [K+1, 3] of UAV 0
        panels.append(
            {
                "title": f"δ_BU = {a:g}, δ_UT = {b:g}",
                "bs": np.asarray(cfg_p.bs_m),
                "tracks": track_vertices(cfg_p),
                "trains": train_positions(cfg_p),
                "paths": {
                    lab: path["learned"],
                    "oracle (DP)": path["oracle:fast"],
                    "SU": path["su"],
                },
            }
        )
        lo = float(rp.objective("ou_oi_learned")[0, 0])
        orc = float(rp.objective("ou_oi_oracle")[0, 0])
        rows.append(
            {
                "pair": [a, b],
                "policy": lab,
                "su_oi": float(rp.objective("su_oi")[0, 0]),
                "learned": lo,
                "oracle": orc,
                "learned_over_oracle": lo / orc if orc > 0 else math.nan,
                "max_altitude_learned": float(path["learned"][:, 2].max()),
                "max_altitude_oracle": float(path["oracle:fast"][:, 2].max()),
            }
        )
    return F.fig8(fig_dir / "fig8_trajectories.png", panels), rows


# ----------------------------------------------------------------------------------------
# fig. 9 / 10
# ----------------------------------------------------------------------------------------
def rbar_stage(res: EvalResult, altitudes: Sequence[float], fig_dir: Path) -> dict[str, Path]:
    """Fig. 9 (R̄(k) of SU-OI, OU-RI, OU-SI, OU-OI) and fig. 10 (fixed altitudes) on the paper
    scenario: ``{"fig9": path, "fig10": path}``."""

    def s0(k: str) -> np.ndarray:  # [R, K] on the paper scenario
        return res.min_rate_bps[k][:, 0]

    def ou(r: str) -> dict[str, np.ndarray]:  # r: the reading, learned | oracle
        return {
            "SU-OI": s0("su_oi"),
            "OU-RI": s0(f"ou_ri_{r}"),
            "OU-SI": s0(f"ou_si_{r}"),
            "OU-OI": s0(f"ou_oi_{r}"),
        }

    fig9 = F.rbar_figure(
        fig_dir / "fig9_rbar_methods.png",
        [
            ("learned trajectory (OU-*: the OI-trained policy's path)", ou("learned")),
            ("oracle trajectory (OU-*: DP path optimised for that assignment)", ou("oracle")),
        ],
        suptitle="Fig. 9: R̄(k) on the paper scenario",
    )
    fa = {f"fixed {h:g} m": s0(f"fa{int(h)}_oi") for h in altitudes}
    learned_oracle = {"OU-OI (learned)": s0("ou_oi_learned"), "OU-OI (oracle)": s0("ou_oi_oracle")}
    fig10 = F.rbar_figure(
        fig_dir / "fig10_rbar_altitude.png",
        [
            (
                "fixed altitude (optimised horizontal path, OI) vs optimised 3-D trajectory",
                {**fa, **learned_oracle},
            )
        ],
        suptitle="Fig. 10: R̄(k) on the paper scenario",
    )
    return {"fig9": fig9, "fig10": fig10}
