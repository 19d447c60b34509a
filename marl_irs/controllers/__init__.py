"""Baseline controllers and the oracle upper bound, usable on every front-end.

A controller maps the state of a :class:`marl_irs.sim.Simulator` to UAV actions
``[B, U, 3]``; call it with the simulator, an :class:`~marl_irs.envs.IRSUAVParallelEnv` or an
:class:`~marl_irs.envs.IRSUAVBatchedEnv` (``controller(env)``). :func:`rollout` runs one
episode through any of them and returns the per-slot ``R̄(k)``; :class:`ControllerPolicy`
makes a controller a TorchRL policy (``env.rollout(H, ControllerPolicy(ctrl, env))``).

Sub-modules:

* :mod:`~marl_irs.controllers.base` -- the :class:`Controller` interface, :func:`sim_of`,
  :class:`ControllerPolicy`.
* :mod:`~marl_irs.controllers.baselines` -- :class:`RandomController`,
  :class:`StaticController` (the paper's SU, :func:`su_positions`), :class:`GreedyController`.
* :mod:`~marl_irs.controllers.grid` -- the oracle's :class:`Grid` (:func:`make_grid`),
  :func:`reachable` and the dynamic programme :func:`dp_max_path`.
* :mod:`~marl_irs.controllers.oracle` -- :func:`plan_oracle` (:class:`OraclePlan`),
  :class:`OracleController` (the grid optimum, no bound off the grid) and
  :class:`FixedAltitudeController`.
* :mod:`~marl_irs.controllers.reference` -- :func:`plan_reference` (:class:`ReferencePlan`),
  :class:`ReferenceController` (a strong reference for ``U`` UAVs, not a bound),
  :func:`plan_strong_dp`, :func:`refine_path`, :func:`replay_value`, :func:`feasible_path`.
* :mod:`~marl_irs.controllers.rollout` -- :func:`rollout` (:class:`RolloutResult`).
"""

from marl_irs.controllers.base import Controller, ControllerPolicy, sim_of
from marl_irs.controllers.baselines import (
    GreedyController,
    RandomController,
    StaticController,
    su_positions,
)
from marl_irs.controllers.grid import Grid, dp_max_path, make_grid, reachable
from marl_irs.controllers.oracle import (
    FixedAltitudeController,
    OracleController,
    OraclePlan,
    plan_oracle,
)
from marl_irs.controllers.reference import (
    ReferenceController,
    ReferencePlan,
    feasible_path,
    plan_reference,
    plan_strong_dp,
    refine_path,
    replay_value,
)
from marl_irs.controllers.rollout import RolloutResult, best_per_env, rollout

__all__ = [
    "Controller",
    "ControllerPolicy",
    "FixedAltitudeController",
    "GreedyController",
    "Grid",
    "OracleController",
    "OraclePlan",
    "RandomController",
    "ReferenceController",
    "ReferencePlan",
    "RolloutResult",
    "StaticController",
    "best_per_env",
    "dp_max_path",
    "feasible_path",
    "make_grid",
    "plan_oracle",
    "plan_reference",
    "plan_strong_dp",
    "reachable",
    "refine_path",
    "replay_value",
    "rollout",
    "sim_of",
    "su_positions",
]
