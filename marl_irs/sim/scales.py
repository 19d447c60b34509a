"""The reward scales: the rate (bit/s) that divides R̄(k) in the rewards, one constant per
config or one per layout (``EnvConfig.reward_scale_of``, docs/model.md "Reward scale").

* ``paper`` (default): the static SU's mean R̄ on the config's paper layout, one constant
  (:func:`reward_scale`);
* ``layout``: each layout's own static-SU mean R̄ (:func:`layout_scale`);
* ``greedy``: each layout's greedy-lookahead mean R̄ (:func:`greedy_scale`),
  so that every layout's rewards sit near 1 per slot at greedy's level.
"""

from __future__ import annotations

import dataclasses
import functools

import torch
from torch import Tensor

from marl_irs.config import EnvConfig
from marl_irs.scenario import Scenario, su_start_m
from marl_irs.sim.lookahead import greedy_mean_rate
from marl_irs.sim.slot import paper_template, static_mean_rate

__all__ = ["greedy_scale", "layout_scale", "reward_scale"]


@functools.lru_cache(maxsize=64)
def reward_scale(cfg: EnvConfig) -> float:
    """The rate (bit/s) that normalises R̄ in the rewards.

    ``cfg.reward_scale_bps`` if set; else the mean R̄(k), k = 1..horizon, of the static SU UAV
    (the default start of the paper layout) on this config's paper layout with the ``fast``
    assignment, floored at ``1e-9 * bandwidth`` (so it is never 0); with
    ``reward_scale_of = "greedy"`` the greedy lookahead's mean R̄ there instead (the paper
    layout's :func:`layout_scale`). Computed once per config. With ``reward_scale_of`` =
    ``"layout"`` or ``"greedy"`` the episodes of other layouts use :func:`layout_scale`.
    """
    if cfg.reward_scale_bps is not None:
        return float(cfg.reward_scale_bps)
    c = dataclasses.replace(cfg, layout="paper", uav=dataclasses.replace(cfg.uav, start_m=None))
    sc = paper_template(c, torch.float64, "cpu")
    if cfg.reward_scale_of == "greedy":
        return float(greedy_scale(c, sc)[0])
    return float(static_mean_rate(c, sc.bs_m, sc.uav_start_m, sc.trains)[0])


def layout_scale(cfg: EnvConfig, sc: Scenario) -> Tensor:
    """``[B]`` reward scales of the layouts of ``sc``: ``reward_scale_of = "layout"``: per
    layout, the mean R̄(k) of static UAVs at its SU positions
    (:func:`marl_irs.scenario.su_start_m`) over its episode (:func:`static_mean_rate`), so that
    every episode's rewards are O(1) whatever its geometry. Floored at ``1e-12 * bandwidth``
    (random layouts' static rates span 1e-4 to 1 bit/s at table 1's radio).
    ``reward_scale_of = "greedy"``: :func:`greedy_scale`."""
    su_m = su_start_m(cfg, sc.bs_m, sc.trains.vertices[:, 0])
    static = static_mean_rate(cfg, sc.bs_m, su_m, sc.trains, floor=1e-12)
    if cfg.reward_scale_of == "greedy":
        return greedy_mean_rate(cfg, sc, static.to(sc.bs_m.dtype))
    return static


def greedy_scale(cfg: EnvConfig, sc: Scenario) -> Tensor:
    """``[B]`` reward scales of ``reward_scale_of = "greedy"``: per layout of ``sc``, the mean
    R̄ of the greedy lookahead over the episode (:func:`marl_irs.sim.lookahead.greedy_mean_rate`,
    scored with the layout's static-SU scale), so that a layout's rewards are about 1 per slot
    at greedy's level whatever its geometry: random layouts' greedy-over-static ratios span
    1.5 to 2,500 (docs/results_generalise.md), which the static scale leaves in the rewards."""
    return layout_scale(cfg.replace(reward_scale_of="greedy"), sc)
