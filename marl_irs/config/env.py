"""Typed, validated scenario configuration (the ``env`` group of the Hydra configs).

``configs/env/*.yaml`` map one-to-one onto :class:`EnvConfig`
(:func:`marl_irs.config.from_dict.env_config_from_dict` builds it from a plain dict or an
OmegaConf node); every dataclass validates its fields on construction. A bad value raises
:class:`ConfigError` naming the field and its allowed range, e.g.
``env.uav.l_min_m = 400.0 must be < env.uav.l_max_m = 350.0``.

Defaults are the paper's table 1 and DESIGN.md; the values the paper leaves open (track shape,
train schedule, altitude band, episode length, R0) are documented in docs/model.md.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field, replace
from typing import Any

from marl_irs.config.channel_params import RATE_MODELS, ChannelParams
from marl_irs.config.parts import (
    ACTION_BASES,
    ASSIGNMENT_METHODS,
    EPISODE_MODES,
    INTER_UAV_MODES,
    LAYOUTS,
    OBSERVATIONS,
    REL_GAP_RANGE,
    REWARDS,
    SEPARATION_MODES,
    TRACK_KINDS,
    RailwayConfig,
    TrackConfig,
    UAVConfig,
    default_tracks,
    num_field,
    opt_num_field,
    part_field,
    seq_field,
    vec_field,
)
from marl_irs.config.validate import ConfigError, check_bool, check_choice

__all__ = [
    "ACTION_BASES",
    "ASSIGNMENT_METHODS",
    "EPISODE_MODES",
    "INTER_UAV_MODES",
    "LAYOUTS",
    "OBSERVATIONS",
    "REL_GAP_RANGE",
    "REWARDS",
    "SEPARATION_MODES",
    "TRACK_KINDS",
    "EnvConfig",
    "RailwayConfig",
    "TrackConfig",
    "UAVConfig",
    "paper_config",
]


def _check_hillclimb(cfg: Any, p: str) -> None:
    """What ``episode_mode="hillclimb"`` needs (docs/model.md, "Algorithm 1 as a hill-climb")."""
    why = None
    if cfg.reward != "paper":
        why = f"{p}.reward = 'paper' (the reading's reward, eq. 13/15), got {cfg.reward!r}"
    elif cfg.hillclimb_steps > cfg.horizon:
        why = f"{p}.hillclimb_steps <= {p}.horizon = {cfg.horizon}, got {cfg.hillclimb_steps}"
    elif cfg.phase_update_s is not None:
        why = f"{p}.phase_update_s = null (trains frozen), got {cfg.phase_update_s!r}"
    if why:
        raise ConfigError(f"{p}.episode_mode = 'hillclimb' needs {why}")


@dataclass(frozen=True)
class EnvConfig:
    """A scenario: UAVs, trains, base station, tracks, slots, channel and reward.

    Attributes:
        n_uav: number of UAV-IRS agents (paper 1).
        n_train: number of trains ``M`` (paper 4); must be <= the total element count.
        dt_s: slot length (paper 1 s).
        horizon: slots per episode (paper leaves it open; 40 s here, 4 km of train travel).
        layout: ``"paper"`` (fixed BS, tracks and schedule below) or ``"random"`` (a random BS,
            track and schedule per episode, as the paper trains; see :mod:`marl_irs.scenario`).
        bs_m: base-station position (paper ``(550, 350, 0)`` in our frame).
        area_m: ``(x_min, x_max, y_min, y_max)`` of the service area: random BS positions and
            observation normalisation.
        tracks: the tracks of the paper layout.
        uav, train: kinematics (:class:`UAVConfig`, :class:`RailwayConfig`).
        channel: IRS geometry and channel constants (:class:`marl_irs.config.ChannelParams`).
        rate_model: ``"additive"`` (eq. 9, the paper) or ``"coherent"``.
        phase_bits: phase quantisation of the coherent model (``None`` = continuous).
        inter_uav: several UAVs in the coherent model: ``"incoherent"`` (default, no sync
            between airframes: ``R_m = B log2(1 + sum_u S_um^2)``, ``S_um`` UAV ``u``'s amplitude
            sum) or ``"coherent"`` (``B log2(1 + (sum_u S_um)^2)``); docs/model.md.
        assignment: element-to-train assignment per slot: ``exact`` | ``fast`` | ``equal`` |
            ``random``.
        assignment_rel_gap: relative optimality gap accepted by the ``exact`` solver.
        assignment_time_limit_s: optional wall-clock cap per instance of the ``exact`` solver
            (seconds, > 0; ``None`` = no wall-clock cap, the default). When reached, the best
            assignment found is used (a warning says so); since where it stops depends on the
            machine's speed and load, a set cap makes results machine-dependent: leave it
            ``None`` for anything reported.
        assignment_work_limit: deterministic work budget per instance of the ``exact`` solver
            (CP-SAT deterministic seconds, > 0; ``None`` = the solver's default,
            :data:`marl_irs.assignment.DEFAULT_WORK_LIMIT`). With no wall-clock cap the result
            depends only on the weights, ``assignment_rel_gap`` and this budget; where the budget
            runs out first, the best assignment found is used, uncertified (its ``status``
            and ``optimal`` say so).
        phase_update_s: IRS phase refresh period within a slot (s, in ``(0, dt_s]``, dividing
            ``dt_s``); ``None`` = phases set once per slot and the rate taken at the slot start
            (the paper's, default). Set: the slot's rate is the slot average with trains moving
            (:func:`marl_irs.channel.slot_averaged_rates`; docs/model.md, "Trains moving").
        reward: ``"minrate"`` (R̄(k) normalised, band and separation penalties; default) or
            ``"paper"`` (eq. 15).
        r0_bps: minimum rate ``R0`` of C2 (paper reward ends the episode below it).
        reward_scale_bps: rate that divides R̄(k) in both rewards (``minrate``: R̄(k)/scale,
            ``paper``: ΔR̄/scale); ``None`` = auto, the mean R̄ of the static SU UAV over one
            episode of this config's paper layout (:func:`marl_irs.sim.reward_scale`).
        reward_scale_of: with ``reward_scale_bps=None``: ``"paper"`` (the paper layout's static
            SU rate for every episode, default) or ``"layout"`` (each episode's own: the mean
            R̄ of a static SU UAV over that episode's layout, :func:`marl_irs.sim.layout_scale`;
            random layouts' rates differ by orders of magnitude) or ``"greedy"`` (each
            episode's own greedy-lookahead mean R̄, :func:`marl_irs.sim.greedy_scale`: rewards
            near 1 per slot at greedy's level on every layout; one greedy rollout per reset).
        episode_mode: ``"trajectory"`` (default) or ``"hillclimb"``: trains frozen at a slot drawn
            per episode, ``reward="paper"`` (:mod:`marl_irs.sim.hillclimb`, docs/model.md).
        hillclimb_steps: ``T_max``, steps per hill-climb episode, ``<= horizon`` (open: 20).
        observation: the per-agent observation (:mod:`marl_irs.sim.rules`): ``"absolute"``
            (area-frame positions in index order, the default) or ``"relative"`` (the agent's
            own frame, trains and other UAVs as fixed-size tokens, for size-independent set
            policies; docs/model.md, "Observations").
        action_base: what an agent's action moves relative to: ``"none"`` (the action is the
            move, the default) or ``"greedy"`` (residual: the move is the greedy lookahead's
            ``g`` plus ``2 a``, clipped to ``[-1, 1]^3``, and every observation ends with ``g``;
            ``a = 0`` flies greedy. :mod:`marl_irs.sim.residual`).
        residual_power: ``p`` in ``[1, 5]``: with ``action_base = "greedy"`` the move is
            ``g + 2 sign(a) |a|^p`` (1: linear, the default; 3: finer corrections near greedy,
            every move still reachable).
        base_scores: with ``action_base = "greedy"``, every observation also ends with the
            greedy lookahead's scores of its 27 candidate moves, relative to the best one
            (:func:`marl_irs.sim.residual.base_moves`): the one-step reward landscape around
            ``g`` that a finer move can interpolate (default ``False``); with ``base_levels``
            ``L`` its ``L^3`` candidates' scores.
        base_levels: with ``action_base = "greedy"``, the values per axis of the lookahead
            whose move ``g`` is the base (:func:`marl_irs.sim.greedy_moves`): 3 (greedy's
            ``{-1, 0, 1}^3``, 27 candidates, the default) or an odd ``L`` in ``[5, 9]`` (``L^3``
            candidates evenly spaced in ``[-1, 1]^3``: 5 gives 125, a finer base that costs
            ~``L^3 / 27`` times greedy's planning per step; docs/model.md, "Residual actions").
    """

    n_uav: int = 1
    n_train: int = 4
    dt_s: float = 1.0
    horizon: int = 40
    layout: str = "paper"
    bs_m: tuple[float, float, float] = (550.0, 350.0, 0.0)
    area_m: tuple[float, float, float, float] = (0.0, 1100.0, 0.0, 700.0)
    tracks: tuple[TrackConfig, ...] = field(default_factory=default_tracks)
    uav: UAVConfig = field(default_factory=UAVConfig)
    train: RailwayConfig = field(default_factory=RailwayConfig)
    channel: ChannelParams = field(default_factory=ChannelParams)
    rate_model: str = "additive"
    phase_bits: int | None = None
    inter_uav: str = "incoherent"
    assignment: str = "fast"
    assignment_rel_gap: float = 1e-4
    assignment_time_limit_s: float | None = None
    assignment_work_limit: float | None = None
    phase_update_s: float | None = None
    reward: str = "minrate"
    r0_bps: float = 0.0
    reward_scale_bps: float | None = None
    reward_scale_of: str = "paper"
    episode_mode: str = "trajectory"
    hillclimb_steps: int = 20
    observation: str = "absolute"
    action_base: str = "none"
    residual_power: float = 1.0
    base_scores: bool = False
    base_levels: int = 3

    def __post_init__(self) -> None:
        self.validate()

    def validate(self, prefix: str = "env") -> None:
        """Raise :class:`ConfigError` naming the first bad field."""
        num_field(self, prefix, "n_uav", lo=1, hi=256, integer=True)
        num_field(self, prefix, "n_train", lo=1, hi=1024, integer=True)
        num_field(self, prefix, "dt_s", lo=0.0, hi=60.0, lo_open=True)
        num_field(self, prefix, "horizon", lo=1, hi=100000, integer=True)
        check_choice(f"{prefix}.layout", self.layout, LAYOUTS)
        bs = vec_field(self, prefix, "bs_m", 3)
        area = vec_field(self, prefix, "area_m", 4)
        if not (area[0] < area[1] and area[2] < area[3]):
            raise ConfigError(
                f"{prefix}.area_m = {self.area_m!r} must satisfy x_min < x_max and y_min < y_max"
            )
        tracks = seq_field(self, prefix, "tracks")
        if not tracks:
            raise ConfigError(f"{prefix}.tracks must hold at least one track")
        for k, t in enumerate(tracks):
            if not isinstance(t, TrackConfig):
                raise ConfigError(
                    f"{prefix}.tracks[{k}] must be a TrackConfig, got {type(t).__name__}"
                )
            t.validate(f"{prefix}.tracks[{k}]")
        part_field(self, prefix, "uav", UAVConfig).validate(f"{prefix}.uav", self.n_uav)
        if bs[2] < 0 or bs[2] >= self.uav.l_min_m:
            raise ConfigError(
                f"{prefix}.bs_m altitude {float(bs[2])!r} is out of range: "
                f"must be >= 0 and < uav.l_min_m = {self.uav.l_min_m}"
            )
        train = part_field(self, prefix, "train", RailwayConfig)
        train.validate(f"{prefix}.train", self.n_train, len(tracks))
        part_field(self, prefix, "channel", ChannelParams).validate(f"{prefix}.channel")
        n_el = self.n_uav * self.channel.n_elements
        if self.n_train > n_el:
            raise ConfigError(
                f"{prefix}.n_train = {self.n_train} is out of range: "
                f"must be <= n_uav * nx * ny = {n_el} "
                "(every train needs at least one element)"
            )
        check_choice(f"{prefix}.rate_model", self.rate_model, RATE_MODELS)
        opt_num_field(self, prefix, "phase_bits", lo=1, hi=16, integer=True)
        check_choice(f"{prefix}.inter_uav", self.inter_uav, INTER_UAV_MODES)
        check_choice(f"{prefix}.assignment", self.assignment, ASSIGNMENT_METHODS)
        num_field(self, prefix, "assignment_rel_gap", **REL_GAP_RANGE)
        opt_num_field(self, prefix, "assignment_time_limit_s", lo=0.0, hi=1e6, lo_open=True)
        opt_num_field(self, prefix, "assignment_work_limit", lo=0.0, hi=1e6, lo_open=True)
        upd = opt_num_field(self, prefix, "phase_update_s", lo=0.0, hi=self.dt_s, lo_open=True)
        if upd is not None and abs(self.dt_s / upd - round(self.dt_s / upd)) > 1e-6:
            raise ConfigError(
                f"{prefix}.phase_update_s = {upd!r} must divide {prefix}.dt_s = {self.dt_s!r} "
                "(dt_s / phase_update_s an integer)"
            )
        check_choice(f"{prefix}.reward", self.reward, REWARDS)
        num_field(self, prefix, "r0_bps", lo=0.0, hi=1e15)
        opt_num_field(self, prefix, "reward_scale_bps", lo=0.0, hi=1e15, lo_open=True)
        check_choice(
            f"{prefix}.reward_scale_of", self.reward_scale_of, ("paper", "layout", "greedy")
        )
        check_choice(f"{prefix}.episode_mode", self.episode_mode, EPISODE_MODES)
        num_field(self, prefix, "hillclimb_steps", lo=1, hi=100000, integer=True)
        if self.episode_mode == "hillclimb":
            _check_hillclimb(self, prefix)
        check_choice(f"{prefix}.observation", self.observation, OBSERVATIONS)
        check_choice(f"{prefix}.action_base", self.action_base, ACTION_BASES)
        num_field(self, prefix, "residual_power", lo=1.0, hi=5.0)
        if check_bool(f"{prefix}.base_scores", self.base_scores) and self.action_base != "greedy":
            raise ConfigError(
                f"{prefix}.base_scores = true needs {prefix}.action_base = 'greedy' (the scores"
                f" are the greedy lookahead's), got {self.action_base!r}"
            )
        num_field(self, prefix, "base_levels", lo=3, hi=9, integer=True)
        if self.base_levels % 2 == 0:
            raise ConfigError(
                f"{prefix}.base_levels = {self.base_levels!r} must be odd, in [3, 9] (the"
                " lookahead's values per axis include 0, hovering)"
            )
        if self.base_levels != 3 and self.action_base != "greedy":
            raise ConfigError(
                f"{prefix}.base_levels = {self.base_levels!r} needs {prefix}.action_base ="
                f" 'greedy' (it sets the residual's base), got {self.action_base!r}"
            )

    @property
    def n_elements(self) -> int:
        """Elements of all UAVs, ``U * N``."""
        return self.n_uav * self.channel.n_elements

    def replace(self, **changes: Any) -> EnvConfig:
        """A copy with top-level fields changed (validated)."""
        return replace(self, **changes)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def paper_config() -> EnvConfig:
    """The paper's case: 1 UAV, 4 trains, 10 x 10 elements at 0.01 m (table 1)."""
    return EnvConfig()
