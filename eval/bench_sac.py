"""SAC throughput: gradient updates per second and collection frames per second (issue 5).

    python eval/bench_sac.py                 # 1 and 4 UAVs, shared and independent parameters
    python eval/bench_sac.py --quick         # fewer repetitions

Updates: one SAC step (twin Q, batch 256, 2x256 MLPs; actor + critics + temperature, backward,
Adam, soft target update) on transitions drawn from a replay buffer filled by the batched env.
Collection: ``torchrl.collectors.Collector`` over ``IRSUAVBatchedEnv`` (64 envs, fast assignment)
with the SAC actor. Writes ``docs/results_sac.md``.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import time
from pathlib import Path

import torch
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from marl_irs.training.config import NetworkConfig, OptimConfig, train_config_from_dict
from marl_irs.training.envs import make_env, observation_dim
from marl_irs.training.modules import (
    make_actor,
    make_critic,
    make_loss,
    make_optimizer,
    sac_losses,
    sac_step,
)

ROOT = Path(__file__).resolve().parents[1]


def bench(n_uav: int, share: bool, n_updates: int, frames: int) -> dict[str, float]:
    cfg = train_config_from_dict(
        {"env": {"n_uav": n_uav, "n_train": 4, "num_envs": 64}, "logger": {"backend": "none"}}
    )
    env = make_env(cfg, seed=0)
    net = NetworkConfig(share_params=share)
    actor = make_actor(observation_dim(env), n_uav, net)
    loss, target = make_loss(
        actor, make_critic(observation_dim(env), n_uav, net), n_uav, OptimConfig()
    )
    opt = make_optimizer(loss, OptimConfig())
    fpb = cfg.env_runtime.num_envs * cfg.env.horizon
    collector = Collector(
        env,
        actor,
        frames_per_batch=fpb,
        total_frames=fpb * (1 + frames // fpb),
        reset_at_each_iter=True,
        auto_register_policy_transforms=False,
    )
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100_000), batch_size=256)
    it = iter(collector)
    rb.extend(next(it).reshape(-1))  # warm-up batch
    t0 = time.perf_counter()
    n = 0
    for data in it:
        n += data.numel()
        rb.extend(data.reshape(-1))
    collect = n / (time.perf_counter() - t0)
    collector.shutdown()

    def step() -> None:  # the trainer's update (no action penalty, no clipping)
        sac_step(loss, opt, target, sac_losses(loss, rb.sample())[1])

    for _ in range(5):
        step()
    t0 = time.perf_counter()
    for _ in range(n_updates):
        step()
    ups = n_updates / (time.perf_counter() - t0)
    return {"collect_fps": collect, "updates_per_s": ups}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--doc", type=Path, default=ROOT / "docs" / "results_sac.md")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    n_updates, frames = (50, 5_000) if args.quick else (300, 30_000)
    rows = []
    for n_uav in (1, 4):
        for share in (True, False):
            r = bench(n_uav, share, n_updates, frames)
            rows.append((n_uav, share, r))
            print(n_uav, share, r, flush=True)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    cmd = (
        "python eval/bench_sac.py"
        + (" --quick" if args.quick else "")
        + (f" --threads {args.threads}" if args.threads != 1 else "")
    )
    lines = [
        "## SAC throughput (issue 5)",
        "",
        f"Command: `{cmd}`  ",
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}, "
        f"{args.threads} torch thread(s); 1-minute load average at the end {load:.1f}; "
        f"date {dt.date.today().isoformat()}.",
        "",
        "| UAVs | parameters | SAC updates/s (batch 256) "
        "| collection frames/s (64 envs, Collector + actor) |",
        "| --- | --- | --- | --- |",
    ]
    for n_uav, share, r in rows:
        lines.append(
            f"| {n_uav} | {'shared' if share else 'independent'} | {r['updates_per_s']:.1f} | "
            f"{r['collect_fps']:,.0f} |"
        )
    lines.append("")
    args.doc.write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
