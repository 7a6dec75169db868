"""Median time of one plan(...) call over the shipped path cluster, and of ``stplan plan`` from the shell.

Run: .venv/bin/python benchmarks/bench_planner.py [--boundary unconstrained|surrogate|physics] [--check] [--cli 5]
Goals: <= 2 ms without the surrogate (unconstrained), <= 1 ms with the surrogate (one core);
``stplan plan`` from the command line <= 2 s wall, imports included (``--cli N`` runs it N times).
``--check`` times the surrogate's plan again with the plan-level roll-model check of its choice
(:mod:`stplan.plancheck`), which the 1 ms goal does not count, and the time per check.
"""
from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time

import numpy as np

from stplan.cluster import load_cluster
from stplan.planner import Planner


def bench(boundary: str, repeats: int, check: bool = False) -> dict:
    """plan() times; ``check``: with the plan-level roll-model check of the choice (stplan.plancheck), apart."""
    planner = Planner(load_cluster(), boundary=boundary, check="auto" if check else False)
    rng = np.random.default_rng(0)
    conds = [(rng.uniform(0.2, 1.0), rng.uniform(50, 110) / 3.6, rng.uniform(0, 40_000)) for _ in range(repeats)]
    planner.plan(0.9, 30.0, 100.0)  # warm-up (lazy imports, caches, the roll model's compiled kernel)
    if planner.checker is not None:
        planner.checker.calls, planner.checker.seconds, planner.checker.rejected = 0, 0.0, 0
    times = []
    for mu, v, m in conds:
        t0 = time.perf_counter()
        planner.plan(mu, v, m)
        times.append(time.perf_counter() - t0)
    out = {"boundary": boundary + (" + check" if check else ""), "calls": repeats,
           "median_ms": 1e3 * statistics.median(times), "p95_ms": 1e3 * float(np.percentile(times, 95))}
    if planner.checker is not None:
        out["check"] = planner.checker.stats()
    return out


def cli_wall(runs: int) -> dict:
    """Wall time of ``stplan plan --mu 0.6 --speed 100 --load 40`` in fresh processes (imports included)."""
    cmd = [sys.executable, "-m", "stplan.cli", "plan", "--mu", "0.6", "--speed", "100", "--load", "40"]
    subprocess.run(cmd, check=True, capture_output=True)  # warm the file cache
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        times.append(time.perf_counter() - t0)
    return {"runs": runs, "median_s": statistics.median(times), "max_s": max(times)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--boundary", action="append", help="boundary to time (repeatable); default unconstrained and surrogate")
    ap.add_argument("--repeats", type=int, default=300)
    ap.add_argument("--check", action="store_true", help="also time the surrogate's plan with the plan-level check of the choice")
    ap.add_argument("--cli", type=int, default=0, metavar="N", help="also time `stplan plan` from the shell N times")
    args = ap.parse_args()
    for name in args.boundary or ["unconstrained", "surrogate"]:
        try:
            r = bench(name, args.repeats if name != "physics" else max(5, args.repeats // 30))
        except Exception as exc:  # a boundary that is not available yet is reported, not fatal
            print(f"plan() with boundary {name}: not available ({type(exc).__name__}: {exc})")
            continue
        print(f"plan() with boundary {r['boundary']:<13} median {r['median_ms']:.3f} ms  p95 {r['p95_ms']:.3f} ms  over {r['calls']} calls")
        if name == "surrogate" and args.check:
            c = bench(name, max(10, args.repeats // 10), check=True)
            k = c["check"]
            print(f"plan() with boundary {c['boundary']:<13} median {c['median_ms']:.3f} ms  p95 {c['p95_ms']:.3f} ms  over "
                  f"{c['calls']} calls: {k['checks']} roll-model checks ({k['rejected']} rejected), "
                  f"{k['ms_per_check']:.1f} ms per check")
    if args.cli:
        c = cli_wall(args.cli)
        print(f"`stplan plan` from the shell: median {c['median_s']:.2f} s wall, max {c['max_s']:.2f} s over {c['runs']} runs")


if __name__ == "__main__":
    main()
