"""Names both front-ends share."""

#: the agent group of both front-ends' TorchRL keys (``("uav", "observation")``, ...); the one
#: definition, which training and evaluation import (as ``marl_irs.envs.GROUP``)
GROUP = "uav"
