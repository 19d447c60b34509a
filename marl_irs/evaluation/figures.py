"""Figures of the paper report (fig. 7-10, beyond the paper) and of the scaling study.

Every function takes plain arrays, writes one PNG and returns its path; none computes a
result (the numbers come from :mod:`marl_irs.evaluation.methods` and the run logs).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

__all__ = [
    "band",
    "rate_unit",
    "fig7",
    "fig8",
    "rbar_figure",
    "beyond_figure",
    "scaling_figure",
]


def rate_unit(values) -> tuple[float, str]:
    """A readable unit for rates ``values`` (bit/s): ``(divisor, name)``."""
    arr = np.abs(
        np.asarray(
            [v for v in np.ravel(np.asarray(values, dtype=float)) if np.isfinite(v)] or [1.0]
        )
    )
    top = float(arr.max()) if arr.size else 1.0
    for div, name in ((1e9, "Gbit/s"), (1e6, "Mbit/s"), (1e3, "kbit/s")):
        if top >= div:
            return div, name
    return 1.0, "bit/s"


_COLORS = {
    "SU-OI": "tab:gray",
    "OU-RI": "tab:red",
    "OU-SI": "tab:orange",
    "OU-OI": "tab:blue",
    "oracle": "tab:green",
    "learned": "tab:blue",
}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: str | Path, dpi: int = 110) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi, bbox_inches="tight")
    _plt().close(fig)
    return path


def _steps_axis(ax) -> None:
    """Env-step axis ticks as 50k, 1.2M."""
    from matplotlib.ticker import FuncFormatter

    def f(x, _pos):
        if abs(x) >= 1e6:
            return f"{x / 1e6:g}M"
        if abs(x) >= 1e3:
            return f"{x / 1e3:g}k"
        return f"{x:g}"

    ax.xaxis.set_major_formatter(FuncFormatter(f))


def band(
    curves: Sequence[tuple[np.ndarray, np.ndarray]],
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Curves ``(x_i, y_i)`` of several seeds on their common x: ``(x, mean, min, max)`` per x
    over the seeds that logged that x (the figures draw the seed range; intervals are in the
    tables)."""
    xs = sorted({float(x) for c in curves for x in c[0]})
    m, lo, hi = [], [], []
    for x in xs:
        vals = [
            float(y[np.argmin(np.abs(cx - x))])
            for cx, y in curves
            if len(cx) and np.min(np.abs(cx - x)) < 1e-9
        ]
        vals = [v for v in vals if np.isfinite(v)]
        m.append(float(np.mean(vals)) if vals else np.nan)
        lo.append(float(np.min(vals)) if vals else np.nan)
        hi.append(float(np.max(vals)) if vals else np.nan)
    return np.asarray(xs), np.asarray(m), np.asarray(lo), np.asarray(hi)


def _plot_band(ax, curves, label, color=None, scale=1.0):
    if not curves:
        return
    x, m, lo, hi = band(curves)
    (line,) = ax.plot(
        x, m / scale, label=f"{label} (mean, range of {len(curves)} seeds)", color=color
    )
    if len(curves) > 1:
        ax.fill_between(x, lo / scale, hi / scale, color=line.get_color(), alpha=0.2, lw=0)


def fig7(
    path: str | Path,
    *,
    convergence: Sequence[tuple[np.ndarray, np.ndarray]],
    references: Mapping[str, float],
    assignment_time: Mapping[str, tuple[Sequence[int], Sequence[float]]],
    reward: Sequence[tuple[np.ndarray, np.ndarray]],
    losses: Mapping[str, Sequence[tuple[np.ndarray, np.ndarray]]],
    assignment_source: str = "",
) -> Path:
    """Fig. 7: (a) convergence, (b) assignment time vs elements, (c) reward, (d) losses."""
    plt = _plt()
    fig, ax = plt.subplots(2, 2, figsize=(11, 7.5))
    a = ax[0, 0]
    div, uname = rate_unit([y for _, ys in convergence for y in ys] + list(references.values()))
    _plot_band(a, convergence, "learned OU-OI", color=_COLORS["learned"], scale=div)
    styles = ["--", ":", "-.", (0, (1, 3))]
    for i, (name, v) in enumerate(references.items()):
        a.axhline(
            v / div,
            ls=styles[i % len(styles)],
            color="k" if "oracle" in name else "0.5",
            lw=1,
            label=name,
        )
    a.set_xlabel("env-steps")
    _steps_axis(a)
    a.set_ylabel(f"Σ_k R̄(k) on the paper scenario [{uname}]")
    a.set_title("(a) convergence (deterministic policy, exact OI)", fontsize=10)
    a.legend(fontsize=7)
    b = ax[0, 1]
    for name, (n, t) in assignment_time.items():
        b.plot(n, np.asarray(t) * 1e3, "o-", label=name)
    b.set_xscale("log")
    b.set_yscale("log")
    b.set_xlabel("IRS elements N (4 trains)")
    b.set_ylabel("time per slot [ms]")
    b.set_title("(b) assignment time vs reflectors", fontsize=10)
    if assignment_source:
        b.text(
            0.01, 0.99, assignment_source, transform=b.transAxes, fontsize=6, va="top", wrap=True
        )
    b.legend(fontsize=7)
    c = ax[1, 0]
    _plot_band(c, reward, "mean reward per env-step", color="tab:purple")
    c.set_xlabel("env-steps")
    _steps_axis(c)
    c.set_ylabel("reward (R̄(k) / SU scale − penalties)")
    c.set_title("(c) training reward")
    c.legend(fontsize=7)
    d = ax[1, 1]
    for name, curves in losses.items():
        _plot_band(d, curves, name)
    d.set_xlabel("env-steps")
    _steps_axis(d)
    d.set_ylabel("loss")
    d.set_yscale("symlog", linthresh=1e-2)
    d.set_title("(d) SAC losses")
    d.legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


def fig8(path: str | Path, panels: Sequence[Mapping]) -> Path:
    """Fig. 8: per panel (a path-loss pair) the 3-D and top views.

    Each panel: ``title``, ``bs [3]``, ``tracks [T, P, 3]``, ``trains [K+1, M, 3]`` (train
    positions per slot), ``paths`` = ``{label: [K+1, 3]}`` (one UAV).
    """
    plt = _plt()
    n = len(panels)
    fig = plt.figure(figsize=(4.6 * n, 8.4))
    for i, p in enumerate(panels):
        ax3 = fig.add_subplot(2, n, i + 1, projection="3d")
        top = fig.add_subplot(2, n, n + i + 1)
        bs = np.asarray(p["bs"])
        trains = np.asarray(p["trains"])  # [K+1, M, 3]
        allx = [bs[0]] + [q[:, 0] for q in p["paths"].values()]
        ally = [bs[1]] + [q[:, 1] for q in p["paths"].values()]
        x0 = min(min(float(np.min(v)) for v in allx) - 250, float(bs[0]) - 600)
        x1 = max(max(float(np.max(v)) for v in allx) + 250, float(bs[0]) + 600)
        y0 = min(min(float(np.min(v)) for v in ally), float(trains[..., 1].min())) - 60
        y1 = max(float(np.max(v)) for v in ally) + 60
        for tr in np.asarray(p["tracks"]):
            keep = (tr[:, 0] >= x0 - 1e3) & (tr[:, 0] <= x1 + 1e3)
            seg = tr[keep] if keep.sum() >= 2 else tr
            ax3.plot(np.clip(seg[:, 0], x0, x1), seg[:, 1], 0 * seg[:, 0], color="0.6", lw=1)
            top.plot(seg[:, 0], seg[:, 1], color="0.6", lw=1)
        for m in range(trains.shape[1]):
            tx, ty = trains[:, m, 0], trains[:, m, 1]
            vis = (tx >= x0) & (tx <= x1)
            top.plot(tx[vis], ty[vis], ".", ms=2, color="0.3")
            ax3.plot(tx[vis], ty[vis], 0 * tx[vis], ".", ms=1.5, color="0.3")
        ax3.scatter([bs[0]], [bs[1]], [bs[2]], marker="^", s=60, color="k")
        top.plot(bs[0], bs[1], "k^", ms=9, label="BS")
        for j, (label, q) in enumerate(p["paths"].items()):
            q = np.asarray(q)
            color = f"C{j}"
            ax3.plot(q[:, 0], q[:, 1], q[:, 2], "-", color=color, label=label)
            ax3.scatter([q[0, 0]], [q[0, 1]], [q[0, 2]], color=color, s=12)
            top.plot(q[:, 0], q[:, 1], "-", color=color, label=label)
            top.plot(q[0, 0], q[0, 1], "o", color=color, ms=4)
            top.plot(q[-1, 0], q[-1, 1], "s", color=color, ms=4)
        ax3.set_xlim(x0, x1)
        ax3.set_ylim(y0, y1)
        ax3.set_zlim(0, max(360.0, max(float(np.max(q[:, 2])) for q in p["paths"].values())))
        ax3.set_xlabel("x [m]")
        ax3.set_ylabel("y [m]")
        ax3.set_zlabel("z [m]")
        ax3.set_title(p["title"], fontsize=9)
        top.set_xlim(x0, x1)
        top.set_ylim(y0, y1)
        top.set_xlabel("x [m]")
        top.set_ylabel("y [m]")
        top.set_title("top view (o start, ■ end; dots: trains each slot)", fontsize=8)
        top.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    return _save(fig, path)


def rbar_figure(
    path: str | Path,
    panels: Sequence[tuple[str, Mapping[str, np.ndarray]]],
    suptitle: str = "",
    log_row: bool = True,
) -> Path:
    """R̄(k) over slots. Each panel ``(title, {label: [R, K]})``; R > 1 draws mean and range.
    ``log_row`` adds the same panels with a logarithmic y axis below (R̄ spans decades)."""
    plt = _plt()
    rows = 2 if log_row else 1
    fig, axes = plt.subplots(
        rows, len(panels), figsize=(6.2 * len(panels), 4.0 * rows), squeeze=False
    )
    div, uname = rate_unit(np.concatenate([np.ravel(y) for _, ser in panels for y in ser.values()]))
    for row in range(rows):
        for ax, (title, series) in zip(axes[row], panels):
            for label, y in series.items():
                y = np.atleast_2d(np.asarray(y)) / div
                k = np.arange(1, y.shape[1] + 1)
                (line,) = ax.plot(
                    k,
                    y.mean(0),
                    label=label + (f" (mean of {y.shape[0]})" if y.shape[0] > 1 else ""),
                )
                if y.shape[0] > 1:
                    ax.fill_between(k, y.min(0), y.max(0), color=line.get_color(), alpha=0.2, lw=0)
            ax.set_xlabel("slot k [s]")
            ax.set_ylabel(f"R̄(k) = min_m R_m(k) [{uname}]")
            if row == 1:
                ax.set_yscale("log")
                ax.set_title("(log scale)", fontsize=9)
            else:
                ax.set_title(title, fontsize=10)
                ax.legend(fontsize=7)
    if suptitle:
        fig.suptitle(suptitle, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def beyond_figure(
    path: str | Path,
    variants: Sequence[str],
    methods: Sequence[str],
    values: np.ndarray,
    errors: np.ndarray | None = None,
    ylabel: str = "Σ_k R̄(k) / OU-OI (oracle), same model and scenario",
) -> Path:
    """Grouped bars: ``values [V, Mth]`` per rate-model variant and method."""
    plt = _plt()
    v_n, m_n = values.shape
    fig, ax = plt.subplots(figsize=(max(8, 1.6 * v_n + 2), 4.2))
    w = 0.8 / m_n
    for j, name in enumerate(methods):
        xs = np.arange(v_n) + (j - (m_n - 1) / 2) * w
        ax.bar(
            xs,
            values[:, j],
            w,
            label=name,
            yerr=None if errors is None else errors[:, j],
            capsize=2,
        )
    ax.set_xticks(np.arange(v_n))
    ax.set_xticklabels(variants, fontsize=8)
    ax.set_ylabel(ylabel, fontsize=9)
    ax.legend(fontsize=7, ncol=4, loc="upper center", bbox_to_anchor=(0.5, -0.18))
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)


def scaling_figure(path: str | Path, rows: Sequence[Mapping]) -> Path:
    """Scaling study: per ``(n_train, elements)`` a line over ``n_uav`` for (a) Σ R̄ of the
    learned policy relative to the best controller, (b) env-steps/s, (c) assignment time, and
    (d) the training curves (learned / best controller against wall time) with the target.
    ``rows``: one dict per sweep point (see :mod:`.scaling`)."""
    plt = _plt()
    fig, ax = plt.subplots(2, 2, figsize=(11, 7.5))
    keys = sorted({(r["n_train"], r["n_elements_per_uav"]) for r in rows})
    uavs = sorted({r["n_uav"] for r in rows})
    for i, (m, n_el) in enumerate(keys):
        sel = sorted(
            (r for r in rows if r["n_train"] == m and r["n_elements_per_uav"] == n_el),
            key=lambda r: r["n_uav"],
        )
        u = [r["n_uav"] for r in sel]
        lab = f"M={m} trains, N={n_el}/UAV"
        c = f"C{i}"
        ax[0, 0].plot(u, [r["learned_over_best"] for r in sel], "o-", color=c, label=lab)
        ax[0, 1].plot(u, [r["env_steps_per_s"] for r in sel], "o-", color=c, label=lab)
        ax[1, 0].plot(u, [r["assign_ms"]["fast"] for r in sel], "o-", color=c, label=lab + " fast")
        ax[1, 0].plot(
            u, [r["assign_ms"]["exact"] for r in sel], "s--", color=c, label=lab + " exact"
        )
        styles = ["-", "--", ":", "-."]
        for j, r in enumerate(sel):
            cv = r.get("curve")
            best = r["objective_bps"].get(r["best_controller"], 0.0)
            if not cv or best <= 0:
                continue
            t = np.asarray(cv[0], dtype=float) / max(1, r["train_frames"]) * r["train_wall_s"]
            ax[1, 1].plot(
                t,
                np.asarray(cv[1], dtype=float) / best,
                styles[j % len(styles)],
                color=c,
                label=f"{r['n_uav']} UAV, M={m}, N={n_el}",
            )
    ax[0, 0].axhline(1.0, color="k", lw=0.8, ls=":")
    ax[0, 0].set_ylabel("learned Σ R̄ / best controller")
    ax[0, 0].set_title("(a) learned policy vs best controller (paper layout)")
    ax[0, 1].set_ylabel("env-steps/s (fast assignment, batch 64)")
    ax[0, 1].set_yscale("log")
    ax[0, 1].set_title("(b) simulator throughput")
    ax[1, 0].set_ylabel("assignment time per slot [ms]")
    ax[1, 0].set_yscale("log")
    ax[1, 0].set_title("(c) assignment time (all UAVs' elements jointly)")
    frac = rows[0].get("target_fraction", 0.9) if rows else 0.9
    ax[1, 1].axhline(frac, color="k", lw=0.8, ls=":", label=f"target {frac:.0%}")
    ax[1, 1].set_xlabel("training wall time [s] (run average rate)")
    ax[1, 1].set_ylabel("eval Σ R̄ / best controller")
    ax[1, 1].set_title("(d) training curves and the time-to-target line")
    for a in (ax[0, 0], ax[0, 1], ax[1, 0]):
        a.set_xlabel("UAVs")
        a.set_xscale("log", base=2)
        a.set_xticks(uavs)
        a.set_xticklabels([str(v) for v in uavs])
    for a in ax.flat:
        a.legend(fontsize=6)
        a.grid(alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)
