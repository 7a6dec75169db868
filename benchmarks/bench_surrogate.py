"""Surrogate boundary vs physics boundary: verdict agreement over a grid of conditions, and plan() time.

Run: .venv/bin/python benchmarks/bench_surrogate.py [--levels 5] [--repeats 300] [--json]

* Agreement: for every condition of a levels^3 grid over mu [0.2, 1.0], speed [50, 110] km/h,
  payload [0, 40] t (it includes the domain's edges and corners, which the Latin hypercubes of
  ``stplan stability evaluate`` rarely reach) and every cluster candidate, the surrogate's
  verdict (p < t and f + q < 0.9) is compared with the physics verdict (the roll model's
  LTR_max < 0.9 and status ok). Goal >= 99.5 % agreement. Disagreements are split into
  false-safe (surrogate feasible, physics not: the dangerous kind) and conservative
  rejections (the price of the two margins). The point estimates alone (p < 0.5, f < 0.9)
  are reported too.
* Timing: median wall time of one ``Planner.plan`` call with the surrogate boundary (every
  candidate in one forward pass in ONNX Runtime, one thread). Goal <= 1 ms.
All runs of the physics side go through ``stplan.vehicle.simulate_lane_changes`` in large
batches (the same model ``PhysicsBoundary`` calls per condition).
"""
from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np


def agreement(levels: int = 5, chunk: int = 512) -> dict:
    from stplan.cluster import load_cluster
    from stplan.stability import load_surrogate
    from stplan.stability.boundary import SurrogateBoundary
    from stplan.vehicle import simulate_lane_changes

    cluster = load_cluster()
    paths = cluster.paths()
    ratios = np.asarray(cluster.ratios, dtype=float)
    b = SurrogateBoundary(load_surrogate())
    mu = np.linspace(0.2, 1.0, levels)
    v = np.linspace(50, 110, levels) / 3.6
    m = np.linspace(0, 40_000, levels)
    M, V, P, R = (a.ravel() for a in np.meshgrid(mu, v, m, np.arange(ratios.size), indexing="ij"))
    t0 = time.perf_counter()
    f, p, sur_feasible = np.empty(M.size), np.empty(M.size), np.empty(M.size, dtype=bool)
    for k in range(0, M.size, ratios.size):
        verdict = b.evaluate(paths, ratios, M[k], V[k], P[k])
        sur_feasible[k:k + ratios.size] = verdict.feasible
        p[k:k + ratios.size] = verdict.failure_probability
    surrogate_s = time.perf_counter() - t0
    f = b.model.predict(np.column_stack([M, V, P, np.ones(M.size), ratios[R]]))
    upper = f + b.q
    t0 = time.perf_counter()
    ltr = np.empty(M.size)
    ok = np.empty(M.size, dtype=bool)
    order = np.argsort(V, kind="stable")  # similar durations per batch
    for s in range(0, M.size, chunk):
        idx = order[s:s + chunk]
        res = simulate_lane_changes([paths[int(i)] for i in R[idx]], V[idx], M[idx], P[idx], keep_series=False)
        ltr[idx], ok[idx] = res.ltr_max, res.status == "ok"
    physics_s = time.perf_counter() - t0
    phys_feasible = (ltr < 0.9) & ok
    point_feasible = (f < 0.9) & (p < 0.5)
    n = M.size
    return {
        "levels": levels, "conditions": n // ratios.size, "candidates": n,
        "agreement": float(np.mean(sur_feasible == phys_feasible)),
        "false_safe": int(np.sum(sur_feasible & ~phys_feasible)),
        "conservative_rejections": int(np.sum(~sur_feasible & phys_feasible)),
        "agreement_point_estimate": float(np.mean(point_feasible == phys_feasible)),
        "physics_infeasible_share": float(np.mean(~phys_feasible)),
        "rmse_vs_physics_no_failure": float(np.sqrt(np.mean((ltr - f)[ok & (ltr < 1.0)] ** 2))),
        "coverage_no_failure": float(np.mean((ltr <= upper)[ok & (ltr < 1.0)])),
        "q": b.q,
        "surrogate_seconds": surrogate_s, "physics_seconds": physics_s,
    }


def plan_time(repeats: int = 300) -> dict:
    from stplan.cluster import load_cluster
    from stplan.planner import Planner

    planner = Planner(load_cluster(), boundary="surrogate")
    rng = np.random.default_rng(0)
    conds = [(rng.uniform(0.2, 1.0), rng.uniform(50, 110) / 3.6, rng.uniform(0, 40_000)) for _ in range(repeats)]
    for c in conds[:5]:
        planner.plan(*c)  # warm-up
    times = []
    for c in conds:
        t0 = time.perf_counter()
        planner.plan(*c)
        times.append(time.perf_counter() - t0)
    b = planner.boundary
    Xn = b.pack(np.asarray(planner.ratios, dtype=float))[1]
    t_fwd = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        b.model.raw(Xn, batch=len(Xn))
        t_fwd.append(time.perf_counter() - t0)
    return {"calls": repeats, "median_ms": 1e3 * statistics.median(times), "p95_ms": 1e3 * float(np.percentile(times, 95)),
            "forward_median_ms": 1e3 * statistics.median(t_fwd)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--levels", type=int, default=5, help="levels per condition axis (levels^3 conditions)")
    ap.add_argument("--repeats", type=int, default=300, help="timed plan() calls")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    a = agreement(args.levels)
    t = plan_time(args.repeats)
    if args.json:
        print(json.dumps({"agreement": a, "plan_time": t}, indent=2))
        return
    print(f"surrogate vs physics over {a['conditions']} conditions x {a['candidates'] // a['conditions']} candidates "
          f"= {a['candidates']} verdicts: agreement {100 * a['agreement']:.2f} % (goal >= 99.5 %), "
          f"false-safe {a['false_safe']}, conservative rejections {a['conservative_rejections']}; "
          f"point estimates (p < 0.5, f < 0.9) agree {100 * a['agreement_point_estimate']:.2f} %; "
          f"physics-infeasible {100 * a['physics_infeasible_share']:.1f} %; RMSE (no failure) {a['rmse_vs_physics_no_failure']:.4f}; "
          f"coverage of U (no failure) {100 * a['coverage_no_failure']:.2f} %, q = {a['q']:.4f}")
    print(f"time for all verdicts: surrogate {a['surrogate_seconds']:.2f} s, physics {a['physics_seconds']:.1f} s "
          f"({a['physics_seconds'] / max(a['surrogate_seconds'], 1e-9):.0f}x)")
    print(f"plan() with the surrogate boundary: median {t['median_ms']:.3f} ms, p95 {t['p95_ms']:.3f} ms over {t['calls']} calls "
          f"(goal <= 1 ms); one forward pass of {len(load_ratios())} candidates {t['forward_median_ms']:.3f} ms")


def load_ratios():
    from stplan.cluster import load_cluster

    return load_cluster().ratios


if __name__ == "__main__":
    main()
