"""The simulator: batched state and step, shared by every front-end.

One :class:`Simulator` holds ``B`` independent scenarios (base station, ``U`` UAV-IRS, ``M``
trains) as tensors and advances all of them per call. The PettingZoo front-end is the
simulator with ``B = 1``; the TorchRL front-end wraps it with ``batch_size=[B]``; the
controllers read its state. Physics is not written here: it is called from
:mod:`marl_irs.geometry` (train motion, UAV kinematics C6/C7), :mod:`marl_irs.sim.slot`
(channel -> assignment -> rates) and :mod:`marl_irs.sim.rules` (separation, reward, flags,
observation).

Slot ``k = 1 .. horizon`` (DESIGN.md §1), in this order:

1. the trains advance ``dt`` along their tracks (:meth:`TrainState.advanced`);
2. each UAV applies its action ``(dx, dy, dz)`` in ``[-1, 1]^3`` scaled by ``v_max dt``,
   displacement norm clipped to ``v_max dt`` (C6), altitude clamped into the band (C7)
   (:func:`marl_irs.geometry.move_uavs`); then the separation rule (``hard``: moves that
   would bring two UAVs closer than ``min_separation_m`` are cancelled);
3. the channel weights ``w[b, n, m]`` of all UAVs' elements (:func:`channel_weights`);
4. the joint assignment of all elements (``cfg.assignment``);
5. the train rates ``R_m(k)`` and ``R̄(k) = min_m R_m(k)``;
6. the shared reward and the termination / truncation flags.

One environment (``B = 1`` on the CPU) runs the same step on numpy views of the same state
(``executor="numpy"``, the default there): at that size every torch call costs more in
dispatch than in arithmetic. Steps 1, 2 and 6 are the same functions on either namespace;
steps 3-5 take the two numpy kernels of :mod:`marl_irs.sim.single` where they apply.

Rewards and the observation are defined in :mod:`marl_irs.sim.rules`, which computes them.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch
from torch import Tensor

from marl_irs.arrays import namespace
from marl_irs.config import EnvConfig, check_number
from marl_irs.geometry import (
    TrackSegments,
    TrainState,
    move_uavs,
    point_on_segments,
)
from marl_irs.sim.episodes import EpisodeStarts, check_seed, episode_steps
from marl_irs.sim.residual import compose, with_base
from marl_irs.sim.rules import (
    StepArrays,
    StepOutput,
    count_violations,
    hard_separation,
    observation,
    observation_frame,
    observation_layout,
    observation_size,
    reward_and_flags,
    shared_parts,
)
from marl_irs.sim.scales import reward_scale
from marl_irs.sim.single import SingleEnvKernels, single_env_unsupported
from marl_irs.sim.slot import (
    elements_per_train,
    paper_template,
    slot_averaged,
    slot_rates_and_counts,
)

__all__ = ["EXECUTORS", "Simulator"]

_STEP_FIELDS = tuple(f.name for f in dataclasses.fields(StepOutput))


def _as_tensor(x: Tensor | np.ndarray) -> Tensor:
    """A tensor as it is; a numpy array of the one-environment step as a tensor sharing its
    memory."""
    return x if isinstance(x, Tensor) else torch.from_numpy(x)


_TRAIN_FIELDS = tuple(f.name for f in dataclasses.fields(TrainState))
#: what the step reads of the state (:meth:`Simulator._state`)
_STATE = ("bs", "uav", "trains", "_seg", "min_rate_bps", "scale_bps", "t", "done")

#: how :class:`Simulator` runs a slot (its ``executor`` argument)
EXECUTORS: tuple[str, ...] = ("auto", "torch", "numpy")


class Simulator(EpisodeStarts):
    """``B`` scenarios of one :class:`EnvConfig`, stepped together.

    Args:
        cfg: the scenario configuration.
        batch_size: number of environments ``B``.
        device, dtype: of all state tensors (float32 default).
        seed: seed of the simulator's ``torch.Generator`` (random layouts, random assignment);
            ``None``: a nondeterministic seed. :meth:`reset` with ``seed`` reseeds it.
        record_paths: keep ``path [B, horizon+1, U, 3]`` (UAV positions per slot, rendering).
        executor: ``"torch"`` (the step on torch tensors), ``"numpy"`` (the same step on numpy
            views for ``B = 1`` on the CPU, with the kernels of :mod:`marl_irs.sim.single`:
            ~10x fewer dispatches per slot, the same results to float rounding) or ``"auto"``
            (numpy where it applies, else torch).

    State (read freely, replace only through :meth:`reset` / :meth:`step`): ``bs [B,3]``,
    ``uav [B,U,3]``, ``trains`` (:class:`TrainState`), ``t [B]`` (slots done),
    ``min_rate_bps [B]`` (R̄ of the last slot; R̄(0) after reset), ``rates_bps [B,M]``,
    ``train_of [B,U*N]``, ``scale_bps [B]`` (reward scale), ``done [B]``, ``episode [B]``
    (resets so far, so planners can tell a new episode).
    """

    def __init__(
        self,
        cfg: EnvConfig,
        batch_size: int,
        *,
        device: torch.device | str = "cpu",
        dtype: torch.dtype = torch.float32,
        seed: int | None = None,
        record_paths: bool = False,
        executor: str = "auto",
    ) -> None:
        if not isinstance(cfg, EnvConfig):
            raise TypeError(f"cfg must be an EnvConfig, got {type(cfg).__name__}")
        batch_size = check_number("batch_size", batch_size, lo=1, integer=True)
        seed = check_seed(seed)
        if executor not in EXECUTORS:
            raise ValueError(
                f"executor = {executor!r} is not allowed: choose one of {list(EXECUTORS)}"
            )
        self.cfg = cfg
        self.batch_size = int(batch_size)
        self.device = torch.device(device)
        self.dtype = dtype
        self.n_uav = cfg.n_uav
        self.n_train = cfg.n_train
        self.n_elements = cfg.n_elements
        self.horizon = episode_steps(cfg)  # hillclimb_steps in hill-climb mode
        self.record_paths = record_paths
        self.generator = torch.Generator()
        if seed is None:
            self.generator.seed()
        else:
            self.generator.manual_seed(int(seed))
        self.reward_scale_bps = reward_scale(cfg)
        why = single_env_unsupported(self.batch_size, self.device, dtype)
        if executor == "numpy" and why is not None:
            raise ValueError(
                f"executor = 'numpy' cannot run this simulator: {why}; use 'torch' or 'auto'"
            )
        self.executor = (
            "numpy" if executor == "numpy" or (executor == "auto" and why is None) else "torch"
        )
        #: the numpy kernels of one environment (``executor == "numpy"``), else ``None``
        self.single = SingleEnvKernels(cfg, dtype) if self.executor == "numpy" else None
        self._frame = observation_frame(cfg, dtype, self.device)
        if self.single is not None:
            self._xp = namespace(np.empty(0))
            fr = self._frame
            self._frame_xp = dataclasses.replace(
                fr,
                centre=fr.centre.numpy(),
                inv=fr.inv.numpy(),
                others=fr.others.numpy(),
                dtype=self.single.dt,
            )
        else:
            self._xp = namespace(torch.empty(0))
            self._frame_xp = self._frame
        u = self.n_uav
        self.obs_dim = observation_size(cfg)
        self.state_dim = 3 * u + 3 + 4 * self.n_train + 2
        self._paper = (
            paper_template(cfg, dtype, str(self.device)) if cfg.layout == "paper" else None
        )
        self._arange = torch.arange(self.batch_size, device=self.device)
        self._action_core = tuple(d for d in (self.batch_size, u, 3) if d != 1)
        self._paper_start: tuple | None = None
        self.reset()

    def _slot_rates(self, bs, uavs, tpos) -> tuple:
        """Rates ``[B, M]``, ``train_of [B, U*N]`` and the elements per train (or ``None``) of
        one slot at reset (:func:`marl_irs.sim.slot.slot_rates_and_counts`; for one environment
        by the numpy kernels of :mod:`marl_irs.sim.single`)."""
        seed = self._assign_seed()
        if self.single is None:
            return slot_rates_and_counts(self.cfg, bs, uavs, tpos, None, seed)
        rates, train_of = self.single.slot_rates(
            bs[0].numpy(), uavs[0].numpy(), tpos[0].numpy(), seed
        )
        return torch.from_numpy(rates[None]), torch.from_numpy(train_of[None]), None

    def _assign_seed(self) -> int | None:
        if self.cfg.assignment != "random":
            return None
        return int(torch.randint(0, 2**31 - 1, (1,), generator=self.generator))

    # ------------------------------------------------------------------ trains
    def train_kinematics(self) -> tuple[Tensor, Tensor]:
        """Train positions ``[B, M, 3]`` and velocities ``[B, M, 3]`` now."""
        return self._tpos, self._tvel

    def train_positions(self, s_m: Tensor) -> tuple[Tensor, Tensor]:
        """Positions and velocities ``[..., B, M, 3]`` of the trains at arc lengths ``s_m``
        (``[..., B, M]``) on their tracks: the known schedule, e.g.
        ``sim.train_positions(sim.trains.advanced(k * dt).s_m)``."""
        seg = self._seg
        if s_m.dim() > 2:
            lead = s_m.shape[:-2]
            seg = TrackSegments(
                *(
                    getattr(seg, f.name).expand(*lead, *getattr(seg, f.name).shape).contiguous()
                    for f in dataclasses.fields(TrackSegments)
                )
            )
        pos, tan = point_on_segments(seg, s_m)
        return pos, tan * self.trains.v_mps.unsqueeze(-1)

    # ------------------------------------------------------------------ step
    def step(self, action: Tensor) -> StepOutput:
        """Advance every environment one slot with UAV actions ``[B, U, 3]`` (size-1 dimensions
        may be left out; any real values, clipped to ``[-1, 1]``, NaN = 0; else an error)."""
        out = self._step(action)
        return StepOutput(*(_as_tensor(getattr(out, f)) for f in _STEP_FIELDS))

    def step_arrays(self, action: Tensor | np.ndarray) -> StepArrays:
        """:meth:`step` for ``B = 1`` with numpy outputs and no batch dimension (what the
        PettingZoo front-end needs: by the numpy executor no torch tensor is made for it)."""
        if self.batch_size != 1:
            raise ValueError(
                "step_arrays runs one environment, this simulator has "
                f"batch_size = {self.batch_size}"
            )
        if self.single is not None:
            out = self._step(action)
            return StepArrays(*(getattr(out, f)[0, ...] for f in _STEP_FIELDS))
        a = np.asarray(action)
        self._check_action(a.shape, a.dtype.kind)
        out = self.step(torch.as_tensor(a))
        return StepArrays(*(getattr(out, f)[0].numpy() for f in _STEP_FIELDS))

    def _check_action(self, shape: tuple, kind: str) -> None:
        """Refuse a non-real action (numpy dtype ``kind``) or one not ``[B, U, 3]``."""
        if kind not in "biuf":
            raise TypeError(f"action must be real, got dtype kind {kind!r} ('c': complex)")
        want = (self.batch_size, self.n_uav, 3)  # size-1 dimensions may be left out
        if shape != want and tuple(d for d in shape if d != 1) != self._action_core:
            raise ValueError(f"action has shape {list(shape)}, must be [B, U, 3] = {list(want)}")

    def _state(self) -> tuple:
        """``bs, uav, trains, segments, R̄, scale, t, done`` in the step's namespace: the
        tensors themselves, or numpy views of them (which share their memory; kept between
        steps, rebuilt after a reset)."""
        if self.single is None:
            return tuple(getattr(self, name) for name in _STATE)
        if self._views is None:
            tr = self.trains
            trains = TrainState(*(getattr(tr, f).numpy() for f in _TRAIN_FIELDS))
            rest = (self.min_rate_bps, self.scale_bps, self.t, self.done)
            self._views = (
                self.bs.numpy(),
                self.uav.numpy(),
                trains,
                self._seg_np,
                *(x.numpy() for x in rest),
            )
        return self._views

    def _step(self, action: Tensor | np.ndarray) -> StepOutput:
        """The slot (module docstring) in the step's namespace; the outputs in it too."""
        xp, cfg, ucfg = self._xp, self.cfg, self.cfg.uav
        b, u = self.batch_size, self.n_uav
        if self.single is None:
            action = torch.as_tensor(action, device=self.device)
            self._check_action(action.shape, "c" if action.is_complex() else "f")
            action = action.to(self.dtype).reshape(b, u, 3)
        else:
            a = action.detach().cpu().numpy() if isinstance(action, Tensor) else np.asarray(action)
            self._check_action(a.shape, a.dtype.kind)
            action = a.astype(self.single.dt, copy=False).reshape(b, u, 3)
        if self.base_action is not None:  # residual actions over the greedy move
            move = compose(self.base_action, _as_tensor(action), self.cfg.residual_power)
            action = move if self.single is None else move.numpy().astype(self.single.dt)
        bs, uav, trains, seg, prev, scale, t, done = self._state()
        # 1. trains
        trains = trains.advanced(self._train_dt_s)  # 0 in hill-climb mode: frozen
        tpos, tan = point_on_segments(seg, trains.s_m)
        tvel = tan * trains.v_mps[..., None]
        # 2. UAVs (C6, C7) and separation
        band = (ucfg.v_max_mps, cfg.dt_s, ucfg.l_min_m, ucfg.l_max_m)
        if self.single is None or self.single.numpy_slot:
            new, _, left = move_uavs(uav, action, *band)
        else:  # the torch slot follows: the torch rounding of the positions, as in a batch
            new, _, left = (x.numpy() for x in move_uavs(self.uav, torch.from_numpy(action), *band))
        if u > 1 and ucfg.separation != "none":  # torch functions, on either namespace's arrays
            nt = _as_tensor(new)
            if ucfg.separation == "hard":
                nt = hard_separation(self.uav, nt, ucfg.min_separation_m)
            n_viol = count_violations(nt, ucfg.min_separation_m)
            new, n_viol = (x if self.single is None else x.numpy() for x in (nt, n_viol))
        else:
            n_viol = xp.zeros_like(t)
        # 3-5. channel, assignment, rates
        if self.single is None:
            rates, train_of, counts = self._slot_rates(bs, new, tpos)
        else:  # the kernels take one environment: no batch dimension
            rates, train_of = self.single.slot_rates(bs[0], new[0], tpos[0], self._assign_seed())
            rates, train_of, counts = rates[None], train_of[None], None
        if cfg.phase_update_s is not None:  # trains moving within the slot: its average rate
            avg = slot_averaged(cfg, *map(_as_tensor, (bs, new)), trains, _as_tensor(train_of))
            rates = avg if self.single is None else avg.numpy()
        min_rate = xp.min(rates, axis=-1)
        # 6. reward and flags
        reward, terminated, penalty = reward_and_flags(xp, cfg, min_rate, prev, left, n_viol, scale)
        t = t + 1
        truncated = (t >= self.horizon) & ~terminated
        done = done | terminated | truncated
        obs = observation(xp, self._frame_xp, new, bs, tpos, tvel, self._obs_t(t), min_rate, scale)
        # the new state (numpy results become tensors sharing their memory, no copy)
        tr = self.trains
        s_m = _as_tensor(trains.s_m)
        self.trains = TrainState(tr.vertices, tr.cum_len, tr.track_of, s_m, tr.v_mps)
        self.uav, self._tpos, self._tvel, self.t, self.done = (
            _as_tensor(x) for x in (new, tpos, tvel, t, done)
        )
        self.rates_bps, self.min_rate_bps, self.train_of = (
            _as_tensor(x) for x in (rates, min_rate, train_of)
        )
        self._counts = counts
        if self.single is not None:
            self._views = (bs, new, trains, seg, min_rate, scale, t, done)
        if self.record_paths:
            path, ar = (self.path, self._arange) if self.single is None else (self.path.numpy(), 0)
            path[ar, xp.minimum(t, self.horizon)] = new
        self._refresh_base()
        return StepOutput(
            obs=with_base(obs, self.base_obs),
            reward=reward,
            terminated=terminated,
            truncated=truncated,
            rates_bps=rates,
            min_rate_bps=min_rate,
            train_of=train_of,
            left_band=left,
            separation_violations=n_viol,
            penalty=penalty,
        )

    # ------------------------------------------------------------------ observations
    def observation(self) -> Tensor:
        """``[B, U, obs_dim]``: see the module docstring and :meth:`obs_layout`."""
        bs, uav, _, _, min_rate, scale, t, _ = self._state()
        tpos, tvel, t = self._tpos, self._tvel, self._obs_t(t)
        if self.single is not None:
            tpos, tvel = tpos.numpy(), tvel.numpy()
        obs = observation(self._xp, self._frame_xp, uav, bs, tpos, tvel, t, min_rate, scale)
        return _as_tensor(with_base(obs, self.base_obs))

    def global_state(self) -> Tensor:
        """``[B, state_dim]``: all UAVs (3U), BS, trains, velocities, t/horizon,
        log(1 + R̄/scale)."""
        xp = namespace(self.uav)
        own, shared, tail = shared_parts(
            xp,
            self._frame,
            self.uav,
            self.bs,
            self._tpos,
            self._tvel,
            self._obs_t(self.t),
            self.min_rate_bps,
            self.scale_bps,
        )
        return torch.cat([own.reshape(self.batch_size, -1), shared, tail], -1)

    def obs_layout(self) -> dict[str, slice]:
        """Slices of the per-agent observation vector (``cfg.observation``'s layout,
        :func:`marl_irs.sim.rules.observation_layout`)."""
        return observation_layout(self.cfg)

    def elements_per_train(self) -> Tensor:
        """``[B, U, M]`` long: how many of each UAV's elements serve each train now."""
        if self.single is None and self._counts is not None:  # the assignment's own counts
            return self._counts.clone()
        return elements_per_train(self.train_of, self.n_uav, self.n_train)

    def elements_per_train_np(self) -> np.ndarray:
        """``[U, M]`` int64 of environment 0: :meth:`elements_per_train` in numpy."""
        u, m = self.n_uav, self.n_train
        to = self.train_of.numpy()[0]
        if u == 1:
            return np.bincount(to, minlength=m)[None]
        flat = (to.reshape(u, -1) + m * np.arange(u)[:, None]).reshape(-1)
        return np.bincount(flat, minlength=u * m).reshape(u, m)
