"""Environment throughput: env-steps/s of the batched TorchRL env, the PettingZoo ParallelEnv
(raw loop and through ``PettingZooWrapper``) and the simulator core, with a breakdown of one
batched step into channel, assignment and the rest.

    python eval/bench_env.py                 # full matrix (several minutes)
    python eval/bench_env.py --quick         # B <= 256, fewer cases
    python eval/bench_env.py --threads 1     # torch intra-op threads (default: torch's)
    python eval/bench_env.py --controllers   # only: the controllers on the paper scenario
    python eval/bench_env.py --uavs-matrix   # only: the several-UAV rows (eval/bench_env_cases.py)
    python eval/bench_env.py --frame docs/figures/paper_scenario.png   # only: render a frame

Prints markdown tables (and ``--json PATH`` writes the raw numbers); the last one, in every run
but ``--controllers`` / ``--frame``, is the several-UAV matrix (issue 13: UAVs x trains in
1 x 4, 2 x 4, 4 x 8, 8 x 16, ``fast``, 1 torch thread, ``B = 256`` and ``4096`` (``--quick``:
256) and the ParallelEnv). Random actions in ``[-1, 1]^3``, the paper layout
(``layout="paper"``, 40-slot episodes, auto-reset), default channel (exact per-element) unless
the row says ``far_field``. ``executor`` is how the simulator ran the slot (``numpy``: the
single-environment executor the ``B = 1`` front-ends use by default, :mod:`marl_irs.sim_np`;
``torch``: the batched core). Each case is timed in ``WINDOWS`` windows; the table gives the
median window and the best one."""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import time
import warnings

import numpy as np
import torch

warnings.filterwarnings("ignore")

from marl_irs.assignment import AssignmentTimeLimitWarning  # noqa: E402
from marl_irs.envs import IRSUAVBatchedEnv, IRSUAVParallelEnv, build_config  # noqa: E402
from marl_irs.sim import Simulator, assign, channel_weights, slot_rates  # noqa: E402

warnings.simplefilter("ignore", AssignmentTimeLimitWarning)


#: timed windows per case: the tables give the median window (and the best one), because
#: timings on this shared 2-core machine swing by +-25 % within seconds
WINDOWS = 5


def _timed(
    fn, min_s: float, max_steps: int, warmup: int = 2, max_s: float | None = None
) -> tuple[float, int, float]:
    """Seconds per call of ``fn`` (after ``warmup`` calls): the median over ``WINDOWS`` windows
    of >= ``min_s / WINDOWS`` seconds each (or ``max_steps`` calls in all), the calls timed and
    the best window's seconds per call. With ``max_s``, a slow case stops early: one warm-up
    call when it took longer than ``max_s``, no further window once the windows took ``max_s``
    in all (at least one window of one call)."""
    for _ in range(warmup):
        t0 = time.perf_counter()
        fn()
        if max_s is not None and time.perf_counter() - t0 > max_s:
            break
    per, total, spent = [], 0, 0.0
    for _ in range(WINDOWS):
        n, t0 = 0, time.perf_counter()
        while total + n < max_steps and (n == 0 or time.perf_counter() - t0 < min_s / WINDOWS):
            fn()
            n += 1
        if n == 0:
            break
        per.append((time.perf_counter() - t0) / n)
        total += n
        spent += per[-1] * n
        if max_s is not None and spent >= max_s:
            break
    per.sort()
    return per[len(per) // 2], total, per[0]


def _torchrl_stepper(env, actions: torch.Tensor):
    """A no-argument step of a TorchRL env cycling through ``actions`` (auto-reset)."""
    state = {"td": env.reset(), "i": 0}

    def step():
        td = state["td"]
        td.set(("uav", "action"), actions[state["i"] % len(actions)])
        state["i"] += 1
        _, state["td"] = env.step_and_maybe_reset(td)

    return step


def bench_batched(
    b: int,
    n_uav: int,
    method: str,
    far_field: bool,
    min_s: float,
    max_steps: int,
    n_train: int | None = None,
    max_s: float | None = None,
) -> dict:
    """The batched TorchRL env, ``B = b`` (``n_train=None``: the scenario's 4 trains)."""
    env = IRSUAVBatchedEnv(
        b,
        n_uav=n_uav,
        n_train=n_train,
        assignment=method,
        channel={"far_field": far_field},
        seed=0,
    )
    g = torch.Generator().manual_seed(0)
    acts = torch.rand(8, b, n_uav, 3, generator=g) * 2 - 1
    step = _torchrl_stepper(env, acts)
    dt, n, best = _timed(step, min_s, max_steps, 1 if method == "exact" else 2, max_s)
    return {
        "front_end": "IRSUAVBatchedEnv",
        "B": b,
        "U": n_uav,
        "M": env.cfg.n_train,
        "assignment": method,
        "far_field": far_field,
        "executor": env.sim.executor,
        "ms_per_step": dt * 1e3,
        "env_steps_per_s": b / dt,
        "best_env_steps_per_s": b / best,
        "steps_timed": n,
    }


def bench_parallel(
    n_uav: int,
    method: str,
    wrapped: bool,
    min_s: float,
    max_steps: int,
    far_field: bool = False,
    executor: str = "auto",
    n_train: int | None = None,
    max_s: float | None = None,
) -> dict:
    """The PettingZoo ParallelEnv, raw loop or ``wrapped`` in TorchRL's ``PettingZooWrapper``."""
    env = IRSUAVParallelEnv(
        n_uav=n_uav,
        n_train=n_train,
        assignment=method,
        seed=0,
        executor=executor,
        channel={"far_field": far_field},
    )
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, (8, n_uav, 3)).astype(np.float32)
    if wrapped:
        from torchrl.envs.libs.pettingzoo import PettingZooWrapper

        w = PettingZooWrapper(env, categorical_actions=False, use_mask=False, seed=0)
        step = _torchrl_stepper(w, torch.from_numpy(acts))
    else:
        env.reset(seed=0)
        agents = env.possible_agents
        dicts = [{a: acts[k, i] for i, a in enumerate(agents)} for k in range(8)]
        state = {"i": 0}

        def step():
            env.step(dicts[state["i"] % 8])
            state["i"] += 1
            if not env.agents:
                env.reset()

    dt, n, best = _timed(step, min_s, max_steps, 1 if method == "exact" else 5, max_s)
    return {
        "front_end": "PettingZooWrapper(IRSUAVParallelEnv)"
        if wrapped
        else "IRSUAVParallelEnv (raw loop)",
        "B": 1,
        "U": n_uav,
        "M": env.cfg.n_train,
        "assignment": method,
        "far_field": far_field,
        "executor": env.sim.executor,
        "ms_per_step": dt * 1e3,
        "env_steps_per_s": 1 / dt,
        "best_env_steps_per_s": 1 / best,
        "steps_timed": n,
    }


def breakdown(b: int, n_uav: int, method: str, far_field: bool, min_s: float) -> dict:
    """ms per step of Simulator.step (the torch core) and, at the same state, of its slot
    (``slot_rates``: channel, assignment and rates as the step runs them, the one-UAV ``fast``
    slot from the weights' product form where it applies) and of the general path's separate
    channel and assignment calls (the weights multiplied out to ``[B, N, M]``); rest = step -
    slot (train motion, kinematics, reward, observation)."""
    sim = Simulator(
        build_config(n_uav=n_uav, assignment=method, channel={"far_field": far_field}),
        b,
        seed=0,
        executor="torch",
    )
    a = torch.rand(b, n_uav, 3, generator=torch.Generator().manual_seed(0)) * 2 - 1

    def step():
        out = sim.step(a)
        if bool(out.done.any()):
            sim.reset(out.done)

    total, _, _ = _timed(step, min_s, 10**6)
    tpos, _ = sim.train_kinematics()
    ch, _, _ = _timed(lambda: channel_weights(sim.cfg, sim.bs, sim.uav, tpos), min_s, 10**6)
    w = channel_weights(sim.cfg, sim.bs, sim.uav, tpos)
    asg, _, _ = _timed(lambda: assign(w, method, rel_gap=sim.cfg.assignment_rel_gap), min_s, 10**6)
    slot, _, _ = _timed(lambda: slot_rates(sim.cfg, sim.bs, sim.uav, tpos), min_s, 10**6)
    return {
        "B": b,
        "U": n_uav,
        "assignment": method,
        "far_field": far_field,
        "step_ms": total * 1e3,
        "slot_ms": slot * 1e3,
        "channel_ms": ch * 1e3,
        "assignment_ms": asg * 1e3,
        "rest_ms": (total - slot) * 1e3,
    }


def controllers_table() -> None:
    """Σ_k R̄(k), return and wall time of every controller on the paper scenario."""
    from marl_irs.config import EnvConfig
    from marl_irs.controllers import (
        FixedAltitudeController,
        GreedyController,
        OracleController,
        StaticController,
        rollout,
    )

    sim = Simulator(EnvConfig(), 1)
    ctrls = [("static SU", StaticController()), ("greedy", GreedyController())]
    ctrls += [(f"fixed altitude {h} m", FixedAltitudeController(float(h))) for h in (100, 200, 300)]
    ctrls += [("oracle (3-D DP)", OracleController())]
    print(
        f"# controllers, paper scenario, reward scale {sim.reward_scale_bps:.4f} bit/s, "
        f"{datetime.datetime.now().isoformat(timespec='seconds')}, load {os.getloadavg()}"
    )
    print("| controller | sum_k R̄(k) (bit/s) | return | wall (s) |\n|---|---:|---:|---:|")
    for name, c in ctrls:
        t0 = time.perf_counter()
        r = rollout(sim, c)
        print(
            f"| {name} | {float(r.objective[0]):.2f} | {float(r.episode_return[0]):.1f} "
            f"| {time.perf_counter() - t0:.1f} |"
        )


def render_paper_frame(path: str, slots: int = 16) -> None:
    """A frame of the paper scenario after ``slots`` oracle steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from marl_irs.controllers import OracleController

    env = IRSUAVParallelEnv(render_mode="rgb_array")
    env.reset(seed=0)
    ctrl = OracleController()
    for _ in range(slots):
        env.step({"uav_0": ctrl(env)[0, 0].numpy()})
    plt.imsave(path, env.render())


def one_and_four_uavs(sizes: tuple[int, ...], min_s: float) -> tuple[list[dict], list[dict]]:
    """The main table's rows (1 and 4 UAVs, 4 trains, ``fast`` and ``exact``, both channels,
    every front-end) and the breakdown of the one-UAV step."""
    rows = []
    for u in (1, 4):
        for method in ("fast", "exact"):
            for b in sizes:
                if method == "exact" and (b > 256 or (u == 4 and b > 1)):
                    continue  # CP-SAT per instance: seconds per step (see the notes)
                rows.append(
                    bench_batched(b, u, method, False, min_s, 10**6 if method == "fast" else 3)
                )
            cap = 10**6 if method == "fast" else 20
            rows.append(bench_parallel(u, method, False, min_s, cap))
            if method == "fast" and u == 1:  # the same loop on the torch core, for the ratio
                rows.append(bench_parallel(u, method, False, min_s, cap, executor="torch"))
            rows.append(bench_parallel(u, method, True, min_s, cap))
        for b in sizes:
            rows.append(bench_batched(b, u, "fast", True, min_s, 10**6))
        rows.append(bench_parallel(u, "fast", False, min_s, 10**6, far_field=True))
    return rows, [breakdown(b, 1, "fast", ff, min_s) for b in sizes for ff in (False, True)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="B <= 256 and fewer cases")
    ap.add_argument(
        "--threads", type=int, default=None, help="torch.set_num_threads (default: torch's)"
    )
    ap.add_argument("--min-s", type=float, default=2.0, help="minimum timed seconds per case")
    ap.add_argument("--json", default=None, help="write the raw numbers here")
    ap.add_argument(
        "--controllers", action="store_true", help="only the controller table (paper scenario)"
    )
    ap.add_argument(
        "--uavs-matrix",
        action="store_true",
        help="only the several-UAV rows (UAVs x trains 1x4, 2x4, 4x8, 8x16; fast; 1 torch "
        "thread; B = 256 and 4096 and the ParallelEnv); the default run includes them",
    )
    ap.add_argument(
        "--frame", default=None, help="only render a frame of the paper scenario to this PNG"
    )
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.controllers:
        controllers_table()
        return
    if args.frame:
        render_paper_frame(args.frame)
        return
    sizes = (1, 256) if args.quick else (1, 256, 4096)
    rows, parts = ([], []) if args.uavs_matrix else one_and_four_uavs(sizes, args.min_s)
    from bench_env_cases import UAV_MATRIX, uav_matrix, uav_matrix_table

    matrix = uav_matrix(UAV_MATRIX, tuple(b for b in sizes if b > 1), args.min_s)
    meta = {
        "date": datetime.datetime.now().isoformat(timespec="seconds"),
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"torch {torch.__version__}",
        "threads": torch.get_num_threads(),
        "loadavg_end": os.getloadavg(),
    }
    print(f"# bench_env  {meta}")
    if rows:
        _main_tables(rows, parts)
    print("\n## Several UAVs (issue 13): fast, exact channel, 1 torch thread\n")
    print(uav_matrix_table(matrix))
    if args.json:
        with open(args.json, "w") as f:
            out = {"meta": meta, "rows": rows, "breakdown": parts, "uav_matrix": matrix}
            json.dump(out, f, indent=1)


def _main_tables(rows: list[dict], parts: list[dict]) -> None:
    """Print the main table and the breakdown."""
    print(
        "| front-end | B | U | assignment | channel | executor | ms/step "
        "| env-steps/s (median) | best window |"
    )
    print("|---|---:|---:|---|---|---|---:|---:|---:|")
    for r in rows:
        ch = "far_field" if r["far_field"] else "exact"
        print(
            f"| {r['front_end']} | {r['B']} | {r['U']} | {r['assignment']} | {ch} "
            f"| {r['executor']} | {r['ms_per_step']:.3f} "
            f"| {r['env_steps_per_s']:,.0f} | {r['best_env_steps_per_s']:,.0f} |"
        )
    print(
        "\n| Simulator.step, U=1, fast | B | channel | step ms | slot ms | rest ms "
        "| multiplied out: channel ms | + assignment ms |"
    )
    print("|---|---:|---|---:|---:|---:|---:|---:|")
    for p in parts:
        ch = "far_field" if p["far_field"] else "exact"
        print(
            f"| | {p['B']} | {ch} | {p['step_ms']:.2f} | {p['slot_ms']:.2f} "
            f"| {p['rest_ms']:.2f} | {p['channel_ms']:.2f} "
            f"| {p['assignment_ms']:.2f} |"
        )


if __name__ == "__main__":
    main()
