"""SAC building blocks for the agent group (:data:`marl_irs.envs.GROUP`): actor, twin critics,
loss, target updates.

Everything is TorchRL: ``MultiAgentMLP`` (parameter sharing and centralised critics are its
``share_params`` / ``centralized`` switches), a ``TanhNormal`` ``ProbabilisticActor`` on
``[-1, 1]^3`` per UAV, ``SACLoss`` with two Q networks and ``SoftUpdate``. ``network.arch =
"set"`` puts the set networks of :mod:`marl_irs.training.set_modules` (any ``U`` and ``M``) in
the MLPs' place, with the same keys.
"""

from __future__ import annotations

import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.data import Bounded, Composite
from torchrl.modules import MultiAgentMLP, ProbabilisticActor, TanhNormal
from torchrl.objectives import SACLoss, SoftUpdate

from marl_irs.envs import GROUP
from marl_irs.training.config import NetworkConfig, OptimConfig
from marl_irs.training.set_modules import SetActorNet, SetCriticNet, set_sizes

OBS = (GROUP, "observation")
ACTION = (GROUP, "action")
ACTION_DIM = 3
_ACT = {"relu": nn.ReLU, "tanh": nn.Tanh, "elu": nn.ELU}


def action_spec(n_uav: int) -> Composite:
    """The unbatched multi-agent action spec: ``(GROUP, "action")`` in ``[-1, 1]^(U x 3)``."""
    action = Bounded(-1.0, 1.0, shape=(n_uav, ACTION_DIM))
    return Composite({GROUP: Composite({"action": action}, shape=(n_uav,))})


class _Concat(nn.Module):
    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        return torch.cat([obs, act], -1)


def make_actor(
    obs_dim: int, n_uav: int, net: NetworkConfig, obs_extra: int = 0
) -> ProbabilisticActor:
    """Per-UAV Gaussian policy squashed by tanh to ``[-1, 1]^3``.

    Reads ``(GROUP, "observation")`` ``[..., U, obs_dim]``, writes ``(GROUP, "action")``
    and ``(GROUP, "action_log_prob")``. Deterministic mode (evaluation) is the tanh of the mean.
    ``net.arch == "set"``: :class:`SetActorNet`, which runs on any ``U`` and ``M`` (``obs_dim``
    and ``n_uav`` only check the layout and size the action spec; ``obs_extra``: own features
    after the relative layout's tail, :func:`marl_irs.sim.observation_extra`).
    """
    if net.arch == "set":
        set_sizes(obs_dim, n_uav, obs_extra)  # a ValueError unless obs_dim is a relative layout
        mlp: nn.Module = SetActorNet(net, ACTION_DIM, obs_extra)
    else:
        mlp = MultiAgentMLP(
            n_agent_inputs=obs_dim,
            n_agent_outputs=2 * ACTION_DIM,
            n_agents=n_uav,
            centralized=False,
            share_params=net.share_params,
            depth=net.depth,
            num_cells=net.hidden,
            activation_class=_ACT[net.activation],
        )
    module = TensorDictModule(
        nn.Sequential(mlp, NormalParamExtractor()),
        in_keys=[OBS],
        out_keys=[(GROUP, "loc"), (GROUP, "scale")],
    )
    return ProbabilisticActor(
        module,
        spec=action_spec(n_uav),
        in_keys=[(GROUP, "loc"), (GROUP, "scale")],
        out_keys=[ACTION],
        distribution_class=TanhNormal,
        distribution_kwargs={"low": -1.0, "high": 1.0},
        return_log_prob=True,
        log_prob_key=(GROUP, "action_log_prob"),
    )


def make_critic(
    obs_dim: int, n_uav: int, net: NetworkConfig, obs_extra: int = 0
) -> TensorDictSequential:
    """Q(o, a) per UAV; centralised = each UAV's Q sees all UAVs' observations and actions.
    ``net.arch == "set"``: :class:`SetCriticNet` (any ``U`` and ``M``; ``obs_extra`` as in
    :func:`make_actor`)."""
    if net.arch == "set":
        set_sizes(obs_dim, n_uav, obs_extra)
        q = SetCriticNet(net, ACTION_DIM, obs_extra)
        return TensorDictSequential(
            TensorDictModule(q, in_keys=[OBS, ACTION], out_keys=[(GROUP, "state_action_value")])
        )
    mlp = MultiAgentMLP(
        n_agent_inputs=obs_dim + ACTION_DIM,
        n_agent_outputs=1,
        n_agents=n_uav,
        centralized=net.centralised_critic,
        share_params=net.share_params,
        depth=net.depth,
        num_cells=net.hidden,
        activation_class=_ACT[net.activation],
    )
    return TensorDictSequential(
        TensorDictModule(_Concat(), in_keys=[OBS, ACTION], out_keys=[(GROUP, "obs_action")]),
        TensorDictModule(
            mlp, in_keys=[(GROUP, "obs_action")], out_keys=[(GROUP, "state_action_value")]
        ),
    )


def make_loss(
    actor: ProbabilisticActor, critic: TensorDictSequential, n_uav: int, optim: OptimConfig
) -> tuple[SACLoss, SoftUpdate]:
    """``SACLoss`` (twin Q, target entropy ``-3`` per UAV) on the group keys, and its
    ``SoftUpdate``."""
    loss = SACLoss(
        actor_network=actor,
        qvalue_network=critic,
        num_qvalue_nets=2,
        loss_function="l2",
        alpha_init=optim.alpha_init,
        delay_qvalue=True,
        target_entropy=-float(ACTION_DIM),
        action_spec=action_spec(n_uav),
    )
    loss.set_keys(
        action=ACTION,
        reward=(GROUP, "reward"),
        done=(GROUP, "done"),
        terminated=(GROUP, "terminated"),
        state_action_value=(GROUP, "state_action_value"),
        log_prob=(GROUP, "action_log_prob"),
    )
    loss.make_value_estimator(gamma=optim.gamma)
    return loss, SoftUpdate(loss, tau=optim.tau)


def make_optimizer(loss: SACLoss, optim: OptimConfig) -> torch.optim.Adam:
    """One Adam with a parameter group per part (actor, critics, temperature), each its own lr."""
    return torch.optim.Adam(
        [
            {
                "params": list(loss.actor_network_params.flatten_keys().values()),
                "lr": optim.lr_actor,
            },
            {
                "params": list(loss.qvalue_network_params.flatten_keys().values()),
                "lr": optim.lr_critic,
            },
            {"params": [loss.log_alpha], "lr": optim.lr_alpha},
        ]
    )


def action_l2(loss: SACLoss, batch, target: torch.Tensor | None = None) -> torch.Tensor:
    """Mean over the batch and the UAVs of ``||tanh(loc) - target||^2``, the squared distance
    of the current actor's deterministic action from ``target [..., U, 3]`` (``None``: 0;
    ``optim.action_l2`` and ``action_l2_levels``, :mod:`marl_irs.training.imitation`;
    differentiable in the actor's parameters, as ``SACLoss`` calls its actor)."""
    with loss.actor_network_params.to_module(loss.actor_network):
        params = loss.actor_network.get_dist_params(batch.select(*loss.actor_network.in_keys))
    action = torch.tanh(params[GROUP, "loc"])
    if target is not None:
        action = action - target.to(action.dtype)
    return action.pow(2).sum(-1).mean()


def sac_losses(
    loss: SACLoss, sample, action_l2_weight: float = 0.0, target: torch.Tensor | None = None
) -> tuple:
    """The SAC loss terms of one replay ``sample`` (``loss(sample)``) and their total (actor +
    twin Q + temperature). With ``action_l2_weight > 0`` the action penalty
    (:func:`action_l2` towards ``target``, ``optim.action_l2``) is stored as
    ``out["action_l2"]`` and added, weighted, to the actor's loss first."""
    out = loss(sample)
    if action_l2_weight > 0:
        out["action_l2"] = action_l2(loss, sample, target)
        out["loss_actor"] = out["loss_actor"] + action_l2_weight * out["action_l2"]
    return out, out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]


def sac_step(
    loss: SACLoss,
    optimizer: torch.optim.Optimizer,
    target_update: SoftUpdate,
    total: torch.Tensor,
    max_grad_norm: float = 0.0,
) -> None:
    """One gradient step on ``total`` (:func:`sac_losses`): zero the gradients, backpropagate,
    clip their global norm to ``max_grad_norm`` (``> 0``; ``optim.max_grad_norm``), step the
    optimizer, then the target critics' soft update."""
    optimizer.zero_grad(set_to_none=True)
    total.backward()
    if max_grad_norm > 0:
        torch.nn.utils.clip_grad_norm_(loss.parameters(), max_grad_norm)
    optimizer.step()
    target_update.step()
