"""Rendering of one environment of a :class:`marl_irs.sim.Simulator` (matplotlib, Agg).

:func:`render_frame` draws a top view (tracks, trains with their heading, BS, UAV paths and
positions), the UAVs' altitude over the episode within the band, and the element split per
train (stacked by UAV, with each train's rate), and returns the figure as an RGB array.
"""

from __future__ import annotations

import numpy as np
import torch
from matplotlib.figure import Figure

__all__ = ["label_levels", "render_frame", "show_frame"]

_UAV_COLOURS = (
    "tab:blue",
    "tab:orange",
    "tab:green",
    "tab:red",
    "tab:purple",
    "tab:brown",
    "tab:pink",
    "tab:olive",
)


def _c(u: int) -> str:
    return _UAV_COLOURS[u % len(_UAV_COLOURS)]


#: label heights (in 3 % of the view's height) tried in turn: above, below, further out
_LEVELS = (1.0, -2.0, 2.2, -3.2, 3.4, -4.4, 4.6, -5.6)


def label_levels(x: np.ndarray, min_gap: float) -> list[float]:
    """A label height (:data:`_LEVELS`) per train at horizontal positions ``x``, such that two
    labels closer than ``min_gap`` in x never share a height (they would overlap); the trains
    are placed left to right, each at the first height no near neighbour uses."""
    out = [0.0] * len(x)
    placed: list[int] = []
    for m in np.argsort(x, kind="stable").tolist():
        used = {out[j] for j in placed if abs(x[j] - x[m]) < min_gap}
        out[m] = next((lv for lv in _LEVELS if lv not in used), _LEVELS[-1])
        placed.append(m)
    return out


def render_frame(
    sim, index: int = 0, *, dpi: int = 80, size_in: tuple[float, float] = (12.0, 4.5)
) -> np.ndarray:
    """RGB frame ``[H, W, 3]`` uint8 of environment ``index`` of ``sim`` (its current slot).

    UAV paths need ``Simulator(record_paths=True)``; without it only the current positions
    are drawn.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    cfg = sim.cfg
    i = int(index)
    t = int(sim.t[i])
    with torch.no_grad():
        tpos, tvel = sim.train_kinematics()
        tpos, tvel = tpos[i].double().cpu().numpy(), tvel[i].double().cpu().numpy()
        uav = sim.uav[i].double().cpu().numpy()
        bs = sim.bs[i].double().cpu().numpy()
        verts = sim.trains.vertices[i].double().cpu().numpy()  # [K, P, 3]
        rates = sim.rates_bps[i].double().cpu().numpy()
        split = sim.elements_per_train()[i].cpu().numpy()  # [U, M]
        path = (
            sim.path[i, : min(t, sim.horizon) + 1].double().cpu().numpy()
            if getattr(sim, "record_paths", False)
            else uav[None]
        )
    n_uav, n_train = uav.shape[0], tpos.shape[0]

    fig = Figure(figsize=size_in, dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    gs = fig.add_gridspec(1, 3, width_ratios=(2.2, 1.0, 1.2), wspace=0.35)
    ax, az, ae = fig.add_subplot(gs[0]), fig.add_subplot(gs[1]), fig.add_subplot(gs[2])

    # ---- top view
    x0, x1, y0, y1 = cfg.area_m
    xs = np.concatenate([[x0, x1, bs[0]], path[..., 0].ravel()])
    ys = np.concatenate([[y0, y1, bs[1]], path[..., 1].ravel()])
    mx, my = 0.25 * (xs.max() - xs.min()) + 50.0, 0.25 * (ys.max() - ys.min()) + 50.0
    xlim, ylim = (xs.min() - mx, xs.max() + mx), (ys.min() - my, ys.max() + my)
    ax.add_patch(
        __import__("matplotlib.patches", fromlist=["Rectangle"]).Rectangle(
            (x0, y0), x1 - x0, y1 - y0, fill=False, ls=":", ec="0.6", lw=0.8
        )
    )
    for k in range(verts.shape[0]):
        ax.plot(verts[k, :, 0], verts[k, :, 1], color="0.35", lw=1.2, zorder=1)
    ax.plot(bs[0], bs[1], marker="^", ms=11, color="black", ls="none", label="BS", zorder=4)
    levels = label_levels(np.clip(tpos[:, 0], *xlim), 0.08 * (xlim[1] - xlim[0]))
    for m in range(n_train):
        px, py = tpos[m, 0], tpos[m, 1]
        inside = xlim[0] <= px <= xlim[1] and ylim[0] <= py <= ylim[1]
        cx, cy = np.clip(px, *xlim), np.clip(py, *ylim)
        speed = np.linalg.norm(tvel[m, :2]) + 1e-9
        dx, dy = tvel[m, 0] / speed, tvel[m, 1] / speed
        ax.plot(
            cx,
            cy,
            marker="s" if inside else ">" if dx > 0 else "<",
            ms=8,
            color="crimson",
            mfc="crimson" if inside else "white",
            ls="none",
            zorder=3,
        )
        ax.annotate(
            "",
            (cx + 0.06 * (xlim[1] - xlim[0]) * dx, cy + 0.06 * (ylim[1] - ylim[0]) * dy),
            (cx, cy),
            arrowprops={"arrowstyle": "->", "color": "crimson", "lw": 1.0},
        )
        ax.text(
            cx,
            cy + 0.03 * (ylim[1] - ylim[0]) * levels[m],
            f"T{m}" + ("" if inside else f" ({px:.0f} m)"),
            fontsize=7,
            color="crimson",
            ha="center",
        )
    for u in range(n_uav):
        ax.plot(path[:, u, 0], path[:, u, 1], color=_c(u), lw=1.5, zorder=2)
        ax.plot(
            uav[u, 0],
            uav[u, 1],
            marker="o",
            ms=9,
            color=_c(u),
            ls="none",
            zorder=5,
            label=f"uav_{u}",
        )
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="upper right", fontsize=7, framealpha=0.7)
    ax.set_title(
        f"slot {t}/{sim.horizon}   R̄ = {float(sim.min_rate_bps[i]):.3g} bit/s", fontsize=10
    )

    # ---- altitude
    ks = np.arange(path.shape[0])
    for u in range(n_uav):
        az.plot(ks, path[:, u, 2], color=_c(u), lw=1.5, marker="." if len(ks) < 60 else None)
    az.axhline(cfg.uav.l_min_m, color="0.5", ls="--", lw=0.8)
    az.axhline(cfg.uav.l_max_m, color="0.5", ls="--", lw=0.8)
    az.set_xlim(0, max(sim.horizon, 1))
    pad = 0.08 * (cfg.uav.l_max_m - cfg.uav.l_min_m)
    az.set_ylim(cfg.uav.l_min_m - pad, cfg.uav.l_max_m + pad)
    az.set_xlabel("slot")
    az.set_ylabel("altitude (m)")
    az.set_title("altitude (band dashed)", fontsize=10)

    # ---- element split per train
    bottom = np.zeros(n_train)
    xt = np.arange(n_train)
    for u in range(n_uav):
        ae.bar(xt, split[u], bottom=bottom, color=_c(u), label=f"uav_{u}")
        bottom += split[u]
    for m in range(n_train):
        ae.text(
            m,
            bottom[m],
            f"{rates[m]:.2g}",
            ha="center",
            va="bottom",
            fontsize=7,
            rotation=90 if n_train > 6 else 0,
        )
    ae.set_xticks(xt, [f"T{m}" for m in range(n_train)], fontsize=7)
    ae.set_ylim(0, max(bottom.max(), 1) * 1.3)
    ae.set_ylabel("elements")
    ae.set_title("elements per train (rate, bit/s)", fontsize=10)

    canvas.draw()
    frame = np.asarray(canvas.buffer_rgba())[..., :3].copy()
    return frame


def show_frame(frame: np.ndarray, figure=None, pause_s: float = 0.05):
    """Show ``frame`` in a pyplot window (``"human"`` mode); returns the figure to reuse."""
    import matplotlib.pyplot as plt

    if figure is None or not plt.fignum_exists(figure.number):
        figure = plt.figure("marl-irs", figsize=(frame.shape[1] / 80, frame.shape[0] / 80))
        figure.add_axes([0, 0, 1, 1]).axis("off")
        figure._irs_image = figure.axes[0].imshow(frame)
    else:
        figure._irs_image.set_data(frame)
    if plt.get_backend().lower() != "agg":
        plt.pause(pause_s)
    else:
        figure.canvas.draw_idle()
    return figure
