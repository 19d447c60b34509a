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
from marl_irs.config.validate import ConfigError, check_choice, check_number, check_vector

__all__ = [
    "ASSIGNMENT_METHODS",
    "LAYOUTS",
    "REWARDS",
    "SEPARATION_MODES",
    "TRACK_KINDS",
    "EnvConfig",
    "RailwayConfig",
    "TrackConfig",
    "UAVConfig",
    "paper_config",
]

ASSIGNMENT_METHODS: tuple[str, ...] = ("exact", "fast", "equal", "random")
REWARDS: tuple[str, ...] = ("minrate", "paper")
LAYOUTS: tuple[str, ...] = ("paper", "random")
SEPARATION_MODES: tuple[str, ...] = ("penalty", "hard", "none")
TRACK_KINDS: tuple[str, ...] = ("straight", "arc")


@dataclass(frozen=True)
class TrackConfig:
    """One railway track on the ground (z = 0).

    ``kind="straight"``: from ``start_xy_m`` to ``end_xy_m``. ``kind="arc"``: a circular arc of
    ``radius_m`` around ``center_xy_m`` from ``start_deg`` to ``end_deg`` (counter-clockwise
    if ``end_deg > start_deg``). Arc length is measured from the start.
    """

    kind: str = "straight"
    start_xy_m: tuple[float, float] = (-2000.0, 0.0)
    end_xy_m: tuple[float, float] = (3100.0, 0.0)
    center_xy_m: tuple[float, float] = (550.0, -1500.0)
    radius_m: float = 1500.0
    start_deg: float = 150.0
    end_deg: float = 30.0

    def validate(self, prefix: str) -> None:
        check_choice(f"{prefix}.kind", self.kind, TRACK_KINDS)
        if self.kind == "straight":
            a = check_vector(f"{prefix}.start_xy_m", self.start_xy_m, 2)
            b = check_vector(f"{prefix}.end_xy_m", self.end_xy_m, 2)
            if a == b:
                raise ConfigError(
                    f"{prefix}.start_xy_m and {prefix}.end_xy_m must differ "
                    "(a track needs length > 0)"
                )
        else:
            check_vector(f"{prefix}.center_xy_m", self.center_xy_m, 2)
            check_number(f"{prefix}.radius_m", self.radius_m, lo=1.0, hi=1e6)
            check_number(f"{prefix}.start_deg", self.start_deg, lo=-720.0, hi=720.0)
            check_number(f"{prefix}.end_deg", self.end_deg, lo=-720.0, hi=720.0)
            if self.start_deg == self.end_deg:
                raise ConfigError(
                    f"{prefix}.start_deg and {prefix}.end_deg must differ "
                    "(a track needs length > 0)"
                )


@dataclass(frozen=True)
class UAVConfig:
    """UAV kinematics and multi-UAV rules.

    Attributes:
        v_max_mps: speed bound C6 (paper 55 m/s); the displacement per slot is <= v_max dt.
        l_min_m, l_max_m: altitude band C7 (paper leaves it open; DESIGN.md suggests 50-350 m).
        start_m: initial positions, one ``[x, y, z]`` per UAV; ``None`` = the SU position
            (midway between BS and the first track, 100 m), UAVs spread along x by the separation.
        min_separation_m: minimum distance between UAVs (multi-UAV).
        separation: ``"penalty"`` (reward minus ``separation_penalty`` per violating pair and
            slot), ``"hard"`` (moves that would violate it are cancelled) or ``"none"``.
        separation_penalty: penalty per violating pair and slot (reward units).
        band_penalty: penalty per UAV and slot whose action pushed it out of the band
            (``minrate`` reward; the paper reward gives -1 and ends the episode instead).
    """

    v_max_mps: float = 55.0
    l_min_m: float = 50.0
    l_max_m: float = 350.0
    start_m: tuple[tuple[float, float, float], ...] | None = None
    min_separation_m: float = 20.0
    separation: str = "penalty"
    separation_penalty: float = 1.0
    band_penalty: float = 0.1

    def validate(self, prefix: str, n_uav: int) -> None:
        check_number(f"{prefix}.v_max_mps", self.v_max_mps, lo=0.0, hi=1000.0, lo_open=True)
        check_number(f"{prefix}.l_min_m", self.l_min_m, lo=0.0, hi=20000.0, lo_open=True)
        check_number(f"{prefix}.l_max_m", self.l_max_m, lo=0.0, hi=20000.0, lo_open=True)
        if self.l_min_m >= self.l_max_m:
            raise ConfigError(
                f"{prefix}.l_min_m = {self.l_min_m!r} must be < {prefix}.l_max_m = {self.l_max_m!r}"
            )
        check_number(f"{prefix}.min_separation_m", self.min_separation_m, lo=0.0, hi=10000.0)
        check_choice(f"{prefix}.separation", self.separation, SEPARATION_MODES)
        check_number(f"{prefix}.separation_penalty", self.separation_penalty, lo=0.0, hi=1e6)
        check_number(f"{prefix}.band_penalty", self.band_penalty, lo=0.0, hi=1e6)
        if self.start_m is not None:
            if len(self.start_m) != n_uav:
                raise ConfigError(
                    f"{prefix}.start_m has {len(self.start_m)} positions, must have n_uav = {n_uav}"
                )
            for u, pos in enumerate(self.start_m):
                xyz = check_vector(f"{prefix}.start_m[{u}]", pos, 3)
                if not self.l_min_m <= xyz[2] <= self.l_max_m:
                    raise ConfigError(
                        f"{prefix}.start_m[{u}] altitude {xyz[2]!r} is out of range: must be in "
                        f"[l_min_m, l_max_m] = [{self.l_min_m}, {self.l_max_m}]"
                    )


@dataclass(frozen=True)
class RailwayConfig:
    """Train schedule of the fixed (paper) layout.

    Attributes:
        speed_mps: train speed (paper 100 m/s).
        track: track index of each train; ``None`` = alternate between the first two tracks.
        start_s_m: initial arc length of each train on its track; ``None`` = the default
            schedule (docs/model.md): trains on track 0 run forwards, on track 1 backwards,
            meeting at the BS's x at slot ~15.
        direction: +1 (towards the track's end) or -1 per train; ``None`` = +1 on even tracks,
            -1 on odd ones.
    """

    speed_mps: float = 100.0
    track: tuple[int, ...] | None = None
    start_s_m: tuple[float, ...] | None = None
    direction: tuple[int, ...] | None = None

    def validate(self, prefix: str, n_train: int, n_tracks: int) -> None:
        check_number(f"{prefix}.speed_mps", self.speed_mps, lo=0.0, hi=1000.0)
        for name in ("track", "start_s_m", "direction"):
            val = getattr(self, name)
            if val is not None and len(val) != n_train:
                raise ConfigError(
                    f"{prefix}.{name} has {len(val)} entries, must have n_train = {n_train}"
                )
        for m, k in enumerate(self.track or ()):
            check_number(f"{prefix}.track[{m}]", k, lo=0, hi=n_tracks - 1, integer=True)
        for m, s in enumerate(self.start_s_m or ()):
            check_number(f"{prefix}.start_s_m[{m}]", s, lo=-1e6, hi=1e6)
        for m, d in enumerate(self.direction or ()):
            check_choice(f"{prefix}.direction[{m}]", d, (1, -1))


def _default_tracks() -> tuple[TrackConfig, ...]:
    # a double-track line along x, 10 m apart, 3 km either side of the BS's x
    return (
        TrackConfig(kind="straight", start_xy_m=(-2450.0, 0.0), end_xy_m=(3550.0, 0.0)),
        TrackConfig(kind="straight", start_xy_m=(-2450.0, -10.0), end_xy_m=(3550.0, -10.0)),
    )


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
        assignment: element-to-train assignment per slot: ``exact`` | ``fast`` | ``equal`` |
            ``random``.
        assignment_rel_gap: relative optimality gap accepted by the ``exact`` solver.
        assignment_time_limit_s: wall-clock limit per instance of the ``exact`` solver (``None``
            = :data:`marl_irs.assignment.DEFAULT_TIME_LIMIT_S`); when reached, the best
            assignment found is used (a warning says so).
        reward: ``"minrate"`` (R̄(k) normalised, band and separation penalties; default) or
            ``"paper"`` (eq. 15).
        r0_bps: minimum rate ``R0`` of C2 (paper reward ends the episode below it).
        reward_scale_bps: rate that divides R̄(k) in both rewards (``minrate``: R̄(k)/scale,
            ``paper``: ΔR̄/scale); ``None`` = auto, the mean R̄ of the static SU UAV over one
            episode of this config's paper layout (:func:`marl_irs.sim.reward_scale`).
    """

    n_uav: int = 1
    n_train: int = 4
    dt_s: float = 1.0
    horizon: int = 40
    layout: str = "paper"
    bs_m: tuple[float, float, float] = (550.0, 350.0, 0.0)
    area_m: tuple[float, float, float, float] = (0.0, 1100.0, 0.0, 700.0)
    tracks: tuple[TrackConfig, ...] = field(default_factory=_default_tracks)
    uav: UAVConfig = field(default_factory=UAVConfig)
    train: RailwayConfig = field(default_factory=RailwayConfig)
    channel: ChannelParams = field(default_factory=ChannelParams)
    rate_model: str = "additive"
    phase_bits: int | None = None
    assignment: str = "fast"
    assignment_rel_gap: float = 1e-4
    assignment_time_limit_s: float | None = None
    reward: str = "minrate"
    r0_bps: float = 0.0
    reward_scale_bps: float | None = None

    def __post_init__(self) -> None:
        self.validate()

    def validate(self, prefix: str = "env") -> None:
        """Raise :class:`ConfigError` naming the first bad field."""
        check_number(f"{prefix}.n_uav", self.n_uav, lo=1, hi=256, integer=True)
        check_number(f"{prefix}.n_train", self.n_train, lo=1, hi=1024, integer=True)
        check_number(f"{prefix}.dt_s", self.dt_s, lo=0.0, hi=60.0, lo_open=True)
        check_number(f"{prefix}.horizon", self.horizon, lo=1, hi=100000, integer=True)
        check_choice(f"{prefix}.layout", self.layout, LAYOUTS)
        bs = check_vector(f"{prefix}.bs_m", self.bs_m, 3)
        area = check_vector(f"{prefix}.area_m", self.area_m, 4)
        if not (area[0] < area[1] and area[2] < area[3]):
            raise ConfigError(
                f"{prefix}.area_m = {self.area_m!r} must satisfy x_min < x_max and y_min < y_max"
            )
        if len(self.tracks) == 0:
            raise ConfigError(f"{prefix}.tracks must hold at least one track")
        for k, t in enumerate(self.tracks):
            if not isinstance(t, TrackConfig):
                raise ConfigError(
                    f"{prefix}.tracks[{k}] must be a TrackConfig, got {type(t).__name__}"
                )
            t.validate(f"{prefix}.tracks[{k}]")
        self.uav.validate(f"{prefix}.uav", self.n_uav)
        if bs[2] < 0 or bs[2] >= self.uav.l_min_m:
            raise ConfigError(
                f"{prefix}.bs_m altitude {bs[2]!r} is out of range: "
                f"must be >= 0 and < uav.l_min_m = {self.uav.l_min_m}"
            )
        self.train.validate(f"{prefix}.train", self.n_train, len(self.tracks))
        self.channel.validate(f"{prefix}.channel")
        n_el = self.n_uav * self.channel.n_elements
        if self.n_train > n_el:
            raise ConfigError(
                f"{prefix}.n_train = {self.n_train} is out of range: "
                f"must be <= n_uav * nx * ny = {n_el} "
                "(every train needs at least one element)"
            )
        check_choice(f"{prefix}.rate_model", self.rate_model, RATE_MODELS)
        if self.phase_bits is not None:
            check_number(f"{prefix}.phase_bits", self.phase_bits, lo=1, hi=16, integer=True)
        check_choice(f"{prefix}.assignment", self.assignment, ASSIGNMENT_METHODS)
        check_number(f"{prefix}.assignment_rel_gap", self.assignment_rel_gap, lo=0.0, hi=1.0)
        if self.assignment_time_limit_s is not None:
            check_number(
                f"{prefix}.assignment_time_limit_s",
                self.assignment_time_limit_s,
                lo=0.0,
                hi=1e6,
                lo_open=True,
            )
        check_choice(f"{prefix}.reward", self.reward, REWARDS)
        check_number(f"{prefix}.r0_bps", self.r0_bps, lo=0.0, hi=1e15)
        if self.reward_scale_bps is not None:
            check_number(
                f"{prefix}.reward_scale_bps", self.reward_scale_bps, lo=0.0, hi=1e15, lo_open=True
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
