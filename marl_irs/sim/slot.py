"""One slot's physics for a batch: channel -> assignment -> rates (DESIGN.md §1, steps 3-5).

The single code path from positions to train rates that the simulator, the controllers and the
evaluation all call; :mod:`marl_irs.sim.scales` normalises the rewards with it.
"""

from __future__ import annotations

import dataclasses
import functools

import torch
from torch import Tensor

from marl_irs.assignment import fast_factored, solve, solve_fast_unchecked, solve_incoherent
from marl_irs.channel import (
    additive_weight_factors,
    coherent_rate,
    element_weights,
    incoherent_rate,
    slot_averaged_rates,
    substep_times,
    train_positions_at,
    train_rates,
    uav_amplitude_sums,
)
from marl_irs.config import EnvConfig
from marl_irs.geometry import TrainState
from marl_irs.scenario import Scenario, paper_scenario

__all__ = [
    "assign",
    "channel_weights",
    "elements_per_train",
    "fast_product_slot",
    "incoherent_slot",
    "incoherent_uavs",
    "paper_template",
    "static_mean_rate",
    "slot_averaged",
    "slot_rates",
    "slot_rates_and_counts",
]


def incoherent_uavs(cfg: EnvConfig) -> bool:
    """Whether the train rates add the UAVs' signals in power: ``cfg.inter_uav="incoherent"``
    with several UAVs in the coherent model (docs/model.md, "Combining across UAVs")."""
    return cfg.rate_model == "coherent" and cfg.inter_uav == "incoherent" and cfg.n_uav > 1


def channel_weights(cfg: EnvConfig, bs: Tensor, uavs: Tensor, trains: Tensor) -> Tensor:
    """Assignment weights ``[..., U*N, M]`` of ``cfg``'s channel and rate model
    (:func:`marl_irs.channel.element_weights`)."""
    return element_weights(bs, uavs, trains, cfg.channel, cfg.rate_model)


def assign(
    weights: Tensor,
    method: str,
    *,
    rel_gap: float = 0.0,
    seed: int | None = None,
    time_limit_s: float | None = None,
    work_limit: float | None = None,
    return_served: bool = False,
) -> Tensor | tuple[Tensor, Tensor]:
    """``train_of [..., N]`` (long) from :func:`marl_irs.assignment.solve` for weights
    ``[..., N, M]`` (batch dimensions flattened into one batched call); with ``return_served``
    also the served weight ``[..., M]`` of every train (``Assignment.served``)."""
    n, m = weights.shape[-2:]
    batch = weights.shape[:-2]
    flat = weights if len(batch) <= 1 else weights.reshape(-1, n, m)
    if method == "fast" and flat.is_floating_point():  # channel weights: finite and >= 0
        a = solve_fast_unchecked(flat)
    else:
        if method == "exact":
            kw = {"rel_gap": rel_gap, "time_limit_s": time_limit_s}
            if work_limit is not None:
                kw["work_limit"] = work_limit
        else:
            kw = {"seed": seed} if method == "random" else {}
        a = solve(flat, method, **kw)
    train_of = a.train_of.reshape(*batch, n)
    if return_served:
        return train_of, a.served.reshape(*batch, m)
    return train_of


def slot_rates(
    cfg: EnvConfig,
    bs: Tensor,
    uavs: Tensor,
    trains: Tensor,
    *,
    method: str | None = None,
    seed: int | None = None,
) -> tuple[Tensor, Tensor]:
    """Train rates ``[..., M]`` (bit/s) and the assignment ``train_of [..., U*N]`` of one slot.

    The rates are :func:`marl_irs.channel.rates_from_weights` of the assignment: the served
    weight ``sum_n 1[train_of[n] = m] w[n, m]`` (which the solver returns) for the additive
    model, :func:`~marl_irs.channel.coherent_rate` of it for the coherent one, and
    :func:`~marl_irs.channel.train_rates` with quantised phases if ``cfg.phase_bits`` is set.

    Args:
        bs ``[..., 3]``, uavs ``[..., U, 3]``, trains ``[..., M, 3]`` (broadcastable batches).
        method: assignment method (default ``cfg.assignment``).
        seed: seed of the ``random`` assignment.
    """
    rates, train_of, _ = slot_rates_and_counts(cfg, bs, uavs, trains, method, seed)
    return rates, train_of


def slot_rates_and_counts(
    cfg: EnvConfig, bs: Tensor, uavs: Tensor, trains: Tensor, method: str | None, seed: int | None
) -> tuple[Tensor, Tensor, Tensor | None]:
    """:func:`slot_rates`, with each UAV's elements per train ``[B, U, M]`` (long) where the
    assignment hands them over (the one-UAV ``fast`` slot), else ``None``."""
    method = method or cfg.assignment
    if incoherent_uavs(cfg):  # several UAVs whose signals add in power
        return incoherent_slot(cfg, bs, uavs, trains, method, seed)
    if method == "fast" and cfg.rate_model == "additive" and cfg.phase_bits is None:
        out = fast_product_slot(cfg, bs, uavs, trains)
        if out is not None:
            return out
    w = channel_weights(cfg, bs, uavs, trains)
    train_of, served = assign(
        w,
        method,
        rel_gap=cfg.assignment_rel_gap,
        seed=seed,
        time_limit_s=cfg.assignment_time_limit_s,
        work_limit=cfg.assignment_work_limit,
        return_served=True,
    )
    if cfg.rate_model == "coherent" and cfg.phase_bits is not None:
        rates = train_rates(bs, uavs, trains, train_of, cfg.channel, "coherent", cfg.phase_bits)
    elif cfg.rate_model == "coherent":
        rates = coherent_rate(served, cfg.channel)
    else:
        rates = served
    return rates, train_of, None


def incoherent_slot(
    cfg: EnvConfig, bs: Tensor, uavs: Tensor, trains: Tensor, method: str, seed: int | None
) -> tuple[Tensor, Tensor, None]:
    """:func:`slot_rates_and_counts` where several UAVs' signals add in power
    (:func:`incoherent_uavs`; docs/model.md, "Combining across UAVs"): ``fast`` and ``exact``
    by :func:`marl_irs.assignment.solve_incoherent` on the coherent weights, ``equal`` and
    ``random`` as on every path (:func:`assign`); the rates
    ``B log2(1 + sum_u S_um^2)`` of the UAVs' amplitude sums
    (:func:`~marl_irs.channel.incoherent_rate`; with ``cfg.phase_bits`` the magnitudes of the
    quantised complex sums, :func:`~marl_irs.channel.train_rates`)."""
    w = channel_weights(cfg, bs, uavs, trains)
    n, m = w.shape[-2:]
    n_uav = uavs.shape[-2]
    if method in ("fast", "exact"):
        kw = {
            "rel_gap": cfg.assignment_rel_gap,
            "time_limit_s": cfg.assignment_time_limit_s,
            "work_limit": cfg.assignment_work_limit,
        }
        a = solve_incoherent(
            w.reshape(-1, n, m), n_uav, method, **(kw if method == "exact" else {})
        )
        train_of = a.train_of.reshape(*w.shape[:-2], n)
    else:
        train_of = assign(w, method, seed=seed)
    if cfg.phase_bits is not None:
        p = cfg.channel
        rates = train_rates(bs, uavs, trains, train_of, p, "coherent", cfg.phase_bits, "incoherent")
    else:
        rates = incoherent_rate(uav_amplitude_sums(w, train_of, n_uav), cfg.channel)
    return rates, train_of, None


def fast_product_slot(
    cfg: EnvConfig, bs: Tensor, uavs: Tensor, trains: Tensor
) -> tuple[Tensor, Tensor, Tensor] | None:
    """:func:`slot_rates` with the ``fast`` assignment and the additive model, from the
    weights' product form (the batched training default), for one or several UAVs per
    environment: the channel's per-element factor is reduced where it is computed, one row per
    UAV (:func:`marl_irs.channel.additive_weight_factors`,
    :func:`marl_irs.assignment.fast_factored`: class counts per UAV and train), so the
    ``[B, U*N, M]`` weights are never written out and read back. The same rates and
    assignment as ``solve(channel_weights(...), "fast")`` to float rounding
    (tests/test_sim.py); instances with a UAV whose elements are not one class (a UAV very
    close to a train) are solved on their weights. ``None`` where this does not apply
    (broadcast batches, the far-field channel, small batches, gradients): :func:`slot_rates`
    then takes the general path. Returns the rates ``[B, M]``, ``train_of [B, U*N]`` and the
    elements per UAV and train ``[B, U, M]``.
    """
    if uavs.dim() != 3 or bs.dim() != 2 or trains.dim() != 3:
        return None
    if not (bs.shape[0] == uavs.shape[0] == trains.shape[0]):
        return None
    f = additive_weight_factors(bs, uavs, trains, cfg.channel)
    if f is None:
        return None
    n_uav = uavs.shape[1]
    # done with f.x before any channel call
    train_of, served, counts, one_class = fast_factored(f, n_uav)
    counts = counts.long()
    if not bool(one_class.all()):
        rows = torch.nonzero(~one_class).squeeze(1)
        a = solve_fast_unchecked(channel_weights(cfg, bs[rows], uavs[rows], trains[rows]))
        train_of[rows] = a.train_of
        served[rows] = a.served
        counts[rows] = elements_per_train(a.train_of, n_uav, counts.shape[-1])
    return served, train_of, counts


def elements_per_train(train_of: Tensor, n_uav: int, n_train: int) -> Tensor:
    """``[B, U, M]`` long: how many of each UAV's elements ``train_of [B, U*N]`` gives each
    train."""
    to = train_of.reshape(train_of.shape[0], n_uav, -1)
    out = torch.zeros(to.shape[0], n_uav, n_train, dtype=torch.long, device=to.device)
    return out.scatter_add_(-1, to, torch.ones_like(to))


@functools.lru_cache(maxsize=64)
def paper_template(cfg: EnvConfig, dtype: torch.dtype, device: str) -> Scenario:
    """The paper scenario of ``cfg`` (B = 1), computed once per process (its schedule search
    takes ~0.1 s). Never mutated: callers expand or clone it."""
    return paper_scenario(cfg, 1, dtype, device)


def static_mean_rate(
    cfg: EnvConfig,
    bs_m: Tensor,
    uav_m: Tensor,
    trains: TrainState,
    floor: float = 1e-9,
    chunk: int = 4096,
) -> Tensor:
    """``[B]``: the mean ``R̄(k)``, ``k = 1..horizon``, of UAVs hovering at ``uav_m [B, U, 3]``
    while the trains of ``trains`` (their state at ``k = 0``) run their schedule, ``fast``
    assignment, floored at ``floor * bandwidth`` (never 0). Evaluated in chunks of ``chunk``
    (layout, slot) instances."""
    b, h = bs_m.shape[0], cfg.horizon
    ks = torch.arange(1, h + 1, dtype=trains.s_m.dtype, device=trains.s_m.device)
    rows = torch.arange(b, device=bs_m.device).repeat_interleave(h)  # (layout, slot) pairs
    steps = ks.repeat(b)
    total = torch.zeros(b, dtype=torch.float64, device=bs_m.device)
    for r, k in zip(rows.split(chunk), steps.split(chunk)):
        t = TrainState(
            trains.vertices[r],
            trains.cum_len[r],
            trains.track_of[r],
            trains.s_m[r] + trains.v_mps[r] * (k[:, None] * cfg.dt_s),
            trains.v_mps[r],
        )
        pos, _ = t.positions()
        rates, _ = slot_rates(cfg, bs_m[r], uav_m[r], pos, method="fast")
        total.index_add_(0, r, rates.amin(-1).double())
    return (total / h).clamp_min(floor * cfg.channel.bandwidth_hz)


def slot_averaged(
    cfg: EnvConfig, bs: Tensor, uavs: Tensor, trains: TrainState, train_of: Tensor
) -> Tensor:
    """Train rates ``[B, M]`` (bit/s) averaged over the slot with ``cfg.phase_update_s``
    (docs/model.md, "Trains moving within a slot"): the slot's assignment ``train_of`` kept, the
    trains moving along their tracks (``trains``: their state at the slot start) and the
    phases refreshed every ``phase_update_s`` for the positions at that refresh
    (:func:`marl_irs.channel.slot_averaged_rates` at the sample times of
    :func:`marl_irs.channel.substep_times`). ``trains`` may hold numpy arrays (the
    one-environment step): they are viewed as tensors."""
    trains = TrainState(
        *(torch.as_tensor(getattr(trains, f.name)) for f in dataclasses.fields(TrainState))
    )
    t, t_ref = substep_times(cfg.dt_s, cfg.phase_update_s)
    return slot_averaged_rates(
        bs,
        uavs,
        train_positions_at(trains, t),
        train_of,
        cfg.channel,
        phase_trains_sub=train_positions_at(trains, t_ref),
        model=cfg.rate_model,
        phase_bits=cfg.phase_bits,
        inter_uav="incoherent" if incoherent_uavs(cfg) else "coherent",
    )
