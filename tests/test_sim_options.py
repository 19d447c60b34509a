"""Physics options as the simulator runs them: trains moving within a slot
(``phase_update_s``) and the band shared between trains (``channel.multiuser``), on both
executors."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from marl_irs.channel import slot_averaged_rates, substep_times, train_positions_at
from marl_irs.envs import build_config
from marl_irs.sim import Simulator


def _episode(cfg, executor, steps=4, seed=0):
    sim = Simulator(cfg, 1, seed=seed, executor=executor)
    g = torch.Generator().manual_seed(seed)
    out = []
    for _ in range(steps):
        o = sim.step(torch.rand(1, cfg.n_uav, 3, generator=g) * 2 - 1)
        out.append(torch.as_tensor(o.rates_bps).double().clone())
    return torch.stack(out), sim


@pytest.mark.parametrize("n_uav", [1, 2])
def test_phase_update_executors_agree_and_match_the_channel(n_uav):
    """With phase_update_s the step's rates are the slot average of the channel function
    (recomputed here from the simulator's state), and both executors give them."""
    cfg = build_config(rate_model="coherent", phase_update_s=0.25, n_uav=n_uav)
    r_t, sim = _episode(cfg, "torch")
    r_n, _ = _episode(cfg, "numpy")
    assert torch.allclose(r_t, r_n, rtol=1e-5)
    # the last step, recomputed: the trains' state at the slot start is the simulator's state
    t, t_ref = substep_times(cfg.dt_s, cfg.phase_update_s)
    tr = sim.trains
    want = slot_averaged_rates(
        sim.bs,
        sim.uav,
        train_positions_at(tr, t),
        sim.train_of,
        cfg.channel,
        phase_trains_sub=train_positions_at(tr, t_ref),
        model="coherent",
        inter_uav=cfg.inter_uav,  # the default, incoherent: several UAVs add in power
    )
    assert torch.allclose(sim.rates_bps.double(), want.double(), rtol=1e-6)


def test_phase_update_static_trains_equal_the_slot_start_rate():
    """Trains at 0 m/s: the slot average equals the instantaneous rate (None)."""
    base = {"rate_model": "coherent", "train": {"speed_mps": 0.0}}
    r0, _ = _episode(build_config(**base), "torch")
    r1, _ = _episode(build_config(**base, phase_update_s=0.5), "torch")
    assert torch.allclose(r0, r1, rtol=1e-6)
    moving0, _ = _episode(build_config(rate_model="coherent"), "torch")
    moving1, _ = _episode(build_config(rate_model="coherent", phase_update_s=1.0), "torch")
    assert not torch.allclose(moving0, moving1, rtol=1e-3)  # moving trains: it matters


@pytest.mark.parametrize("mode", ["orthogonal", "orthogonal_full_power"])
@pytest.mark.parametrize("n_uav", [1, 2])
def test_multiuser_on_both_executors(mode, n_uav):
    """The one-environment kernels use the train's share of the band as the torch core does;
    orthogonal (total power kept) is exactly 1/M of multicast in the additive model at the
    paper's (linear) SNRs."""
    cfg = build_config(n_uav=n_uav, channel={"multiuser": mode})
    r_t, _ = _episode(cfg, "torch")
    r_n, _ = _episode(cfg, "numpy")
    assert torch.allclose(r_t, r_n, rtol=1e-5)
    if mode == "orthogonal":
        multi, _ = _episode(build_config(n_uav=n_uav), "torch")
        np.testing.assert_allclose(r_t.numpy(), multi.numpy() / cfg.n_train, rtol=1e-5)
