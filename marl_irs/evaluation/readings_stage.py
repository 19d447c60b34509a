"""The readings stage of the paper's evaluation (issue 15, items 1, 2, 4 and 5): methods tables
with OU-RI read as random phases and SU-OI read as three fixed IRSs at the paper's squares,
the gains against an SNR offset, and the oracle's grid resolution.

Every trajectory here is a controller without training (the DP oracle, the static SU, fixed
sites), so the stage needs no policy: ``python eval/paper.py preset=readings`` runs it alone.
The models of :mod:`marl_irs.evaluation.readings`; the numbers are kept per slot in
``readings_eval.json`` and every interval is over layouts (scenario seeds, n = S).
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from marl_irs.assignment import solve
from marl_irs.channel import coherent_rate, element_weights
from marl_irs.config import EnvConfig
from marl_irs.evaluation.layout_stats import layout_means, layout_summary
from marl_irs.evaluation.methods import (
    SCORE_SEED_OFFSET,
    EvalResult,
    MethodSpec,
    ReplayController,
    ScenarioSet,
    TrajectorySet,
    build_trajectories,
    score_methods,
    score_positions,
)
from marl_irs.evaluation.readings import (
    SQUARES_M,
    expected_random_phase_power,
    fixed_irs_config,
    layout_config,
    random_phase_power,
)
from marl_irs.evaluation.report import gain, ordering
from marl_irs.sim import Simulator

log = logging.getLogger(__name__)

__all__ = [
    "ReadingSpec",
    "readings_table",
    "score_random_phases",
    "slot_geometry",
]


@dataclass(frozen=True)
class ReadingSpec(MethodSpec):
    """A method of a readings table; ``assign`` names its assignment in the table."""

    assign: str = ""

    @property
    def assignment(self) -> str:  # the table's assignment column
        return self.assign or super().assignment


# ----------------------------------------------------------------------------------------
# random phases (item 1)
# ----------------------------------------------------------------------------------------
def slot_geometry(
    cfg: EnvConfig, positions: np.ndarray, seed: int
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """BS ``[3]``, UAVs ``[K, U, 3]`` and trains ``[K, M, 3]`` of every slot when
    ``positions`` ``[K+1, U, 3]`` are replayed on ``cfg`` (the states the slot's rates use)."""
    sim = Simulator(cfg.replace(assignment="equal"), 1, seed=seed, dtype=torch.float64)
    sim.reset(seed=seed)
    ctrl = ReplayController(positions)
    uavs, trains = [], []
    for _ in range(sim.horizon):
        sim.step(ctrl(sim))
        uavs.append(sim.uav[0].clone())
        trains.append(sim.train_kinematics()[0][0].clone())
    return sim.bs[0].clone(), torch.stack(uavs), torch.stack(trains)


def _association(amplitude: torch.Tensor, how: str) -> torch.Tensor:
    """``train_of [N]``: eq. 9 on the expected powers ``a²`` (``optimal``, exact, scaled to a
    maximum of 1 first) or the equal split."""
    if how == "equal":
        return solve(amplitude, "equal").train_of
    w = amplitude * amplitude
    return solve(w / w.max().clamp_min(1e-300), "exact").train_of


def score_random_phases(
    cfg: EnvConfig,
    positions: np.ndarray,
    association: str,
    seed: int,
    draws: int = 16,
) -> tuple[np.ndarray, np.ndarray]:
    """OU-RI read as random phases on the coherent model: per slot the association
    (``optimal`` | ``equal``, :func:`_association`), then ``draws`` independent uniform phase
    draws; ``R_m = B log2(1 + P_m)`` (:func:`~marl_irs.evaluation.readings.random_phase_power`).
    Returns ``E min_m R_m`` per slot ``[K]`` (mean over draws) and ``E R_m`` ``[K, M]``."""
    if association not in ("optimal", "equal"):
        raise ValueError(f"association = {association!r} must be 'optimal' or 'equal'")
    if not 1 <= int(draws) <= 100_000:
        raise ValueError(f"draws = {draws} must be in [1, 100000]")
    bs, uavs, trains = slot_geometry(cfg, positions, seed)
    gen = torch.Generator().manual_seed(int(seed))
    mins, rates = [], []
    for k in range(uavs.shape[0]):
        a = element_weights(bs, uavs[k], trains[k], cfg.channel, "coherent")  # [N, M]
        train_of = _association(a, association)
        theta = 2 * torch.pi * torch.rand(int(draws), a.shape[0], generator=gen, dtype=a.dtype)
        p = random_phase_power(
            a.expand(int(draws), *a.shape), train_of.expand(int(draws), -1), theta
        )
        r = coherent_rate(p.sqrt(), cfg.channel)  # [D, M]
        mins.append(float(r.amin(-1).mean()))
        rates.append(r.mean(0).numpy())
    return np.asarray(mins), np.stack(rates)


def expected_power_check(cfg: EnvConfig, positions: np.ndarray, seed: int) -> float:
    """Σ_k min_m E P_m / Σ_k min_m (Σ a)² on the optimal association: how much of the
    co-phased power random phases keep in expectation (≈ 1/N per train for equal elements)."""
    bs, uavs, trains = slot_geometry(cfg, positions, seed)
    num = den = 0.0
    for k in range(uavs.shape[0]):
        a = element_weights(bs, uavs[k], trains[k], cfg.channel, "coherent")
        t = _association(a, "optimal")
        num += float(expected_random_phase_power(a, t).min())
        onehot = torch.nn.functional.one_hot(t, a.shape[1]).to(a.dtype)
        den += float(((a * onehot).sum(0) ** 2).min())
    return num / den if den > 0 else float("nan")


# ----------------------------------------------------------------------------------------
# a readings table: one layout, one rate model
# ----------------------------------------------------------------------------------------
def _methods(model: str, squares: bool) -> list[ReadingSpec]:
    rows = [ReadingSpec("su_oi", "SU-OI (one UAV, SU point)", "su", "OI", "baseline")]
    if squares:
        rows.append(
            ReadingSpec(
                "su_oi_fixed3",
                "SU-OI (three fixed IRSs at the squares)",
                "fixed3",
                "OI",
                "baseline",
                assign="fast",
            )
        )
    rows.append(
        ReadingSpec("ou_ri_oracle", "OU-RI (random association)", "oracle:equal", "RI", "oracle")
    )
    if model == "coherent":
        rows += [
            ReadingSpec(
                "ou_ri_phase_oi",
                "OU-RI (random phases, optimal association)",
                "additive:oracle:fast",
                "RI",
                "oracle",
                assign="random phases, exact",
            ),
            ReadingSpec(
                "ou_ri_phase_si",
                "OU-RI (random phases, equal association)",
                "additive:oracle:equal",
                "RI",
                "oracle",
                assign="random phases, equal",
            ),
        ]
    rows += [
        ReadingSpec("ou_si_oracle", "OU-SI (oracle traj.)", "oracle:equal", "SI", "oracle"),
        ReadingSpec("ou_oi_oracle", "OU-OI (oracle)", "oracle:fast", "OI", "oracle"),
    ]
    return rows


def _fixed_positions(cfg: EnvConfig, sites: Sequence[Sequence[float]], s_n: int) -> np.ndarray:
    """``[1, S, K+1, 3, 3]``: the sites at every slot (hovering)."""
    p = np.asarray(sites, dtype=float)
    return np.broadcast_to(p, (1, s_n, cfg.horizon + 1, *p.shape)).copy()


def _chains(methods: Sequence[ReadingSpec]) -> dict[str, list[str]]:
    """The paper's ordering OU-OI ≥ OU-SI ≥ SU-OI ≥ OU-RI once per SU and RI reading."""
    keys = [m.key for m in methods]
    sus = [k for k in ("su_oi", "su_oi_fixed3") if k in keys]
    ris = [k for k in ("ou_ri_oracle", "ou_ri_phase_oi", "ou_ri_phase_si") if k in keys]
    return {f"{su} / {ri}": ["ou_oi_oracle", "ou_si_oracle", su, ri] for su in sus for ri in ris}


def readings_table(
    base: EnvConfig,
    layout: str,
    model: str,
    scen: ScenarioSet,
    grid_kw: dict,
    draws: int = 16,
    plans: dict | None = None,
) -> dict:
    """The methods of :func:`_methods` on ``layout`` under ``model`` (``additive`` |
    ``coherent``) over the scenario seeds: per-slot data, summary, gains and orderings, every
    ``all`` interval over layouts. ``plans`` caches oracle trajectories per (layout, model)."""
    if model not in ("additive", "coherent"):
        raise ValueError(f"model = {model!r} must be 'additive' or 'coherent'")
    plans = {} if plans is None else plans
    cfg = layout_config(base, layout).replace(rate_model=model, phase_bits=None)
    squares = layout == "squares"
    methods = _methods(model, squares)

    def plan(c: EnvConfig, key: tuple) -> TrajectorySet:
        if key not in plans:
            plans[key] = build_trajectories(
                c, scen, ["su", "oracle:fast", "oracle:equal"], grid_kw=grid_kw
            )
        return plans[key]

    tr = plan(cfg, (layout, model))
    positions = dict(tr.positions)
    if model == "coherent":  # random phases: the DP of the expected power (additive weights)
        add = plan(cfg.replace(rate_model="additive"), (layout, "additive"))
        positions.update({f"additive:{k}": v for k, v in add.positions.items()})
    if squares:
        positions["fixed3"] = _fixed_positions(cfg, SQUARES_M, len(scen.seeds))
    trajs = TrajectorySet(positions)
    plain = [
        m for m in methods if m.key not in ("su_oi_fixed3", "ou_ri_phase_oi", "ou_ri_phase_si")
    ]
    res = score_methods(cfg, scen, plain, trajs)
    mins, rates = dict(res.min_rate_bps), dict(res.rates_bps)
    for m in methods:
        if m.key in mins:
            continue
        rows_m, rows_r = [], []
        for j, s in enumerate(scen.seeds):
            c_s, seed = scen.config(cfg, s), SCORE_SEED_OFFSET + s
            if m.key == "su_oi_fixed3":
                mr, rt = score_positions(
                    fixed_irs_config(c_s), positions["fixed3"][0, j], "fast", seed
                )
            else:
                how = "optimal" if m.key == "ou_ri_phase_oi" else "equal"
                mr, rt = score_random_phases(c_s, positions[m.trajectory][0, j], how, seed, draws)
            rows_m.append(mr)
            rows_r.append(rt)
        mins[m.key] = np.stack(rows_m)[None]
        rates[m.key] = np.stack(rows_r)[None]
    order = [m.key for m in methods]
    full = EvalResult(
        cfg, scen, tuple(methods), {k: mins[k] for k in order}, {k: rates[k] for k in order}, trajs
    )
    return _table_entry(full, layout, model, draws)


def _table_entry(res: EvalResult, layout: str, model: str, draws: int) -> dict:
    lm = layout_means(res)
    keys = [m.key for m in res.methods]
    dens = [k for k in ("su_oi", "su_oi_fixed3", "ou_si_oracle") if k in keys]
    gains = {
        f"ou_oi_oracle/{b}": {
            "paper": gain(res, "ou_oi_oracle", b, 0).to_dict() | {"unit": "one value"},
            "all": gain(lm, "ou_oi_oracle", b).to_dict() | {"unit": "layout"},
        }
        for b in dens
    }
    orders = {
        name: {"paper": ordering(res, chain, 0), "all": ordering(lm, chain)}
        for name, chain in _chains(res.methods).items()
    }
    return {
        "layout": layout,
        "model": model,
        "random_phase_draws": draws,
        "config": res.cfg.to_dict(),
        "methods": [dataclasses.asdict(m) | {"assignment": m.assignment} for m in res.methods],
        "labels": {m.key: m.label for m in res.methods},
        "min_rate_bps": {k: v.tolist() for k, v in res.min_rate_bps.items()},
        "summary": layout_summary(res),
        "gains": gains,
        "ordering": orders,
    }


def readings_stage(opts: Mapping, base: EnvConfig, scen: ScenarioSet, grid_kw: dict) -> dict:
    """The ``readings`` options: ``tables`` (``[layout, model]`` pairs), ``draws``,
    ``magnitude`` (:func:`marl_irs.evaluation.magnitude.magnitude_sweep`) and ``grid_check``
    (:func:`marl_irs.evaluation.magnitude.grid_resolution`)."""
    from marl_irs.evaluation.magnitude import grid_resolution, magnitude_sweep

    r = opts.get("readings") or {}
    if not r.get("enabled", True):
        return {}
    draws = int(r.get("draws", 16))
    plans: dict = {}
    tables = [
        readings_table(base, str(lay), str(mod), scen, grid_kw, draws, plans)
        for lay, mod in (r.get("tables") or [["paper", "coherent"], ["squares", "additive"]])
    ]
    out = {"tables": tables}
    mag = r.get("magnitude") or {}
    if mag.get("enabled", True):
        out["magnitude"] = magnitude_sweep(base, mag)
    gc = r.get("grid_check") or {}
    if gc.get("enabled", True):
        out["grid_check"] = grid_resolution(base, gc.get("grids") or [[27.5, 50.0], [13.75, 25.0]])
    return out
