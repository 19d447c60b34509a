"""Typed, validated training configuration (``configs/sac.yaml`` and its groups).

:func:`train_config_from_dict` turns the Hydra node into :class:`TrainConfig`, whose ``env``
is a validated :class:`marl_irs.config.EnvConfig`. The YAML's env node also carries two
front-end keys that are not part of the scenario, ``backend`` (``batched`` | ``pettingzoo``)
and ``num_envs``: they become :attr:`TrainConfig.env_runtime` (:class:`EnvRuntimeConfig`), and
:meth:`TrainConfig.to_dict` puts them back under ``env``, so that the dict has the YAML's shape
and ``train_config_from_dict(cfg.to_dict()) == cfg``. Unknown keys, values of the wrong
type (``2.0`` or ``'4'`` for an integer, a string for a yes/no field) and out-of-range values
raise :class:`ConfigError` naming the field, before anything is built; numpy numbers are
accepted and stored as plain Python values.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import re
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

from marl_irs.config import EnvConfig, env_config_from_dict
from marl_irs.config.validate import ConfigError, check_bool, check_choice, check_number, store
from marl_irs.training.added_later import ADDED_LATER, without_added_later  # noqa: F401
from marl_irs.training.config_checks import check_combinations

BACKENDS = ("batched", "pettingzoo")
LOGGERS = ("wandb", "csv", "tensorboard", "none")
ACTIVATIONS = ("relu", "tanh", "elu")
ARCHS = ("mlp", "set")


def _field(p: str, name: str) -> str:
    return f"{p}.{name}" if p else name


def _int(obj: Any, p: str, name: str, lo: float, hi: float) -> None:
    """Check an integer field of ``obj`` (strict: no 2.0, '4', True) and store it plain."""
    value = check_number(_field(p, name), getattr(obj, name), lo=lo, hi=hi, integer=True)
    store(obj, name, value)


def _real(obj: Any, p: str, name: str, **bounds: Any) -> None:
    """Check a real field of ``obj`` and store it as a plain Python number."""
    store(obj, name, check_number(_field(p, name), getattr(obj, name), **bounds))


def _bool(obj: Any, p: str, *names: str) -> None:
    """Check yes/no fields of ``obj`` (booleans only) and store them as ``bool``."""
    for name in names:
        store(obj, name, check_bool(_field(p, name), getattr(obj, name)))


def _str(obj: Any, p: str, name: str) -> None:
    value = getattr(obj, name)
    if not isinstance(value, str):
        raise ConfigError(f"{_field(p, name)} = {value!r} must be a string")


@dataclass(frozen=True)
class NetworkConfig:
    """Actor and critics: MLPs (``torchrl.modules.MultiAgentMLP``) or set networks
    (:mod:`marl_irs.training.set_modules`)."""

    hidden: int = 256  #: units per hidden layer
    depth: int = 2  #: hidden layers
    activation: str = "relu"  #: relu | tanh | elu
    share_params: bool = True  #: one network for all UAVs (parameter sharing)
    centralised_critic: bool = True  #: critics see every UAV's observation and action
    #: mlp: one MLP over the flat observation (sized for one U and M) | set: per-token encoders
    #: and mean + max pooling over trains and other UAVs, the same parameters for any U and M
    #: (needs env.observation = relative and share_params)
    arch: str = "mlp"

    def validate(self, p: str) -> None:
        _int(self, p, "hidden", 1, 8192)
        _int(self, p, "depth", 0, 16)
        check_choice(f"{p}.activation", self.activation, ACTIVATIONS)
        _bool(self, p, "share_params", "centralised_critic")
        check_choice(f"{p}.arch", self.arch, ARCHS)
        if self.arch == "set" and not self.share_params:
            raise ConfigError(
                f"{p}.arch = 'set' needs {p}.share_params = true (one network for any number "
                "of UAVs)"
            )


@dataclass(frozen=True)
class OptimConfig:
    """SAC loss and optimisers."""

    lr_actor: float = 3e-4
    lr_critic: float = 3e-4
    lr_alpha: float = 3e-3
    gamma: float = 0.99  #: discount
    tau: float = 0.005  #: target-network soft-update rate (SoftUpdate)
    alpha_init: float = 1.0  #: initial entropy temperature
    reward_scale: float = 0.1  #: env rewards are multiplied by this before the loss
    batch_size: int = 256  #: transitions per gradient step
    updates_per_frame: float = 0.1  #: gradient steps per collected env-step (UTD ratio)
    max_grad_norm: float = 10.0  #: gradient clipping (0 = off)
    #: actor loss + ``action_l2`` x mean squared deterministic action ``tanh(loc)`` per UAV
    #: (0 = off). With ``env.action_base=greedy`` it keeps the policy at greedy's move except
    #: where the critics prefer another by more than the penalty
    action_l2: float = 0.0
    #: odd >= 5 (needs action_base=greedy, backend batched, action_l2 > 0): the penalty pulls
    #: towards the lookahead's move over this many values per axis instead (the residual to it,
    #: :mod:`marl_irs.training.imitation`); None = towards greedy's (residual 0)
    action_l2_levels: int | None = None

    def validate(self, p: str) -> None:
        for name in ("lr_actor", "lr_critic", "lr_alpha"):
            _real(self, p, name, lo=0.0, hi=1.0, lo_open=True)
        _real(self, p, "gamma", lo=0.0, hi=1.0)
        _real(self, p, "tau", lo=0.0, hi=1.0, lo_open=True)
        _real(self, p, "alpha_init", lo=0.0, hi=100.0, lo_open=True)
        _real(self, p, "reward_scale", lo=0.0, hi=1e6, lo_open=True)
        _int(self, p, "batch_size", 1, 1_000_000)
        _real(self, p, "updates_per_frame", lo=0.0, hi=64.0, lo_open=True)
        _real(self, p, "max_grad_norm", lo=0.0, hi=1e6)
        _real(self, p, "action_l2", lo=0.0, hi=1e6)
        if self.action_l2_levels is not None:
            _int(self, p, "action_l2_levels", 5, 101)
            if self.action_l2_levels % 2 == 0 or self.action_l2 <= 0:
                raise ConfigError(
                    f"{p}.action_l2_levels = {self.action_l2_levels!r} must be odd (>= 5) and"
                    f" needs {p}.action_l2 > 0 (got {self.action_l2!r}), or be null"
                )


@dataclass(frozen=True)
class CollectorConfig:
    """Data collection (``torchrl.collectors.Collector``)."""

    total_frames: int = 200_000  #: env-steps to collect in the whole run
    frames_per_batch: int | None = None  #: None = num_envs * horizon (one episode per env)
    init_random_frames: int = 10_240  #: uniformly random actions first

    def validate(self, p: str) -> None:
        _int(self, p, "total_frames", 1, 1e12)
        if self.frames_per_batch is not None:
            _int(self, p, "frames_per_batch", 1, 1e9)
        _int(self, p, "init_random_frames", 0, 1e12)


@dataclass(frozen=True)
class BufferConfig:
    """Replay buffer (``TensorDictReplayBuffer`` over ``LazyTensorStorage``)."""

    capacity: int = 300_000  #: transitions kept
    in_checkpoint: bool = True  #: save the buffer with checkpoints (exact resume)

    def validate(self, p: str) -> None:
        _int(self, p, "capacity", 1, 1e9)
        _bool(self, p, "in_checkpoint")


@dataclass(frozen=True)
class EvalConfig:
    """Evaluation on fixed held-out scenarios, deterministic actions.

    With the defaults the evaluation's numbers do not depend on the machine: ``exact`` runs
    without a wall-clock cap, bounded only by its deterministic work budget (``work_limit``).
    """

    every_batches: int = 10  #: evaluate every this many collected batches (0 = only at the end)
    random_scenarios: int = 4  #: held-out random-layout scenarios besides the paper one
    scenario_seed: int = 2024  #: seed of the held-out scenarios (never used for training)
    assignment: str = "exact"  #: assignment method during evaluation: exact|fast|equal|random
    rel_gap: float = 1e-3  #: exact solver: certified relative gap accepted, in [0, 1) as solve's
    #: exact solver: optional wall-clock cap per slot instance in seconds (> 0; None = none, the
    #: default). A cap makes evaluation results depend on machine speed and load.
    time_limit_s: float | None = None
    #: exact solver: deterministic work budget per slot instance (CP-SAT deterministic seconds,
    #: > 0; None = the solver's default); instances it stops uncertified are counted in
    #: ``eval/<set>/<controller>/uncertified_slots``
    work_limit: float | None = None
    oracle: bool = True  #: compute the DP oracle on the paper scenario (1 UAV) for the gap
    figure: bool = True  #: trajectory figure at each evaluation
    #: score every layout of both sets against its own reference planner and the greedy
    #: controller (planned once, at the start): ``eval/<set>/reference_fraction`` (mean over
    #: layouts of policy / reference) and ``eval/<set>/over_greedy``; the per-layout values go
    #: to ``summary.json``'s ``layouts``
    reference: bool = False
    #: what greedy's lookahead (and the reference's greedy candidate) plans with: None =
    #: ``assignment``; ``"fast"`` as the residual action base does (far cheaper with several
    #: UAVs, docs/results_reference.md); trajectories are still scored with ``assignment``
    greedy_assignment: str | None = None
    #: the several-UAV reference's best-response starts: ``"all"`` (hover, SU, greedy) or
    #: ``"greedy"`` (greedy's only, 2-4x cheaper at 4 x 8; docs/results_reference.md)
    reference_starts: str = "all"

    def validate(self, p: str) -> None:
        _int(self, p, "every_batches", 0, 1e9)
        _int(self, p, "random_scenarios", 0, 10_000)
        _int(self, p, "scenario_seed", 0, 2**62)
        check_choice(f"{p}.assignment", self.assignment, ("exact", "fast", "equal", "random"))
        _real(self, p, "rel_gap", lo=0.0, hi=1.0, hi_open=True)  # solve(): rel_gap in [0, 1)
        for name in ("time_limit_s", "work_limit"):
            if getattr(self, name) is not None:
                _real(self, p, name, lo=0.0, hi=1e6, lo_open=True)
        _bool(self, p, "oracle", "figure", "reference")
        if self.greedy_assignment is not None:
            check_choice(f"{p}.greedy_assignment", self.greedy_assignment, ("exact", "fast"))
        check_choice(f"{p}.reference_starts", self.reference_starts, tuple(REFERENCE_STARTS))


@dataclass(frozen=True)
class CheckpointConfig:
    """Checkpoints (``<run>/checkpoints/``, :mod:`marl_irs.training.checkpoint`)."""

    every_batches: int = 50  #: periodic checkpoint interval in batches (0 = final only)
    keep_last: int = 2  #: checkpoints kept; older ones are deleted after each successful save

    def validate(self, p: str) -> None:
        _int(self, p, "every_batches", 0, 1e9)
        _int(self, p, "keep_last", 1, 1e6)


@dataclass(frozen=True)
class LoggerConfig:
    """Logging through TorchRL's loggers."""

    backend: str = "wandb"  #: wandb | csv | tensorboard | none
    project: str = "marl-irs"  #: wandb project
    mode: str = "offline"  #: wandb mode: offline (default, sync later) | online | disabled
    progress: bool = True  #: tqdm progress bar

    def validate(self, p: str) -> None:
        check_choice(f"{p}.backend", self.backend, LOGGERS)
        _str(self, p, "project")
        check_choice(f"{p}.mode", self.mode, ("offline", "online", "disabled"))
        _bool(self, p, "progress")


@dataclass(frozen=True)
class EnvRuntimeConfig:
    """How the training env runs (the ``backend`` and ``num_envs`` keys of the YAML's ``env``
    node), as opposed to what it is (the scenario, :class:`marl_irs.config.EnvConfig`)."""

    backend: str = "batched"  #: batched (IRSUAVBatchedEnv) | pettingzoo (wrapped ParallelEnv)
    num_envs: int = 64  #: parallel environments (pettingzoo: serial copies)

    def validate(self, p: str) -> None:
        check_choice(f"{p}.backend", self.backend, BACKENDS)
        _int(self, p, "num_envs", 1, 1_000_000)


@dataclass(frozen=True)
class TrainConfig:
    """Everything ``train/sac.py`` needs, in the order of ``configs/sac.yaml``."""

    env: EnvConfig = field(default_factory=EnvConfig)  #: the scenario (YAML ``env``)
    env_runtime: EnvRuntimeConfig = field(default_factory=EnvRuntimeConfig)  #: env.backend, ...
    seed: int = 0
    threads: int = 1  #: torch threads (0 = torch's default; 1 is fastest on 2 cores)
    #: torch device of the batched env, the networks, the replay buffer and the updates: cpu |
    #: cuda | cuda:N | auto (cuda where available, else cpu). Evaluation and the pettingzoo
    #: backend run on the CPU; CP-SAT (exact) always does.
    device: str = "cpu"
    resume: str | None = None  #: run directory or checkpoint to continue from
    resume_to_new_dir: bool = False  #: continue a resumed run in a new directory (else its own)
    overwrite: bool = False  #: start in a directory holding another run's results (deletes them)
    stop_after_batches: int | None = None  #: stop early (tests: simulate a killed run)
    network: NetworkConfig = field(default_factory=NetworkConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    collector: CollectorConfig = field(default_factory=CollectorConfig)
    buffer: BufferConfig = field(default_factory=BufferConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    checkpoint: CheckpointConfig = field(default_factory=CheckpointConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)

    def __post_init__(self) -> None:
        self.env_runtime.validate("env")
        _int(self, "", "seed", 0, 2**62)
        _int(self, "", "threads", 0, 1024)
        if not isinstance(self.device, str) or not re.fullmatch(
            r"cpu|auto|cuda(:\d+)?", self.device
        ):
            raise ConfigError(
                f"device = {self.device!r} must be one of cpu, cuda, cuda:<index>, auto"
            )
        for name in ("network", "optim", "collector", "buffer", "eval", "checkpoint", "logger"):
            getattr(self, name).validate(name)
        if self.stop_after_batches is not None:
            _int(self, "", "stop_after_batches", 1, 1e12)
        check_combinations(self)
        if self.resume is not None and (not isinstance(self.resume, str) or not self.resume):
            raise ConfigError(
                f"resume = {self.resume!r} must be a run directory or checkpoint path (a string)"
                " or null"
            )
        _bool(self, "", "resume_to_new_dir", "overwrite")

    @property
    def frames_per_batch(self) -> int:
        return self.collector.frames_per_batch or self.env_runtime.num_envs * self.env.horizon

    def to_dict(self) -> dict:
        """The YAML's shape: ``env`` holds the scenario's keys and ``backend``, ``num_envs``."""
        out = dataclasses.asdict(self)
        out["env"] = {**out["env"], **out.pop("env_runtime")}
        return out

    def fingerprint(self) -> str:
        """Hash of everything that fixes parameter shapes and the learning problem.

        Checkpoints store it; resuming refuses a checkpoint whose fingerprint differs (another
        env, network or optimiser configuration). Budgets, logging and eval are excluded.
        """
        # keys added later, at the default that reproduces the behaviour before them, are left
        # out, so that older checkpoints resume (ADDED_LATER)
        env = without_added_later("env", self.env.to_dict())
        network = without_added_later("network", dataclasses.asdict(self.network))
        keep = {
            "env": env,
            "backend": self.env_runtime.backend,
            "num_envs": self.env_runtime.num_envs,
            "network": network,
            "optim": without_added_later("optim", dataclasses.asdict(self.optim)),
            "frames_per_batch": self.frames_per_batch,
            "buffer_capacity": self.buffer.capacity,
        }
        return hashlib.sha256(json.dumps(keep, sort_keys=True, default=str).encode()).hexdigest()[
            :16
        ]


#: ``EvalConfig.reference_starts`` -> the best-response starts of the several-UAV reference
REFERENCE_STARTS = {"all": ("hover", "su", "greedy"), "greedy": ("greedy",)}

_SECTIONS = {
    "network": NetworkConfig,
    "optim": OptimConfig,
    "collector": CollectorConfig,
    "buffer": BufferConfig,
    "eval": EvalConfig,
    "checkpoint": CheckpointConfig,
    "logger": LoggerConfig,
}
_IGNORED = {"hydra", "preset"}
_RUNTIME_KEYS = tuple(f.name for f in fields(EnvRuntimeConfig))  # the env node's front-end keys


def _mapping(data: Any, name: str) -> dict:
    if data is None:
        return {}
    if not isinstance(data, Mapping):
        raise ConfigError(f"{name} = {data!r} must be a mapping of keys (a YAML section)")
    return dict(data)


def _section(cls: type, data: Any, name: str) -> Any:
    data = _mapping(data, name)
    allowed = {f.name for f in fields(cls)}
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise ConfigError(
            f"{name} has unknown key(s) {unknown}: allowed keys are {sorted(allowed)}"
        )
    try:
        return cls(**data)
    except TypeError as e:  # pragma: no cover - guarded by the key check
        raise ConfigError(f"{name}: {e}") from None


def train_config_from_dict(data: Any) -> TrainConfig:
    """Build a :class:`TrainConfig` from the Hydra config (dict or OmegaConf node)."""
    try:
        from omegaconf import DictConfig, OmegaConf

        if isinstance(data, DictConfig):
            data = OmegaConf.to_container(data, resolve=True)
    except ImportError:  # pragma: no cover
        pass
    data = {k: v for k, v in _mapping(data, "the training config").items() if k not in _IGNORED}
    env_node = _mapping(data.pop("env", None), "env")
    runtime = {k: env_node.pop(k) for k in _RUNTIME_KEYS if k in env_node}
    kwargs: dict[str, Any] = {
        "env": env_config_from_dict(env_node, "env"),
        "env_runtime": EnvRuntimeConfig(**runtime),
    }
    allowed = {f.name for f in fields(TrainConfig)} - {"env", "env_runtime"}
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise ConfigError(
            f"unknown top-level key(s) {unknown}: allowed keys are {sorted(allowed | {'env'})}"
        )
    for k, v in data.items():
        kwargs[k] = _section(_SECTIONS[k], v, k) if k in _SECTIONS else v
    if kwargs.get("logger") is None:
        kwargs["logger"] = LoggerConfig()
    return TrainConfig(**kwargs)
