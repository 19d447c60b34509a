"""Environment front-ends over :class:`marl_irs.sim.Simulator`.

* :class:`IRSUAVParallelEnv`: PettingZoo ``ParallelEnv`` (one scenario, agents ``uav_i``).
* :class:`IRSUAVBatchedEnv`: TorchRL ``EnvBase`` with ``batch_size=[B]``, group ``"uav"``.
"""

from marl_irs.config import build_config
from marl_irs.envs.keys import GROUP
from marl_irs.envs.pettingzoo_env import IRSUAVParallelEnv

__all__ = ["GROUP", "IRSUAVBatchedEnv", "IRSUAVParallelEnv", "build_config"]


def __getattr__(name: str):
    # TorchRL is imported lazily: it is slow to import and prints deprecation warnings
    if name == "IRSUAVBatchedEnv":
        from marl_irs.envs.torchrl_env import IRSUAVBatchedEnv

        return IRSUAVBatchedEnv
    raise AttributeError(f"module 'marl_irs.envs' has no attribute {name!r}")
