"""Means and 95 % Student-t intervals over seeds (no scipy needed).

``mean_ci(values)`` gives the mean and the two-sided ``t``-interval
``mean +- t_{0.975, n-1} * s / sqrt(n)``; with one value (or zero spread) the interval is the
point itself. ``ratio_ci`` is the interval of a paired ratio (e.g. a method's gain over a
baseline on the same seeds), computed on the per-seed ratios. ``cluster_mean_ci`` takes the
layout (a cluster of seeds) as the unit: per-layout means first, then the interval over layouts.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

__all__ = ["CI", "cluster_mean_ci", "mean_ci", "ratio_ci", "t_quantile"]

# two-sided 95 % quantiles t_{0.975, df}, df = 1..30
_T975 = (
    12.7062,
    4.3027,
    3.1824,
    2.7764,
    2.5706,
    2.4469,
    2.3646,
    2.3060,
    2.2622,
    2.2281,
    2.2010,
    2.1788,
    2.1604,
    2.1448,
    2.1314,
    2.1199,
    2.1098,
    2.1009,
    2.0930,
    2.0860,
    2.0796,
    2.0739,
    2.0687,
    2.0639,
    2.0595,
    2.0555,
    2.0518,
    2.0484,
    2.0452,
    2.0423,
)
_Z975 = 1.959964


def t_quantile(df: int) -> float:
    """``t_{0.975, df}``: the table for ``df <= 30``, a Cornish-Fisher expansion beyond
    (error < 1e-4 there)."""
    if df < 1:
        raise ValueError(f"df = {df} must be >= 1")
    if df <= len(_T975):
        return _T975[df - 1]
    z = _Z975
    g1 = (z**3 + z) / 4.0
    g2 = (5 * z**5 + 16 * z**3 + 3 * z) / 96.0
    g3 = (3 * z**7 + 19 * z**5 + 17 * z**3 - 15 * z) / 384.0
    return z + g1 / df + g2 / df**2 + g3 / df**3


@dataclass(frozen=True)
class CI:
    """Mean and 95 % t-interval of ``n`` values."""

    mean: float
    lo: float
    hi: float
    n: int
    std: float

    @property
    def half(self) -> float:
        return 0.5 * (self.hi - self.lo)

    def fmt(self, scale: float = 1.0, digits: int = 2) -> str:
        """``mean [lo, hi]`` divided by ``scale``."""
        m, lo, hi = self.mean / scale, self.lo / scale, self.hi / scale
        return f"{m:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"

    def to_dict(self) -> dict:
        return {**asdict(self), "half": self.half}

    @classmethod
    def from_dict(cls, d: dict) -> CI:
        """The inverse of :meth:`to_dict` (extra keys such as ``half`` ignored)."""
        return cls(d["mean"], d["lo"], d["hi"], d["n"], d["std"])


def mean_ci(values: Sequence[float]) -> CI:
    """Mean and 95 % Student-t interval; NaNs are an error (they would hide a failure)."""
    xs = [float(v) for v in values]
    if not xs:
        raise ValueError("mean_ci needs at least one value")
    if any(not math.isfinite(x) for x in xs):
        raise ValueError(f"mean_ci got non-finite values: {xs}")
    n = len(xs)
    m = sum(xs) / n
    if n == 1:
        return CI(m, m, m, 1, 0.0)
    s = math.sqrt(sum((x - m) ** 2 for x in xs) / (n - 1))
    h = t_quantile(n - 1) * s / math.sqrt(n)
    return CI(m, m - h, m + h, n, s)


def ratio_ci(num: Sequence[float], den: Sequence[float], minus_one: bool = True) -> CI:
    """Interval of the paired ratios ``num_i / den_i`` (minus 1 with ``minus_one``: a gain)."""
    if len(num) != len(den):
        raise ValueError(f"paired ratio needs equal lengths, got {len(num)} and {len(den)}")
    r = [float(a) / float(b) - (1.0 if minus_one else 0.0) for a, b in zip(num, den)]
    return mean_ci(r)


def cluster_mean_ci(values: Sequence[Sequence[float]]) -> CI:
    """Interval with the cluster (e.g. the layout) as the unit: ``values[r][s]`` holds
    replicate ``r`` (e.g. a training seed) of cluster ``s``; the mean over replicates of each
    cluster first, then :func:`mean_ci` over the ``S`` cluster means (``n = S``)."""
    rows = [[float(v) for v in row] for row in values]
    if not rows or not rows[0]:
        raise ValueError("cluster_mean_ci needs a non-empty [R, S] table")
    if any(len(r) != len(rows[0]) for r in rows):
        raise ValueError("cluster_mean_ci needs every replicate row to have S values")
    s_n = len(rows[0])
    return mean_ci([sum(r[s] for r in rows) / len(rows) for s in range(s_n)])
