"""Set-structured actor and critic bodies (``network.arch = "set"``): the same parameters for
any number of trains ``M`` and UAVs ``U``.

They read the relative observation (``env.observation = "relative"``,
:func:`marl_irs.sim.rules.relative_observation`): per agent ``u`` a vector
``[self (7) | M train tokens (6 each) | U-1 other-UAV tokens (4 each) | tail (2)]``
(:data:`marl_irs.sim.rules.RELATIVE_TOKENS`). ``U`` is the observation's agent dimension and
``M = (D - 7 - 4 (U-1) - 2) / 6`` (:func:`split_tokens`), so nothing in a module depends on
either.

Observation encoder (:class:`SetEncoder`), per agent::

    e_u = [self_u, tail_u, pool_m phi_t(train token m), pool_j phi_o(other-UAV token j)]

with ``phi_t``, ``phi_o`` MLPs applied to every token alike (one hidden layer, ``w =
max(8, hidden // 4)`` units and outputs: the tokens are small, and a quarter of the width keeps
an update within ~3x of the MLP's) and ``pool`` the mean and the element-wise max over the set
(``2 w`` values; an empty set, e.g. no other UAV, pools to zeros). Mean and max, unlike a sum,
keep their scale when the set grows, which is what lets a policy trained at one size run at
another. Both are symmetric functions of the tokens, so
permuting the trains, or the other UAVs, leaves ``e_u`` unchanged (DeepSets, Zaheer et al.
2017).

Actor (:class:`SetActorNet`): ``MLP(e_u) -> (loc, scale)`` of SAC's ``TanhNormal`` per UAV,
shared by all UAVs (permuting the UAVs permutes the actions). Critic (:class:`SetCriticNet`):
``Q_u = MLP([e_u, a_u, pool_{j != u} psi([e_j, a_j])])`` (``psi``: one hidden layer of ``w``
units, like the token encoders): centralised (each UAV's value sees
every UAV's observation encoding and action) but symmetric in the other UAVs and of no fixed
size; ``centralised_critic = false`` drops the pooled term (``Q_u(o_u, a_u)``).
"""

from __future__ import annotations

import torch
from torch import Tensor, nn
from torchrl.modules import MLP

from marl_irs.sim.rules import RELATIVE_TOKENS
from marl_irs.training.config import NetworkConfig

__all__ = [
    "SetActorNet",
    "SetCriticNet",
    "SetEncoder",
    "pool",
    "pool_others",
    "set_sizes",
    "split_tokens",
    "token_width",
]

_ACT = {"relu": nn.ReLU, "tanh": nn.Tanh, "elu": nn.ELU}
K = RELATIVE_TOKENS


def set_sizes(obs_dim: int, n_uav: int, extra: int = 0) -> int:
    """The number of trains ``M`` of a relative observation of ``obs_dim`` values per agent and
    ``n_uav`` agents, ending with ``extra`` own features after the tail (the greedy move of
    ``env.action_base = "greedy"``: :func:`marl_irs.sim.observation_extra`); a ``ValueError``
    if ``obs_dim`` is no such layout."""
    fixed = K.self_dim + K.tail_dim + extra + K.other_dim * (n_uav - 1)
    rest = obs_dim - fixed
    if n_uav < 1 or rest < K.train_dim or rest % K.train_dim:
        raise ValueError(
            f"an observation of {obs_dim} values per agent with U = {n_uav} agents is not the "
            f"relative layout {K.self_dim} + {K.train_dim} M + {K.other_dim} (U-1) + "
            f"{K.tail_dim} + {extra} (M >= 1 trains): set networks need env.observation = "
            "'relative'"
        )
    return rest // K.train_dim


def split_tokens(obs: Tensor, extra: int = 0) -> tuple[Tensor, Tensor, Tensor]:
    """``obs [..., U, D]`` -> own features with the tail and the ``extra`` ones
    ``[..., U, 9 + extra]``, train tokens ``[..., U, M, 6]`` and other-UAV tokens
    ``[..., U, U-1, 4]``."""
    u, d = obs.shape[-2], obs.shape[-1]
    m = set_sizes(d, u, extra)
    lead = obs.shape[:-1]
    a = K.self_dim
    b = a + K.train_dim * m
    c = b + K.other_dim * (u - 1)
    own = torch.cat([obs[..., :a], obs[..., c:]], -1)
    trains = obs[..., a:b].reshape(*lead, m, K.train_dim)
    others = obs[..., b:c].reshape(*lead, u - 1, K.other_dim)
    return own, trains, others


def pool(x: Tensor) -> Tensor:
    """Mean and element-wise max over the set dimension: ``[..., n, h] -> [..., 2h]``; an
    empty set (``n = 0``) gives zeros."""
    if x.shape[-2] == 0:
        return x.new_zeros((*x.shape[:-2], 2 * x.shape[-1]))
    return torch.cat([x.mean(-2), x.amax(-2)], -1)


def pool_others(x: Tensor) -> Tensor:
    """For every agent ``u``, :func:`pool` over the other agents ``j != u``:
    ``[..., U, h] -> [..., U, 2h]`` (zeros for one agent)."""
    u = x.shape[-2]
    if u == 1:
        return x.new_zeros((*x.shape[:-1], 2 * x.shape[-1]))
    mean = (x.sum(-2, keepdim=True) - x) / (u - 1)
    self_mask = torch.eye(u, dtype=torch.bool, device=x.device).unsqueeze(-1)  # [u, j, 1]
    others = torch.where(self_mask, float("-inf"), x.unsqueeze(-3))  # [..., u, j, h]
    return torch.cat([mean, others.amax(-2)], -1)


def token_width(net: NetworkConfig) -> int:
    """``w``, the units of the token encoders and of their outputs (module docstring)."""
    return max(8, net.hidden // 4)


def _mlp(n_in: int, n_out: int, depth: int, net: NetworkConfig, width: int | None = None) -> MLP:
    return MLP(
        in_features=n_in,
        out_features=n_out,
        depth=depth,
        num_cells=net.hidden if width is None else width,
        activation_class=_ACT[net.activation],
    )


class SetEncoder(nn.Module):
    """``[..., U, D]`` relative observations -> ``[..., U, out_dim]`` per-agent encodings,
    symmetric in the trains and in the other UAVs (module docstring); ``out_dim = 9 + extra +
    4 w`` (``extra``: own features after the tail, :func:`set_sizes`)."""

    def __init__(self, net: NetworkConfig, extra: int = 0) -> None:
        super().__init__()
        self.extra = int(extra)
        w = token_width(net)
        self.train_token = _mlp(K.train_dim, w, 1, net, w)
        self.other_token = _mlp(K.other_dim, w, 1, net, w)
        self.out_dim = K.self_dim + K.tail_dim + self.extra + 4 * w

    def forward(self, obs: Tensor) -> Tensor:
        own, trains, others = split_tokens(obs, self.extra)
        return torch.cat([own, pool(self.train_token(trains)), pool(self.other_token(others))], -1)


class SetActorNet(nn.Module):
    """``[..., U, D] -> [..., U, 2 * action_dim]`` (loc and the scale's pre-activation, for
    ``NormalParamExtractor``), one network for every UAV."""

    def __init__(self, net: NetworkConfig, action_dim: int, extra: int = 0) -> None:
        super().__init__()
        self.encoder = SetEncoder(net, extra)
        self.head = _mlp(self.encoder.out_dim, 2 * action_dim, net.depth, net)

    def forward(self, obs: Tensor) -> Tensor:
        return self.head(self.encoder(obs))


class SetCriticNet(nn.Module):
    """``Q_u`` of every UAV ``[..., U, 1]`` from observations ``[..., U, D]`` and actions
    ``[..., U, action_dim]`` (module docstring)."""

    def __init__(self, net: NetworkConfig, action_dim: int, extra: int = 0) -> None:
        super().__init__()
        self.encoder = SetEncoder(net, extra)
        e = self.encoder.out_dim + action_dim
        self.centralised = net.centralised_critic
        w = token_width(net)
        self.agent_token = _mlp(e, w, 1, net, w) if self.centralised else None
        width = e + (2 * w if self.centralised else 0)
        self.head = _mlp(width, 1, net.depth, net)

    def forward(self, obs: Tensor, action: Tensor) -> Tensor:
        x = torch.cat([self.encoder(obs), action], -1)
        if self.agent_token is not None:
            x = torch.cat([x, pool_others(self.agent_token(x))], -1)
        return self.head(x)
