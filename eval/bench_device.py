"""Env throughput and SAC updates on the CPU and on an accelerator, in one run (issue 14).

    python eval/bench_device.py                       # cpu and cuda (if present), full sizes
    python eval/bench_device.py --quick               # small sizes (seconds; the test runs this)
    python eval/bench_device.py --devices cpu,cuda --out bench_device.json

Env: :class:`marl_irs.sim.Simulator` stepping ``B`` environments with random actions and the
``fast`` assignment (the training's), per (UAVs x trains) and batch size, on each device
(``torch.cuda.synchronize`` before every clock reading). SAC: one update (twin Q, 2 x 256
MLPs, actor + critics + temperature, backward, Adam, soft target update) on a replay buffer
of transitions from the batched env on that device, batch 256 and 1024. The CPU rows use
``--threads`` torch threads. Prints a markdown table and writes the JSON given by ``--out``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import torch
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from marl_irs.config import EnvConfig
from marl_irs.sim import Simulator
from marl_irs.training.config import NetworkConfig, OptimConfig, train_config_from_dict
from marl_irs.training.envs import make_env, observation_dim, resolve_device
from marl_irs.training.modules import (
    make_actor,
    make_critic,
    make_loss,
    make_optimizer,
    sac_losses,
    sac_step,
)


def _sync(dev: torch.device) -> None:
    if dev.type == "cuda":
        torch.cuda.synchronize(dev)


def env_rate(n_uav: int, n_train: int, batch: int, dev: torch.device, steps: int) -> float:
    """Env-steps/s of ``batch`` environments on ``dev`` (random actions, fast assignment)."""
    cfg = EnvConfig(n_uav=n_uav, n_train=n_train, layout="random", assignment="fast")
    sim = Simulator(cfg, batch, seed=0, device=dev)
    g = torch.Generator(device=dev).manual_seed(0)

    def act() -> torch.Tensor:
        return torch.rand(batch, n_uav, 3, generator=g, device=dev) * 2 - 1

    sim.step(act())  # warm-up
    _sync(dev)
    t0 = time.perf_counter()
    for _ in range(steps):
        if bool(sim.done.all()):
            sim.reset()
        sim.step(act())
    _sync(dev)
    return batch * steps / (time.perf_counter() - t0)


def sac_rate(n_uav: int, batch_size: int, dev: torch.device, n_updates: int) -> float:
    """SAC updates/s on ``dev`` with a batch of ``batch_size`` transitions."""
    cfg = train_config_from_dict(
        {"env": {"n_uav": n_uav, "n_train": 4, "num_envs": 64}, "logger": {"backend": "none"}}
    )
    env = make_env(cfg, seed=0, device=dev)
    net, opt_cfg = NetworkConfig(), OptimConfig()
    obs = observation_dim(env)
    actor = make_actor(obs, n_uav, net).to(dev)
    loss, target = make_loss(actor, make_critic(obs, n_uav, net).to(dev), n_uav, opt_cfg)
    loss = loss.to(dev)
    opt = make_optimizer(loss, opt_cfg)
    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(10_000, device=dev), batch_size=batch_size
    )
    with torch.no_grad():
        rb.extend(env.rollout(cfg.env.horizon, actor, break_when_any_done=False).reshape(-1))

    def step() -> None:  # the trainer's update (no action penalty, no clipping)
        sac_step(loss, opt, target, sac_losses(loss, rb.sample())[1])

    for _ in range(3):
        step()
    _sync(dev)
    t0 = time.perf_counter()
    for _ in range(n_updates):
        step()
    _sync(dev)
    return n_updates / (time.perf_counter() - t0)


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--devices", default="cpu,auto", help="comma-separated: cpu, cuda, auto")
    ap.add_argument("--quick", action="store_true", help="small sizes and few repetitions")
    ap.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    ap.add_argument("--out", type=Path, default=None, help="JSON file to write")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    devices: list[torch.device] = []
    for name in args.devices.split(","):
        dev = resolve_device(name.strip())
        if dev not in devices:
            devices.append(dev)
    sizes = [(1, 4), (4, 8)]
    batches = [64, 256] if args.quick else [1024, 4096, 16384]
    steps, n_updates = (3, 5) if args.quick else (20, 200)
    sac_batches = [64] if args.quick else [256, 1024]
    rows = []
    for dev in devices:
        for u, m in sizes:
            for b in batches:
                rate = env_rate(u, m, b, dev, steps)
                rows.append(
                    {"what": "env", "device": str(dev), "size": [u, m], "batch": b, "per_s": rate}
                )
                print(rows[-1], flush=True)
        for u in (1, 4):
            for bs in sac_batches:
                rate = sac_rate(u, bs, dev, n_updates)
                rows.append(
                    {"what": "sac", "device": str(dev), "size": [u, 4], "batch": bs, "per_s": rate}
                )
                print(rows[-1], flush=True)
    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "none"
    cmd = "python eval/bench_device.py" + (" --quick" if args.quick else "")
    lines = [
        f"Command: `{cmd} --devices {args.devices}`; {platform.processor() or platform.machine()},"
        f" {os.cpu_count()} cores, {args.threads} CPU torch thread(s), GPU: {gpu},"
        f" torch {torch.__version__}.",
        "",
        "| what | device | UAVs x trains | batch | per second |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        unit = "env-steps" if r["what"] == "env" else "SAC updates"
        lines.append(
            f"| {r['what']} | {r['device']} | {r['size'][0]} x {r['size'][1]} | {r['batch']}"
            f" | {r['per_s']:,.0f} {unit} |"
        )
    report = {"command": cmd, "gpu": gpu, "rows": rows, "markdown": "\n".join(lines)}
    print(report["markdown"])
    if args.out:
        args.out.write_text(json.dumps(report, indent=1))
    return report


if __name__ == "__main__":
    main()
