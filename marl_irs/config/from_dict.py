"""``configs/env/*.yaml`` -> :class:`EnvConfig`: plain dicts or OmegaConf nodes to dataclasses.

Unknown keys are rejected and every value is validated, so a typo or a bad range raises
:class:`ConfigError` naming the field.
"""

from __future__ import annotations

from dataclasses import fields
from typing import Any

from marl_irs.config.channel_params import ChannelParams
from marl_irs.config.env import EnvConfig, RailwayConfig, TrackConfig, UAVConfig
from marl_irs.config.validate import ConfigError

__all__ = ["build_config", "env_config_from_dict"]

_NESTED = {"uav": UAVConfig, "train": RailwayConfig, "channel": ChannelParams}


def _to_plain(obj: Any) -> Any:
    try:
        from omegaconf import DictConfig, ListConfig, OmegaConf

        if isinstance(obj, (DictConfig, ListConfig)):
            return OmegaConf.to_container(obj, resolve=True)
    except ImportError:  # pragma: no cover - hydra-core is a dependency
        pass
    return obj


def _tuplify(v: Any) -> Any:
    if isinstance(v, list):
        return tuple(_tuplify(x) for x in v)
    return v


def _build(cls: type, data: dict, prefix: str) -> Any:
    if not isinstance(data, dict):
        raise ConfigError(f"{prefix} must be a mapping, got {type(data).__name__}")
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(
            f"{prefix} has unknown key(s) {unknown}: allowed keys are {sorted(known)}"
        )
    kwargs = {}
    for k, v in data.items():
        if k in _NESTED and cls is EnvConfig:
            v = v if isinstance(v, _NESTED[k]) else _build(_NESTED[k], v or {}, f"{prefix}.{k}")
        elif k == "tracks" and cls is EnvConfig:
            if not isinstance(v, (list, tuple)):
                raise ConfigError(f"{prefix}.tracks must be a list of tracks")
            v = tuple(
                t if isinstance(t, TrackConfig) else _build(TrackConfig, t, f"{prefix}.tracks[{i}]")
                for i, t in enumerate(v)
            )
        else:
            v = _tuplify(v)
        kwargs[k] = v
    try:
        obj = cls.__new__(cls)
        cls.__init__(obj, **kwargs)
    except TypeError as e:
        raise ConfigError(f"{prefix}: {e}") from None
    return obj


def env_config_from_dict(data: Any, prefix: str = "env") -> EnvConfig:
    """Build and validate an :class:`EnvConfig` from a dict or OmegaConf node."""
    data = _to_plain(data)
    if isinstance(data, EnvConfig):
        return data
    data = dict(data or {})
    try:
        return _build(EnvConfig, data, prefix)
    except ConfigError as e:
        # ChannelParams validates itself under the name "channel": report it under the prefix
        msg = str(e)
        if msg.startswith("channel.") and not msg.startswith(f"{prefix}."):
            msg = f"{prefix}.{msg}"
        raise ConfigError(msg) from None


_NESTED_KEYS = ("uav", "train", "channel")


def build_config(config: EnvConfig | dict | None = None, **overrides: Any) -> EnvConfig:
    """An :class:`EnvConfig` from a base (``None`` = the paper's) and keyword overrides.

    Nested sections may be overridden with dicts that are merged into the base's, e.g.
    ``build_config(n_uav=3, uav={"v_max_mps": 30})``. ``None`` values are ignored.
    """
    overrides = {k: v for k, v in overrides.items() if v is not None}
    if config is None:
        config = EnvConfig()
    base = config.to_dict() if isinstance(config, EnvConfig) else dict(config)
    if not overrides:
        return config if isinstance(config, EnvConfig) else env_config_from_dict(base)
    for key, val in overrides.items():
        if key in _NESTED_KEYS and isinstance(val, dict) and isinstance(base.get(key), dict):
            base[key] = {**base[key], **val}
        else:
            base[key] = val
    if "n_uav" in overrides and "uav" in base and isinstance(base["uav"], dict):
        start = base["uav"].get("start_m")
        if (
            start is not None
            and len(start) != overrides["n_uav"]
            and "start_m" not in (overrides.get("uav") or {})
        ):
            base["uav"] = {**base["uav"], "start_m": None}
    return env_config_from_dict(base)
