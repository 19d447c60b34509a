"""The channel model: per-element SNRs, assignment weights and train rates (DESIGN.md §2).

Everything is batch-first torch (``[..., n, m]``), float32 or float64, differentiable with
respect to the UAV positions, and computed in the log domain so that no NaN/inf leaves it:

* ``log g[n, m]`` (eq. 1, 4, 5) is assembled from logarithms of distances and of the pattern,
  so tiny gains never underflow before they are multiplied and huge ones never overflow;
* a point on or above the IRS plane (``cos(theta) <= 0``) gets ``F = 0``, i.e. the floor
  :data:`LOG_FLOOR` (``g = exp(LOG_FLOOR) = 0`` in float32 and float64);
* distances are clamped below at ``ChannelParams.min_dist_m`` (a UAV straight above a train or
  the BS, or zero distance, is finite and has finite gradients).

Element ``n`` of UAV ``u`` sits at ``uav_u + offset_n`` (offsets in the horizontal plane,
:func:`marl_irs.geometry.element_offsets`), so for every link
``|p_n - q|^2 = |c_u - q|^2 + 2 offset_n . (c_u - q) + |offset_n|^2`` and the altitude
difference is the same for all elements of a UAV. The exact per-element computation is then a
batched matmul plus a few elementwise operations on ``[..., U, N, M]`` (no ``[..., U, N, M, 3]``
tensor is ever built). ``ChannelParams.far_field=True`` evaluates every element at its UAV's
centre instead (see docs/model.md for the bound on its deviation, tested in tests/).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Literal

import torch
from torch import Tensor

from marl_irs._validate import ConfigError, check_choice, check_number

RateModel = Literal["additive", "coherent"]
RATE_MODELS: tuple[str, ...] = ("additive", "coherent")
PATHLOSS_MODELS: tuple[str, ...] = ("paper", "tang")

#: log-gain given to blocked links (F = 0): exp(-1000) == 0 in float32 and float64.
LOG_FLOOR = -1000.0
#: log-gain ceiling (g <= e^60 ~ 1e26): only reached at sub-millimetre distances.
LOG_CEIL = 60.0
SPEED_OF_LIGHT_MPS = 299_792_458.0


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
        check_number(p + "nx", self.nx, lo=1, hi=1024, integer=True)
        check_number(p + "ny", self.ny, lo=1, hi=1024, integer=True)
        check_number(p + "dx_m", self.dx_m, lo=0.0, hi=10.0, lo_open=True)
        check_number(p + "dy_m", self.dy_m, lo=0.0, hi=10.0, lo_open=True)
        check_number(p + "tx_power_dbm", self.tx_power_dbm, lo=-100.0, hi=100.0)
        check_number(p + "noise_power_dbm", self.noise_power_dbm, lo=-250.0, hi=50.0)
        check_number(p + "bandwidth_hz", self.bandwidth_hz, lo=0.0, hi=1e12, lo_open=True)
        check_number(p + "rho0_db", self.rho0_db, lo=-200.0, hi=0.0)
        check_number(p + "d0_m", self.d0_m, lo=0.0, hi=1e3, lo_open=True)
        check_number(p + "delta_bu", self.delta_bu, lo=1.0, hi=6.0)
        check_number(p + "delta_ut", self.delta_ut, lo=1.0, hi=6.0)
        check_number(p + "alpha", self.alpha, lo=0.0, hi=1.0, lo_open=True)
        check_number(p + "pattern_exponent", self.pattern_exponent, lo=0.0, hi=20.0)
        check_number(p + "wavelength_m", self.wavelength_m, lo=0.0, hi=10.0, lo_open=True)
        check_choice(p + "pathloss", self.pathloss, PATHLOSS_MODELS)
        check_number(p + "gain_tx_dbi", self.gain_tx_dbi, lo=-50.0, hi=80.0)
        check_number(p + "gain_rx_dbi", self.gain_rx_dbi, lo=-50.0, hi=80.0)
        if not isinstance(self.far_field, bool):
            raise ConfigError(f"{p}far_field = {self.far_field!r} must be true or false")
        check_number(p + "min_dist_m", self.min_dist_m, lo=0.0, hi=1.0, lo_open=True)

    @property
    def n_elements(self) -> int:
        """Elements per UAV, ``N = nx * ny``."""
        return self.nx * self.ny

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


def _resolve(params: ChannelParams | None) -> ChannelParams:
    if params is None:
        return ChannelParams()
    if not isinstance(params, ChannelParams):
        raise TypeError(f"params must be a ChannelParams, got {type(params).__name__}")
    return params


def _check_inputs(bs: Tensor, uavs: Tensor, trains: Tensor) -> None:
    for name, t, rank in (("bs", bs, 1), ("uavs", uavs, 2), ("trains", trains, 2)):
        if not isinstance(t, Tensor):
            raise TypeError(f"{name} must be a torch.Tensor, got {type(t).__name__}")
        if t.dim() < rank or t.shape[-1] != 3:
            want = "[..., 3]" if rank == 1 else "[..., K, 3]"
            raise ValueError(f"{name} must have shape {want}, got {tuple(t.shape)}")
        if not t.is_floating_point():
            raise TypeError(f"{name} must be a floating-point tensor, got {t.dtype}")
    if not (bs.dtype == uavs.dtype == trains.dtype):
        raise TypeError(f"bs, uavs, trains must share a dtype, got {bs.dtype}, {uavs.dtype}, {trains.dtype}")


def _log_dz(dz: Tensor, q: float) -> Tensor:
    """``q log(dz)`` for altitude gaps ``dz``; blocked links (``dz <= 0``, F = 0) get
    :data:`LOG_FLOOR` (finite, so gradients stay finite)."""
    tiny = torch.finfo(dz.dtype).tiny
    val = q * torch.log(dz.clamp_min(tiny))
    return torch.where(dz > 0, val, torch.full_like(val, LOG_FLOOR))


def _grid_dist_sq(v: Tensor, ox: Tensor, oy: Tensor) -> Tensor:
    """``|v + o_ij|^2`` for all elements ``(i, j)`` of a planar array.

    ``v [..., K, 3]`` (UAV centre minus the far point, for K points), ``ox [Nx]``, ``oy [Ny]``;
    the offsets separate, so ``|v|^2 + (2 vx ox_i + ox_i^2) + (2 vy oy_j + oy_j^2)`` is a single
    broadcast sum. Returns ``[..., Nx, Ny, K]``.
    """
    base = (v * v).sum(-1)  # [..., K]
    xt = 2.0 * v[..., None, :, 0] * ox[:, None] + (ox * ox)[:, None]  # [..., Nx, K]
    yt = 2.0 * v[..., None, :, 1] * oy[:, None] + (oy * oy)[:, None]  # [..., Ny, K]
    return (xt + base.unsqueeze(-2)).unsqueeze(-2) + yt.unsqueeze(-3)


def log_element_snr(
    bs: Tensor, uavs: Tensor, trains: Tensor, params: ChannelParams | None = None
) -> Tensor:
    """Natural log of the per-element received SNR ``g[n, m]`` (eq. 1, 4, 5; DESIGN.md §2).

    ``log g = log C + q log dz_b - (q + delta_bu)/2 log d_b^2 + q log dz_t - (q + delta_ut)/2 log d_t^2``
    with ``cos(theta) = dz / d`` (eq. 1, ``F = cos^q``), ``beta(d) = rho0 (d/d0)^-delta`` (eq. 4)
    and ``C`` from :meth:`ChannelParams.log_gain_constant`.

    Args:
        bs: base-station position ``[..., 3]`` (metres).
        uavs: UAV positions ``[..., U, 3]``.
        trains: train positions ``[..., M, 3]``.
        params: channel constants; ``None`` = the paper's.

    Returns:
        ``[..., U*N, M]``, elements numbered UAV by UAV, ``n = i * ny + j`` within a UAV.
        Entries are in ``[LOG_FLOOR, LOG_CEIL]``.
    """
    p = _resolve(params)
    _check_inputs(bs, uavs, trains)
    batch = torch.broadcast_shapes(bs.shape[:-1], uavs.shape[:-2], trains.shape[:-2])
    n_uav, n_train = uavs.shape[-2], trains.shape[-2]
    d_bu, d_ut = p.exponents()
    q = p.pattern_exponent
    eps2 = p.min_dist_m * p.min_dist_m
    c_b, c_t = 0.5 * (q + d_bu), 0.5 * (q + d_ut)

    v_b = (uavs - bs.unsqueeze(-2)).unsqueeze(-2)  # [..., U, 1, 3] BS -> UAV centre
    v_t = uavs.unsqueeze(-2) - trains.unsqueeze(-3)  # [..., U, M, 3] train -> UAV centre
    # distance-independent part per (UAV, train): constant + pattern numerators q log dz
    head = _log_dz(v_t[..., 2], q) + (_log_dz(v_b[..., 0, 2:3], q) + p.log_gain_constant())  # [..., U, M]
    if p.far_field:
        # every element at its UAV's centre
        log_b = -c_b * torch.log((v_b[..., 0, :] * v_b[..., 0, :]).sum(-1).clamp_min(eps2))  # [..., U]
        log_t = -c_t * torch.log((v_t * v_t).sum(-1).clamp_min(eps2))  # [..., U, M]
        log_g = (head + log_b.unsqueeze(-1) + log_t).clamp(LOG_FLOOR, LOG_CEIL)
        log_g = log_g.unsqueeze(-2).expand(*batch, n_uav, p.n_elements, n_train)
        return log_g.reshape(*batch, n_uav * p.n_elements, n_train)
    ox = (torch.arange(p.nx, dtype=uavs.dtype, device=uavs.device) - (p.nx - 1) / 2.0) * p.dx_m
    oy = (torch.arange(p.ny, dtype=uavs.dtype, device=uavs.device) - (p.ny - 1) / 2.0) * p.dy_m
    log_b = torch.log(_grid_dist_sq(v_b, ox, oy).clamp_min_(eps2)).mul_(-c_b)  # [..., U, Nx, Ny, 1]
    log_d2_t = torch.log_(_grid_dist_sq(v_t, ox, oy).clamp_min_(eps2))  # [..., U, Nx, Ny, M]
    log_g = log_b + head[..., None, None, :]
    log_g = torch.add(log_g, log_d2_t, alpha=-c_t, out=log_d2_t).clamp_(LOG_FLOOR, LOG_CEIL)
    log_g = log_g.expand(*batch, *log_g.shape[-4:])
    return log_g.reshape(*batch, n_uav * p.n_elements, n_train)


def element_weights(
    bs: Tensor,
    uavs: Tensor,
    trains: Tensor,
    params: ChannelParams | None = None,
    model: str = "additive",
) -> Tensor:
    """Assignment weights ``w[..., n, m] >= 0`` for every element (of all UAVs) and train.

    The public contract. ``model="additive"`` (the paper's eq. 9) gives the element rates
    ``R[n, m] = B log2(1 + g[n, m])`` in bit/s; ``model="coherent"`` gives the amplitudes
    ``a[n, m] = sqrt(g[n, m])`` whose in-phase sum sets the train SNR (DESIGN.md §2).

    Args:
        bs: ``[..., 3]``; uavs: ``[..., U, 3]``; trains: ``[..., M, 3]`` (metres, z up).
        params: :class:`ChannelParams` (``None`` = the paper's table 1).
        model: ``"additive"`` or ``"coherent"``.

    Returns:
        ``[..., U*N, M]`` in the dtype of the inputs.
    """
    if model not in RATE_MODELS:
        raise ValueError(f"model = {model!r} is not allowed: choose one of {list(RATE_MODELS)}")
    p = _resolve(params)
    log_g = log_element_snr(bs, uavs, trains, p)
    if model == "additive":
        # log2(1 + e^x) = softplus(x) / ln 2: exact for tiny g, no overflow for huge g
        return torch.nn.functional.softplus(log_g) * (p.bandwidth_hz / math.log(2.0))
    return torch.exp(0.5 * log_g)


def served_weight(weights: Tensor, train_of: Tensor) -> Tensor:
    """``sum_n 1[train_of[n] = m] * w[n, m]`` for every train: ``[..., N, M] -> [..., M]``.

    This is the quantity the assignment maximises the minimum of (``Z`` of eq. 9): the train
    rates in the additive model, the amplitude sums in the coherent one.
    """
    if train_of.shape != weights.shape[:-1]:
        raise ValueError(
            f"train_of must have shape {tuple(weights.shape[:-1])}, got {tuple(train_of.shape)}"
        )
    idx = train_of.long()
    picked = weights.gather(-1, idx.unsqueeze(-1)).squeeze(-1)
    out = torch.zeros(weights.shape[:-2] + weights.shape[-1:], dtype=weights.dtype, device=weights.device)
    return out.scatter_add(-1, idx, picked)


def coherent_rate(amplitude_sum: Tensor, params: ChannelParams | None = None) -> Tensor:
    """``B log2(1 + S^2)`` for a (magnitude of a) coherent amplitude sum ``S >= 0``."""
    p = _resolve(params)
    tiny = torch.finfo(amplitude_sum.dtype).tiny
    log_snr = 2.0 * torch.log(amplitude_sum.clamp_min(tiny))
    rate = torch.nn.functional.softplus(log_snr) * (p.bandwidth_hz / math.log(2.0))
    return torch.where(amplitude_sum > 0, rate, torch.zeros_like(rate))


def rates_from_weights(
    weights: Tensor, train_of: Tensor, params: ChannelParams | None = None, model: str = "additive"
) -> Tensor:
    """Train rates ``R_m`` in bit/s from weights of :func:`element_weights` and an assignment.

    ``additive`` (eq. 9): ``R_m = sum_n i[n, m] R[n, m]``; ``coherent`` with continuous phases:
    ``R_m = B log2(1 + (sum_n i[n, m] a[n, m])^2)``.
    """
    if model not in RATE_MODELS:
        raise ValueError(f"model = {model!r} is not allowed: choose one of {list(RATE_MODELS)}")
    served = served_weight(weights, train_of)
    return served if model == "additive" else coherent_rate(served, params)


def los_phase(
    bs: Tensor, uavs: Tensor, trains: Tensor, params: ChannelParams | None = None
) -> Tensor:
    """LoS phase ``-2 pi (d_bn + d_nm) / lambda`` of the path BS -> element n -> train m.

    Computed in float64 (path lengths of kilometres at centimetre wavelengths), returned as
    ``[..., U*N, M]`` float64 in ``(-pi, pi]``.
    """
    from marl_irs.geometry import element_positions

    p = _resolve(params)
    _check_inputs(bs, uavs, trains)
    pos = element_positions(uavs.double(), p)  # [..., UN, 3]
    d_b = torch.linalg.vector_norm(pos - bs.double().unsqueeze(-2), dim=-1)  # [..., UN]
    d_t = torch.linalg.vector_norm(pos.unsqueeze(-2) - trains.double().unsqueeze(-3), dim=-1)
    path = d_b.unsqueeze(-1) + d_t
    cycles = path / p.wavelength_m
    frac = cycles - torch.floor(cycles)  # fractional wavelengths, exact enough in float64
    return torch.remainder(-2.0 * math.pi * frac + math.pi, 2.0 * math.pi) - math.pi


def quantize_phase(phase: Tensor, bits: int | None) -> Tensor:
    """Round phases to the nearest of ``2^bits`` levels ``k 2 pi / 2^bits`` (``None``: as is)."""
    if bits is None:
        return phase
    check_number("phase_bits", bits, lo=1, hi=16, integer=True)
    step = 2.0 * math.pi / (2**bits)
    return torch.round(phase / step) * step


def element_phases(
    bs: Tensor,
    uavs: Tensor,
    trains: Tensor,
    train_of: Tensor,
    params: ChannelParams | None = None,
    bits: int | None = None,
) -> Tensor:
    """Phase shift of each element, co-phasing the train it serves (``[..., U*N]``, float64).

    Element ``n`` serving train ``m`` cancels its LoS phase: ``theta_n = -psi[n, m]``,
    quantised to ``bits`` bits if given (eq. 5's ``Phi``).
    """
    psi = los_phase(bs, uavs, trains, params)
    own = psi.gather(-1, train_of.long().unsqueeze(-1)).squeeze(-1)
    return quantize_phase(torch.remainder(-own, 2.0 * math.pi), bits)


def train_rates(
    bs: Tensor,
    uavs: Tensor,
    trains: Tensor,
    train_of: Tensor,
    params: ChannelParams | None = None,
    model: str = "additive",
    phase_bits: int | None = None,
) -> Tensor:
    """Train rates ``R_m`` (bit/s, ``[..., M]``) of an assignment under either rate model.

    ``additive``: eq. 9. ``coherent``: each element co-phases its train; with ``phase_bits``
    the phases are quantised and ``R_m = B log2(1 + |sum_n i[n,m] a[n,m] e^{j(psi+theta)}|^2)``.
    """
    p = _resolve(params)
    weights = element_weights(bs, uavs, trains, p, model)
    if model == "additive" or phase_bits is None:
        return rates_from_weights(weights, train_of, p, model)
    psi = los_phase(bs, uavs, trains, p)  # [..., UN, M]
    theta = element_phases(bs, uavs, trains, train_of, p, phase_bits)  # [..., UN]
    idx = train_of.long().unsqueeze(-1)
    err = (psi.gather(-1, idx).squeeze(-1) + theta).to(weights.dtype)  # residual phase
    amp = weights.gather(-1, idx).squeeze(-1)
    m = weights.shape[-1]
    shape = weights.shape[:-2] + (m,)
    re = torch.zeros(shape, dtype=amp.dtype, device=amp.device).scatter_add(-1, idx.squeeze(-1), amp * torch.cos(err))
    im = torch.zeros(shape, dtype=amp.dtype, device=amp.device).scatter_add(-1, idx.squeeze(-1), amp * torch.sin(err))
    return coherent_rate(torch.sqrt(re * re + im * im), p)
