"""The single-environment executor: :meth:`marl_irs.sim.Simulator.step` for ``B = 1`` in numpy.

Why it exists. At ``B = 1`` every eager torch operation costs ~2-5 µs of dispatch however small
its tensor, and a slot of the torch core is ~500 of them (1.4-1.8 ms): ~550 steps/s for the
PettingZoo env, against the 5,000 the issue asks for. The same slot written for one
environment is ~80 numpy operations of ~1 µs. This module is that slot, for the configurations
that matter at ``B = 1``; the torch core (:mod:`marl_irs.sim`, :mod:`marl_irs.channel`,
:mod:`marl_irs.assignment`) stays the reference and the only batched implementation, and
``tests/test_sim_np.py`` checks this executor against it slot by slot (docs/model.md,
"Single-environment executor", says why this deviates from "physics written once").

What is computed here, for one UAV with the ``fast`` assignment and continuous phases (the
results agree with the torch core's to float rounding, not bit for bit):

* train motion on the precomputed segments (:func:`marl_irs.geometry.point_on_segments`), in
  the simulator's dtype;
* UAV kinematics C6/C7 (:func:`marl_irs.geometry.move_uavs`), in Python floats;
* the per-element weights of both rate models, exact and far-field
  (:func:`marl_irs.channel.element_weights`, DESIGN.md §2, eq. 1, 4, 5, 9), directly per
  element in float64 and rounded once to the simulator's dtype;
* the ``fast`` assignment of one class of alike elements (every UAV-IRS alone, and the far
  field): the class-count solution of :func:`marl_irs.assignment._fast_counts`;
* rates (eq. 9 additive; coherent with continuous phases), reward, flags and observation.

Everything else is the torch core's, called on the same state, so those slots equal the torch
executor's bit for bit: several UAVs (their kinematics, the separation rule, the channel and
the several-class ``fast``), ``exact``, ``equal`` and ``random`` assignments, quantised phases,
and a single UAV whose elements are not one class.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
import torch

from marl_irs.assignment import FAST_CLASS_RTOL
from marl_irs.channel import LOG_CEIL, LOG_FLOOR

if TYPE_CHECKING:
    from marl_irs.sim import Simulator, StepOutput

__all__ = ["SingleEnvExecutor", "StepArrays", "fill_class", "supports"]

_TINY64 = float(np.finfo(np.float64).tiny)
_TORCH_TO_NP = {torch.float32: np.float32, torch.float64: np.float64}


class StepArrays(NamedTuple):
    """One slot of one environment in numpy: the fields of :class:`marl_irs.sim.StepOutput`
    without the batch dimension (``reward``, ``min_rate``, ``penalty`` are 0-d arrays)."""

    obs: np.ndarray
    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    rates: np.ndarray
    min_rate: np.ndarray
    train_of: np.ndarray
    left_band: np.ndarray
    separation_violations: np.ndarray
    penalty: np.ndarray

    @property
    def done(self) -> bool:
        return bool(self.terminated) or bool(self.truncated)

    def to_torch(self) -> StepOutput:
        """The :class:`~marl_irs.sim.StepOutput` (``B = 1``) sharing this memory."""
        from marl_irs.sim import StepOutput

        return StepOutput(*(torch.from_numpy(np.asarray(x)[None]) for x in self))


def supports(sim: Simulator) -> str | None:
    """``None`` if this executor can run ``sim``, else the reason it cannot."""
    if sim.batch_size != 1:
        return f"batch_size = {sim.batch_size} (the numpy executor runs one environment)"
    if sim.device.type != "cpu":
        return f"device = {sim.device} (the numpy executor runs on the CPU)"
    if sim.dtype not in _TORCH_TO_NP:
        return f"dtype = {sim.dtype} (float32 or float64)"
    return None


def fill_class(h: np.ndarray, cnt: int) -> np.ndarray:
    """Counts ``k [M]`` (``sum k = cnt``) of ``cnt`` identical elements with weights ``h [M] > 0``
    that maximise ``min_m k_m h_m``: :func:`marl_irs.assignment._fill_class` from empty trains
    (water level ``L`` that ``cnt - M`` elements reach, ``k_m = ceil(L / h_m)``, then at most
    ``M`` single elements to the worst train). Python floats (float64): M is small."""
    hs = h.tolist()
    m = len(hs)
    lev = max(cnt - m, 0) / sum(1.0 / x for x in hs)
    shrink = 1.0 - 16.0 * float(np.finfo(h.dtype).eps)
    k = []
    for x in hs:
        q = lev / x
        k.append(min(math.ceil(q * shrink), cnt) if q < math.inf else 0)
    total = sum(k)
    for _ in range(m):
        if total >= cnt:
            break
        j = min(range(m), key=lambda i: k[i] * hs[i])
        k[j] += 1
        total += 1
    if total < cnt:  # float rounding or trains without weight: the rest to the worst train
        k[min(range(m), key=lambda i: k[i] * hs[i])] += cnt - total
    elif total > cnt:  # an overshoot from the largest count
        k[max(range(m), key=k.__getitem__)] -= total - cnt
    return np.array(k, dtype=np.int64)


class SingleEnvExecutor:
    """The numpy slot of one :class:`~marl_irs.sim.Simulator` (``B = 1``), reading and writing
    the simulator's torch state in place (numpy views share the tensors' memory)."""

    def __init__(self, sim: Simulator) -> None:
        why = supports(sim)
        if why is not None:
            raise ValueError(f"the numpy executor cannot run this simulator: {why}")
        self.sim = sim
        cfg = sim.cfg
        p = cfg.channel
        self.cfg, self.p = cfg, p
        self.dt = _TORCH_TO_NP[sim.dtype]
        i = np.arange(p.nx, dtype=np.float64) - (p.nx - 1) / 2.0
        j = np.arange(p.ny, dtype=np.float64) - (p.ny - 1) / 2.0
        # element offsets [N, 2] (n = i * ny + j, DESIGN.md §2) and their squared norms
        self.off_xy = np.stack([np.repeat(i * p.dx_m, p.ny), np.tile(j * p.dy_m, p.nx)], -1)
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
        self.centre = sim._centre.numpy()
        self.inv = sim._inv.numpy()
        self.others = sim._others.numpy()
        self.numpy_slot = cfg.n_uav == 1 and cfg.assignment == "fast" and cfg.phase_bits is None
        self.ar_m = np.arange(cfg.n_train)  # train ids
        self.ar_n = np.arange(cfg.n_uav * p.n_elements)
        self.inv_v = self.dt(sim._inv_v)
        self.dt_s = self.dt(cfg.dt_s)
        self.step_m = cfg.uav.v_max_mps * cfg.dt_s
        self._tracks_src: tuple | None = None
        self._tracks_cache: tuple = ()

    # ------------------------------------------------------------------ physics
    def _log_dz(self, dz: np.ndarray) -> np.ndarray:
        """``q log dz``; blocked links (``dz <= 0``: F = 0) get ``LOG_FLOOR``."""
        out = self.q * np.log(np.maximum(dz, _TINY64))
        if not (dz > 0).all():
            out[dz <= 0] = LOG_FLOOR
        return out

    def weights_t(self, bs: np.ndarray, uav: np.ndarray, tpos: np.ndarray) -> np.ndarray:
        """``w.T [M, U*N]`` (train-major) of :func:`marl_irs.channel.element_weights`: float64
        math, the simulator's dtype out; with ``far_field`` and one UAV a stride-0 view over the
        elements, as the torch core returns.

        ``log g = log C + q log dz_b - (q + delta_bu)/2 log d_b^2 + q log dz_t - (q + delta_ut)/2
        log d_t^2`` (eq. 1, 4, 5) with ``|c + o_n - x|^2 = |c - x|^2 + 2 (c - x) . o_n + |o_n|^2``
        for the UAV centre ``c`` and the element offset ``o_n`` (horizontal, DESIGN.md §2).
        """
        p = self.p
        c = uav.astype(np.float64)  # [U, 3] UAV centres
        pts = np.concatenate([bs[None], tpos]).astype(np.float64)  # [1 + M, 3]: BS, then trains
        v = c[:, None, :] - pts  # [U, 1 + M, 3] from each point to each centre
        lz = self._log_dz(v[..., 2])  # q log dz (pattern of both hops), [U, 1 + M]
        head = (self.log_c + lz[:, :1]) + lz[:, 1:]  # [U, M]
        s2 = (v * v).sum(-1)  # [U, 1 + M] squared centre distances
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
        elif log_g.max() <= self.log_g_linear:  # log(1 + g) = g (1 - g/2 + ...) = g to the dtype
            w = np.exp(log_g) * self.to_rate
        else:
            w = np.logaddexp(0.0, log_g) * self.to_rate
        w = w.astype(self.dt)
        n_uav, m, n = uav.shape[0], tpos.shape[0], p.n_elements
        if p.far_field:
            return np.broadcast_to(w.T[:, :, None], (m, n_uav, n)).reshape(m, n_uav * n)
        return (w[0] if n_uav == 1 else w.transpose(1, 0, 2).reshape(m, n_uav * n))

    def weights(self, bs: np.ndarray, uav: np.ndarray, tpos: np.ndarray) -> np.ndarray:
        """``w [U*N, M]``: :meth:`weights_t` transposed (a view)."""
        return self.weights_t(bs, uav, tpos).T

    def assign_one_class(self, wt: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """The ``fast`` assignment ``(train_of [N], served [M])`` for train-major weights
        ``wt = w.T [M, N]`` whose elements form one class (every train's weights within
        ``FAST_CLASS_RTOL`` of each other, or identical: a stride-0 view), as
        :func:`marl_irs.assignment._fast_counts` gives it; ``None`` for several classes (the
        torch core solves those)."""
        m, n = wt.shape
        tiny = np.finfo(wt.dtype).tiny
        if n > 1 and wt.strides[1] == 0:  # identical elements (far field)
            k = fill_class(np.maximum(wt[:, 0], tiny), n)
            return np.repeat(self.ar_m, k), (k * wt[:, 0]).astype(wt.dtype)
        if not bool((wt.max(1) <= wt.min(1) * (1.0 + FAST_CLASS_RTOL)).all()):
            return None
        k = fill_class(np.maximum(wt.sum(1) / wt.dtype.type(n), tiny), n)
        train_of = np.repeat(self.ar_m, k)
        return train_of, np.bincount(train_of, weights=wt[train_of, self.ar_n], minlength=m).astype(wt.dtype)

    def slot_rates(self, bs: np.ndarray, uav: np.ndarray, tpos: np.ndarray, seed: int | None) -> tuple[np.ndarray, np.ndarray]:
        """Train rates ``[M]`` (bit/s) and ``train_of [U*N]``: :func:`marl_irs.sim.slot_rates`.

        In numpy for one UAV with the ``fast`` assignment and continuous phases (its elements
        are one class); otherwise (several UAVs: several classes, whose ``fast`` heuristic
        answers a different weight rounding with a different assignment; ``exact``, ``equal``,
        ``random``; quantised phases) by the torch core on the same state, so every executor
        gives the same assignment there.
        """
        cfg = self.cfg
        if self.numpy_slot:
            one = self.assign_one_class(self.weights_t(bs, uav, tpos))
            if one is not None:
                train_of, served = one
                if cfg.rate_model == "additive":
                    return served, train_of
                s64 = served.astype(np.float64)  # channel.coherent_rate
                log_snr = 2.0 * np.log(np.maximum(s64, np.finfo(served.dtype).tiny))
                return np.where(s64 > 0, np.logaddexp(0.0, log_snr) * self.to_rate, 0.0).astype(served.dtype), train_of
        from marl_irs.sim import slot_rates

        rates, train_of = slot_rates(cfg, *(torch.from_numpy(np.ascontiguousarray(x))[None] for x in (bs, uav, tpos)), seed=seed)
        return rates[0].numpy(), train_of[0].numpy()

    # ------------------------------------------------------------------ the slot
    def _tracks(self) -> tuple:
        """Per-episode constants: numpy views of the track segments, train speeds and BS, and,
        when every train has one segment (straight tracks), that segment's start, tangent, arc
        length and the train velocities. Rebuilt when reset replaces those tensors."""
        sim = self.sim
        src = (sim._seg, sim.trains.v_mps, sim.bs)
        if self._tracks_src is None or any(x is not y for x, y in zip(src, self._tracks_src)):
            seg = sim._seg
            first, last = seg.first.numpy()[0], seg.last.numpy()[0]
            views = (seg.cum_len.numpy()[0], first, last, seg.start.numpy()[0], seg.tangent.numpy()[0], seg.s0.numpy()[0])
            v_mps, bs = sim.trains.v_mps.numpy()[0], sim.bs.numpy()[0]
            single = None
            if bool((first == last).all()):
                tan = views[4][self.ar_m, first]
                single = (views[3][self.ar_m, first], tan, views[5][self.ar_m, first], tan * v_mps[:, None])
            self._tracks_cache = (views, single, v_mps, bs)
            self._tracks_src = src
        return self._tracks_cache

    def _move(self, uav: np.ndarray, act: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:func:`marl_irs.geometry.move_uavs` (C6, C7) in Python floats: new positions ``[U, 3]``
        and ``left_band [U]``."""
        step = self.step_m
        lo, hi = self.cfg.uav.l_min_m, self.cfg.uav.l_max_m
        rows, left = [], []
        for (x, y, z), (ax, ay, az) in zip(uav.tolist(), act.tolist()):
            # clip to [-1, 1] (NaN = 0), scale by v_max dt, clip the norm to v_max dt (C6)
            ax, ay, az = (0.0 if c != c else min(max(c, -1.0), 1.0) * step for c in (ax, ay, az))
            f = min(step / max(math.sqrt(ax * ax + ay * ay + az * az), step), 1.0)
            z = z + az * f
            left.append(z < lo or z > hi)
            rows.append((x + ax * f, y + ay * f, min(max(z, lo), hi)))  # the band (C7)
        return np.array(rows, dtype=self.dt), np.array(left)

    def step(self, action: torch.Tensor | np.ndarray) -> StepArrays:
        """:meth:`marl_irs.sim.Simulator.step` for ``B = 1``: the same state updates, the output
        as numpy arrays (:meth:`StepArrays.to_torch` gives the ``StepOutput``)."""
        sim, cfg, ucfg = self.sim, self.cfg, self.cfg.uav
        dt = self.dt
        u = sim.n_uav
        act = action.detach().cpu().numpy() if isinstance(action, torch.Tensor) else np.asarray(action)
        act = act.reshape(u, 3)
        views, single, v_mps, bs = self._tracks()
        # 1. trains (TrainState.advanced + geometry.point_on_segments)
        tr = sim.trains
        s = tr.s_m.numpy()[0] + v_mps * self.dt_s
        if single is not None:  # one segment per train: its line, extended beyond the ends
            start, tan, s0, tvel = single
            tpos = start + tan * (s - s0)[:, None]
        else:
            cum_len, first, last, start, tangent, s0 = views
            k = np.minimum(np.maximum((cum_len <= s[:, None]).sum(-1) - 1, first), last)
            tan = tangent[self.ar_m, k]
            tpos = start[self.ar_m, k] + tan * (s - s0[self.ar_m, k])[:, None]
            tvel = tan * v_mps[:, None]
        sim.trains = type(tr)(tr.vertices, tr.cum_len, tr.track_of, torch.from_numpy(s[None]), tr.v_mps)
        sim._tpos, sim._tvel = torch.from_numpy(tpos[None]), torch.from_numpy(tvel[None])
        # 2. UAVs (geometry.move_uavs: C6, C7) and separation
        if self.numpy_slot:
            new, left = self._move(sim.uav.numpy()[0], act)
        else:  # the torch core's rounding, so the torch core's assignment below sees its inputs
            from marl_irs.geometry import move_uavs

            nt, _, lt = move_uavs(sim.uav, torch.from_numpy(np.ascontiguousarray(act))[None], ucfg.v_max_mps, cfg.dt_s, ucfg.l_min_m, ucfg.l_max_m)
            new, left = nt[0].numpy(), lt[0].numpy()
        n_left = int(left.sum())
        penalty = ucfg.band_penalty * n_left
        n_viol = 0
        if u > 1 and ucfg.separation != "none":
            from marl_irs.sim import _count_violations, _hard_separation

            nt = torch.from_numpy(new[None])
            if ucfg.separation == "hard":
                nt = _hard_separation(sim.uav, nt, ucfg.min_separation_m)
                new = nt[0].numpy()
            n_viol = int(_count_violations(nt, ucfg.min_separation_m)[0])
            if ucfg.separation == "penalty":
                penalty += ucfg.separation_penalty * n_viol
        sim.uav = torch.from_numpy(new[None])
        # 3-5. channel, assignment, rates
        rates, train_of = self.slot_rates(bs, new, tpos, sim._assign_seed())
        min_rate = rates.min()
        scale = sim.reward_scale_bps
        # 6. reward and flags
        if cfg.reward == "minrate":
            reward = float(min_rate) / scale - penalty
            terminated = False
        else:
            prev = float(sim.min_rate.numpy()[0])
            out = n_left > 0
            fell = bool(min_rate < prev or min_rate < cfg.r0_bps)
            reward = -1.0 if out else (0.0 if fell else (float(min_rate) - prev) / scale if min_rate > prev else 0.0)
            sep = ucfg.separation_penalty * n_viol if u > 1 and ucfg.separation == "penalty" else 0.0
            reward -= sep
            penalty = sep + (1.0 if out else 0.0)
            terminated = out or fell
        t = int(sim.t.numpy()[0]) + 1
        truncated = t >= sim.horizon and not terminated
        sim.t = torch.from_numpy(np.array([t]))
        sim.done = torch.from_numpy(np.array([bool(sim.done.numpy()[0]) or terminated or truncated]))
        min_arr = np.array(min_rate, dtype=dt)
        sim.rates, sim.min_rate, sim.train_of = (torch.from_numpy(x[None]) for x in (rates, min_arr, train_of))
        if sim.record_paths:
            sim.path.numpy()[0, min(t, sim.horizon)] = new
        obs = self.observation(new, bs, tpos, tvel, t, float(min_rate))
        return StepArrays(
            obs, np.array(reward, dtype=dt), np.array(terminated), np.array(truncated), rates, min_arr, train_of,
            left, np.array(n_viol), np.array(penalty, dtype=dt),
        )

    def observation_now(self) -> np.ndarray:
        """``[U, obs_dim]`` of the simulator's current state."""
        sim = self.sim
        return self.observation(
            sim.uav.numpy()[0], sim.bs.numpy()[0], sim._tpos.numpy()[0], sim._tvel.numpy()[0], int(sim.t.numpy()[0]),
            float(sim.min_rate.numpy()[0]),
        )

    def observation(
        self, uav: np.ndarray, bs: np.ndarray, tpos: np.ndarray, tvel: np.ndarray, t: int, min_rate: float
    ) -> np.ndarray:
        """``[U, obs_dim]``: :meth:`marl_irs.sim.Simulator.observation` of this state."""
        sim = self.sim
        dt = self.dt
        u = sim.n_uav
        own = (uav - self.centre) * self.inv
        shared = np.concatenate([
            (bs - self.centre) * self.inv, ((tpos[:, :2] - self.centre[:2]) * self.inv[:2]).reshape(-1),
            (tvel[:, :2] * self.inv_v).reshape(-1),
        ])
        tail = np.array([dt(t) / dt(sim.horizon), np.log1p(dt(min_rate) / dt(sim.reward_scale_bps))], dtype=dt)
        if u == 1:
            return np.concatenate([own[0], shared, tail])[None]
        parts = [own, np.repeat(shared[None], u, 0), own[self.others].reshape(u, 3 * (u - 1)), np.repeat(tail[None], u, 0)]
        return np.concatenate(parts, -1)
