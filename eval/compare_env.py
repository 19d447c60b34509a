"""Environment throughput of this checkout against another one, in interleaved rounds.

    git worktree add /tmp/before <commit>        # or: git archive <commit> | tar -x -C /tmp/before
    python eval/compare_env.py --other /tmp/before --rounds 3 --min-s 3

Each round runs, in a fresh process per checkout (1 torch thread, that checkout's own
``marl_irs`` and ``eval/bench_env.py``), the PettingZoo ``ParallelEnv`` raw loop and the batched
env at ``B = 4096`` (1 UAV, 100 elements, 4 trains, ``fast``, exact channel), alternating the two
checkouts so that both see the same machine phases. Timings on a shared machine swing by
25-40 % within minutes: compare the two checkouts round by round.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_CASE = """
import json, sys, torch
torch.set_num_threads(1)
tree, min_s = sys.argv[1], float(sys.argv[2])
sys.path.insert(0, tree + "/eval")
import bench_env as B
import marl_irs
assert marl_irs.__file__.startswith(tree), marl_irs.__file__
pz = B.bench_parallel(1, "fast", False, min_s, 10**6)
bt = B.bench_batched(4096, 1, "fast", False, min_s, 10**6)
print(json.dumps({"parallel_env": pz["env_steps_per_s"],
                  "parallel_env_best": pz["best_env_steps_per_s"],
                  "b4096": bt["env_steps_per_s"], "b4096_best": bt["best_env_steps_per_s"]}))
"""


def run_case(tree: Path, min_s: float) -> dict:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(tree)}
    out = subprocess.run(
        [sys.executable, "-c", _CASE, str(tree), str(min_s)],
        cwd=tree,
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--other", required=True, help="the other checkout (e.g. the code before)")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds")
    ap.add_argument("--min-s", type=float, default=3.0, help="minimum timed seconds per case")
    args = ap.parse_args()
    trees = {"other": Path(args.other).resolve(), "this": ROOT}
    print(
        "| round | checkout | ParallelEnv steps/s (median / best) "
        "| B=4096 env-steps/s (median / best) |"
    )
    print("|---:|---|---:|---:|")
    for r in range(1, args.rounds + 1):
        for name, tree in trees.items():
            d = run_case(tree, args.min_s)
            print(
                f"| {r} | {name} | {d['parallel_env']:,.0f} / {d['parallel_env_best']:,.0f} "
                f"| {d['b4096']:,.0f} / {d['b4096_best']:,.0f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
