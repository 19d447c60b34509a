"""One multi-agent SAC training run, readable top to bottom (TorchRL sota-implementations style):
config -> env -> modules -> replay buffer -> resume -> collector -> evaluation and logging ->
loop -> final evaluation -> save.

:func:`train` is the training entry point: ``train/sac.py`` (Hydra) and the evaluation
(:mod:`marl_irs.training.launch`) both call it. A run directory receives ``config.yaml``,
``config.json`` (:meth:`TrainConfig.to_dict`), ``checkpoints/``, ``policy.pt``, ``figures/``,
the logger's files and ``summary.json``.

What a run promises: a new run claims a directory no other run used
(:func:`marl_irs.training.rundir.claim_run_dir`); ``resume=<run>`` continues that run in its
own directory (``resume_to_new_dir=true``: in ``run_dir``), refuses any override that would
change what it computes and records the allowed ones (``summary.json``'s ``resumes``); a run
already finished is left as it is. Every update checks its loss, every save the parameters,
for NaN/inf (:class:`~marl_irs.training.safe_io.NonFiniteError`: the run stops, no
``summary.json`` says it finished). SIGINT/SIGTERM stop the run at the next batch boundary
after a checkpoint (``summary.json``: ``finished: false``, ``interrupted``).
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path
from typing import Any

import torch
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs.utils import ExplorationType

from marl_irs.envs import GROUP
from marl_irs.sim import observation_extra
from marl_irs.training import checkpoint as ckpt
from marl_irs.training import rundir
from marl_irs.training.buffer_io import restore_buffer
from marl_irs.training.config import TrainConfig
from marl_irs.training.envs import (
    env_rng_state,
    make_env,
    min_rate_of,
    observation_dim,
    resolve_device,
    set_env_rng_state,
)
from marl_irs.training.evaluation import Evaluator, save_figure
from marl_irs.training.imitation import TARGET_KEY
from marl_irs.training.loggers import (
    close_logger,
    describe,
    hydra_overrides,
    log_image,
    log_metrics,
    make_logger,
    run_identity,
)
from marl_irs.training.modules import (
    make_actor,
    make_critic,
    make_loss,
    make_optimizer,
    sac_losses,
    sac_step,
)
from marl_irs.training.progress import Progress, eval_postfix
from marl_irs.training.safe_io import NonFiniteError, check_finite, first_non_finite
from marl_irs.training.signals import StopOnSignal

log = logging.getLogger("train.sac")  # the script's logger name: train/sac.py's log lines

LOSS_TERMS = ("loss_actor", "loss_qvalue", "loss_alpha", "alpha", "entropy")


def config_yaml(cfg: TrainConfig) -> str:
    """``cfg`` as YAML, in the shape of ``configs/sac.yaml`` (for runs not composed by Hydra)."""
    from omegaconf import OmegaConf

    return OmegaConf.to_yaml(OmegaConf.create(json.loads(json.dumps(cfg.to_dict()))))


def train(cfg: TrainConfig, run_dir: Path, *, yaml_text: str | None = None) -> dict:
    """One training run of ``cfg`` writing into ``run_dir``; returns ``summary.json``'s dict.

    ``yaml_text`` is written as ``config.yaml`` (``train/sac.py``: the composed Hydra config);
    ``None`` writes :func:`config_yaml` of ``cfg``. A resumed run that had already finished is
    not touched: its ``summary.json`` is returned.
    """
    # ---------------------------------------------------------------- config (+ resume checks)
    run_dir = Path(run_dir)
    device = resolve_device(cfg.device)  # a missing GPU fails here, before anything is written
    state, where, resumes = None, None, []
    if cfg.resume:
        state, where, resumes = _check_resume(cfg, run_dir)
        if state["counters"]["frames"] >= cfg.collector.total_frames:
            return _already_finished(cfg, where, state)
    config_json = json.dumps(cfg.to_dict(), indent=1, default=str)
    if state is not None and not cfg.resume_to_new_dir:
        rundir.write_text_atomic(run_dir / "config.json", config_json)
    else:
        rundir.claim_run_dir(run_dir, config_json, overwrite=cfg.overwrite)
    text = config_yaml(cfg) if yaml_text is None else yaml_text
    rundir.write_text_atomic(run_dir / "config.yaml", text)
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    n_uav = cfg.env.n_uav

    # ---------------------------------------------------------------- env
    env = make_env(cfg, seed=cfg.seed, device=device)
    obs_dim = observation_dim(env)

    # ---------------------------------------------------------------- modules
    extra = observation_extra(cfg.env)  # the greedy move of env.action_base=greedy
    actor = make_actor(obs_dim, n_uav, cfg.network, extra).to(device)
    critic = make_critic(obs_dim, n_uav, cfg.network, extra).to(device)
    loss, target_update = make_loss(actor, critic, n_uav, cfg.optim)
    loss = loss.to(device)
    optimizer = make_optimizer(loss, cfg.optim)

    # ---------------------------------------------------------------- replay buffer
    buffer = TensorDictReplayBuffer(
        storage=LazyTensorStorage(cfg.buffer.capacity, device=device),
        batch_size=cfg.optim.batch_size,
    )

    # ---------------------------------------------------------------- resume
    counters = {"batches": 0, "frames": 0, "updates": 0, "wall_s": 0.0}
    if state is not None:
        ckpt.load_state_dict_checked(loss, state["loss"], "networks", where)
        ckpt.load_state_dict_checked(optimizer, state["optimizer"], "optimiser", where)
        counters.update(state["counters"])
        if state["buffer"] is not None:
            restore_buffer(buffer, *state["buffer"])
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
    identity = run_identity(cfg, hydra_overrides())
    logger = make_logger(cfg.logger, run_dir, run_dir.name, cfg.to_dict(), identity)
    where_to = describe(logger, run_dir)  # run dir, logger, wandb mode, path, sync command
    log.info("%s", where_to)
    end_frames = counters["frames"] + remaining  # what the run will have collected at its end
    progress = Progress(end_frames, counters["frames"], enabled=cfg.logger.progress)
    last_eval: dict[str, float] = {}
    evaluated_at = -1  # the batch of the newest evaluation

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
        params = loss.state_dict()
        check_finite(params, f"run {run_dir}: parameters at batch {counters['batches']}")
        snapshot = {
            "fingerprint": cfg.fingerprint(),
            "config": cfg.to_dict(),
            "loss": params,
            "optimizer": optimizer.state_dict(),
            "counters": dict(counters),
            "torch_rng": torch.get_rng_state(),
            "env_rng": env_rng_state(env),
            "resumes": resumes,
        }
        kept = buffer if cfg.buffer.in_checkpoint else None
        ckpt.save_checkpoint(
            run_dir, tag, state=snapshot, buffer=kept, keep_last=cfg.checkpoint.keep_last
        )
        _save_policy(actor, run_dir / "policy.pt")

    # ---------------------------------------------------------------- loop
    n_updates = max(1, round(cfg.frames_per_batch * cfg.optim.updates_per_frame))
    # the logged loss terms, and the action penalty where it is on (optim.action_l2)
    loss_terms = LOSS_TERMS + (("action_l2",) if cfg.optim.action_l2 > 0 else ())
    imitate = cfg.optim.action_l2_levels is not None  # the penalty's target: a finer lookahead
    t_start = time.perf_counter() - counters["wall_s"]
    batches_this_process = 0
    saved_at = -1  # the batch of the newest checkpoint this process wrote
    t_prev = time.perf_counter()
    with StopOnSignal() as stop:
        done_of = (run_dir, counters["frames"], cfg.collector.total_frames, fpb)
        log.info("training %s: %d of %d frames done, batches of %d frames", *done_of)
        try:
            for data in collector:
                t_batch = time.perf_counter()
                collect_s = t_batch - t_prev
                counters["batches"] += 1
                counters["frames"] += data.numel()
                _check_batch(data, run_dir, counters["batches"])
                buffer.extend(data.reshape(-1))

                train_metrics: dict[str, float] = {}
                if counters["frames"] >= cfg.collector.init_random_frames:
                    sums = dict.fromkeys(loss_terms, 0.0)
                    for _ in range(n_updates):
                        sample = buffer.sample()
                        target = sample.get(TARGET_KEY) if imitate else None
                        out, total = sac_losses(loss, sample, cfg.optim.action_l2, target)
                        if not bool(torch.isfinite(total)):
                            raise NonFiniteError(
                                f"run {run_dir}: the SAC loss is {float(total.detach())} at batch "
                                f"{counters['batches']} (update {counters['updates'] + 1}): "
                                "the run is stopped (its last checkpoint predates it)"
                            )
                        sac_step(loss, optimizer, target_update, total, cfg.optim.max_grad_norm)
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

                b = counters["batches"]
                if cfg.eval.every_batches and b % cfg.eval.every_batches == 0:
                    last_eval, evaluated_at = evaluate(), b
                if cfg.checkpoint.every_batches and b % cfg.checkpoint.every_batches == 0:
                    save(f"step_{b:06d}")
                    saved_at = b
                progress.update(
                    counters["frames"],
                    train_metrics["train/frames_per_s"],
                    last_eval,
                )
                batches_this_process += 1
                if stop.signum is not None:
                    log.warning("%s: stopping after batch %d", stop.name, b)
                    break
                if cfg.stop_after_batches is not None and (
                    batches_this_process >= cfg.stop_after_batches
                ):
                    log.info("stopping after %d batches (stop_after_batches)", batches_this_process)
                    break
                if counters["frames"] >= cfg.collector.total_frames:
                    break
                t_prev = time.perf_counter()
        finally:
            collector.shutdown()
            progress.close()

        # ------------------------------------------------------------ save + final evaluation
        finished = counters["frames"] >= cfg.collector.total_frames
        interrupted = None if finished else stop.name
        tag = "final" if finished else f"step_{counters['batches']:06d}"
        if finished or saved_at != counters["batches"]:  # the state at this batch boundary
            save(tag)
        # pre-empted: no time to evaluate; evaluated at this batch already: the same numbers
        done = interrupted or evaluated_at == counters["batches"]
        final = last_eval if done else evaluate()
    summary: dict[str, Any] = {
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
    if cfg.eval.reference and evaluator.per_layout:
        summary["layouts"] = evaluator.per_layout  # set -> controller -> Σ_k R̄(k) per layout
    if interrupted:
        summary["interrupted"] = interrupted
    if resumes:
        summary["resumes"] = resumes
    rundir.write_text_atomic(run_dir / "summary.json", json.dumps(summary, indent=1))
    close_logger(logger, run_dir)
    if interrupted:
        log.warning(
            "interrupted by %s at %d frames: checkpoint %s saved; continue with resume=%s",
            interrupted,
            counters["frames"],
            tag,
            run_dir,
        )
    log.info("done: %s", done_line(final))
    log.info("%s", where_to)
    return summary


def done_line(final: dict[str, float]) -> str:
    """The final log line's evaluation: the progress bar's values (docs/metrics.md), then every
    Σ_k R̄(k) in bit/s."""
    shown = " ".join(f"{k}={v}" for k, v in eval_postfix(final).items())
    rates = {k: round(v, 4) for k, v in final.items() if k.endswith("sum_min_rate_bps")}
    return f"{shown} {json.dumps(rates)}"


def _check_resume(cfg: TrainConfig, run_dir: Path) -> tuple[dict, Path, list]:
    """Load and check the checkpoint ``cfg.resume`` names; returns ``(state, checkpoint,
    resumes)``, ``resumes`` being the run's resume history with this one appended."""
    state, where = ckpt.load_checkpoint(cfg.resume)
    own = where.parent.parent
    if not cfg.resume_to_new_dir and own.resolve() != run_dir.resolve():
        raise rundir.RunDirInUse(
            f"resume={cfg.resume!r} continues run {own} in its own directory, not in {run_dir}: "
            "pass resume_to_new_dir=true to continue it in a new directory"
        )
    allowed = ckpt.check_compatible(state, cfg.fingerprint(), cfg.to_dict(), where)
    entry = {"from": str(where), "at_frames": state["counters"]["frames"], "changed": allowed}
    resumes = [*state.get("resumes", []), entry]
    return state, where, resumes


def _already_finished(cfg: TrainConfig, where: Path, state: dict) -> dict:
    """A resumed run that has nothing left to do: say so, change nothing."""
    frames = state["counters"]["frames"]
    log.info(
        "run %s has already finished (%d frames of collector.total_frames=%d): nothing to "
        "train; raise collector.total_frames to extend it",
        where.parent.parent,
        frames,
        cfg.collector.total_frames,
    )
    path = where.parent.parent / "summary.json"
    if path.is_file():
        return json.loads(path.read_text())
    return {"finished": True, "frames": frames, "batches": state["counters"]["batches"]}


#: the collected entries the SAC loss reads (NaN/inf there would poison the replay buffer)
CHECKED_KEYS = (
    (GROUP, "observation"),
    (GROUP, "action"),
    ("next", GROUP, "observation"),
    ("next", GROUP, "reward"),
)


def _check_batch(data: Any, run_dir: Path, batch: int) -> None:
    """Refuse a collected batch whose observations, actions or rewards hold NaN/inf."""
    entries = {"/".join(k): data.get(k, None) for k in CHECKED_KEYS}
    bad = first_non_finite({k: v for k, v in entries.items() if v is not None})
    if bad is not None:
        raise NonFiniteError(f"run {run_dir}: collected batch {batch} has NaN/inf in {bad}")


def _save_policy(actor: torch.nn.Module, path: Path) -> None:
    """``policy.pt``: the actor's tensors only (loaded with ``weights_only=True``), atomically."""
    tmp = path.with_name(path.name + ".tmp")
    try:
        torch.save({k: v.detach().cpu() for k, v in actor.state_dict().items()}, tmp)
        tmp.replace(path)
    except (OSError, RuntimeError) as e:
        tmp.unlink(missing_ok=True)
        raise ckpt.CheckpointWriteError(
            getattr(e, "errno", None), f"could not write {path} ({e}); the previous one is intact"
        ) from None
