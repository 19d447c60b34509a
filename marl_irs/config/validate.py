"""Field validation shared by every config dataclass.

Each check raises :class:`ConfigError` with the field's dotted name, the bad value and the
allowed type and range, so a user sees e.g. ``env.uav.v_max_mps = -3.0 is out of range: must
be > 0``.

Types are strict: an integer field takes a Python or numpy integer (``2.0``, ``'4'``, ``2.7``
and ``True`` are refused); a real field takes a Python or numpy integer or float (booleans and
strings are refused); a yes/no field takes a Python or numpy bool. The checks return the value
as a plain Python number/bool (``np.int64(2)`` -> ``2``, ``np.float32(10)`` -> ``10.0``), so a
config that stores the returned value stays hashable and serialisable.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import numpy as np

__all__ = [
    "ConfigError",
    "check_bool",
    "check_choice",
    "check_number",
    "check_vector",
    "plain_number",
    "plain_vector",
    "store",
]


class ConfigError(ValueError):
    """A configuration value is outside its allowed range or of the wrong kind."""


def _range_text(lo: float | None, hi: float | None, lo_open: bool, hi_open: bool) -> str:
    parts = []
    if lo is not None:
        parts.append(f"{'>' if lo_open else '>='} {lo:g}")
    if hi is not None:
        parts.append(f"{'<' if hi_open else '<='} {hi:g}")
    return " and ".join(parts)


def plain_number(value: Any, *, integer: bool = False) -> int | float | None:
    """``value`` as a Python ``int``/``float`` if it is a number of the right kind, else ``None``.

    Integers: ``int`` or ``np.integer`` (never ``bool``/``np.bool_``). Reals: those and
    ``float``/``np.floating``. Python values are returned unchanged (an ``int`` in a real field
    stays an ``int``), numpy scalars become the matching Python type.
    """
    if isinstance(value, (bool, np.bool_)):
        return None
    if isinstance(value, (int, np.integer)):
        return int(value)
    if integer:
        return None
    if isinstance(value, (float, np.floating)):  # np.float64 is a float subclass: made plain
        return float(value)
    return None


def check_number(
    name: str,
    value: Any,
    *,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    hi_open: bool = False,
    integer: bool = False,
) -> int | float:
    """Check that ``value`` is a finite number in ``[lo, hi]`` (ends open if asked).

    Returns the value as a plain Python number (see :func:`plain_number`).
    """
    rng = _range_text(lo, hi, lo_open, hi_open)
    plain = plain_number(value, integer=integer)
    if plain is None:
        kind = "an integer" if integer else "a real number"
        extra = f" {rng}" if rng else ""
        raise ConfigError(f"{name} = {value!r} must be {kind}{extra} (got {type(value).__name__})")
    if not integer and not math.isfinite(plain):
        raise ConfigError(f"{name} = {plain!r} must be finite")
    ok = True
    if lo is not None and (plain <= lo if lo_open else plain < lo):
        ok = False
    if hi is not None and (plain >= hi if hi_open else plain > hi):
        ok = False
    if not ok:
        raise ConfigError(f"{name} = {plain!r} is out of range: must be {rng}")
    return plain


def check_bool(name: str, value: Any) -> bool:
    """Check that ``value`` is a Python or numpy bool (no strings, no 0/1); return a ``bool``."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    raise ConfigError(
        f"{name} = {value!r} must be a boolean, true or false (got {type(value).__name__})"
    )


def check_choice(name: str, value: Any, choices: Iterable[Any]) -> None:
    """Check that ``value`` is one of ``choices``."""
    choices = tuple(choices)
    try:
        ok = bool(value in choices)
    except (TypeError, ValueError):  # e.g. an array-like value
        ok = False
    if not ok or isinstance(value, (bool, np.bool_)) and not any(c is value for c in choices):
        raise ConfigError(f"{name} = {value!r} is not allowed: choose one of {list(choices)}")


def check_vector(name: str, value: Any, length: int = 3) -> tuple[float, ...]:
    """Check a finite real vector of the given length and return it as a tuple of floats."""
    if isinstance(value, (str, bytes)):
        raise ConfigError(f"{name} = {value!r} must be a list of {length} numbers")
    try:
        items = tuple(value)
    except TypeError:
        raise ConfigError(f"{name} = {value!r} must be a list of {length} numbers") from None
    if len(items) != length:
        raise ConfigError(f"{name} = {value!r} must have {length} entries, got {len(items)}")
    seq = []
    for v in items:
        plain = plain_number(v)
        if plain is None:
            raise ConfigError(f"{name} = {value!r} must be a list of {length} real numbers")
        seq.append(float(plain))
    if not all(math.isfinite(v) for v in seq):
        raise ConfigError(f"{name} = {value!r} must be finite")
    return tuple(seq)


def store(obj: Any, name: str, value: Any) -> None:
    """Set field ``name`` of a frozen dataclass ``obj`` to its checked, plain value (used by
    the ``validate`` methods, so a config holds Python numbers and tuples only)."""
    if getattr(obj, name) is not value:
        object.__setattr__(obj, name, value)


def plain_vector(name: str, value: Any, length: int) -> tuple[int | float, ...]:
    """:func:`check_vector`, returning the entries as plain Python numbers of their own kind
    (``int`` stays ``int``, numpy scalars become Python ones) in a tuple."""
    check_vector(name, value, length)
    return tuple(plain_number(v) for v in value)  # type: ignore[misc]
