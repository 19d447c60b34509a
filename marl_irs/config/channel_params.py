"""Channel constants: :class:`ChannelParams` (the paper's table 1) and its dB helpers.

The IRS geometry and link-budget parameters of DESIGN.md §2, validated on construction; the
channel itself (:mod:`marl_irs.channel`) evaluates eq. 1, 4, 5 and 9 with them.
"""

from __future__ import annotations

import functools
import math
import warnings
from dataclasses import asdict, dataclass, replace

from marl_irs.config.validate import ConfigError, check_bool, check_choice, check_number, store

__all__ = [
    "CELL_GAINS",
    "MULTIUSER_MODES",
    "PAPER_RHO0_WAVELENGTH",
    "PATHLOSS_MODELS",
    "RATE_MODELS",
    "RHO0_TOLERANCE_DB",
    "ChannelParams",
    "Rho0WavelengthWarning",
    "aperture_gain",
    "db_to_linear",
    "dbm_to_watt",
    "free_space_rho0_db",
    "pattern_gain",
]

#: rate models of eq. 9 (``additive``, the paper) and of the co-phased sum (``coherent``)
RATE_MODELS: tuple[str, ...] = ("additive", "coherent")
#: path-loss models: eq. 4 on both hops (``paper``) or Tang et al.'s free-space cell (``tang``)
PATHLOSS_MODELS: tuple[str, ...] = ("paper", "tang")
#: Tang cell gain: ``2 (q + 1)`` of the pattern (``pattern``) or capped by the cell's aperture
CELL_GAINS: tuple[str, ...] = ("pattern", "aperture")
#: how the trains share the band: one signal at full B (``multicast``, the paper) or B/M each
#: with the BS power split (``orthogonal``) or at full power per share (``orthogonal_full_power``)
MULTIUSER_MODES: tuple[str, ...] = ("multicast", "orthogonal", "orthogonal_full_power")
#: the paper's (rho0_db, wavelength_m): -20 dB with the project's 2 cm, accepted as set
PAPER_RHO0_WAVELENGTH: tuple[float, float] = (-20.0, 0.02)
#: |rho0_db - 20 log10(lambda / (4 pi d0))| above which a set rho0_db is flagged inconsistent
RHO0_TOLERANCE_DB = 1.0


class Rho0WavelengthWarning(UserWarning):
    """``rho0_db`` and ``wavelength_m`` are set to values free space does not relate."""


#: the numeric fields of :class:`ChannelParams` and their allowed ranges (checked in order)
_LIMITS: dict[str, dict] = {
    "nx": {"lo": 1, "hi": 1024, "integer": True},
    "ny": {"lo": 1, "hi": 1024, "integer": True},
    "dx_m": {"lo": 0.0, "hi": 10.0, "lo_open": True},
    "dy_m": {"lo": 0.0, "hi": 10.0, "lo_open": True},
    "tx_power_dbm": {"lo": -100.0, "hi": 100.0},
    "noise_power_dbm": {"lo": -250.0, "hi": 50.0},
    "bandwidth_hz": {"lo": 0.0, "hi": 1e12, "lo_open": True},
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
        rho0_db: path gain at the reference distance (eq. 4); paper -20 dB. ``None``: derived
            from the wavelength, the free-space ``rho0 = (lambda / (4 pi d0))^2``
            (:func:`free_space_rho0_db`); a set value more than :data:`RHO0_TOLERANCE_DB` away
            from it (other than the paper's pair :data:`PAPER_RHO0_WAVELENGTH`) warns
            (:class:`Rho0WavelengthWarning`, ``pathloss="paper"`` only).
        d0_m: reference distance of eq. 4; paper 1 m.
        delta_bu, delta_ut: path-loss exponents BS->UAV and UAV->train; paper 2.6 and 2.8.
        alpha: element reflection amplitude (``alpha`` of eq. 5, Tang's ``A``); default 1.
        pattern_exponent: ``q`` of the element power pattern ``F = cos(theta)^q`` (eq. 1: 3).
        wavelength_m: carrier wavelength for LoS phases (coherent model, Tang option);
            default 0.02 m (half-wavelength spacing at 0.01 m).
        pathloss: ``"paper"`` (eq. 4 on both hops) or ``"tang"`` (Tang et al., IEEE TWC 2021:
            per-cell free-space gain ``Gt Gr G dx dy lambda^2 A^2 / (64 pi^3 d1^2 d2^2)``).
        gain_tx_dbi, gain_rx_dbi: antenna gains ``Gt``, ``Gr`` of the Tang option.
        cell_gain: Tang's cell gain ``G``: ``"pattern"`` (``2 (q + 1)``, :func:`pattern_gain`)
            or ``"aperture"`` (``min(2 (q + 1), 4 pi dx dy / lambda^2)``, :func:`aperture_gain`;
            ``pathloss="tang"`` only).
        multiuser: ``"multicast"`` (every train gets the full band ``B``, the paper),
            ``"orthogonal"`` (``B/M`` per train, the BS power split equally: the SNR per train
            is unchanged) or ``"orthogonal_full_power"`` (``B/M`` per train at the full power
            ``p`` each: SNR x ``M``); see :meth:`for_trains`.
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
    rho0_db: float | None = -20.0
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
    cell_gain: str = "pattern"
    multiuser: str = "multicast"

    def __post_init__(self) -> None:
        self.validate("channel")

    def validate(self, prefix: str = "channel") -> None:
        """Raise :class:`ConfigError` naming the first field outside its allowed range."""
        p = prefix + "."
        for name, limits in _LIMITS.items():
            store(self, name, check_number(p + name, getattr(self, name), **limits))
        if self.rho0_db is not None:
            store(self, "rho0_db", check_number(p + "rho0_db", self.rho0_db, lo=-200.0, hi=0.0))
        check_choice(p + "pathloss", self.pathloss, PATHLOSS_MODELS)
        store(self, "far_field", check_bool(p + "far_field", self.far_field))
        check_choice(p + "cell_gain", self.cell_gain, CELL_GAINS)
        if self.cell_gain != "pattern" and self.pathloss != "tang":
            raise ConfigError(
                f"{p}cell_gain = {self.cell_gain!r} applies to {p}pathloss = 'tang' only "
                f"(got {p}pathloss = {self.pathloss!r}): the paper's eq. 4 has no cell gain"
            )
        check_choice(p + "multiuser", self.multiuser, MULTIUSER_MODES)
        self._check_rho0_wavelength(p)

    def _check_rho0_wavelength(self, p: str) -> None:
        """Warn (:class:`Rho0WavelengthWarning`) when a set ``rho0_db`` is not free space at
        ``wavelength_m`` (eq. 4 with ``pathloss="paper"``; the paper's pair is accepted)."""
        if self.pathloss != "paper" or self.rho0_db is None:
            return
        if (self.rho0_db, self.wavelength_m) == PAPER_RHO0_WAVELENGTH:
            return
        derived = free_space_rho0_db(self.wavelength_m, self.d0_m)
        if abs(self.rho0_db - derived) > RHO0_TOLERANCE_DB:
            warnings.warn(
                f"{p}rho0_db = {self.rho0_db!r} is inconsistent with {p}wavelength_m = "
                f"{self.wavelength_m!r}: free space at d0_m = {self.d0_m!r} gives "
                f"(lambda / (4 pi d0))^2 = {derived:.2f} dB (allowed: within "
                f"{RHO0_TOLERANCE_DB:g} dB, or the paper's pair {PAPER_RHO0_WAVELENGTH}); set "
                f"{p}rho0_db = null to derive it (docs/model.md, 'Consistent rho0 and lambda')",
                Rho0WavelengthWarning,
                stacklevel=3,
            )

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

    @property
    def rho0_db_used(self) -> float:
        """``rho0`` of eq. 4 in dB: ``rho0_db``, or free space at ``wavelength_m`` if ``None``."""
        if self.rho0_db is None:
            return free_space_rho0_db(self.wavelength_m, self.d0_m)
        return self.rho0_db

    @property
    def cell_gain_linear(self) -> float:
        """Tang's cell gain ``G`` used by :meth:`log_gain_constant` (``cell_gain``)."""
        g = pattern_gain(self.pattern_exponent)
        if self.cell_gain == "aperture":
            g = min(g, aperture_gain(self.dx_m, self.dy_m, self.wavelength_m))
        return g

    def band_share(self, n_train: int) -> tuple[float, float]:
        """``(bandwidth_hz, snr_factor)`` of one train's share of the band when ``n_train``
        trains share it (``multiuser``): ``(B, 1)`` multicast, ``(B/M, 1)`` orthogonal (power
        ``p/M`` over noise ``sigma^2/M``), ``(B/M, M)`` orthogonal at full power per share."""
        if self.multiuser == "multicast":
            return self.bandwidth_hz, 1.0
        m = check_number("n_train", n_train, lo=1, integer=True)
        return self.bandwidth_hz / m, (float(m) if self.multiuser != "orthogonal" else 1.0)

    def for_trains(self, n_train: int) -> ChannelParams:
        """The multicast-equivalent constants of one train's share of the band: ``self`` for
        ``multiuser="multicast"``; else ``bandwidth_hz = B/M`` and, at full power per share,
        ``noise_power_dbm`` lowered by ``10 log10 M`` (the SNR x M). Every channel function
        evaluates its rates with these, so ``R_m = (B/M) log2(1 + c SNR_m)``, ``c`` in
        :meth:`band_share`, in one place (docs/model.md, "Sharing the band")."""
        if self.multiuser == "multicast":
            return self
        return _shared(self, int(check_number("n_train", n_train, lo=1, integer=True)))

    def exponents(self) -> tuple[float, float]:
        """Path-loss exponents ``(delta_bu, delta_ut)`` actually used (Tang: free space, 2)."""
        return (2.0, 2.0) if self.pathloss == "tang" else (self.delta_bu, self.delta_ut)

    def log_gain_constant(self) -> float:
        """Natural log of every distance-independent factor of ``g[n, m]`` (eq. 5).

        ``paper``: ``p/sigma^2 * alpha^2 * rho0^2 * d0^(delta_bu + delta_ut)``;
        ``tang``: ``p/sigma^2 * Gt Gr G dx dy lambda^2 A^2 / (64 pi^3)`` with
        ``G = 2 (q + 1)`` (``4 pi / integral of cos^q``, 8 for ``cos^3``), capped at
        ``4 pi dx dy / lambda^2`` with ``cell_gain="aperture"`` (:attr:`cell_gain_linear`);
        ``rho0`` is :attr:`rho0_db_used`.
        """
        c = math.log(self.snr_scale) + 2.0 * math.log(self.alpha)
        if self.pathloss == "tang":
            g_cell = self.cell_gain_linear
            c += math.log(db_to_linear(self.gain_tx_dbi) * db_to_linear(self.gain_rx_dbi))
            c += math.log(g_cell * self.dx_m * self.dy_m * self.wavelength_m**2 / (64 * math.pi**3))
        else:
            c += 2.0 * math.log(db_to_linear(self.rho0_db_used))
            c += (self.delta_bu + self.delta_ut) * math.log(self.d0_m)
        return c

    def to_dict(self) -> dict:
        return asdict(self)


def pattern_gain(q: float = 3.0) -> float:
    """Tang's cell gain ``G = 4 pi / (int_0^{2 pi} int_0^{pi/2} cos^q(t) sin(t) dt dphi)``.

    The integral is ``2 pi / (q + 1)``, hence ``G = 2 (q + 1)`` (8 for the paper's cos^3).
    """
    return 2.0 * (q + 1.0)


def aperture_gain(dx_m: float, dy_m: float, wavelength_m: float) -> float:
    """Physical-optics gain limit of a ``dx x dy`` cell, ``4 pi dx dy / lambda^2`` (pi for
    half-wavelength cells)."""
    return 4.0 * math.pi * dx_m * dy_m / wavelength_m**2


def free_space_rho0_db(wavelength_m: float, d0_m: float = 1.0) -> float:
    """Free-space path gain at ``d0``, ``20 log10(lambda / (4 pi d0))`` dB (Friis; eq. 4's
    ``rho0`` consistent with ``lambda``): -20.0 dB at 1.26 m, -56.0 dB at 2 cm."""
    return 20.0 * math.log10(wavelength_m / (4.0 * math.pi * d0_m))


@functools.lru_cache(maxsize=256)
def _shared(p: ChannelParams, n_train: int) -> ChannelParams:
    """:meth:`ChannelParams.for_trains` for the orthogonal modes (cached: configs are frozen)."""
    bandwidth_hz, snr_factor = p.band_share(n_train)
    noise_dbm = p.noise_power_dbm - 10.0 * math.log10(snr_factor)
    with warnings.catch_warnings():  # the caller's constants were checked already
        warnings.simplefilter("ignore", Rho0WavelengthWarning)
        return replace(
            p, bandwidth_hz=bandwidth_hz, noise_power_dbm=noise_dbm, multiuser="multicast"
        )
