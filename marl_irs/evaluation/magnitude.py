"""Where the paper's magnitudes come from (issue 15, item 4) and how far a finer grid moves the
DP oracle (item 5).

:func:`magnitude_sweep`: the gains of OU-OI over SU-OI and over OU-SI against an SNR offset
(every element SNR times ``10^(offset/10)``,
:func:`~marl_irs.evaluation.readings.snr_offset_config`)
on the paper and the convoy layouts, with controllers that need no training: the DP oracle
(coarse grid) planned per offset for OI (``fast``) and SI (``equal``), the static SU; scored
with ``exact`` (OI) and ``equal`` (SI) on scenario 0. At table 1's values ``g ~ 1e-8``, so
``log2(1 + g)`` is linear and the gains are SNR ratios; as the offset grows the rate becomes
logarithmic in the SNR and the gains shrink.

:func:`grid_resolution`: the oracle OU-OI on the paper scenario for several DP grids.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import torch

from marl_irs.config import EnvConfig
from marl_irs.controllers import plan_oracle
from marl_irs.evaluation.methods import (
    MethodSpec,
    ScenarioSet,
    build_trajectories,
    score_methods,
    score_positions,
)
from marl_irs.evaluation.readings import layout_config, snr_offset_config
from marl_irs.sim import Simulator

__all__ = ["grid_resolution", "magnitude_figure", "magnitude_sweep"]

_METHODS = (
    MethodSpec("su_oi", "SU-OI", "su", "OI", "baseline"),
    MethodSpec("ou_si_oracle", "OU-SI (oracle traj.)", "oracle:equal", "SI", "oracle"),
    MethodSpec("ou_oi_oracle", "OU-OI (oracle)", "oracle:fast", "OI", "oracle"),
)


def magnitude_sweep(base: EnvConfig, opts: Mapping) -> dict:
    """Options: ``offsets_db`` (default 0, 20, …, 160), ``layouts`` (default paper, convoy),
    ``grid`` (oracle grid, default 55 m × 50 m). Returns per layout and offset the three
    objectives and the two gains."""
    offsets = [float(x) for x in (opts.get("offsets_db") or range(0, 161, 20))]
    layouts = [str(x) for x in (opts.get("layouts") or ["paper", "convoy"])]
    grid_kw = dict(opts.get("grid") or {"xy_step_m": 55.0, "z_step_m": 50.0})
    one = ScenarioSet((0,))
    out: dict = {"offsets_db": offsets, "grid_kw": grid_kw, "layouts": {}}
    t0 = time.perf_counter()
    for lay in layouts:
        c0 = layout_config(base.replace(reward="minrate"), lay)
        rows = []
        for off in offsets:
            c = snr_offset_config(c0, off)
            kinds = ["su", "oracle:fast", "oracle:equal"]
            tr = build_trajectories(c, one, kinds, grid_kw=grid_kw)
            res = score_methods(c, one, _METHODS, tr)
            obj = {m.key: float(res.objective(m.key)[0, 0]) for m in _METHODS}
            oi = obj["ou_oi_oracle"]
            rows.append(
                {
                    "offset_db": off,
                    "tx_power_dbm": c.channel.tx_power_dbm,
                    "noise_power_dbm": c.channel.noise_power_dbm,
                    "objective_bps": obj,
                    "gain_over_su_oi": oi / obj["su_oi"] - 1 if obj["su_oi"] > 0 else np.nan,
                    "gain_over_ou_si": (
                        oi / obj["ou_si_oracle"] - 1 if obj["ou_si_oracle"] > 0 else np.nan
                    ),
                }
            )
        out["layouts"][lay] = {"horizon": c0.horizon, "train": c0.train.__dict__, "rows": rows}
    out["seconds"] = time.perf_counter() - t0
    return out


def magnitude_figure(mag: Mapping, path: Path) -> Path:
    """Gains (%, log axis) against the SNR offset, one panel per layout, the paper's +19.9 % /
    +4 % as dashed lines."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lays = list(mag["layouts"])
    fig, axes = plt.subplots(1, len(lays), figsize=(5.2 * len(lays), 3.8), squeeze=False)
    for ax, lay in zip(axes[0], lays):
        rows = mag["layouts"][lay]["rows"]
        x = [r["offset_db"] for r in rows]
        for key, lab, col in (
            ("gain_over_su_oi", "OU-OI over SU-OI", "C0"),
            ("gain_over_ou_si", "OU-OI over OU-SI", "C1"),
        ):
            y = np.array([100 * r[key] for r in rows], dtype=float)
            ax.plot(x, np.where(y > 0, y, np.nan), "o-", color=col, label=lab)
        ax.axhline(19.9, color="C0", ls="--", lw=0.8, label="paper: +19.9 %")
        ax.axhline(4.0, color="C1", ls="--", lw=0.8, label="paper: +4 %")
        ax.set_yscale("log")
        ax.set_xlabel("SNR offset [dB] (every element SNR × 10^(offset/10))")
        ax.set_ylabel("gain of OU-OI [%]")
        ax.set_title(f"{lay} layout ({mag['layouts'][lay]['horizon']} slots)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def grid_resolution(base: EnvConfig, grids: Sequence[Sequence[float]]) -> list[dict]:
    """The oracle OU-OI (planned with ``fast``, scored with ``exact``) on the paper scenario for
    each ``(xy_step_m, z_step_m)`` grid: Σ_k R̄(k) and the planning time."""
    cfg = base.replace(reward="minrate", layout="paper")
    rows = []
    for xy, z in grids:
        sim = Simulator(cfg, 1, seed=0)
        sim.reset(seed=0)
        t0 = time.perf_counter()
        plan = plan_oracle(
            sim, 0, grid_kw={"xy_step_m": float(xy), "z_step_m": float(z)}, method="fast"
        )
        sec = time.perf_counter() - t0
        mr, _ = score_positions(cfg, plan.positions.double().cpu().numpy(), "exact", 10_000)
        rows.append(
            {
                "xy_step_m": float(xy),
                "z_step_m": float(z),
                "objective_bps": float(mr.sum()),
                "plan_s": sec,
            }
        )
    torch.set_num_threads(torch.get_num_threads())
    return rows
