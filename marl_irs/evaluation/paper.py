"""The paper's evaluation, end to end (``eval/paper.py`` is a thin Hydra app over :func:`run`).

Steps: policies (given run directories, or ``train/sac.py`` runs started here) -> trajectories
of every method on every scenario seed -> per-slot scores -> table, gains, the paper's
ordering -> fig. 7-10 -> beyond the paper (coherent model, b-bit phases, the realistic preset)
-> ``paper_eval.json`` (all per-slot data), ``marl_eval.json``, an offline wandb run and the
markdown report ``results_paper.md``. The numbers in the report are computed from the per-slot
data in ``paper_eval.json`` only (tests/test_eval.py recomputes them).
"""

from __future__ import annotations

import csv
import dataclasses
import datetime as _dt
import json
import logging
import math
import os
import platform
import shutil
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from marl_irs.config import EnvConfig, env_config_from_dict
from marl_irs.evaluation import figures as F
from marl_irs.evaluation.logs import read_scalar, read_summary
from marl_irs.evaluation.methods import (
    EvalResult,
    MethodSpec,
    ScenarioSet,
    TrajectorySet,
    build_trajectories,
    method_table,
    paper_methods,
    score_methods,
)
from marl_irs.evaluation.report import (
    PAPER_GAINS,
    gain,
    log_wandb,
    markdown_table,
    marl_eval_json,
    method_summary,
    ordering,
)
from marl_irs.evaluation.stats import CI

log = logging.getLogger(__name__)

ROOT = Path(__file__).resolve().parents[2]
TRAIN_SCRIPT = ROOT / "train" / "sac.py"

__all__ = ["env_yaml_config", "latest_run", "machine_info", "run", "train_policies"]


# ----------------------------------------------------------------------------------------
# environment of the run
# ----------------------------------------------------------------------------------------
def machine_info() -> dict:
    """CPU, cores, threads, library versions and the date (for the report header)."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        import torchrl

        trl = torchrl.__version__
    except Exception:  # noqa: BLE001
        trl = "?"
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "torchrl": trl,
        "platform": platform.platform(),
        "date": _dt.datetime.now().strftime("%Y-%m-%d %H:%M"),
    }


def env_yaml_config(name: str) -> EnvConfig | None:
    """``configs/env/<name>.yaml`` as an :class:`EnvConfig` (front-end keys dropped), or None."""
    path = ROOT / "configs" / "env" / f"{name}.yaml"
    if not path.is_file():
        return None
    from omegaconf import OmegaConf

    data = OmegaConf.to_container(OmegaConf.load(path), resolve=True) or {}
    data = {k: v for k, v in data.items() if k not in ("backend", "num_envs", "defaults")}
    return env_config_from_dict(data)


# ----------------------------------------------------------------------------------------
# training
# ----------------------------------------------------------------------------------------
def _train_config_dir(out: Path) -> list[str]:
    """``--config-dir`` with a stand-in ``env/paper.yaml`` if the checkout has none yet."""
    if (ROOT / "configs" / "env" / "paper.yaml").is_file():
        return []
    d = out / "train_configs"
    (d / "env").mkdir(parents=True, exist_ok=True)
    import yaml

    data = json.loads(json.dumps(EnvConfig().to_dict()))
    (d / "env" / "paper.yaml").write_text("# stand-in: EnvConfig defaults (configs/env/paper.yaml missing)\n" + yaml.safe_dump(data, sort_keys=False))
    return ["--config-dir", str(d)]


def train_policies(
    run_dirs: Sequence[Path], seeds: Sequence[int], overrides: Sequence[str], threads: int, out: Path, jobs: int = 1
) -> list[Path]:
    """Run ``train/sac.py`` (same interpreter, ``logger=csv``) for every seed whose run directory
    has no finished run yet, ``jobs`` at a time; returns the run directories. Each run's
    stdout/stderr go to ``<run dir>.log``."""
    extra = _train_config_dir(out)
    env = {**os.environ, "WANDB_MODE": "offline", "PYTHONUNBUFFERED": "1"}
    if threads:
        env["OMP_NUM_THREADS"] = str(threads)
    todo = []
    for d, k in zip(run_dirs, seeds):
        d = Path(d)
        if (d / "summary.json").is_file() and (d / "policy.pt").is_file():
            log.info("reusing the finished training run %s", d)
            continue
        cmd = [sys.executable, str(TRAIN_SCRIPT), *extra, f"seed={k}", "logger=csv", "logger.progress=false",
               f"threads={threads}", f"hydra.run.dir={d}", *overrides]
        todo.append((d, k, cmd))
    running: list[tuple[Path, int, subprocess.Popen, float]] = []

    def reap(p_list):
        d, k, proc, t0 = p_list
        rc = proc.wait()
        if rc != 0:
            tail = Path(f"{d}.log").read_text()[-4000:] if Path(f"{d}.log").is_file() else ""
            raise RuntimeError(f"train/sac.py failed for seed {k} (exit {rc}); log {d}.log:\n{tail}")
        log.info("trained seed %d in %.0f s", k, time.perf_counter() - t0)

    for d, k, cmd in todo:
        while len(running) >= max(1, int(jobs)):
            reap(running.pop(0))
        d.parent.mkdir(parents=True, exist_ok=True)
        log.info("training: %s", " ".join(cmd))
        fh = open(f"{d}.log", "w")  # noqa: SIM115 - closed when the process ends
        proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=fh, stderr=subprocess.STDOUT, text=True)
        fh.close()
        running.append((d, k, proc, time.perf_counter()))
    while running:
        reap(running.pop(0))
    return [Path(d) for d in run_dirs]


def latest_run(root: Path | None = None) -> Path:
    """The newest finished ``train/sac.py`` run under ``outputs/`` (e.g. the one ``make train``
    just wrote): ``policy=latest``."""
    root = root or ROOT / "outputs"
    runs = [p.parent for p in root.glob("*/*/summary.json") if (p.parent / "policy.pt").is_file()]
    if not runs:
        raise FileNotFoundError(f"no finished train/sac.py run under {root} (run `make train` first)")
    return max(runs, key=lambda p: (p / "summary.json").stat().st_mtime)


def _load(run_dirs: Sequence[Path]):
    from marl_irs.training import load_policy

    actors, cfgs = [], []
    for d in run_dirs:
        a, c = load_policy(d)
        actors.append(a)
        cfgs.append(c)
    base = cfgs[0].env
    for d, c in zip(run_dirs, cfgs):
        if c.env != base:
            raise ValueError(f"{d} was trained on another env config than {run_dirs[0]}: evaluate them separately")
    return actors, cfgs


# ----------------------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------------------
def _with_exponents(cfg: EnvConfig, bu: float, ut: float) -> EnvConfig:
    return cfg.replace(channel=dataclasses.replace(cfg.channel, delta_bu=float(bu), delta_ut=float(ut)))


def train_positions(cfg: EnvConfig) -> np.ndarray:
    """Train positions ``[K+1, M, 3]`` of ``cfg``'s paper scenario."""
    from marl_irs.sim import Simulator

    sim = Simulator(cfg.replace(layout="paper", assignment="equal"), 1, seed=0)
    out = [sim.train_kinematics()[0][0].double().numpy()]
    for _ in range(cfg.horizon):
        sim.step(torch.zeros(1, cfg.n_uav, 3))
        out.append(sim.train_kinematics()[0][0].double().numpy())
    return np.stack(out)


def _tracks(cfg: EnvConfig) -> np.ndarray:
    from marl_irs.scenario import paper_scenario

    return paper_scenario(cfg, 1, torch.float64).trains.vertices[0].numpy()


def _ci_dict(ci: CI) -> dict:
    return ci.to_dict()


def _pct(ci: CI) -> str:
    if not math.isfinite(ci.mean):
        return "n/a"
    if ci.n == 1 or ci.hi == ci.lo:
        return f"{100 * ci.mean:+.1f} %"
    return f"{100 * ci.mean:+.1f} % [{100 * ci.lo:+.1f}, {100 * ci.hi:+.1f}]"


def _frac(ci: CI) -> str:
    if ci.n == 1 or ci.hi == ci.lo:
        return f"{100 * ci.mean:.1f} %"
    return f"{100 * ci.mean:.1f} % [{100 * ci.lo:.1f}, {100 * ci.hi:.1f}]"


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
                data.setdefault(r["method"], {}).setdefault(int(r["n"]), []).append(float(r["time_s"]))
            except (KeyError, ValueError):
                continue
        if data:
            out = {m: (sorted(v), [float(np.median(v[n])) for n in sorted(v)]) for m, v in data.items()}
            return out, f"from eval/bench_assignment.py ({path}), paper-geometry instances, M = 4, median"
    from marl_irs.evaluation.timing import assignment_times

    r = assignment_times(cfg, sides=tuple(opts.get("sides", (4, 10))), n_slots=int(opts.get("slots", 3)),
                         repeats=int(opts.get("repeats", 1)))
    out = {m: (r["n_elements"], r["seconds"][m]) for m in r["seconds"]}
    return out, "measured by marl_irs.evaluation.timing (paper scenario, SU position, median of slots)"


# ----------------------------------------------------------------------------------------
# the evaluation
# ----------------------------------------------------------------------------------------
def _kinds(methods: Sequence[MethodSpec]) -> list[str]:
    out: list[str] = []
    for m in methods:
        if m.trajectory not in out:
            out.append(m.trajectory)
    return out


def _summaries(res: EvalResult) -> dict:
    """Gains, ordering and learned/oracle fraction of one evaluation."""
    has_learned = any(m.trajectory == "learned" for m in res.methods)
    g: dict[str, Any] = {}
    pairs = [("oracle", "ou_oi_oracle", "su_oi"), ("oracle", "ou_oi_oracle", "ou_si_oracle")]
    if has_learned:
        pairs = [("learned", "ou_oi_learned", "su_oi"), ("learned", "ou_oi_learned", "ou_si_learned"),
                 ("learned", "ou_oi_learned", "ou_si_oracle")] + pairs
    for reading, a, b in pairs:
        g[f"{a}/{b}"] = {"reading": reading, "paper": _ci_dict(gain(res, a, b, 0)), "all": _ci_dict(gain(res, a, b))}
    orders = {}
    chains = {"oracle": ["ou_oi_oracle", "ou_si_oracle", "su_oi", "ou_ri_oracle"]}
    if has_learned:
        chains["learned"] = ["ou_oi_learned", "ou_si_learned", "su_oi", "ou_ri_learned"]
    for reading, chain in chains.items():
        orders[reading] = {"paper": ordering(res, chain, 0), "all": ordering(res, chain)}
    frac = {}
    if has_learned:
        frac = {"paper": _ci_dict(gain(res, "ou_oi_learned", "ou_oi_oracle", 0)),
                "all": _ci_dict(gain(res, "ou_oi_learned", "ou_oi_oracle"))}
        for k in ("paper", "all"):  # gain -> fraction
            frac[k] = {**frac[k], "mean": frac[k]["mean"] + 1, "lo": frac[k]["lo"] + 1, "hi": frac[k]["hi"] + 1}
    rel = {}
    for m in res.methods:  # paired ratio to the same scenario's oracle OU-OI
        c = gain(res, m.key, "ou_oi_oracle")
        rel[m.key] = {**c.to_dict(), "mean": c.mean + 1, "lo": c.lo + 1, "hi": c.hi + 1}
    return {"gains": g, "ordering": orders, "learned_over_oracle": frac, "relative_to_oracle": rel}


def _ci(d: Mapping) -> CI:
    return CI(d["mean"], d["lo"], d["hi"], d["n"], d["std"])


def _order_text(o: Mapping, labels: Mapping[str, str]) -> str:
    parts = []
    for link in o["links"]:
        d = _ci(link["diff"])
        mark = "≥" if link["holds"] else "<"
        if d.n == 1:
            sig = "one value"
        else:
            sig = "significant" if link["significant"] else ("reversed, significant" if link["reversed"] else "not significant")
        span = f"{d.mean:.3g}" if d.n == 1 else f"{d.mean:.3g} [{d.lo:.3g}, {d.hi:.3g}]"
        parts.append(f"{labels[link['a']]} {mark} {labels[link['b']]} (Δ = {span} bit/s, {sig})")
    verdict = "**reproduced**" if o["reproduced"] else "**not reproduced**"
    observed = " > ".join(labels[k] for k in o["observed_order"])
    return f"{verdict}: " + "; ".join(parts) + f". Observed order: {observed}."


def run(opts: Mapping, out: Path, command: str) -> dict:
    """Run the whole evaluation with options ``opts`` (configs/eval/paper.yaml) into ``out``."""
    t_start = time.perf_counter()
    out = Path(out)
    fig_dir = out / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    threads = int(opts.get("threads", 1) or 0)
    if threads:
        torch.set_num_threads(threads)
    timings: dict[str, float] = {}

    # ------------------------------------------------------------ policies
    t0 = time.perf_counter()
    policy = opts.get("policy")
    if policy == "latest":
        run_dirs = [latest_run()]
        trained_here = False
    elif policy:
        items = policy if isinstance(policy, (list, tuple)) else str(policy).split(",")
        run_dirs = [Path(str(p).strip()) for p in items if str(p).strip()]
        trained_here = False
    else:
        n = int(opts.get("seeds", 5))
        tdir = Path(opts.get("train_dir") or out)
        run_dirs = [tdir / f"train_seed{k}" for k in range(n)]
        train_policies(run_dirs, list(range(n)), list(opts.get("train_overrides") or []), threads, tdir,
                       int(opts.get("train_jobs", 1)))
        trained_here = True
    timings["training_s"] = time.perf_counter() - t0
    actors, tcfgs = _load(run_dirs)
    base = tcfgs[0].env.replace(reward="minrate", layout="paper")
    train_info = []
    for d in run_dirs:
        try:
            s = read_summary(d)
            train_info.append({"run": str(d), "seed": s.get("seed"), "frames": s.get("frames"),
                               "wall_time_s": s.get("wall_time_s"), "updates": s.get("updates")})
        except FileNotFoundError:
            train_info.append({"run": str(d)})

    sc_opts = opts.get("scenario") or {}
    scen = ScenarioSet(tuple(range(int(sc_opts.get("seeds", 5)))), float(sc_opts.get("jitter_train_m", 150.0)),
                       float(sc_opts.get("jitter_bs_m", 20.0)))
    o_opts = opts.get("oracle") or {}
    grid_kw = {k: o_opts[k] for k in ("xy_step_m", "z_step_m") if o_opts.get(k) is not None}
    if o_opts.get("z_step_m", 50.0) is None:
        grid_kw["z_step_m"] = 50.0
    altitudes = [float(h) for h in (opts.get("altitudes") or (100.0, 200.0, 300.0))]
    ri_plan = str(o_opts.get("ri_plan", "equal"))
    methods = method_table(altitudes, learned=True, ri_plan=ri_plan, ri_draw_row=bool(o_opts.get("ri_draw_row", True)))
    labels = {m.key: m.label for m in methods}

    # ------------------------------------------------------------ the paper's methods
    t0 = time.perf_counter()
    trajs = build_trajectories(base, scen, _kinds(methods), actors=actors, grid_kw=grid_kw)
    res = score_methods(base, scen, methods, trajs)
    timings["paper_methods_s"] = time.perf_counter() - t0
    summary = method_summary(res)
    stats = _summaries(res)
    unit = F.rate_unit([s["all"]["mean"] for s in summary.values()])

    # ------------------------------------------------------------ fig. 7
    t0 = time.perf_counter()
    curves = {name: [] for name in ("conv", "reward", "loss_actor", "loss_qvalue", "loss_alpha")}
    names = {"conv": "eval/policy/paper/sum_min_rate_bps", "reward": "train/reward", "loss_actor": "train/loss_actor",
             "loss_qvalue": "train/loss_qvalue", "loss_alpha": "train/loss_alpha"}
    for d in run_dirs:
        for k, name in names.items():
            try:
                curves[k].append(read_scalar(d, name))
            except FileNotFoundError:
                log.warning("%s: no CSV scalar %s (train with logger=csv for fig. 7)", d, name)
    refs = {
        "OU-OI (oracle)": float(res.objective("ou_oi_oracle")[0, 0]),
        "OU-SI (oracle traj.)": float(res.objective("ou_si_oracle")[0, 0]),
        "SU-OI": float(res.objective("su_oi")[0, 0]),
    }
    at_data, at_source = assignment_time_data(base, opts.get("assignment_time") or {})
    figs = {}
    figs["fig7"] = F.fig7(
        fig_dir / "fig7_training.png", convergence=curves["conv"], references=refs, assignment_time=at_data,
        reward=curves["reward"], losses={"actor": curves["loss_actor"], "critic (Q)": curves["loss_qvalue"],
                                         "entropy temperature": curves["loss_alpha"]},
        assignment_source=at_source,
    )
    timings["fig7_s"] = time.perf_counter() - t0

    # ------------------------------------------------------------ fig. 8 (path-loss pairs)
    t0 = time.perf_counter()
    pl = opts.get("pathloss") or {}
    pairs = [tuple(float(x) for x in p) for p in (pl.get("pairs") or [(2.6, 2.8)])]
    pair_actor = {}
    if pl.get("train") and not policy:
        for a, b in pairs:
            if (a, b) == (base.channel.delta_bu, base.channel.delta_ut):
                continue
            d = Path(opts.get("train_dir") or out) / f"train_pathloss_{a:g}_{b:g}"
            ov = list(opts.get("train_overrides") or []) + [f"env.channel.delta_bu={a}", f"env.channel.delta_ut={b}"]
            train_policies([d], [0], ov, threads, d.parent)  # one at a time (they follow the main runs)
            pair_actor[(a, b)] = _load([d])[0][0]
    from marl_irs.evaluation.methods import ScenarioSet as _SS

    one = _SS((0,), scen.jitter_train_m, scen.jitter_bs_m)
    panels, pair_rows = [], []
    for a, b in pairs:
        cfg_p = _with_exponents(base, a, b)
        own = (a, b) == (base.channel.delta_bu, base.channel.delta_ut)
        actor = actors[0] if own else pair_actor.get((a, b), actors[0])
        lab = "learned" if own or (a, b) in pair_actor else f"learned on ({base.channel.delta_bu:g}, {base.channel.delta_ut:g}), flown here"
        ms = (MethodSpec("su_oi", "SU-OI", "su", "OI", "baseline"),
              MethodSpec("ou_oi_learned", "OU-OI (learned)", "learned", "OI", "learned"),
              MethodSpec("ou_oi_oracle", "OU-OI (oracle)", "oracle:fast", "OI", "oracle"))
        if own:
            tp = TrajectorySet({k: trajs.positions[k][:1, :1] for k in ("su", "learned", "oracle:fast")})
        else:
            tp = build_trajectories(cfg_p, one, ["su", "learned", "oracle:fast"], actors=[actor], grid_kw=grid_kw)
        rp = score_methods(cfg_p, one, ms, tp)
        panels.append({
            "title": f"δ_BU = {a:g}, δ_UT = {b:g}", "bs": np.asarray(cfg_p.bs_m), "tracks": _tracks(cfg_p),
            "trains": train_positions(cfg_p),
            "paths": {lab: tp.positions["learned"][0, 0, :, 0], "oracle (DP)": tp.positions["oracle:fast"][0, 0, :, 0],
                      "SU": tp.positions["su"][0, 0, :, 0]},
        })
        lo = float(rp.objective("ou_oi_learned")[0, 0])
        orc = float(rp.objective("ou_oi_oracle")[0, 0])
        pair_rows.append({"pair": [a, b], "policy": lab, "su_oi": float(rp.objective("su_oi")[0, 0]), "learned": lo,
                          "oracle": orc, "learned_over_oracle": lo / orc if orc > 0 else math.nan,
                          "max_altitude_learned": float(tp.positions["learned"][0, 0, :, 0, 2].max()),
                          "max_altitude_oracle": float(tp.positions["oracle:fast"][0, 0, :, 0, 2].max())})
    figs["fig8"] = F.fig8(fig_dir / "fig8_trajectories.png", panels)
    timings["fig8_s"] = time.perf_counter() - t0

    # ------------------------------------------------------------ fig. 9 / 10
    s0 = lambda k: res.min_rate[k][:, 0]  # noqa: E731 - [R, K] on the paper scenario
    figs["fig9"] = F.rbar_figure(
        fig_dir / "fig9_rbar_methods.png",
        [("learned trajectory (OU-*: the OI-trained policy's path)",
          {"SU-OI": s0("su_oi"), "OU-RI": s0("ou_ri_learned"), "OU-SI": s0("ou_si_learned"), "OU-OI": s0("ou_oi_learned")}),
         ("oracle trajectory (OU-*: DP path optimised for that assignment)",
          {"SU-OI": s0("su_oi"), "OU-RI": s0("ou_ri_oracle"), "OU-SI": s0("ou_si_oracle"), "OU-OI": s0("ou_oi_oracle")})],
        suptitle="Fig. 9: R̄(k) on the paper scenario",
    )
    fa = {f"fixed {h:g} m": s0(f"fa{int(h)}_oi") for h in altitudes}
    figs["fig10"] = F.rbar_figure(
        fig_dir / "fig10_rbar_altitude.png",
        [("fixed altitude (optimised horizontal path, OI) vs optimised 3-D trajectory",
          {**fa, "OU-OI (learned)": s0("ou_oi_learned"), "OU-OI (oracle)": s0("ou_oi_oracle")})],
        suptitle="Fig. 10: R̄(k) on the paper scenario",
    )

    # ------------------------------------------------------------ beyond the paper
    t0 = time.perf_counter()
    beyond = []
    b_opts = opts.get("beyond") or {}
    if b_opts.get("enabled", True):
        core = [m for m in paper_methods(ri_plan, False) if m.key != "random_oi"]
        variants = [("additive (paper)", base, None)]
        for bits in b_opts.get("phase_bits") or []:
            c = base.replace(rate_model="coherent", phase_bits=None if bits is None else int(bits))
            variants.append((f"coherent, {'continuous' if bits is None else f'{int(bits)}-bit'} phases", c, None))
        plan_cache: dict[EnvConfig, TrajectorySet] = {}
        for name, c, _ in variants:
            if c == base:
                rv = EvalResult(base, scen, tuple(core), {m.key: res.min_rate[m.key] for m in core},
                                {m.key: res.rates[m.key] for m in core}, trajs)
            else:
                pc = c.replace(phase_bits=None)
                if pc not in plan_cache:
                    plan_cache[pc] = build_trajectories(pc, scen, _kinds(core), actors=actors, grid_kw=grid_kw, reuse=TrajectorySet(
                        {k: trajs.positions[k] for k in ("su", "learned")}))
                rv = score_methods(c, scen, core, plan_cache[pc])
            beyond.append({"variant": name, "config": {"rate_model": c.rate_model, "phase_bits": c.phase_bits},
                           "summary": method_summary(rv), **_summaries(rv)})
        if b_opts.get("realistic", True):
            rc = env_yaml_config("realistic")
            if rc is not None:
                rc = rc.replace(reward="minrate", layout="paper")
                use_learned = rc.n_uav == base.n_uav and rc.n_train == base.n_train
                core_r = [m for m in core if use_learned or m.trajectory != "learned"]
                r_opts = b_opts.get("realistic_opts") or {}
                scen_r = ScenarioSet(tuple(range(int(r_opts.get("scenarios", 1)))), scen.jitter_train_m, scen.jitter_bs_m)
                grid_r = {**grid_kw, **{k: v for k, v in (r_opts.get("grid") or {}).items() if v is not None}}
                oi = str(r_opts.get("oi_assignment", "fast"))
                tr_r = build_trajectories(rc, scen_r, _kinds(core_r), actors=actors, grid_kw=grid_r, fly_assignment=oi)
                rv = score_methods(rc, scen_r, core_r, tr_r, assignment_of={"OI": oi})
                beyond.append({"variant": "realistic preset (configs/env/realistic.yaml)"
                               + (" — learned = paper policy flown closed-loop" if use_learned else ""),
                               "config": {"rate_model": rc.rate_model, "phase_bits": rc.phase_bits, "n_elements": rc.n_elements,
                                          "pathloss": rc.channel.pathloss, "oi_assignment": oi,
                                          "scenarios": list(scen_r.seeds), "grid_kw": grid_r},
                               "summary": method_summary(rv), **_summaries(rv)})
    timings["beyond_s"] = time.perf_counter() - t0
    if beyond:
        show = ["su_oi", "ou_ri_learned", "ou_si_learned", "ou_oi_learned", "ou_ri_oracle", "ou_si_oracle", "ou_oi_oracle"]
        vals = np.full((len(beyond), len(show)), np.nan)
        errs = np.full_like(vals, np.nan)
        for i, b in enumerate(beyond):
            for j, k in enumerate(show):
                if k in b["relative_to_oracle"]:
                    r = b["relative_to_oracle"][k]
                    vals[i, j] = r["mean"]
                    errs[i, j] = 0.5 * (r["hi"] - r["lo"])
        figs["beyond"] = F.beyond_figure(fig_dir / "beyond_rate_models.png",
                                         [b["variant"].split(" — ")[0].split(" (configs")[0].replace(", ", ",\n") for b in beyond],
                                         [labels.get(k, k) for k in show], vals, errs)

    # ------------------------------------------------------------ outputs
    timings["total_s"] = time.perf_counter() - t_start
    info = machine_info()
    data = {
        "command": command, "machine": info, "timings_s": timings, "policies": train_info, "trained_here": trained_here,
        "env": base.to_dict(), "scenarios": {"seeds": list(scen.seeds), "jitter_train_m": scen.jitter_train_m,
                                             "jitter_bs_m": scen.jitter_bs_m, "description": scen.describe()},
        "grid_kw": grid_kw, "methods": [dataclasses.asdict(m) for m in methods],
        "min_rate_bps": {k: v.tolist() for k, v in res.min_rate.items()},
        "summary": summary, **stats, "paper_gains": PAPER_GAINS, "pathloss": pair_rows, "beyond": beyond,
        "assignment_time": {"source": at_source, "data": {k: [list(map(float, v[0])), list(map(float, v[1]))] for k, v in at_data.items()}},
        "trajectory_seconds": trajs.seconds,
        "positions_paper_scenario": {k: v[:, 0].tolist() for k, v in trajs.positions.items()},
    }
    absolute = {m.key: res.objective(m.key).tolist() for m in methods}
    conv = {"ou_oi_learned": [(list(c[0]), list(c[1])) for c in curves["conv"]]}
    tasks = {f"paper_{base.n_uav}uav_{base.n_train}trains": absolute}
    for b in beyond:  # one task per rate-model variant
        tname = "paper_" + "".join(ch if ch.isalnum() else "_" for ch in b["variant"].split(" — ")[0]).strip("_")
        tasks[tname] = {k: v["objective_bps"] for k, v in b["summary"].items()}
    marl_eval_json(out / "marl_eval.json", "marl-irs", tasks, {f"paper_{base.n_uav}uav_{base.n_train}trains": conv})

    wandb_dir = None
    if opts.get("wandb", True):
        rows = [[s["label"], s["assignment"], s["paper"]["mean"], s["all"]["mean"], s["all"]["lo"], s["all"]["hi"], s["all"]["n"]]
                for s in summary.values()]
        flat = {f"{k}/all_mean_bps": s["all"]["mean"] for k, s in summary.items()}
        flat.update({f"gain/{k}/all_mean": v["all"]["mean"] for k, v in stats["gains"].items()})
        if stats["learned_over_oracle"]:
            flat["learned_over_oracle/paper"] = stats["learned_over_oracle"]["paper"]["mean"]
        wandb_dir = log_wandb(out, "paper-eval", {"command": command, "env": base.to_dict(), "scenarios": list(scen.seeds)},
                              flat, {"methods": (["method", "assignment", "paper_bps", "mean_bps", "lo_bps", "hi_bps", "n"], rows)},
                              {k: str(v) for k, v in figs.items()})
    if wandb_dir:
        try:
            wandb_dir = str(Path(wandb_dir).resolve().relative_to(Path.cwd().resolve()))
        except ValueError:
            pass
    data["wandb_dir"] = wandb_dir
    try:
        data["out_dir"] = str(out.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        data["out_dir"] = str(out)
    (out / "paper_eval.json").write_text(json.dumps(data, indent=1, default=float))
    md = render_markdown(data, labels, unit, figs, out)
    (out / "results_paper.md").write_text(md)
    if opts.get("publish", False):
        publish(out, figs, md, prefix=str(opts.get("figures_prefix", "paper_")))
    return data


def publish(out: Path, figs: Mapping[str, Path], md: str, prefix: str = "paper_") -> None:
    """Copy the figures to ``docs/figures/<prefix><name>.png`` and the report to
    ``docs/results_paper.md`` (figure links rewritten)."""
    dst = ROOT / "docs" / "figures"
    dst.mkdir(parents=True, exist_ok=True)
    for p in figs.values():
        shutil.copy2(p, dst / f"{prefix}{Path(p).name}")
    text = md.replace("](figures/", f"](figures/{prefix}")
    (ROOT / "docs" / "results_paper.md").write_text(text)


# ----------------------------------------------------------------------------------------
# markdown
# ----------------------------------------------------------------------------------------
def render_markdown(data: Mapping, labels: Mapping[str, str], unit: tuple[float, str], figs: Mapping[str, Path], out: Path) -> str:
    div, uname = unit
    m = data["machine"]
    lines = [
        "# Paper reproduction (fig. 7-10, methods table, beyond the paper)",
        "",
        f"Generated by `{data['command']}` on {m['date']}; machine: {m['cpu']}, {m['cores']} cores, "
        f"{m['torch_threads']} torch thread(s), Python {m['python']}, torch {m['torch']}, torchrl {m['torchrl']}. "
        f"Wall time {data['timings_s']['total_s']:.0f} s (training {data['timings_s']['training_s']:.0f} s).",
        "",
        f"Run directory: `{data.get('out_dir', out)}` (per-slot data `paper_eval.json`, marl-eval `marl_eval.json`, "
        f"offline wandb run `{data.get('wandb_dir') or '-'}`).",
        "",
        "Policies: " + ", ".join(
            f"`{p['run']}` (seed {p.get('seed')}, {p.get('frames')} env-steps, {p.get('wall_time_s') or 0:.0f} s)" for p in data["policies"]
        ) + ".",
        "",
        f"Scenarios: {data['scenarios']['description']}. Every method flies its trajectory on every scenario; "
        "learned methods once per training seed. Intervals are 95 % Student-t intervals: on the paper scenario over "
        "training seeds (controllers and oracles are deterministic there: one value), over all scenarios over every "
        "(training seed, scenario) pair. Σ_k R̄(k) is the paper's objective, "
        f"{data['env']['horizon']} slots of {data['env']['dt_s']:g} s, evaluated with the exact assignment for OI.",
        "",
        "## Σ_k R̄(k) per method",
        "",
    ]
    summ = data["summary"]
    n_scen = len(data["scenarios"]["seeds"])
    rel = {k: _frac(_ci(v)) for k, v in data["relative_to_oracle"].items()}
    lines.append(markdown_table(summ, unit, n_scen, {"/ OU-OI (oracle), paired, all scenarios": rel}))
    lines += ["", "### Gains of OU-OI (paired per seed and scenario)", "",
              "| gain | reading | paper scenario | all scenarios | paper reports |", "| --- | --- | --- | --- | --- |"]
    for k, g in data["gains"].items():
        a, b = k.split("/")
        paper = {"su_oi": "+19.9 %", "ou_si_learned": "+4 %", "ou_si_oracle": "+4 %"}.get(b, "")
        lines.append(f"| {labels[a]} over {labels[b]} | {g['reading']} | {_pct(_ci(g['paper']))} | {_pct(_ci(g['all']))} | {paper} |")
    if data["learned_over_oracle"]:
        lo = data["learned_over_oracle"]
        lines += ["", f"**Learned OU-OI / oracle OU-OI**: {_frac(_ci(lo['paper']))} on the paper scenario "
                  f"(target ≥ 95 %: {'met' if lo['paper']['mean'] >= 0.95 else 'NOT met'}), "
                  f"{_frac(_ci(lo['all']))} over all scenarios."]
    lines += ["", "### The paper's ordering OU-OI ≥ OU-SI ≥ SU-OI ≥ OU-RI", ""]
    for reading, o in data["ordering"].items():
        for where in ("paper", "all"):
            lines.append(f"- {reading} trajectories, {'paper scenario' if where == 'paper' else 'all scenarios'}: "
                         + _order_text(o[where], labels))
    rel = lambda p: f"figures/{Path(p).name}"  # noqa: E731
    lines += [
        "", "## Fig. 7: training and assignment time", "",
        f"![fig7]({rel(figs['fig7'])})", "",
        "(a) Σ_k R̄(k) of the deterministic policy on the paper scenario at each training evaluation "
        "(train/sac.py's evaluator, exact assignment), mean and range over training seeds, against this run's "
        "oracle, OU-SI oracle and SU-OI; (b) assignment time per slot vs elements, "
        f"{data['assignment_time']['source']}; (c) mean training reward per env-step; (d) SAC losses.",
        "", "## Fig. 8: trajectories for path-loss exponent pairs", "",
        f"![fig8]({rel(figs['fig8'])})", "",
        "| (δ_BU, δ_UT) | policy | SU-OI | learned OU-OI | oracle OU-OI | learned / oracle | max altitude learned / oracle [m] |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in data["pathloss"]:
        lines.append(f"| ({r['pair'][0]:g}, {r['pair'][1]:g}) | {r['policy']} | {r['su_oi']:.4g} | {r['learned']:.4g} | "
                     f"{r['oracle']:.4g} | {100 * r['learned_over_oracle']:.1f} % | "
                     f"{r['max_altitude_learned']:.0f} / {r['max_altitude_oracle']:.0f} |")
    lines += ["", "(Σ_k R̄(k) in bit/s on the paper scenario.)", "",
              "## Fig. 9: R̄(k) of SU-OI, OU-RI, OU-SI, OU-OI", "", f"![fig9]({rel(figs['fig9'])})", "",
              "Left: OU-* fly the OI-trained policy's trajectory (recorded under OI, replayed under SI / RI); "
              "right: each OU-* flies the DP trajectory optimised for its own assignment. Bands: range over training seeds.",
              "", "## Fig. 10: fixed altitude vs the optimised trajectory", "", f"![fig10]({rel(figs['fig10'])})", ""]
    if data["beyond"]:
        lines += ["## Beyond the paper: rate model and phase quantisation", "",
                  f"![beyond]({rel(figs['beyond'])})", "",
                  "Bars: Σ_k R̄(k) relative to the same model's oracle OU-OI on the same scenario (paired ratio, mean "
                  "over all training seeds x scenarios; error bars: 95 % t-interval). Learned = the additive-trained OI trajectories replayed under each model (not retrained); "
                  "oracles are replanned per model (b-bit variants reuse the continuous-phase plan, since per-cell "
                  "quantised planning costs ~5x; the replay is scored with quantised phases).", "",
                  f"| model | SU-OI [{uname}] | OU-OI learned | OU-OI oracle | OU-OI/SU-OI (oracle) | OU-OI/OU-SI (oracle) | "
                  "OU-OI/OU-SI (learned traj.) | learned / oracle | paper ordering (oracle, all scenarios) |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        for b in data["beyond"]:
            s = b["summary"]
            g = b["gains"]
            bu = F.rate_unit([s["su_oi"]["all"]["mean"], s["ou_oi_oracle"]["all"]["mean"]])

            def fmt(k: str, s=s, bu=bu) -> str:
                return f"{s[k]['all']['mean'] / bu[0]:.3g} {bu[1]}" if k in s else "–"

            lo = _frac(_ci(b["learned_over_oracle"]["all"])) if b["learned_over_oracle"] else "–"
            gl = _pct(_ci(g["ou_oi_learned/ou_si_learned"]["all"])) if "ou_oi_learned/ou_si_learned" in g else "–"
            o = b["ordering"]["oracle"]["all"]
            lines.append(f"| {b['variant']} | {fmt('su_oi')} | {fmt('ou_oi_learned')} | {fmt('ou_oi_oracle')} | "
                         f"{_pct(_ci(g['ou_oi_oracle/su_oi']['all']))} | {_pct(_ci(g['ou_oi_oracle/ou_si_oracle']['all']))} | {gl} | "
                         f"{lo} | {'reproduced' if o['reproduced'] else 'not reproduced'}: "
                         f"{' > '.join(labels[k] for k in o['observed_order'])} |")
    lines += ["", "Files: `paper_eval.json` (every per-slot R̄(k), trajectory and number above), `marl_eval.json` "
              "(marl-eval format: env `marl-irs`, one algorithm per method, `return` = Σ_k R̄(k) in bit/s), "
              f"`results_paper.md`; wandb offline run: `{data.get('wandb_dir') or 'see run dir'}`.", ""]
    return "\n".join(lines)
