"""Field validation shared by every config dataclass.

Each check raises :class:`ConfigError` with the field's dotted name, the bad value and the
allowed range, so a user sees e.g. ``env.uav.v_max_mps = -3.0 is out of range: must be > 0``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any


class ConfigError(ValueError):
    """A configuration value is outside its allowed range or of the wrong kind."""


def check_number(
    name: str,
    value: Any,
    *,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    hi_open: bool = False,
    integer: bool = False,
) -> None:
    """Check that ``value`` is a finite number in ``[lo, hi]`` (ends open if asked)."""
    kind = "an integer" if integer else "a number"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{name} = {value!r} must be {kind}")
    if integer and not float(value).is_integer():
        raise ConfigError(f"{name} = {value!r} must be an integer")
    if not math.isfinite(float(value)):
        raise ConfigError(f"{name} = {value!r} must be finite")
    parts = []
    if lo is not None:
        parts.append(f"{'>' if lo_open else '>='} {lo:g}")
    if hi is not None:
        parts.append(f"{'<' if hi_open else '<='} {hi:g}")
    ok = True
    if lo is not None and (value <= lo if lo_open else value < lo):
        ok = False
    if hi is not None and (value >= hi if hi_open else value > hi):
        ok = False
    if not ok:
        raise ConfigError(f"{name} = {value!r} is out of range: must be {' and '.join(parts)}")


def check_choice(name: str, value: Any, choices: Iterable[Any]) -> None:
    """Check that ``value`` is one of ``choices``."""
    choices = tuple(choices)
    if value not in choices:
        raise ConfigError(f"{name} = {value!r} is not allowed: choose one of {list(choices)}")


def check_vector(name: str, value: Any, length: int = 3) -> tuple[float, ...]:
    """Check a finite numeric vector of the given length and return it as a tuple of floats."""
    try:
        seq = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} = {value!r} must be a list of {length} numbers") from None
    if len(seq) != length:
        raise ConfigError(f"{name} = {value!r} must have {length} entries, got {len(seq)}")
    if not all(math.isfinite(v) for v in seq):
        raise ConfigError(f"{name} = {value!r} must be finite")
    return seq
