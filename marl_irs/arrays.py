"""The array namespace of the physics functions that run on numpy and on torch.

Train motion, UAV kinematics and the slot's bookkeeping (:mod:`marl_irs.geometry`,
:mod:`marl_irs.sim.rules`) are written once against the array API and take numpy arrays (one
environment) or torch tensors (batches). numpy >= 2.1 is itself an array-API namespace, so it is
used directly (its functions are ~5x cheaper than the wrapped ones on the 3-element arrays of
one environment); torch goes through :mod:`array_api_compat`.
"""

from __future__ import annotations

from typing import Any

import array_api_compat
import numpy as np

__all__ = ["namespace"]


def namespace(x: Any) -> Any:
    """The array-API namespace of ``x``: :mod:`numpy` for numpy arrays, else
    :func:`array_api_compat.array_namespace` (torch)."""
    if isinstance(x, np.ndarray):
        return np
    return array_api_compat.array_namespace(x)
