"""One multi-agent SAC training run, readable top to bottom (TorchRL sota-implementations style):
config -> env -> modules -> replay buffer -> resume -> collector -> evaluation and logging ->
loop -> final evaluation -> save.

:func:`train` is the training entry point: ``train/sac.py`` (Hydra) and the evaluation
(:mod:`marl_irs.training.launch`) both call it. A run directory receives ``config.yaml``,
``config.json`` (:meth:`TrainConfig.to_dict`), ``checkpoints/``, ``policy.pt``, ``figures/``,
the logger's files and ``summary.json``.
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path

import torch
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs.utils import ExplorationType

from marl_irs.envs import GROUP
from marl_irs.training import checkpoint as ckpt
from marl_irs.training.config import TrainConfig
from marl_irs.training.envs import (
    env_rng_state,
    make_env,
    min_rate_of,
    observation_dim,
    set_env_rng_state,
)
from marl_irs.training.evaluation import Evaluator, save_figure
from marl_irs.training.loggers import close_logger, log_image, log_metrics, make_logger
from marl_irs.training.modules import make_actor, make_critic, make_loss, make_optimizer
from marl_irs.training.progress import Progress

log = logging.getLogger("train.sac")  # the script's logger name: train/sac.py's log lines

LOSS_TERMS = ("loss_actor", "loss_qvalue", "loss_alpha", "alpha", "entropy")


def config_yaml(cfg: TrainConfig) -> str:
    """``cfg`` as YAML, in the shape of ``configs/sac.yaml`` (for runs not composed by Hydra)."""
    from omegaconf import OmegaConf

    return OmegaConf.to_yaml(OmegaConf.create(json.loads(json.dumps(cfg.to_dict()))))


def train(cfg: TrainConfig, run_dir: Path, *, yaml_text: str | None = None) -> dict:
    """One training run of ``cfg`` writing into ``run_dir``; returns ``summary.json``'s dict.

    ``yaml_text`` is written as ``config.yaml`` (``train/sac.py``: the composed Hydra config);
    ``None`` writes :func:`config_yaml` of ``cfg``.
    """
    # ---------------------------------------------------------------- config
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "config.yaml").write_text(config_yaml(cfg) if yaml_text is None else yaml_text)
    (run_dir / "config.json").write_text(json.dumps(cfg.to_dict(), indent=1, default=str))
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    n_uav = cfg.env.n_uav

    # ---------------------------------------------------------------- env
    env = make_env(cfg, seed=cfg.seed)
    obs_dim = observation_dim(env)

    # ---------------------------------------------------------------- modules
    actor = make_actor(obs_dim, n_uav, cfg.network)
    critic = make_critic(obs_dim, n_uav, cfg.network)
    loss, target_update = make_loss(actor, critic, n_uav, cfg.optim)
    optimizer = make_optimizer(loss, cfg.optim)

    # ---------------------------------------------------------------- replay buffer
    buffer = TensorDictReplayBuffer(
        storage=LazyTensorStorage(cfg.buffer.capacity), batch_size=cfg.optim.batch_size
    )

    # ---------------------------------------------------------------- resume
    counters = {"batches": 0, "frames": 0, "updates": 0, "wall_s": 0.0}
    state = None
    if cfg.resume:
        state, where = ckpt.load_checkpoint(cfg.resume)
        ckpt.check_compatible(state, cfg.fingerprint(), cfg.to_dict(), where)
        ckpt.load_state_dict_checked(loss, state["loss"], "networks", where)
        optimizer.load_state_dict(state["optimizer"])
        counters.update(state["counters"])
        if (where / ckpt.BUFFER_DIR).exists():
            buffer.loads(where / ckpt.BUFFER_DIR)
        log.info("resumed from %s at %d frames", where, counters["frames"])

    # ---------------------------------------------------------------- collector
    fpb = cfg.frames_per_batch
    left = max(cfg.collector.total_frames - counters["frames"], 1)
    remaining = -(-left // fpb) * fpb  # whole batches
    collector = Collector(
        env,
        actor,
        frames_per_batch=fpb,
        total_frames=remaining,
        init_random_frames=max(0, cfg.collector.init_random_frames - counters["frames"]),
        reset_at_each_iter=True,  # one batch = one episode per env: resumable at batch boundaries
        exploration_type=ExplorationType.RANDOM,
        auto_register_policy_transforms=False,  # the actor is stateless: no InitTracker needed
    )
    if state is not None:  # restore RNG streams after the collector's own initial reset
        torch.set_rng_state(state["torch_rng"])
        set_env_rng_state(env, state["env_rng"])

    # ---------------------------------------------------------------- evaluation + logging
    evaluator = Evaluator(cfg)
    logger = make_logger(cfg.logger, run_dir, run_dir.name, hparams=cfg.to_dict())
    progress = Progress(cfg.collector.total_frames, counters["frames"], enabled=cfg.logger.progress)
    last_eval: dict[str, float] = {}

    def evaluate() -> dict[str, float]:
        metrics, figure = evaluator.run(actor)
        metrics["eval/wall_s"] = time.perf_counter() - t_start  # training time to this evaluation
        step = counters["frames"]
        log_metrics(logger, metrics, step)
        if figure is not None:
            save_figure(figure, run_dir / "figures" / f"eval_{step:09d}.png")
            log_image(logger, "eval/trajectory", figure, step)
        return metrics

    def save(tag: str) -> None:
        state = {
            "fingerprint": cfg.fingerprint(),
            "config_json": json.dumps(cfg.to_dict(), default=str),
            "loss": loss.state_dict(),
            "optimizer": optimizer.state_dict(),
            "counters": dict(counters),
            "torch_rng": torch.get_rng_state(),
            "env_rng": env_rng_state(env),
        }
        kept = buffer if cfg.buffer.in_checkpoint else None
        ckpt.save_checkpoint(run_dir, tag, state=state, buffer=kept)
        torch.save(actor.state_dict(), run_dir / "policy.pt")

    # ---------------------------------------------------------------- loop
    n_updates = max(1, round(cfg.frames_per_batch * cfg.optim.updates_per_frame))
    t_start = time.perf_counter() - counters["wall_s"]
    batches_this_process = 0
    t_prev = time.perf_counter()
    for data in collector:
        t_batch = time.perf_counter()
        collect_s = t_batch - t_prev
        counters["batches"] += 1
        counters["frames"] += data.numel()
        buffer.extend(data.reshape(-1))

        train_metrics: dict[str, float] = {}
        if counters["frames"] >= cfg.collector.init_random_frames:
            sums = dict.fromkeys(LOSS_TERMS, 0.0)
            for _ in range(n_updates):
                out = loss(buffer.sample())
                total = out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]
                optimizer.zero_grad(set_to_none=True)
                total.backward()
                if cfg.optim.max_grad_norm > 0:
                    torch.nn.utils.clip_grad_norm_(loss.parameters(), cfg.optim.max_grad_norm)
                optimizer.step()
                target_update.step()
                counters["updates"] += 1
                for k in sums:
                    sums[k] += float(out[k].detach())
            train_metrics = {f"train/{k}": v / n_updates for k, v in sums.items()}
        update_s = time.perf_counter() - t_batch
        train_metrics.update(
            {
                "train/reward": float(data["next", GROUP, "reward"].mean()),
                "train/min_rate_bps": float(min_rate_of(data).mean()),
                "train/collect_frames_per_s": data.numel() / max(collect_s, 1e-9),
                "train/updates_per_s": (n_updates / update_s) if train_metrics else 0.0,
                "train/frames_per_s": data.numel() / max(collect_s + update_s, 1e-9),
                "train/updates": counters["updates"],
            }
        )
        counters["wall_s"] = time.perf_counter() - t_start
        log_metrics(logger, train_metrics, counters["frames"])

        if cfg.eval.every_batches and counters["batches"] % cfg.eval.every_batches == 0:
            last_eval = evaluate()
        if cfg.checkpoint.every_batches and counters["batches"] % cfg.checkpoint.every_batches == 0:
            save(f"step_{counters['batches']:06d}")
        progress.update(
            counters["frames"],
            train_metrics["train/frames_per_s"],
            last_eval.get("eval/policy/sum_min_rate_bps"),
        )
        batches_this_process += 1
        if cfg.stop_after_batches is not None and batches_this_process >= cfg.stop_after_batches:
            log.info("stopping after %d batches (stop_after_batches)", batches_this_process)
            break
        if counters["frames"] >= cfg.collector.total_frames:
            break
        t_prev = time.perf_counter()
    collector.shutdown()
    progress.close()

    # ---------------------------------------------------------------- final evaluation + save
    finished = counters["frames"] >= cfg.collector.total_frames
    final = evaluate()
    save("final" if finished else f"step_{counters['batches']:06d}")
    summary = {
        "finished": finished,
        "frames": counters["frames"],
        "batches": counters["batches"],
        "updates": counters["updates"],
        "wall_time_s": counters["wall_s"],
        "seed": cfg.seed,
        "n_uav": cfg.env.n_uav,
        "n_train": cfg.env.n_train,
        "fingerprint": cfg.fingerprint(),
        "eval": final,
    }
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=1))
    close_logger(logger)
    rates = {k: v for k, v in final.items() if k.endswith("sum_min_rate_bps")}
    log.info("done: %s", json.dumps(rates))
    return summary
