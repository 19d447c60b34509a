"""Channel constants: :class:`ChannelParams` (the paper's table 1) and its dB helpers.

The IRS geometry and link-budget parameters of DESIGN.md §2, validated on construction; the
channel itself (:mod:`marl_irs.channel`) evaluates eq. 1, 4, 5 and 9 with them.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from marl_irs.config.validate import check_bool, check_choice, check_number, store

__all__ = [
    "PATHLOSS_MODELS",
    "RATE_MODELS",
    "ChannelParams",
    "db_to_linear",
    "dbm_to_watt",
    "pattern_gain",
]

#: rate models of eq. 9 (``additive``, the paper) and of the co-phased sum (``coherent``)
RATE_MODELS: tuple[str, ...] = ("additive", "coherent")
#: path-loss models: eq. 4 on both hops (``paper``) or Tang et al.'s free-space cell (``tang``)
PATHLOSS_MODELS: tuple[str, ...] = ("paper", "tang")


#: the numeric fields of :class:`ChannelParams` and their allowed ranges (checked in order)
_LIMITS: dict[str, dict] = {
    "nx": {"lo": 1, "hi": 1024, "integer": True},
    "ny": {"lo": 1, "hi": 1024, "integer": True},
    "dx_m": {"lo": 0.0, "hi": 10.0, "lo_open": True},
    "dy_m": {"lo": 0.0, "hi": 10.0, "lo_open": True},
    "tx_power_dbm": {"lo": -100.0, "hi": 100.0},
    "noise_power_dbm": {"lo": -250.0, "hi": 50.0},
    "bandwidth_hz": {"lo": 0.0, "hi": 1e12, "lo_open": True},
    "rho0_db": {"lo": -200.0, "hi": 0.0},
    "d0_m": {"lo": 0.0, "hi": 1e3, "lo_open": True},
    "delta_bu": {"lo": 1.0, "hi": 6.0},
    "delta_ut": {"lo": 1.0, "hi": 6.0},
    "alpha": {"lo": 0.0, "hi": 1.0, "lo_open": True},
    "pattern_exponent": {"lo": 0.0, "hi": 20.0},
    "wavelength_m": {"lo": 0.0, "hi": 10.0, "lo_open": True},
    "gain_tx_dbi": {"lo": -50.0, "hi": 80.0},
    "gain_rx_dbi": {"lo": -50.0, "hi": 80.0},
    "min_dist_m": {"lo": 0.0, "hi": 1.0, "lo_open": True},
}


def db_to_linear(db: float) -> float:
    """Power ratio of a value in dB."""
    return 10.0 ** (db / 10.0)


def dbm_to_watt(dbm: float) -> float:
    """Power in watts of a value in dBm."""
    return 10.0 ** ((dbm - 30.0) / 10.0)


@dataclass(frozen=True)
class ChannelParams:
    """IRS geometry and channel constants. Defaults are the paper's table 1 and DESIGN.md §2.

    Attributes:
        nx, ny: elements along x and y per UAV (``N = nx * ny``); paper 10 x 10.
        dx_m, dy_m: element spacing in metres; paper 0.01 m.
        tx_power_dbm: BS transmit power ``p``; paper 10 dBm.
        noise_power_dbm: receiver noise ``sigma^2``; paper -100 dBm.
        bandwidth_hz: ``B``; paper 20 MHz.
        rho0_db: path gain at the reference distance (eq. 4); paper -20 dB.
        d0_m: reference distance of eq. 4; paper 1 m.
        delta_bu, delta_ut: path-loss exponents BS->UAV and UAV->train; paper 2.6 and 2.8.
        alpha: element reflection amplitude (``alpha`` of eq. 5, Tang's ``A``); default 1.
        pattern_exponent: ``q`` of the element power pattern ``F = cos(theta)^q`` (eq. 1: 3).
        wavelength_m: carrier wavelength for LoS phases (coherent model, Tang option);
            default 0.02 m (half-wavelength spacing at 0.01 m).
        pathloss: ``"paper"`` (eq. 4 on both hops) or ``"tang"`` (Tang et al., IEEE TWC 2021:
            per-cell free-space gain ``Gt Gr G dx dy lambda^2 A^2 / (64 pi^3 d1^2 d2^2)``).
        gain_tx_dbi, gain_rx_dbi: antenna gains ``Gt``, ``Gr`` of the Tang option.
        far_field: evaluate all elements of a UAV at its centre (fast path, docs/model.md).
        min_dist_m: distances are clamped below at this value (zero distance is finite).
    """

    nx: int = 10
    ny: int = 10
    dx_m: float = 0.01
    dy_m: float = 0.01
    tx_power_dbm: float = 10.0
    noise_power_dbm: float = -100.0
    bandwidth_hz: float = 20e6
    rho0_db: float = -20.0
    d0_m: float = 1.0
    delta_bu: float = 2.6
    delta_ut: float = 2.8
    alpha: float = 1.0
    pattern_exponent: float = 3.0
    wavelength_m: float = 0.02
    pathloss: str = "paper"
    gain_tx_dbi: float = 0.0
    gain_rx_dbi: float = 0.0
    far_field: bool = False
    min_dist_m: float = 1e-3

    def __post_init__(self) -> None:
        self.validate("channel")

    def validate(self, prefix: str = "channel") -> None:
        """Raise :class:`ConfigError` naming the first field outside its allowed range."""
        p = prefix + "."
        for name, limits in _LIMITS.items():
            store(self, name, check_number(p + name, getattr(self, name), **limits))
        check_choice(p + "pathloss", self.pathloss, PATHLOSS_MODELS)
        store(self, "far_field", check_bool(p + "far_field", self.far_field))

    @property
    def n_elements(self) -> int:
        """Elements per UAV, ``N = nx * ny``."""
        return self.nx * self.ny

    @property
    def array_radius_m(self) -> float:
        """Half-diagonal of one UAV's array: the largest element offset from its centre."""
        return math.hypot(0.5 * (self.nx - 1) * self.dx_m, 0.5 * (self.ny - 1) * self.dy_m)

    @property
    def snr_scale(self) -> float:
        """``p / sigma^2`` as a linear ratio."""
        return dbm_to_watt(self.tx_power_dbm) / dbm_to_watt(self.noise_power_dbm)

    def exponents(self) -> tuple[float, float]:
        """Path-loss exponents ``(delta_bu, delta_ut)`` actually used (Tang: free space, 2)."""
        return (2.0, 2.0) if self.pathloss == "tang" else (self.delta_bu, self.delta_ut)

    def log_gain_constant(self) -> float:
        """Natural log of every distance-independent factor of ``g[n, m]`` (eq. 5).

        ``paper``: ``p/sigma^2 * alpha^2 * rho0^2 * d0^(delta_bu + delta_ut)``;
        ``tang``: ``p/sigma^2 * Gt Gr G dx dy lambda^2 A^2 / (64 pi^3)`` with
        ``G = 2 (q + 1)`` (``4 pi / integral of cos^q``, 8 for ``cos^3``).
        """
        c = math.log(self.snr_scale) + 2.0 * math.log(self.alpha)
        if self.pathloss == "tang":
            g_cell = pattern_gain(self.pattern_exponent)
            c += math.log(db_to_linear(self.gain_tx_dbi) * db_to_linear(self.gain_rx_dbi))
            c += math.log(g_cell * self.dx_m * self.dy_m * self.wavelength_m**2 / (64 * math.pi**3))
        else:
            c += 2.0 * math.log(db_to_linear(self.rho0_db))
            c += (self.delta_bu + self.delta_ut) * math.log(self.d0_m)
        return c

    def to_dict(self) -> dict:
        return asdict(self)


def pattern_gain(q: float = 3.0) -> float:
    """Tang's cell gain ``G = 4 pi / (int_0^{2 pi} int_0^{pi/2} cos^q(t) sin(t) dt dphi)``.

    The integral is ``2 pi / (q + 1)``, hence ``G = 2 (q + 1)`` (8 for the paper's cos^3).
    """
    return 2.0 * (q + 1.0)
