"""The channel model: per-element SNRs, assignment weights and train rates (DESIGN.md §2).

Everything is batch-first torch (``[..., n, m]``), float32 or float64, differentiable with
respect to the UAV positions, and computed in the log domain so that no NaN/inf leaves it:

* ``log g[n, m]`` (eq. 1, 4, 5) is assembled from logarithms of distances and of the pattern,
  so tiny gains never underflow before they are multiplied and huge ones never overflow;
* a point on or above the IRS plane (``cos(theta) <= 0``) gets ``F = 0``, i.e. the floor
  :data:`LOG_FLOOR` (rates and amplitudes exactly 0 in float32 and float64);
* distances are clamped below at ``ChannelParams.min_dist_m`` (a UAV straight above a train or
  the BS, or zero distance, is finite and has finite gradients).

Every element is evaluated exactly (:mod:`marl_irs.channel.exact`);
``ChannelParams.far_field=True`` evaluates every element at its UAV's centre instead, and
:func:`far_field_log_error_bound` bounds its error (docs/model.md).

Sub-modules, ground up: :mod:`~marl_irs.channel.inputs` (argument checks),
:mod:`~marl_irs.channel.centre` (the per-(UAV, train) part), :mod:`~marl_irs.channel.exact`
(the per-element exponent and its layout), :mod:`~marl_irs.channel.snr` (``log g``),
:mod:`~marl_irs.channel.weights` (assignment weights), :mod:`~marl_irs.channel.phases` (LoS
phases), :mod:`~marl_irs.channel.rates` (train rates) and :mod:`~marl_irs.channel.motion`
(trains moving within a slot: stale phases, slot-averaged rates). The constants
(:class:`ChannelParams`) live in :mod:`marl_irs.config` and are re-exported here.
"""

from marl_irs.channel.centre import LOG_CEIL, LOG_FLOOR
from marl_irs.channel.exact import (
    BATCH_INNER_MIN_ROWS,
    ROW_BLOCK,
    WORKSPACE_MAX_BYTES,
    block_rows,
)
from marl_irs.channel.motion import (
    doppler_hz,
    slot_averaged_rates,
    stale_phase_rates,
    substep_times,
    train_positions_at,
    update_period_table,
)
from marl_irs.channel.phases import element_phases, los_phase, quantize_phase
from marl_irs.channel.rates import (
    coherent_rate,
    incoherent_amplitude,
    incoherent_rate,
    phased_rates,
    rates_from_weights,
    served_weight,
    train_rates,
    uav_amplitude_sums,
)
from marl_irs.channel.snr import far_field_log_error_bound, log_element_snr
from marl_irs.channel.weights import (
    MAX_SPLIT_DEV,
    WeightFactors,
    additive_weight_factors,
    element_weights,
)
from marl_irs.config import (
    PATHLOSS_MODELS,
    RATE_MODELS,
    ChannelParams,
    db_to_linear,
    dbm_to_watt,
    pattern_gain,
)
from marl_irs.config.channel_params import (
    CELL_GAINS,
    MULTIUSER_MODES,
    Rho0WavelengthWarning,
    aperture_gain,
    free_space_rho0_db,
)

__all__ = [
    "BATCH_INNER_MIN_ROWS",
    "CELL_GAINS",
    "LOG_CEIL",
    "LOG_FLOOR",
    "MAX_SPLIT_DEV",
    "MULTIUSER_MODES",
    "PATHLOSS_MODELS",
    "RATE_MODELS",
    "ROW_BLOCK",
    "WORKSPACE_MAX_BYTES",
    "ChannelParams",
    "Rho0WavelengthWarning",
    "WeightFactors",
    "additive_weight_factors",
    "aperture_gain",
    "block_rows",
    "coherent_rate",
    "db_to_linear",
    "dbm_to_watt",
    "doppler_hz",
    "element_phases",
    "element_weights",
    "far_field_log_error_bound",
    "free_space_rho0_db",
    "incoherent_amplitude",
    "incoherent_rate",
    "log_element_snr",
    "los_phase",
    "pattern_gain",
    "phased_rates",
    "quantize_phase",
    "rates_from_weights",
    "served_weight",
    "slot_averaged_rates",
    "stale_phase_rates",
    "substep_times",
    "train_positions_at",
    "train_rates",
    "uav_amplitude_sums",
    "update_period_table",
]
