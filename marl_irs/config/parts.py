"""The parts of the scenario configuration: tracks, UAVs, trains (:class:`TrackConfig`,
:class:`UAVConfig`, :class:`RailwayConfig`), the choice tuples and the field checks that
:class:`marl_irs.config.env.EnvConfig` and they share. Defaults: the paper's table 1 and
DESIGN.md (docs/model.md lists the open choices)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from marl_irs.config.validate import (
    ConfigError,
    check_choice,
    check_number,
    plain_vector,
    store,
)

__all__ = [
    "ASSIGNMENT_METHODS",
    "EPISODE_MODES",
    "INTER_UAV_MODES",
    "LAYOUTS",
    "OBSERVATIONS",
    "REL_GAP_RANGE",
    "REWARDS",
    "SEPARATION_MODES",
    "TRACK_KINDS",
    "RailwayConfig",
    "TrackConfig",
    "UAVConfig",
    "default_tracks",
    "num_field",
    "opt_num_field",
    "part_field",
    "seq_field",
    "vec_field",
]

ASSIGNMENT_METHODS: tuple[str, ...] = ("exact", "fast", "equal", "random")
REWARDS: tuple[str, ...] = ("minrate", "paper")
#: one step per slot, trains moving | Algorithm 1 as a hill-climb (:mod:`marl_irs.sim.hillclimb`)
EPISODE_MODES: tuple[str, ...] = ("trajectory", "hillclimb")
LAYOUTS: tuple[str, ...] = ("paper", "random")
SEPARATION_MODES: tuple[str, ...] = ("penalty", "hard", "none")
TRACK_KINDS: tuple[str, ...] = ("straight", "arc")
#: ``inter_uav``: several UAVs' amplitudes add in phase (coherent) or in power (incoherent)
INTER_UAV_MODES: tuple[str, ...] = ("coherent", "incoherent")
#: per-agent observation layouts (:mod:`marl_irs.sim.rules`; docs/model.md, "Observations")
OBSERVATIONS: tuple[str, ...] = ("absolute", "relative")
#: what an action moves relative to (``EnvConfig.action_base``): itself, or the greedy move
ACTION_BASES: tuple[str, ...] = ("none", "greedy")
#: the relative gap the ``exact`` solver accepts (``[0, 1)``, as
#: :func:`marl_irs.assignment.solve` checks it)
REL_GAP_RANGE: dict[str, Any] = {"lo": 0.0, "hi": 1.0, "hi_open": True}


def num_field(obj: Any, prefix: str, name: str, **limits: Any) -> Any:
    """Check field ``name`` of ``obj`` (:func:`check_number`) and store its plain value."""
    value = check_number(f"{prefix}.{name}", getattr(obj, name), **limits)
    store(obj, name, value)
    return value


def opt_num_field(obj: Any, prefix: str, name: str, **limits: Any) -> Any:
    """:func:`_num` for a field that may be ``None``."""
    return None if getattr(obj, name) is None else num_field(obj, prefix, name, **limits)


def vec_field(obj: Any, prefix: str, name: str, length: int) -> tuple:
    """Check a vector field (:func:`plain_vector`) and store it as a tuple of plain numbers."""
    value = plain_vector(f"{prefix}.{name}", getattr(obj, name), length)
    store(obj, name, value)
    return value


def seq_field(obj: Any, prefix: str, name: str) -> tuple | None:
    """A list/tuple field (or ``None``) stored as a tuple; anything else is refused."""
    value = getattr(obj, name)
    if value is None:
        return None
    if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple)):
        raise ConfigError(f"{prefix}.{name} = {value!r} must be a list (or null)")
    value = tuple(value)
    store(obj, name, value)
    return value


def part_field(obj: Any, prefix: str, name: str, cls: type) -> Any:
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
        a = vec_field(self, prefix, "start_xy_m", 2)
        b = vec_field(self, prefix, "end_xy_m", 2)
        vec_field(self, prefix, "center_xy_m", 2)
        num_field(self, prefix, "radius_m", lo=1.0, hi=1e6)
        num_field(self, prefix, "start_deg", lo=-720.0, hi=720.0)
        num_field(self, prefix, "end_deg", lo=-720.0, hi=720.0)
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
        num_field(self, prefix, "v_max_mps", lo=0.0, hi=1000.0, lo_open=True)
        num_field(self, prefix, "l_min_m", lo=0.0, hi=20000.0, lo_open=True)
        num_field(self, prefix, "l_max_m", lo=0.0, hi=20000.0, lo_open=True)
        if self.l_min_m >= self.l_max_m:
            raise ConfigError(
                f"{prefix}.l_min_m = {self.l_min_m!r} must be < {prefix}.l_max_m = {self.l_max_m!r}"
            )
        num_field(self, prefix, "min_separation_m", lo=0.0, hi=10000.0)
        check_choice(f"{prefix}.separation", self.separation, SEPARATION_MODES)
        num_field(self, prefix, "separation_penalty", lo=0.0, hi=1e6)
        num_field(self, prefix, "band_penalty", lo=0.0, hi=1e6)
        start = seq_field(self, prefix, "start_m")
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


#: train timings of random layouts (:attr:`RailwayConfig.random_schedule`)
RANDOM_SCHEDULES = ("uniform", "mixed")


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
        random_schedule: how random layouts (``layout: random``) time the trains:
            ``uniform`` = each train passes the track's centre at its own uniform time in the
            episode; ``mixed`` = per layout with probability 1/2 that, else the trains meet:
            all pass the centre (+-600 m) at one common time in the episode's central 80 %
            (as the paper layout's trains, which meet at the BS's x at slot ~15).
            :func:`marl_irs.scenario.sample_scenarios`.
    """

    speed_mps: float = 100.0
    track: tuple[int, ...] | None = None
    start_s_m: tuple[float, ...] | None = None
    direction: tuple[int, ...] | None = None
    random_schedule: str = "uniform"

    def validate(self, prefix: str, n_train: int, n_tracks: int) -> None:
        """Raise :class:`ConfigError` naming the first bad field."""
        num_field(self, prefix, "speed_mps", lo=0.0, hi=1000.0)
        check_choice(f"{prefix}.random_schedule", self.random_schedule, RANDOM_SCHEDULES)
        for name in ("track", "start_s_m", "direction"):
            val = seq_field(self, prefix, name)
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


def default_tracks() -> tuple[TrackConfig, ...]:
    # a double-track line along x, 10 m apart, 3 km either side of the BS's x
    return (
        TrackConfig(kind="straight", start_xy_m=(-2450.0, 0.0), end_xy_m=(3550.0, 0.0)),
        TrackConfig(kind="straight", start_xy_m=(-2450.0, -10.0), end_xy_m=(3550.0, -10.0)),
    )
