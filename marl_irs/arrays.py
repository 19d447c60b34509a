"""The array namespace of the physics functions that run on numpy and on torch.

Train motion, UAV kinematics and the slot's bookkeeping (:mod:`marl_irs.geometry`,
:mod:`marl_irs.sim.rules`) are written once against the array API and take numpy arrays (one
environment) or torch tensors (batches). numpy >= 2.1 is itself an array-API namespace, so it is
used directly, except for the reductions whose numpy functions spend several µs in Python on
the 3-element arrays of one environment (``min``, ``sum``, ``linalg.vector_norm``): those go
straight to the ufuncs. torch goes through :mod:`array_api_compat`.
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import array_api_compat
import numpy as np

__all__ = ["namespace"]


def _vector_norm(x: np.ndarray, /, *, axis: int | None = None, keepdims: bool = False):
    """The 2-norm ``sqrt(sum x^2)`` over ``axis`` (real arrays)."""
    return np.sqrt(np.add.reduce(x * x, axis=axis, keepdims=keepdims))


def _sum(x: np.ndarray, /, *, axis: int | None = None, dtype=None, keepdims: bool = False):
    return np.add.reduce(x, axis=axis, dtype=dtype, keepdims=keepdims)


def _min(x: np.ndarray, /, *, axis: int | None = None, keepdims: bool = False):
    return np.minimum.reduce(x, axis=axis, keepdims=keepdims)


class _Numpy:
    """:mod:`numpy` as an array-API namespace for small arrays (see the module docstring). Its
    names are copied into the instance, so that a lookup costs no ``__getattr__`` call."""

    def __init__(self) -> None:
        names = {k: getattr(np, k) for k in dir(np) if not k.startswith("_")}
        names.update(linalg=SimpleNamespace(vector_norm=_vector_norm), min=_min, sum=_sum)
        self.__dict__.update(names)


_NUMPY = _Numpy()


def namespace(x: Any) -> Any:
    """The array-API namespace of ``x``: numpy (:class:`_Numpy`) for numpy arrays, else
    :func:`array_api_compat.array_namespace` (torch)."""
    if isinstance(x, np.ndarray):
        return _NUMPY
    return array_api_compat.array_namespace(x)
