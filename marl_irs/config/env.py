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
from marl_irs.config.validate import (
    ConfigError,
    check_choice,
    check_number,
    plain_vector,
    store,
)

__all__ = [
    "ASSIGNMENT_METHODS",
    "LAYOUTS",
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

ASSIGNMENT_METHODS: tuple[str, ...] = ("exact", "fast", "equal", "random")
REWARDS: tuple[str, ...] = ("minrate", "paper")
LAYOUTS: tuple[str, ...] = ("paper", "random")
SEPARATION_MODES: tuple[str, ...] = ("penalty", "hard", "none")
TRACK_KINDS: tuple[str, ...] = ("straight", "arc")
#: the relative gap the ``exact`` solver accepts (``[0, 1)``, as
#: :func:`marl_irs.assignment.solve` checks it)
REL_GAP_RANGE: dict[str, Any] = {"lo": 0.0, "hi": 1.0, "hi_open": True}


def _num(obj: Any, prefix: str, name: str, **limits: Any) -> Any:
    """Check field ``name`` of ``obj`` (:func:`check_number`) and store its plain value."""
    value = check_number(f"{prefix}.{name}", getattr(obj, name), **limits)
    store(obj, name, value)
    return value


def _opt_num(obj: Any, prefix: str, name: str, **limits: Any) -> Any:
    """:func:`_num` for a field that may be ``None``."""
    return None if getattr(obj, name) is None else _num(obj, prefix, name, **limits)


def _vec(obj: Any, prefix: str, name: str, length: int) -> tuple:
    """Check a vector field (:func:`plain_vector`) and store it as a tuple of plain numbers."""
    value = plain_vector(f"{prefix}.{name}", getattr(obj, name), length)
    store(obj, name, value)
    return value


def _seq(obj: Any, prefix: str, name: str) -> tuple | None:
    """A list/tuple field (or ``None``) stored as a tuple; anything else is refused."""
    value = getattr(obj, name)
    if value is None:
        return None
    if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple)):
        raise ConfigError(f"{prefix}.{name} = {value!r} must be a list (or null)")
    value = tuple(value)
    store(obj, name, value)
    return value


def _part(obj: Any, prefix: str, name: str, cls: type) -> Any:
    """A nested section must be an instance of its dataclass (dicts: see from_dict)."""
    value = getattr(obj, name)
    if not isinstance(value, cls):
        raise ConfigError(
            f"{prefix}.{name} must be a {cls.__name__}, got {type(value).__name__} "
            "(build a config from plain dicts with marl_irs.config.env_config_from_dict or "
            "build_config)"
        )
    return value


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
        """Raise :class:`ConfigError` naming the first bad field (every field is checked)."""
        check_choice(f"{prefix}.kind", self.kind, TRACK_KINDS)
        a = _vec(self, prefix, "start_xy_m", 2)
        b = _vec(self, prefix, "end_xy_m", 2)
        _vec(self, prefix, "center_xy_m", 2)
        _num(self, prefix, "radius_m", lo=1.0, hi=1e6)
        _num(self, prefix, "start_deg", lo=-720.0, hi=720.0)
        _num(self, prefix, "end_deg", lo=-720.0, hi=720.0)
        if self.kind == "straight" and a == b:
            raise ConfigError(
                f"{prefix}.start_xy_m and {prefix}.end_xy_m must differ (a track needs length > 0)"
            )
        if self.kind == "arc" and self.start_deg == self.end_deg:
            raise ConfigError(
                f"{prefix}.start_deg and {prefix}.end_deg must differ (a track needs length > 0)"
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
        """Raise :class:`ConfigError` naming the first bad field."""
        _num(self, prefix, "v_max_mps", lo=0.0, hi=1000.0, lo_open=True)
        _num(self, prefix, "l_min_m", lo=0.0, hi=20000.0, lo_open=True)
        _num(self, prefix, "l_max_m", lo=0.0, hi=20000.0, lo_open=True)
        if self.l_min_m >= self.l_max_m:
            raise ConfigError(
                f"{prefix}.l_min_m = {self.l_min_m!r} must be < {prefix}.l_max_m = {self.l_max_m!r}"
            )
        _num(self, prefix, "min_separation_m", lo=0.0, hi=10000.0)
        check_choice(f"{prefix}.separation", self.separation, SEPARATION_MODES)
        _num(self, prefix, "separation_penalty", lo=0.0, hi=1e6)
        _num(self, prefix, "band_penalty", lo=0.0, hi=1e6)
        start = _seq(self, prefix, "start_m")
        if start is not None:
            if len(start) != n_uav:
                raise ConfigError(
                    f"{prefix}.start_m has {len(start)} positions, must have n_uav = {n_uav}"
                )
            plain = tuple(plain_vector(f"{prefix}.start_m[{u}]", p, 3) for u, p in enumerate(start))
            for u, xyz in enumerate(plain):
                if not self.l_min_m <= xyz[2] <= self.l_max_m:
                    raise ConfigError(
                        f"{prefix}.start_m[{u}] altitude {float(xyz[2])!r} is out of range: must "
                        f"be in [l_min_m, l_max_m] = [{self.l_min_m}, {self.l_max_m}]"
                    )
            store(self, "start_m", plain)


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
        """Raise :class:`ConfigError` naming the first bad field."""
        _num(self, prefix, "speed_mps", lo=0.0, hi=1000.0)
        for name in ("track", "start_s_m", "direction"):
            val = _seq(self, prefix, name)
            if val is not None and len(val) != n_train:
                raise ConfigError(
                    f"{prefix}.{name} has {len(val)} entries, must have n_train = {n_train}"
                )
        if self.track is not None:
            hi = n_tracks - 1
            kw = {"lo": 0, "hi": hi, "integer": True}
            track = tuple(
                check_number(f"{prefix}.track[{m}]", k, **kw) for m, k in enumerate(self.track)
            )
            store(self, "track", track)
        if self.start_s_m is not None:
            starts = tuple(
                check_number(f"{prefix}.start_s_m[{m}]", s, lo=-1e6, hi=1e6)
                for m, s in enumerate(self.start_s_m)
            )
            store(self, "start_s_m", starts)
        if self.direction is not None:
            dirs = []
            for m, d in enumerate(self.direction):
                d = check_number(f"{prefix}.direction[{m}]", d, lo=-1, hi=1, integer=True)
                check_choice(f"{prefix}.direction[{m}]", d, (1, -1))
                dirs.append(d)
            store(self, "direction", tuple(dirs))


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
    assignment_work_limit: float | None = None
    phase_update_s: float | None = None
    reward: str = "minrate"
    r0_bps: float = 0.0
    reward_scale_bps: float | None = None

    def __post_init__(self) -> None:
        self.validate()

    def validate(self, prefix: str = "env") -> None:
        """Raise :class:`ConfigError` naming the first bad field."""
        _num(self, prefix, "n_uav", lo=1, hi=256, integer=True)
        _num(self, prefix, "n_train", lo=1, hi=1024, integer=True)
        _num(self, prefix, "dt_s", lo=0.0, hi=60.0, lo_open=True)
        _num(self, prefix, "horizon", lo=1, hi=100000, integer=True)
        check_choice(f"{prefix}.layout", self.layout, LAYOUTS)
        bs = _vec(self, prefix, "bs_m", 3)
        area = _vec(self, prefix, "area_m", 4)
        if not (area[0] < area[1] and area[2] < area[3]):
            raise ConfigError(
                f"{prefix}.area_m = {self.area_m!r} must satisfy x_min < x_max and y_min < y_max"
            )
        tracks = _seq(self, prefix, "tracks")
        if not tracks:
            raise ConfigError(f"{prefix}.tracks must hold at least one track")
        for k, t in enumerate(tracks):
            if not isinstance(t, TrackConfig):
                raise ConfigError(
                    f"{prefix}.tracks[{k}] must be a TrackConfig, got {type(t).__name__}"
                )
            t.validate(f"{prefix}.tracks[{k}]")
        _part(self, prefix, "uav", UAVConfig).validate(f"{prefix}.uav", self.n_uav)
        if bs[2] < 0 or bs[2] >= self.uav.l_min_m:
            raise ConfigError(
                f"{prefix}.bs_m altitude {float(bs[2])!r} is out of range: "
                f"must be >= 0 and < uav.l_min_m = {self.uav.l_min_m}"
            )
        train = _part(self, prefix, "train", RailwayConfig)
        train.validate(f"{prefix}.train", self.n_train, len(tracks))
        _part(self, prefix, "channel", ChannelParams).validate(f"{prefix}.channel")
        n_el = self.n_uav * self.channel.n_elements
        if self.n_train > n_el:
            raise ConfigError(
                f"{prefix}.n_train = {self.n_train} is out of range: "
                f"must be <= n_uav * nx * ny = {n_el} "
                "(every train needs at least one element)"
            )
        check_choice(f"{prefix}.rate_model", self.rate_model, RATE_MODELS)
        _opt_num(self, prefix, "phase_bits", lo=1, hi=16, integer=True)
        check_choice(f"{prefix}.assignment", self.assignment, ASSIGNMENT_METHODS)
        _num(self, prefix, "assignment_rel_gap", **REL_GAP_RANGE)
        _opt_num(self, prefix, "assignment_time_limit_s", lo=0.0, hi=1e6, lo_open=True)
        _opt_num(self, prefix, "assignment_work_limit", lo=0.0, hi=1e6, lo_open=True)
        upd = _opt_num(self, prefix, "phase_update_s", lo=0.0, hi=self.dt_s, lo_open=True)
        if upd is not None and abs(self.dt_s / upd - round(self.dt_s / upd)) > 1e-6:
            raise ConfigError(
                f"{prefix}.phase_update_s = {upd!r} must divide {prefix}.dt_s = {self.dt_s!r} "
                "(dt_s / phase_update_s an integer)"
            )
        check_choice(f"{prefix}.reward", self.reward, REWARDS)
        _num(self, prefix, "r0_bps", lo=0.0, hi=1e15)
        _opt_num(self, prefix, "reward_scale_bps", lo=0.0, hi=1e15, lo_open=True)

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
