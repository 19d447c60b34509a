"""One episode of a controller on any front-end, recorded slot by slot (:func:`rollout`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import torch
from torch import Tensor

from marl_irs.controllers.base import sim_of
from marl_irs.sim import Simulator

__all__ = ["RolloutResult", "best_per_env", "rollout"]


@dataclass
class RolloutResult:
    """One episode per environment.

    Attributes (``K`` slots run, ``B`` environments):
        min_rate_bps: ``[K, B]`` ``R̄(k)`` in bit/s (``nan`` after an environment's episode ended).
        rates_bps: ``[K, B, M]`` train rates.
        reward: ``[K, B]`` rewards (``nan`` after the end).
        positions: ``[K+1, B, U, 3]`` UAV positions from slot 0.
        alive: ``[K, B]`` the slot belongs to the episode.
    """

    min_rate_bps: Tensor
    rates_bps: Tensor
    reward: Tensor
    positions: Tensor
    alive: Tensor

    @property
    def objective(self) -> Tensor:
        """``sum_k R̄(k)`` per environment (bit/s)."""
        return torch.where(self.alive, self.min_rate_bps, torch.zeros_like(self.min_rate_bps)).sum(
            0
        )

    @property
    def episode_return(self) -> Tensor:
        """``sum_k r(k)`` per environment (the rewards of the episode's slots)."""
        return torch.where(self.alive, self.reward, torch.zeros_like(self.reward)).sum(0)


def best_per_env(first: RolloutResult, second: RolloutResult) -> RolloutResult:
    """Per environment, the episode of ``first`` or of ``second`` with the higher
    ``sum_k R̄(k)`` (``first`` on ties): the two rollouts of the same environments, every field
    taken from the winner."""
    take = second.objective > first.objective  # [B]

    def pick(a: Tensor, b: Tensor) -> Tensor:
        return torch.where(take.view(1, -1, *([1] * (a.dim() - 2))), b, a)

    return RolloutResult(
        **{f.name: pick(getattr(first, f.name), getattr(second, f.name)) for f in fields(first)}
    )


def _live_or_nan(x: Tensor, live: Tensor) -> Tensor:
    """``x`` (float64, on the CPU) where ``live``, ``nan`` after the episode's end."""
    x = x.double().cpu()
    return torch.where(live, x, torch.full_like(x, math.nan))


def rollout(
    target,
    controller,
    *,
    seed: int | None = None,
    reset: bool = True,
    max_steps: int | None = None,
) -> RolloutResult:
    """Run ``controller`` for one episode on a Simulator, an IRSUAVParallelEnv or an
    IRSUAVBatchedEnv (through that front-end's own API) and record R̄(k) per slot."""
    sim = sim_of(target)
    max_steps = sim.horizon if max_steps is None else max_steps
    if isinstance(target, Simulator):
        kind = "sim"
    else:
        kind = "pz" if hasattr(target, "possible_agents") else "torchrl"
    td = None
    if reset:
        if kind == "sim":
            sim.reset(seed=seed)
        elif kind == "pz":
            target.reset(seed=seed)
        else:
            if seed is not None:
                target.set_seed(seed)
            td = target.reset()
    if kind == "torchrl":
        from torchrl.envs.utils import step_mdp

        if td is None:
            td = target.reset()
    mins, rates, rewards, alive = [], [], [], []
    pos = [sim.uav.clone()]
    ended = sim.done.clone()
    for _ in range(max_steps):
        if bool(ended.all()):
            break
        action = controller(sim)
        if kind == "sim":
            out = sim.step(action)
            r, mr, rt, done = out.reward, out.min_rate_bps, out.rates_bps, out.done
        elif kind == "pz":
            agents = list(target.agents)
            acts = {
                a: action[0, i].detach().cpu().numpy()
                for i, a in enumerate(target.possible_agents)
                if a in agents
            }
            _, rew, term, trunc, infos = target.step(acts)
            a0 = agents[0]
            r = torch.tensor([rew[a0]], dtype=torch.float64)
            mr = torch.tensor([float(infos[a0]["min_rate"])], dtype=torch.float64)
            rt = torch.as_tensor(infos[a0]["rates"], dtype=torch.float64).unsqueeze(0)
            done = torch.tensor([term[a0] or trunc[a0]])
        else:
            td.set(("uav", "action"), action.to(torch.float32))
            td = target.step(td)
            nxt = td.get("next")
            r = nxt.get(("uav", "reward"))[:, 0, 0]
            mr = nxt.get(("uav", "info", "min_rate"))[:, 0]
            rt = nxt.get(("uav", "info", "rates"))[:, 0]
            done = nxt.get("done")[:, 0]
            td = step_mdp(td)
        live = ~ended
        mins.append(_live_or_nan(mr, live))
        rewards.append(_live_or_nan(r, live))
        rates.append(rt.double().cpu())
        alive.append(live.cpu())
        pos.append(sim.uav.clone())
        ended = ended | done.to(ended.device)
    return RolloutResult(
        torch.stack(mins),
        torch.stack(rates),
        torch.stack(rewards),
        torch.stack(pos),
        torch.stack(alive),
    )
