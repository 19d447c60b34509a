"""The simulator layer: one slot's physics (:mod:`~marl_irs.sim.slot`), the slot's
bookkeeping written once for numpy and torch (:mod:`~marl_irs.sim.rules`), the two numpy
kernels of one environment (:mod:`~marl_irs.sim.single`) and the batched
:class:`~marl_irs.sim.core.Simulator` (:mod:`~marl_irs.sim.core`)."""

from marl_irs.sim.core import EXECUTORS, Simulator
from marl_irs.sim.lookahead import greedy_directions, greedy_moves
from marl_irs.sim.rules import (
    StepArrays,
    StepOutput,
    count_violations,
    hard_separation,
    observation_extra,
)
from marl_irs.sim.scales import greedy_scale, layout_scale, reward_scale
from marl_irs.sim.slot import (
    assign,
    channel_weights,
    elements_per_train,
    slot_rates,
    slot_rates_and_counts,
    static_mean_rate,
)

__all__ = [
    "EXECUTORS",
    "Simulator",
    "StepArrays",
    "StepOutput",
    "assign",
    "channel_weights",
    "count_violations",
    "elements_per_train",
    "greedy_directions",
    "greedy_moves",
    "greedy_scale",
    "hard_separation",
    "layout_scale",
    "observation_extra",
    "reward_scale",
    "slot_rates",
    "slot_rates_and_counts",
    "static_mean_rate",
]
