"""Every parameter dataclass of the project and its validation (the bottom layer).

* :mod:`marl_irs.config.validate`: :class:`ConfigError` and the field checks;
* :mod:`marl_irs.config.channel_params`: :class:`ChannelParams` (table 1), the rate and
  path-loss model names and the dB helpers;
* :mod:`marl_irs.config.env`: the scenario (:class:`EnvConfig` and its parts);
* :mod:`marl_irs.config.from_dict`: :func:`env_config_from_dict` (``configs/env/*.yaml``) and
  :func:`build_config` (a base config with keyword overrides, as the environments take them).

Nothing here imports from ``marl_irs`` outside this package.
"""

from marl_irs.config.channel_params import (
    PATHLOSS_MODELS,
    RATE_MODELS,
    ChannelParams,
    db_to_linear,
    dbm_to_watt,
    pattern_gain,
)
from marl_irs.config.env import (
    ASSIGNMENT_METHODS,
    LAYOUTS,
    REL_GAP_RANGE,
    REWARDS,
    SEPARATION_MODES,
    TRACK_KINDS,
    EnvConfig,
    RailwayConfig,
    TrackConfig,
    UAVConfig,
    paper_config,
)
from marl_irs.config.from_dict import build_config, env_config_from_dict
from marl_irs.config.validate import (
    ConfigError,
    check_bool,
    check_choice,
    check_number,
    check_vector,
    plain_number,
)

__all__ = [
    "ASSIGNMENT_METHODS",
    "LAYOUTS",
    "PATHLOSS_MODELS",
    "RATE_MODELS",
    "REL_GAP_RANGE",
    "REWARDS",
    "SEPARATION_MODES",
    "TRACK_KINDS",
    "ChannelParams",
    "ConfigError",
    "EnvConfig",
    "RailwayConfig",
    "TrackConfig",
    "UAVConfig",
    "check_bool",
    "check_choice",
    "check_number",
    "check_vector",
    "db_to_linear",
    "dbm_to_watt",
    "build_config",
    "env_config_from_dict",
    "paper_config",
    "plain_number",
    "pattern_gain",
]
