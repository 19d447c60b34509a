"""Multi-agent SAC training: the entry point :func:`marl_irs.training.loop.train` (which
``train/sac.py`` and the evaluation call; Hydra glue and worker processes in
:mod:`~marl_irs.training.launch`), and its parts: validated config, SAC modules, env builders,
checkpoints (``checkpoint``: pickle-free, verified files from ``safe_io`` and ``buffer_io``),
run directories (``rundir``), clean stops on signals (``signals``), loggers, evaluation and
policy loading (:func:`load_policy`)."""

from marl_irs.training.config import TrainConfig, train_config_from_dict


def load_policy(run_dir, env=None):  # noqa: ANN001, ANN201 - thin lazy re-export
    """See :func:`marl_irs.training.policy.load_policy` (``env``: run it in another
    environment config, e.g. another size for a set policy)."""
    from marl_irs.training.policy import load_policy as _load

    return _load(run_dir, env)


__all__ = ["TrainConfig", "load_policy", "train_config_from_dict"]
