"""Names both front-ends share."""

#: the agent group of both front-ends' TorchRL keys (``("uav", "observation")``, ...); the one
#: definition, which training and evaluation import (as ``marl_irs.envs.GROUP``)
GROUP = "uav"


def agent_names(n_uav: int) -> list[str]:
    """The agents ``uav_0 .. uav_{U-1}`` (PettingZoo's ``possible_agents``; the TorchRL
    ``group_map``'s members, as ``PettingZooWrapper`` names them)."""
    return [f"{GROUP}_{i}" for i in range(n_uav)]
