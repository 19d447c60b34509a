"""Throughput of :func:`marl_irs.channel.element_weights` (exact and far-field paths).

    python eval/bench_channel.py            # full table, writes docs/results_channel.md
    python eval/bench_channel.py --quick    # fewer repeats (seconds), same table

Cases: B in {1, 1024, 8192} environments of the paper's size (1 UAV, 10 x 10 elements, 4 trains)
and one 100 x 100-element array (B = 1), float32 and float64, both rate models, exact and
far-field paths, for each requested torch thread count. The figure of merit is element-train
weights per second (B * U * N * M / time per call). The median of the repeats is reported;
timings on a shared machine are noisy, so compare rows of one run (they share its load).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import math
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from marl_irs.channel import (  # noqa: E402
    ChannelParams,
    element_weights,
    far_field_log_error_bound,
    log_element_snr,
)

TARGET = 1e8  # weights/s, exact path, float32, B = 8192
ROOT = Path(__file__).resolve().parents[1]


def inputs(b: int, n_train: int, dtype: torch.dtype, seed: int = 0):
    """Random scenes in the paper's ranges: BS in the area, UAV in the area and altitude band,
    trains on the double track within 2.5 km of the BS's x."""
    g = torch.Generator().manual_seed(seed)

    def u(*s):
        return torch.rand(*s, generator=g, dtype=torch.float64)

    bs = torch.stack([1100 * u(b), 700 * u(b), torch.zeros(b, dtype=torch.float64)], -1)
    uav = torch.stack([1100 * u(b, 1), 700 * u(b, 1), 50 + 300 * u(b, 1)], -1)
    tr = torch.stack(
        [
            550 + 2500 * (2 * u(b, n_train) - 1),
            -10.0 * (u(b, n_train) < 0.5),
            torch.zeros(b, n_train, dtype=torch.float64),
        ],
        -1,
    )
    return bs.to(dtype), uav.to(dtype), tr.to(dtype)


def time_call(fn, repeats: int, min_time_s: float) -> tuple[float, float]:
    """Median wall-clock and process-CPU seconds per call over ``repeats`` timed rounds (after
    two warm-ups), each round looping until ``min_time_s`` of wall-clock time has passed."""
    fn()
    fn()
    wall, cpu = [], []
    for _ in range(repeats):
        n, t0, c0 = 0, time.perf_counter(), time.process_time()
        while True:
            fn()
            n += 1
            dt = time.perf_counter() - t0
            if dt >= min_time_s:
                break
        wall.append(dt / n)
        cpu.append((time.process_time() - c0) / n)
    return statistics.median(wall), statistics.median(cpu)


def naive_weights(bs, uav, tr, p: ChannelParams, model: str):
    """Baseline: a direct eager transcription of DESIGN.md §2 (per-element positions, norms,
    cosines, log-domain SNR, softplus), as one would first write it."""
    from marl_irs.geometry import element_positions

    q, to_rate = p.pattern_exponent, p.bandwidth_hz / math.log(2.0)
    pos = element_positions(uav, p)  # [B, N, 3]
    vb = pos - bs.unsqueeze(-2)
    vt = pos.unsqueeze(-2) - tr.unsqueeze(-3)  # [B, N, M, 3]
    db, dt = torch.linalg.vector_norm(vb, dim=-1), torch.linalg.vector_norm(vt, dim=-1)
    log_g = (
        p.log_gain_constant()
        + (q * torch.log(vb[..., 2].clamp_min(1e-30)) - (q + p.delta_bu) * torch.log(db)).unsqueeze(
            -1
        )
        + q * torch.log(vt[..., 2].clamp_min(1e-30))
        - (q + p.delta_ut) * torch.log(dt)
    )
    if model == "additive":
        return torch.nn.functional.softplus(log_g) * to_rate
    return torch.exp(0.5 * log_g)


def run(args) -> tuple[list[dict], list[str]]:
    rows, notes = [], []
    cases = [(b, 10) for b in args.batches] + [(1, 100)]
    for threads in args.threads:
        torch.set_num_threads(threads)
        for dtype in (torch.float32, torch.float64):
            for b, side in cases:
                p_exact = ChannelParams(nx=side, ny=side)
                p_far = ChannelParams(nx=side, ny=side, far_field=True)
                bs, uav, tr = inputs(b, 4, dtype)
                n_w = b * side * side * 4
                for model in ("additive", "coherent"):
                    paths = [
                        ("exact", element_weights, p_exact),
                        ("far-field", element_weights, p_far),
                    ]
                    if b > 1 and dtype == torch.float32:
                        paths.append(("naive baseline", naive_weights, p_exact))
                    for path, fn, p in paths:
                        with torch.no_grad():
                            sec, cpu = time_call(
                                lambda a=(bs, uav, tr, p, model), fn=fn: fn(*a),
                                args.repeats,
                                args.min_time,
                            )
                        rows.append(
                            dict(
                                threads=threads,
                                dtype=str(dtype).replace("torch.", ""),
                                model=model,
                                path=path,
                                batch=b,
                                array=f"{side}x{side}",
                                weights=n_w,
                                ms=sec * 1e3,
                                rate=n_w / sec,
                                cpu_rate=n_w / max(cpu, 1e-9),
                            )
                        )
                        print(_fmt_row(rows[-1]), flush=True)
    # accuracy on the benchmark's own inputs
    bs, uav, tr = inputs(1024, 4, torch.float32)
    w32 = element_weights(bs, uav, tr)
    w64 = element_weights(bs.double(), uav.double(), tr.double())
    notes.append(
        "float32 vs float64 (B = 1024, additive): max relative difference "
        f"{((w32.double() / w64) - 1).abs().max().item():.2e}"
    )
    le = log_element_snr(bs.double(), uav.double(), tr.double())
    lf = log_element_snr(bs.double(), uav.double(), tr.double(), ChannelParams(far_field=True))
    dev = (le - lf).abs().amax(-2)
    bound = far_field_log_error_bound(bs.double(), uav.double(), tr.double())[:, 0]
    notes.append(
        f"far field vs exact (B = 1024, 10x10): max |log g error| {dev.max().item():.2e} "
        f"(bound {bound.max().item():.2e}; worst observed/bound {(dev / bound).max().item():.3f}), "
        f"i.e. rates within {100 * math.expm1(dev.max().item()):.2f} %"
    )
    return rows, notes


def _fmt_row(r: dict) -> str:
    return (
        f"| {r['threads']} | {r['dtype']} | {r['model']} | {r['path']} | {r['batch']} | "
        f"{r['array']} | "
        f"{r['weights']:,} | {r['ms']:.3f} | {r['rate'] / 1e6:,.1f} | {r['cpu_rate'] / 1e6:,.1f} |"
    )


HEADER = (
    "| threads | dtype | model | path | B | array | weights/call | ms/call | M weights/s "
    "| M weights/CPU-s |\n"
    "|---|---|---|---|---|---|---|---|---|---|"
)


def report(rows: list[dict], notes: list[str], args, load0: tuple[float, float, float]) -> str:
    cmd = (
        "python eval/bench_channel.py"
        + (" --quick" if args.quick else "")
        + (f" --threads {','.join(map(str, args.threads))}" if args.threads_given else "")
    )
    lines = [
        "## Channel throughput: `element_weights`",
        "",
        f"Command: `{cmd}` (from the repository root). "
        f"Date: {_dt.datetime.now().strftime('%Y-%m-%d %H:%M')}.",
        f"Machine: {os.cpu_count()}-core CPU ({platform.processor() or platform.machine()}), "
        f"no GPU; Python {platform.python_version()}, torch {torch.__version__}. "
        f"Load average at start: {load0[0]:.2f} / {load0[1]:.2f} / {load0[2]:.2f} "
        "(other jobs share the cores).",
        "",
        "Paper-size environments: 1 UAV, 10 x 10 elements, 4 trains (400 weights each); the last "
        "rows of each block are one 100 x 100-element array (B = 1, 40,000 weights). `exact` "
        "evaluates every element; `far-field` evaluates each UAV's centre and repeats it "
        "(error bound in docs/model.md); `naive baseline` is a direct eager transcription of the "
        "formulas (`naive_weights` in the script), run in the same process for a "
        "load-independent ratio. "
        "Median of repeats, no autograd. `M weights/s` is wall-clock throughput; `M weights/CPU-s` "
        "divides by this process's CPU time instead (all its threads), which discounts time the "
        "scheduler gave to other jobs but not their cache and memory-bandwidth contention.",
        "",
        HEADER,
        *[_fmt_row(r) for r in rows],
        "",
    ]
    lines += [f"- {n}" for n in notes]
    for threads in args.threads:
        sel = [
            r
            for r in rows
            if r["threads"] == threads
            and r["dtype"] == "float32"
            and r["batch"] == max(args.batches)
            and r["array"] == "10x10"
            and r["path"] == "exact"
        ]
        for r in sel:
            verdict = "meets" if r["rate"] >= TARGET else "misses"
            lines.append(
                f"- Target >= 1e8 weights/s (exact, float32, B = {r['batch']}, {r['model']}, "
                f"{threads} thread(s)): "
                f"{r['rate'] / 1e6:.0f} M/s wall-clock, {verdict} it "
                f"({r['cpu_rate'] / 1e6:.0f} M/s per CPU-second)."
            )
    for threads in args.threads:
        for model in ("additive", "coherent"):
            ex = [
                r
                for r in rows
                if r["threads"] == threads
                and r["batch"] == max(args.batches)
                and r["dtype"] == "float32"
                and r["model"] == model
                and r["array"] == "10x10"
            ]
            e = next((r for r in ex if r["path"] == "exact"), None)
            f = next((r for r in ex if r["path"] == "far-field"), None)
            n = next((r for r in ex if r["path"] == "naive baseline"), None)
            if e and f and n:
                lines.append(
                    f"- float32, {model}, B = {e['batch']}, {threads} thread(s): exact is "
                    f"{n['ms'] / e['ms']:.1f}x the naive "
                    f"baseline; far-field is {e['ms'] / f['ms']:.1f}x the exact path; exact at "
                    f"{e['cpu_rate'] / 1e6:.0f} M weights per CPU-second."
                )
    lines += [
        "",
        "Reading the table: on a shared 2-core machine torch's default of 2 threads is far "
        "slower than 1 whenever other jobs run: the element-wise `exp`/`log` kernels go "
        "multi-threaded even on tiny tensors and then wait for the second, busy core (a "
        "400-element `torch.log` measured ~10 ms with 2 threads against ~3 us with 1 at load "
        "~5). Use `torch.set_num_threads(1)` (or `threads=1`) here. Wall-clock rows scale with "
        "the share of a core the scheduler grants; compare rows of one run.",
    ]
    return "\n".join(lines) + "\n"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--quick", action="store_true", help="few repeats (a smoke run of the same table)"
    )
    ap.add_argument(
        "--threads",
        type=str,
        default=None,
        help="comma-separated torch thread counts to run, e.g. 1,2 "
        "(default: 1 and torch's default)",
    )
    ap.add_argument(
        "--out",
        type=Path,
        default=ROOT / "docs" / "results_channel.md",
        help="markdown fragment to write",
    )
    ap.add_argument("--no-write", action="store_true", help="print only")
    args = ap.parse_args(argv)
    args.threads_given = args.threads is not None
    default_threads = torch.get_num_threads()
    args.threads = (
        [int(t) for t in args.threads.split(",")] if args.threads else sorted({1, default_threads})
    )
    args.batches = [1, 1024, 8192]
    args.repeats = 3 if args.quick else 7
    args.min_time = 0.02 if args.quick else 0.2
    load0 = os.getloadavg()
    print(HEADER)
    rows, notes = run(args)
    text = report(rows, notes, args, load0)
    print()
    print(text)
    if not args.no_write:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
