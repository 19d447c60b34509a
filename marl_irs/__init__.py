"""marl-irs: UAV-carried intelligent reflecting surfaces relaying to high-speed trains.

Parameters (:mod:`marl_irs.config`), physics (:mod:`marl_irs.geometry`,
:mod:`marl_irs.scenario`, :mod:`marl_irs.channel`), the element-to-train assignment
(:mod:`marl_irs.assignment`), the batched simulator (:mod:`marl_irs.sim`) and its PettingZoo and
TorchRL front-ends (:mod:`marl_irs.envs`), controllers and SAC training helpers.
"""

from marl_irs.config import (
    ChannelParams,
    ConfigError,
    EnvConfig,
    env_config_from_dict,
    paper_config,
)


def __getattr__(name: str):  # noqa: ANN202 - element_weights (torch) only when asked for
    if name == "element_weights":
        from marl_irs.channel import element_weights

        return element_weights
    raise AttributeError(f"module 'marl_irs' has no attribute {name!r}")


__version__ = "0.1.0"
__all__ = [
    "ChannelParams",
    "ConfigError",
    "EnvConfig",
    "element_weights",
    "env_config_from_dict",
    "paper_config",
]
