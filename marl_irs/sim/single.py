"""The numpy kernels of the single-environment slot (``B = 1``).

Why they exist. At ``B = 1`` every eager torch operation costs ~2-5 µs of dispatch however
small its tensor. The torch channel (:func:`marl_irs.channel.element_weights`) is built for
batches and takes ~550 µs for one environment; the ``fast`` assignment's class machinery
another ~600 µs (several UAVs: tens of ms). Everything else of the slot (train motion, UAV
kinematics and separation, reward, flags, observation) is written once, against the array
namespace, and run by :class:`marl_irs.sim.Simulator` on numpy arrays for one environment and
on torch tensors for batches (docs/model.md, "Single-environment executor"). Only these
kernels are a second implementation, and ``tests/test_sim_single.py`` checks each against
the torch code it mirrors:

* :meth:`SingleEnvKernels.weights_t`: the per-element weights of both rate models, exact and
  far-field (:func:`marl_irs.channel.element_weights`, DESIGN.md §2, eq. 1, 4, 5, 9), directly
  per element in float64 and rounded once to the simulator's dtype;
* the ``fast`` class counts of :mod:`marl_irs.assignment.counts_np` (they live in the
  assignment layer, which ``exact`` also uses): ``fill_class`` for one class of alike elements
  (one UAV-IRS, the far field; :func:`marl_irs.assignment.counts.count_split`) and
  ``class_counts_np`` for several (one per UAV-IRS;
  :func:`marl_irs.assignment.counts.class_counts` for one instance: the same candidates,
  order and dtype arithmetic, the same counts).

Slots these kernels do not cover (``exact`` / ``equal`` / ``random``, quantised phases,
elements that ``fast`` does not split into clean classes) go to the torch slot
(:func:`marl_irs.sim.slot.slot_rates`) on the same state, so they equal the batched core's.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from marl_irs.assignment import FAST_CLASS_RTOL, FAST_MAX_CLASSES
from marl_irs.assignment.class_sums import uav_classes_one
from marl_irs.assignment.counts_np import class_counts_np, class_swaps_np, fill_class, fill_levels
from marl_irs.assignment.multiclass import class_segments
from marl_irs.channel import LOG_CEIL, LOG_FLOOR, coherent_rate
from marl_irs.config import EnvConfig
from marl_irs.geometry import element_offsets
from marl_irs.sim.slot import incoherent_uavs, slot_rates

__all__ = [
    "NUMPY_DTYPES",
    "SingleEnvKernels",
    "class_counts_np",
    "class_swaps_np",
    "fill_class",
    "fill_levels",
    "single_env_unsupported",
]

_TINY64 = float(np.finfo(np.float64).tiny)
#: the simulator dtypes the single-environment path runs, and their numpy types
NUMPY_DTYPES = {torch.float32: np.float32, torch.float64: np.float64}


def single_env_unsupported(batch_size: int, device: torch.device, dtype: torch.dtype) -> str | None:
    """``None`` if the numpy single-environment path can run a simulator of this batch size,
    device and dtype, else the reason it cannot."""
    if batch_size != 1:
        return f"batch_size = {batch_size} (the numpy executor runs one environment)"
    if device.type != "cpu":
        return f"device = {device} (the numpy executor runs on the CPU)"
    if dtype not in NUMPY_DTYPES:
        return f"dtype = {dtype} (float32 or float64)"
    return None


class SingleEnvKernels:
    """The numpy channel and ``fast`` assignment of one environment of ``cfg`` (``dtype``:
    the simulator's torch float type)."""

    def __init__(self, cfg: EnvConfig, dtype: torch.dtype) -> None:
        p = cfg.channel.for_trains(cfg.n_train)  # one train's share of the band (multiuser)
        self.cfg, self.p = cfg, p
        self.dt = NUMPY_DTYPES[dtype]
        self.tiny = np.finfo(self.dt).tiny
        # element offsets [N, 2] (geometry's, DESIGN.md §2) and their squared norms
        self.off_xy = element_offsets(p, torch.float64).numpy()[:, :2]
        self.off_sq = (self.off_xy**2).sum(-1)
        self.off_2xy_t = 2.0 * self.off_xy.T  # [2, N]
        d_bu, d_ut = p.exponents()
        self.q = p.pattern_exponent
        c_b, c_t = 0.5 * (self.q + d_bu), 0.5 * (self.q + d_ut)
        self.coef = np.array([c_b] + [c_t] * cfg.n_train)  # per column: BS, then trains
        self.log_c = p.log_gain_constant()
        self.eps2 = p.min_dist_m**2
        self.to_rate = p.bandwidth_hz / math.log(2.0)
        # below this log g, log(1 + g) = g within a quarter of the output dtype's epsilon
        self.log_g_linear = math.log(0.5 * float(np.finfo(self.dt).eps))
        # incoherent inter-UAV combining (powers add) takes the torch slot
        self.numpy_slot = (
            cfg.assignment == "fast" and cfg.phase_bits is None and not incoherent_uavs(cfg)
        )
        self.ar_m = np.arange(cfg.n_train)  # train ids
        self.ar_n = np.arange(cfg.n_uav * p.n_elements)

    def _log_dz(self, dz: np.ndarray) -> np.ndarray:
        """``q log dz``; blocked links (``dz <= 0``: F = 0) get ``LOG_FLOOR``."""
        out = self.q * np.log(np.maximum(dz, _TINY64))
        if not (dz > 0).all():
            out[dz <= 0] = LOG_FLOOR
        return out

    def weights_t(self, bs: np.ndarray, uav: np.ndarray, tpos: np.ndarray) -> np.ndarray:
        """``w.T [M, U*N]`` (train-major) of :func:`marl_irs.channel.element_weights`: float64
        math, the simulator's dtype out; with ``far_field`` and one UAV a stride-0 view over
        the elements, as the torch core returns.

        ``log g = log C + q log dz_b - (q + delta_bu)/2 log d_b^2 + q log dz_t
        - (q + delta_ut)/2 log d_t^2`` (eq. 1, 4, 5) with ``|c + o_n - x|^2 = |c - x|^2
        + 2 (c - x) . o_n + |o_n|^2`` for the UAV centre ``c`` and the element offset ``o_n``
        (horizontal, DESIGN.md §2).
        """
        p = self.p
        c = uav.astype(np.float64)  # [U, 3] UAV centres
        pts = np.concatenate([bs[None], tpos], dtype=np.float64)  # [1 + M, 3]: BS, trains
        v = c[:, None, :] - pts  # [U, 1 + M, 3] from each point to each centre
        lz = self._log_dz(v[..., 2])  # q log dz (pattern of both hops), [U, 1 + M]
        head = (self.log_c + lz[:, :1]) + lz[:, 1:]  # [U, M]
        s2 = np.add.reduce(v * v, axis=-1)  # [U, 1 + M] squared centre distances
        if p.far_field:
            e = np.log(np.maximum(s2, self.eps2)) * self.coef  # (q + delta)/2 log d^2 per hop
            log_g = head - e[:, :1] - e[:, 1:]  # [U, M]
        else:  # [U, 1 + M, N] per element: |v|^2 + 2 v . o_n + |o_n|^2
            s2 = (s2[:, :, None] + self.off_sq) + v[..., :2] @ self.off_2xy_t
            e = np.log(np.maximum(s2, self.eps2)) * self.coef[:, None]
            log_g = (head[:, :, None] - e[:, :1]) - e[:, 1:]  # [U, M, N]
        log_g = np.minimum(np.maximum(log_g, LOG_FLOOR), LOG_CEIL)
        if self.cfg.rate_model == "coherent":
            w = np.exp(0.5 * log_g)
        elif (
            np.maximum.reduce(log_g, axis=None) <= self.log_g_linear
        ):  # log(1 + g) = g (1 - g/2 + ...) = g
            w = np.exp(log_g) * self.to_rate
        else:
            w = np.logaddexp(0.0, log_g) * self.to_rate
        w = w.astype(self.dt)
        n_uav, m, n = uav.shape[0], tpos.shape[0], p.n_elements
        if p.far_field:
            return np.broadcast_to(w.T[:, :, None], (m, n_uav, n)).reshape(m, n_uav * n)
        return w[0] if n_uav == 1 else w.transpose(1, 0, 2).reshape(m, n_uav * n)

    def weights(self, bs: np.ndarray, uav: np.ndarray, tpos: np.ndarray) -> np.ndarray:
        """``w [U*N, M]``: :meth:`weights_t` transposed (a view)."""
        return self.weights_t(bs, uav, tpos).T

    def assign_one_class(self, wt: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """The ``fast`` assignment ``(train_of [N], served [M])`` for train-major weights
        ``wt = w.T [M, N]`` whose elements form one class (every train's weights within
        ``FAST_CLASS_RTOL`` of each other, or identical: a stride-0 view), as
        :func:`marl_irs.assignment.classes.fast_counts` gives it; ``None`` for several
        classes (the torch slot solves those)."""
        m, n = wt.shape
        tiny = self.tiny
        if n > 1 and wt.strides[1] == 0:  # identical elements (far field)
            k = fill_class(np.maximum(wt[:, 0], tiny), n)
            return np.repeat(self.ar_m, k), (k * wt[:, 0]).astype(wt.dtype)
        hi, lo = np.maximum.reduce(wt, axis=1), np.minimum.reduce(wt, axis=1)
        if not bool(np.logical_and.reduce(hi <= lo * (1.0 + FAST_CLASS_RTOL))):
            return None
        k = fill_class(np.maximum(np.add.reduce(wt, axis=1) / wt.dtype.type(n), tiny), n)
        train_of = np.repeat(self.ar_m, k)
        served = np.bincount(train_of, weights=wt[train_of, self.ar_n], minlength=m)
        return train_of, served.astype(wt.dtype)

    def assign_classes(self, wt: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """The ``fast`` assignment ``(train_of [U*N], served [M])`` for the train-major weights
        ``wt [M, U*N]`` of several UAVs, as :func:`marl_irs.assignment.classes.fast_counts`
        gives it where its classes are clean: elements cut where some train's weight jumps by
        more than ``FAST_CLASS_RTOL`` (at UAV boundaries; never inside a UAV of alike
        elements), each class alike within it; class means summed in element order in float64,
        as torch does; :func:`class_counts_np`; each class's counts as blocks. ``None`` for
        one class or unclean ones (the torch slot: its sum order, the refinement)."""
        m, un = wt.shape
        u, dt, rtol = self.cfg.n_uav, wt.dtype, FAST_CLASS_RTOL
        one = uav_classes_one(wt, u, rtol)  # one class per UAV: one compiled call
        if one is not None:
            return one
        # classes across or within UAVs: fast_counts' cuts
        starts = class_segments(wt.T)[:-1]
        if starts.size == 1 or starts.size > FAST_MAX_CLASSES:
            return None
        hi = np.maximum.reduceat(wt, starts, axis=1)
        if not bool((hi <= np.minimum.reduceat(wt, starts, axis=1) * (1.0 + rtol)).all()):
            return None
        size = np.diff(np.append(starts, un))
        csum = np.stack(
            [np.cumsum(wt[:, i : i + k], 1, np.float64)[:, -1] for i, k in zip(starts, size)], 1
        )
        h = np.maximum((csum / size).T.astype(dt), self.tiny)  # [G, M] class means
        kk = class_counts_np(h, size)
        train_of = np.repeat(np.tile(self.ar_m, len(size)), kk.reshape(-1))
        served = np.bincount(train_of, weights=wt[train_of, self.ar_n], minlength=m)
        return train_of, served.astype(dt)

    def slot_rates(
        self, bs: np.ndarray, uav: np.ndarray, tpos: np.ndarray, seed: int | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Train rates ``[M]`` (bit/s) and ``train_of [U*N]`` of one environment:
        :func:`marl_irs.sim.slot.slot_rates`.

        By the kernels with the ``fast`` assignment and continuous phases where the elements
        are one class per UAV; otherwise by the torch slot on the same state, so every
        executor gives the same assignment there.
        """
        cfg = self.cfg
        if self.numpy_slot:
            wt = self.weights_t(bs, uav, tpos)
            one = self.assign_one_class(wt) if cfg.n_uav == 1 else self.assign_classes(wt)
            if one is not None:
                train_of, served = one
                if cfg.rate_model == "additive":
                    return served, train_of
                return coherent_rate(torch.from_numpy(served), self.p).numpy(), train_of
        as_t = (torch.from_numpy(np.ascontiguousarray(x))[None] for x in (bs, uav, tpos))
        rates, train_of = slot_rates(cfg, *as_t, seed=seed)
        return rates[0].numpy(), train_of[0].numpy()
