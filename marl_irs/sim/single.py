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
* :func:`fill_class`: the ``fast`` counts of one class of alike elements (one UAV-IRS, the
  far field): :func:`marl_irs.assignment.counts.count_split`;
* :func:`class_counts_np`: the ``fast`` counts of several classes (one per UAV-IRS),
  :func:`marl_irs.assignment.counts.class_counts` for one instance (:func:`fill_levels`,
  :func:`class_swaps_np`): the same candidates, order and dtype arithmetic, the same counts.

Slots these kernels do not cover (``exact`` / ``equal`` / ``random``, quantised phases,
elements that ``fast`` does not split into clean classes) go to the torch slot
(:func:`marl_irs.sim.slot.slot_rates`) on the same state, so they equal the batched core's.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from marl_irs.assignment import CLASS_SWAP_ROUNDS, FAST_CLASS_RTOL, FAST_MAX_CLASSES
from marl_irs.channel import LOG_CEIL, LOG_FLOOR, coherent_rate
from marl_irs.config import EnvConfig
from marl_irs.geometry import element_offsets
from marl_irs.sim.slot import slot_rates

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
_SHRINK: dict = {}  # fill_class's 1 - 16 eps per dtype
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


def fill_class(h: np.ndarray, cnt: int) -> np.ndarray:
    """Counts ``k [M]`` (int64, ``sum k = cnt``) of ``cnt`` identical elements with weights
    ``h [M] > 0`` that maximise ``min_m k_m h_m``: :func:`marl_irs.assignment.counts.count_split`
    (:func:`fill_levels` from empty trains, whose water level is ``(cnt - M)^+ / sum_m 1/h_m``).
    Python floats (float64): M is small."""
    shrink = _SHRINK.get(h.dtype)
    if shrink is None:
        shrink = _SHRINK[h.dtype] = 1.0 - 16.0 * float(np.finfo(h.dtype).eps)
    return np.array(fill_levels([0.0] * h.shape[0], h.tolist(), cnt, shrink), dtype=np.int64)


def fill_levels(s: list, h: list, cnt: int, shrink: float) -> list[int]:
    """Counts ``k [M]`` (``sum k = cnt``) of ``cnt`` identical elements with weights ``h [M] > 0``
    onto trains at levels ``s [M]`` maximising ``min_m (s_m + k_m h_m)``: one instance of
    :func:`marl_irs.assignment.counts.fill_class`, step by step (its water level, ceilings,
    single elements to the first worst train, rounding leftover). ``s``, ``h``: lists of the
    dtype's scalars (Python floats for float64, ``np.float32``), so every operation rounds as
    torch's does; ``shrink`` is ``1 - 16 eps``."""
    m = len(h)
    base = max(cnt - m, 0)
    if any(s):  # the water level: the lowest over prefixes of the trains sorted by level
        num = den = 0.0 * h[0]
        lev = math.inf
        for j in sorted(range(m), key=s.__getitem__):  # stable, as torch's sort at these sizes
            inv = 1.0 / h[j]
            num = num + s[j] * inv
            den = den + inv
            lev = min(lev, (base + num) / den)
    else:  # empty trains: the full prefix's (count_split's) level
        lev = base / sum(1.0 / x for x in h)
    k = []
    for sj, x in zip(s, h):
        q = (lev - sj) / x
        k.append(min(math.ceil(q * shrink), cnt) if q > 0.0 and q != math.inf else 0)
    total = sum(k)
    lv = [sj + kj * x for sj, kj, x in zip(s, k, h)]
    for _ in range(m):
        if total >= cnt:
            break
        i = lv.index(min(lv))  # the first worst train
        k[i] += 1
        lv[i] = s[i] + k[i] * h[i]
        total += 1
    if total < cnt:  # float rounding or trains without weight: the rest to the worst train
        k[lv.index(min(lv))] += cnt - total
    elif total > cnt:  # an overshoot from the largest count
        k[k.index(max(k))] -= total - cnt
    return k


#: class_swaps_np's candidates per (u, a), candidate-major, and torch's index of each among
#: _swap_round's 11 (0, 1, 2: x = floor, floor + 1, x_max at y = 0; 3, 4, 6: the same at
#: y = y_max; 9, 10: y = floor, floor + 1 at x = x_max). Torch's 5, 7, 8 move nothing to the
#: worst train (x = 0): their level is at most s_b, so they never pass the acceptance test.
_INF = np.inf
_FORCE = np.array([[0, 0, _INF, 0, 0, _INF, _INF, _INF], [-_INF] * 3 + [_INF] * 3 + [0, 0]])
_OFF = np.array([[0.0, 1, 0, 0, 1, 0, 0, 0], [0.0, 0, 0, 0, 0, 0, 0, 1]])  # floor + 1 columns
_COLB = np.array([0.0, 0, 0, 1, 1, 0, 0, 0])  # the x edge at y = y_max


def _levels(kk: np.ndarray, h: np.ndarray) -> np.ndarray:
    """``(kk * h).sum(0)`` in the order torch sums ``[1, G, M]`` over ``G`` on the CPU:
    sequential up to 4 classes, else its cascade sum (4 interleaved partial sums, the
    leftover rows into the first, then the partials in order)."""
    p = kk * h
    g = p.shape[0]
    if g > 4:
        q = g // 4
        acc = np.add.reduce(p[: 4 * q].reshape(q, 4, -1), axis=0)  # sequential over q
        p = [acc[0], *p[4 * q :], *acc[1:]]
    s = p[0]
    for x in p[1:]:
        s = s + x
    return s


def class_swaps_np(kk: np.ndarray, h: np.ndarray, rounds: int) -> np.ndarray:
    """:func:`marl_irs.assignment.counts.class_swaps` for one instance: counts ``kk [G, M]``
    improved by trades between the worst train ``b`` and each other train ``a`` for class
    weights ``h [G, M] > 0``, at most ``rounds`` rounds; a new float array.

    As torch's ``_swap_round``: ``x`` of class ``u`` from ``a`` to ``b`` and ``y`` of the class
    ``v*(a)`` on ``b`` with the largest ``h_va / h_vb`` back, the same candidates evaluated with
    the same operations in ``h``'s dtype, the first best in torch's (candidate, u, a) order,
    made when its level exceeds ``s_b (1 + 4 eps)``; stops at the first round without one."""
    (g, m), dt = h.shape, h.dtype
    kk = kk.astype(dt)
    if m < 2 or rounds <= 0:
        return kk
    grow = dt.type(1.0 + 4.0 * float(np.finfo(dt).eps))
    # per column: +inf pins x (row 0) / y (row 1) to its upper end after clipping, -inf to 0
    force4 = np.broadcast_to(_FORCE.astype(dt)[:, :, None, None], (2, 8, g, m))
    off4 = _OFF.astype(dt)[:, :, None, None]
    colb2 = _COLB.astype(dt)[:, None]
    ar_g, ar_m = np.arange(g)[:, None], np.arange(m)
    su_all = h[None] + h.T[:, :, None]  # [b, G, M]: h_ua + h_ub
    num, z = np.empty((2, 2, 8, g, m), dt)
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):  # inf as torch's
        for _ in range(rounds):
            if not _swap_round(kk, h, (force4, off4, colb2, ar_g, ar_m, su_all, num, z), grow):
                break
    return kk


def _swap_round(kk: np.ndarray, h: np.ndarray, ws: tuple, grow: np.floating) -> bool:
    """One round of :func:`class_swaps_np` on ``kk`` in place (``ws``: its work arrays);
    whether it made a trade."""
    force4, off4, colb2, ar_g, ar_m, su_all, num, z = ws
    g, m = h.shape
    s = _levels(kk, h)
    b = int(s.argmin())
    sb = s[b]
    hb, kb = h[:, b], kk[:, b]
    eff = h / hb[:, None]
    eff[kb <= 0] = -1.0
    vs = eff.argmax(0)  # [M] v*(a), the first best class
    hva, hvb = h[vs, ar_m], hb[vs]
    ymax = np.where(eff[vs, ar_m] > 0, kb[vs], 0.0).astype(h.dtype, copy=False)
    su = su_all[b]
    sv = hva + hvb  # [M]
    diff = s - sb
    # x edges: (diff + y (h_va + h_vb)) / (h_ua + h_ub); y edges: (x_max (..) - diff) / (..)
    t0 = colb2 * (ymax * sv)
    t0 += diff
    np.add(t0[:, None, :], force4[0], out=num[0])
    t1 = kk * su
    t1 -= diff
    np.add(t1, force4[1], out=num[1])
    np.divide(num[0], su, out=z[0])
    np.divide(num[1], sv, out=z[1])
    np.floor(z, out=z)
    z += off4
    np.maximum(z, 0.0, out=z)
    np.minimum(z[0], kk, out=z[0])
    np.minimum(z[1], ymax, out=z[1])
    x, y = z[0], z[1]
    f1 = s - x * h
    f1 += y * hva
    f2 = x * hb[:, None]
    f2 += sb
    f2 -= y * hvb
    lo = np.minimum(f1, f2)
    lo[:, :, b] = -np.inf
    lo[3:, ar_g == vs] = -np.inf  # u == v* with y > 0
    i = int(lo.argmax())
    if not lo.flat[i] > sb * grow:
        return False
    r = i % (g * m)
    u, a = divmod(r, m)
    xi, yi, v = x.flat[i], y.flat[i], int(vs[a])
    kk[u, a] -= xi
    kk[u, b] += xi
    kk[v, b] -= yi
    kk[v, a] += yi
    return True


def class_counts_np(h: np.ndarray, cnt) -> np.ndarray:
    """Counts ``kk [G, M]`` (int64, row ``g`` sums to ``cnt[g]``) of ``G`` classes of alike
    elements with class weights ``h [G, M] > 0`` (float32 or float64): one instance of
    :func:`marl_irs.assignment.counts.class_counts` (default rounds): :func:`fill_levels` class
    by class onto the levels before, then :func:`class_swaps_np` (``G > 1``)."""
    (g, m), dt = h.shape, h.dtype
    shrink = 1.0 - 16.0 * float(np.finfo(dt).eps)
    rows = h.tolist() if dt == np.float64 else list(h)  # scalars that round as torch does
    acc = [0.0 * rows[0][0]] * m
    ks = []
    for j in range(g):
        hj = rows[j] if dt == np.float64 else list(rows[j])
        k = fill_levels(acc, hj, int(cnt[j]), shrink)
        acc = [x + kj * y for x, kj, y in zip(acc, k, hj)]
        ks.append(k)
    kk = np.array(ks, dtype=dt)
    if g > 1:
        kk = class_swaps_np(kk, h, CLASS_SWAP_ROUNDS * g * m)
    return kk.astype(np.int64)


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
        self.numpy_slot = cfg.assignment == "fast" and cfg.phase_bits is None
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
        w3 = wt.reshape(m, u, -1)
        hi, lo = np.maximum.reduce(w3, axis=2), np.minimum.reduce(w3, axis=2)  # [M, U]
        e0, e1 = w3[:, :-1, -1], w3[:, 1:, 0]  # the elements either side of a UAV boundary
        if bool((hi <= lo * (1.0 + rtol)).all()) and bool(
            (np.abs(e1 - e0) > rtol * np.maximum(e1, e0)).any(0).all()
        ):  # one class per UAV
            size = np.full(u, un // u)
            csum = np.cumsum(w3, axis=2, dtype=np.float64)[:, :, -1]
        else:  # classes across or within UAVs: fast_counts' cuts
            w0, w1 = wt[:, :-1], wt[:, 1:]
            cuts = np.flatnonzero((np.abs(w1 - w0) > rtol * np.maximum(w1, w0)).any(0)) + 1
            if cuts.size == 0 or cuts.size >= FAST_MAX_CLASSES:
                return None
            starts = np.concatenate([[0], cuts])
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
