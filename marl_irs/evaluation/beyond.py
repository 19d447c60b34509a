"""Beyond the paper: the paper's core methods under the coherent rate model, b-bit phases and
the ``realistic`` env preset (``configs/env/realistic.yaml``), and their figure."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from marl_irs.config import EnvConfig, env_config_from_dict
from marl_irs.evaluation import figures as F
from marl_irs.evaluation.layout_stats import layout_statistics, layout_summary
from marl_irs.evaluation.machine import ROOT
from marl_irs.evaluation.methods import (
    EvalResult,
    MethodSpec,
    ScenarioSet,
    TrajectorySet,
    build_trajectories,
    paper_methods,
    score_methods,
)
from marl_irs.evaluation.paper_stages import trajectory_kinds

#: the methods of the figure, in its order
SHOWN = (
    "su_oi",
    "ou_ri_learned",
    "ou_si_learned",
    "ou_oi_learned",
    "ou_ri_oracle",
    "ou_si_oracle",
    "ou_oi_oracle",
)


def env_yaml_config(name: str) -> EnvConfig | None:
    """``configs/env/<name>.yaml`` as an :class:`EnvConfig`, or None if there is no such file."""
    path = ROOT / "configs" / "env" / f"{name}.yaml"
    if not path.is_file():
        return None
    from omegaconf import OmegaConf

    data = OmegaConf.to_container(OmegaConf.load(path), resolve=True) or {}
    return env_config_from_dict({k: v for k, v in data.items() if k != "defaults"})


def _entry(variant: str, config: dict, rv: EvalResult) -> dict:
    return {
        "variant": variant,
        "config": config,
        "summary": layout_summary(rv),  # "all": the layout (scenario seed) as the unit
        **layout_statistics(rv),
    }


def _rate_model_variants(
    base: EnvConfig,
    scen: ScenarioSet,
    core: Sequence[MethodSpec],
    res: EvalResult,
    trajs: TrajectorySet,
    actors: Sequence,
    grid_kw: dict,
    phase_bits: Sequence,
) -> list[dict]:
    """The additive model (the paper's, rescored from ``res``) and the coherent one with each
    of ``phase_bits`` (oracles replanned per model, b-bit variants reuse the continuous plan)."""
    variants = [("additive (paper)", base)]
    for bits in phase_bits:
        c = base.replace(rate_model="coherent", phase_bits=None if bits is None else int(bits))
        phases = "continuous" if bits is None else f"{int(bits)}-bit"
        variants.append((f"coherent, {phases} phases", c))
    plan_cache: dict[EnvConfig, TrajectorySet] = {}
    out = []
    for name, c in variants:
        if c == base:
            rv = EvalResult(
                base,
                scen,
                tuple(core),
                {m.key: res.min_rate_bps[m.key] for m in core},
                {m.key: res.rates_bps[m.key] for m in core},
                trajs,
            )
        else:
            pc = c.replace(phase_bits=None)
            if pc not in plan_cache:
                reuse = TrajectorySet({k: trajs.positions[k] for k in ("su", "learned")})
                kinds = trajectory_kinds(core)
                plan_cache[pc] = build_trajectories(
                    pc, scen, kinds, actors=actors, grid_kw=grid_kw, reuse=reuse
                )
            rv = score_methods(c, scen, core, plan_cache[pc])
        config = {"rate_model": c.rate_model, "phase_bits": c.phase_bits}
        out.append(_entry(name, config, rv))
    return out


def _realistic_variant(
    base: EnvConfig,
    scen: ScenarioSet,
    core: Sequence[MethodSpec],
    actors: Sequence,
    grid_kw: dict,
    r_opts: Mapping,
) -> dict | None:
    """The ``realistic`` preset (None without its YAML): learned = the paper policy flown
    closed-loop when the UAV and train counts match; OI scored with ``oi_assignment``."""
    rc = env_yaml_config("realistic")
    if rc is None:
        return None
    rc = rc.replace(reward="minrate", layout="paper")
    use_learned = rc.n_uav == base.n_uav and rc.n_train == base.n_train
    core_r = [m for m in core if use_learned or m.trajectory != "learned"]
    seeds = tuple(range(int(r_opts.get("scenarios", 1))))
    scen_r = ScenarioSet(seeds, scen.jitter_train_m, scen.jitter_bs_m)
    grid_r = {**grid_kw, **{k: v for k, v in (r_opts.get("grid") or {}).items() if v is not None}}
    oi = str(r_opts.get("oi_assignment", "fast"))
    kinds = trajectory_kinds(core_r)
    tr_r = build_trajectories(rc, scen_r, kinds, actors=actors, grid_kw=grid_r, fly_assignment=oi)
    rv = score_methods(rc, scen_r, core_r, tr_r, assignment_of={"OI": oi})
    variant = "realistic preset (configs/env/realistic.yaml)"
    if use_learned:
        variant += " — learned = paper policy flown closed-loop"
    config = {
        "rate_model": rc.rate_model,
        "phase_bits": rc.phase_bits,
        "n_elements": rc.n_elements,
        "pathloss": rc.channel.pathloss,
        "oi_assignment": oi,
        "scenarios": list(scen_r.seeds),
        "grid_kw": grid_r,
    }
    return _entry(variant, config, rv)


def beyond_stage(
    opts: Mapping,
    base: EnvConfig,
    scen: ScenarioSet,
    res: EvalResult,
    trajs: TrajectorySet,
    actors: Sequence,
    grid_kw: dict,
    ri_plan: str,
) -> list[dict]:
    """One entry per variant (``beyond`` options): summary, gains, ordering, fractions."""
    b_opts = opts.get("beyond") or {}
    if not b_opts.get("enabled", True):
        return []
    core = [m for m in paper_methods(ri_plan, False) if m.key != "random_oi"]
    bits = b_opts.get("phase_bits") or []
    out = _rate_model_variants(base, scen, core, res, trajs, actors, grid_kw, bits)
    if b_opts.get("realistic", True):
        r_opts = b_opts.get("realistic_opts") or {}
        entry = _realistic_variant(base, scen, core, actors, grid_kw, r_opts)
        if entry is not None:
            out.append(entry)
    return out


def beyond_figure(beyond: Sequence[Mapping], labels: Mapping[str, str], fig_dir: Path) -> Path:
    """Bars: every :data:`SHOWN` method relative to its model's oracle OU-OI, per variant."""
    vals = np.full((len(beyond), len(SHOWN)), np.nan)
    errs = np.full_like(vals, np.nan)
    for i, b in enumerate(beyond):
        for j, k in enumerate(SHOWN):
            if k in b["relative_to_oracle"]:
                r = b["relative_to_oracle"][k]
                vals[i, j] = r["mean"]
                errs[i, j] = 0.5 * (r["hi"] - r["lo"])
    names = [
        b["variant"].split(" — ")[0].split(" (configs")[0].replace(", ", ",\n") for b in beyond
    ]
    path = fig_dir / "beyond_rate_models.png"
    return F.beyond_figure(path, names, [labels.get(k, k) for k in SHOWN], vals, errs)
