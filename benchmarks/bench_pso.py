"""Throughput of the vectorised path fitness and of the PSO path-cluster build.

Run: .venv/bin/python benchmarks/bench_pso.py [--json]

Prints
- fitness evaluations per second of the swarm-vectorised fitness (fixed basis matrices times
  the control points, :func:`stplan.path.bspline_metrics`) against a per-particle loop over
  ``scipy.interpolate.BSpline`` objects computing the same figures on the same u grid;
- the time of one PSO run (one weight ratio, default settings) and of the full default cluster
  build (23 ratios), the goal being "well under a minute";
- the time of ``bspline_path`` (one dense ReferencePath) and of scalar ``y_at`` lookups.
"""
from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np
from scipy.interpolate import BSpline

from stplan.cluster import DEFAULT_BOUNDS, build_cluster, fitness, optimise_ratio
from stplan.path import KNOTS, METRIC_POINTS, bspline_path, control_points


def _timeit(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def loop_fitness(k: np.ndarray, ratio: float) -> np.ndarray:
    """The same fitness, one scipy BSpline per particle (what a straightforward port does)."""
    u = np.linspace(0.0, 1.0, METRIC_POINTS)
    w = np.ones(METRIC_POINTS)
    w[1:-1:2], w[2:-1:2] = 4.0, 2.0
    w /= 3.0 * (METRIC_POINTS - 1)
    out = np.empty(len(k))
    for i, (k1, k2) in enumerate(k):
        c = BSpline(KNOTS, control_points(k1, k2), 3)
        d1, d2 = c.derivative(1)(u), c.derivative(2)(u)
        sp = np.hypot(d1[:, 0], d1[:, 1])
        kap = np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / sp**3
        out[i] = sp @ w + ratio * (kap @ w)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    rng = np.random.default_rng(0)
    (lo1, hi1), (lo2, hi2) = DEFAULT_BOUNDS
    swarm = np.column_stack((rng.uniform(lo1, hi1, 40), rng.uniform(lo2, hi2, 40)))
    np.testing.assert_allclose(fitness(swarm, 1000.0), loop_fitness(swarm, 1000.0), rtol=1e-9)
    t_vec = _timeit(lambda: fitness(swarm, 1000.0), 200)
    t_loop = _timeit(lambda: loop_fitness(swarm, 1000.0), 10)
    t_pso = _timeit(lambda: optimise_ratio(1000.0, np.random.default_rng(1)), 5)
    t0 = time.perf_counter()
    build_cluster()
    t_build = time.perf_counter() - t0
    t_path = _timeit(lambda: bspline_path(10.0, 30.0), 50)
    p = bspline_path(10.0, 30.0)
    xs = np.linspace(-5.0, 55.0, 10_000).tolist()
    t_y = _timeit(lambda: [p.y_at(x) for x in xs], 5) / len(xs)

    res = {
        "swarm": 40,
        "u_points": METRIC_POINTS,
        "fitness_vectorised_evals_per_s": 40 / t_vec,
        "fitness_loop_evals_per_s": 40 / t_loop,
        "fitness_speedup": t_loop / t_vec,
        "pso_one_ratio_s": t_pso,
        "cluster_build_23_ratios_s": t_build,
        "bspline_path_ms": 1e3 * t_path,
        "y_at_scalar_us": 1e6 * t_y,
    }
    if args.json:
        print(json.dumps(res))
        return
    print(f"fitness, swarm of 40 x {METRIC_POINTS} u points: vectorised {res['fitness_vectorised_evals_per_s']:,.0f} evals/s, "
          f"per-particle BSpline loop {res['fitness_loop_evals_per_s']:,.0f} evals/s -> {res['fitness_speedup']:.0f}x")
    print(f"one PSO run (40 particles x 150 iterations): {t_pso:.3f} s; default cluster build (23 ratios): {t_build:.2f} s (goal: well under 60 s)")
    print(f"bspline_path(10, 30) at 0.25 m: {res['bspline_path_ms']:.2f} ms; ReferencePath.y_at(scalar): {res['y_at_scalar_us']:.2f} us")


if __name__ == "__main__":
    main()
