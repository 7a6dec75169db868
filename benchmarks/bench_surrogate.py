"""Surrogate boundary vs physics boundary: verdict agreement over a grid of conditions and road curvatures, and plan() time.

Run: .venv/bin/python benchmarks/bench_surrogate.py [--levels 5] [--curvatures 0,1/800,-1/800,1/600,-1/600]
     [--repeats 300] [--json]

* Agreement: for every condition of a levels^3 grid over mu [0.2, 1.0], speed [50, 110] km/h,
  payload [0, 40] t (it includes the domain's edges and corners, which the Latin hypercubes of
  ``stplan stability evaluate`` rarely reach), every road curvature of ``--curvatures``
  (kappa_rel [1/m]: + = the change goes to the inside of the curve; the cluster's paths change
  left, so the road curvature is kappa_rel) and every cluster candidate, the surrogate's
  verdict (p < t and f + q < 0.9) is compared with the physics verdict (the roll model's
  LTR_max < 0.9 and status ok). Goal >= 99.5 % agreement. Disagreements are split into
  false-safe (surrogate feasible, physics not: the dangerous kind) and conservative
  rejections (the price of the two margins), over all verdicts and per curvature. The point
  estimates alone (p < 0.5, f < 0.9) are reported too.
* Timing: median wall time of one ``Planner.plan`` call with the surrogate boundary (every
  candidate in one forward pass in ONNX Runtime, one thread), and of one boundary call on a
  curve. Goal <= 1 ms.
All runs of the physics side go through ``stplan.vehicle.simulate_lane_changes`` in large
batches (the same model ``PhysicsBoundary`` calls per condition).
"""
from __future__ import annotations

import argparse
import json
import statistics
import time
from fractions import Fraction

import numpy as np

DEFAULT_CURVATURES = "0,1/800,-1/800,1/600,-1/600"


def _verdict_figures(sur, phys, ltr, f, upper, p, ok) -> dict:
    """Agreement, false-safe and the point-estimate figures of one set of verdicts."""
    point = (f < 0.9) & (p < 0.5)
    fine = ok & (ltr < 1.0)
    return {"candidates": int(sur.size), "agreement": float(np.mean(sur == phys)),
            "false_safe": int(np.sum(sur & ~phys)), "conservative_rejections": int(np.sum(~sur & phys)),
            "agreement_point_estimate": float(np.mean(point == phys)), "physics_infeasible_share": float(np.mean(~phys)),
            "rmse_vs_physics_no_failure": float(np.sqrt(np.mean((ltr - f)[fine] ** 2))) if fine.any() else float("nan"),
            "coverage_no_failure": float(np.mean((ltr <= upper)[fine])) if fine.any() else float("nan")}


def _physics(paths, R, V, M, P, K, chunk: int):
    from stplan.vehicle import simulate_lane_changes

    ltr, ok = np.empty(M.size), np.empty(M.size, dtype=bool)
    order = np.lexsort((K, V))  # similar durations per batch
    for s in range(0, M.size, chunk):
        idx = order[s:s + chunk]
        res = simulate_lane_changes([paths[int(i)] for i in R[idx]], V[idx], M[idx], P[idx], keep_series=False,
                                    road_curvature=K[idx])
        ltr[idx], ok[idx] = res.ltr_max, res.status == "ok"
    return ltr, ok


def agreement(levels: int = 5, curvatures=(0.0,), chunk: int = 512) -> dict:
    from stplan.cluster import load_cluster
    from stplan.stability import load_surrogate
    from stplan.stability.boundary import SurrogateBoundary

    cluster = load_cluster()
    paths = cluster.paths()
    ratios = np.asarray(cluster.ratios, dtype=float)
    b = SurrogateBoundary(load_surrogate())
    mu = np.linspace(0.2, 1.0, levels)
    v = np.linspace(50, 110, levels) / 3.6
    m = np.linspace(0, 40_000, levels)
    K, M, V, P, R = (a.ravel() for a in np.meshgrid(np.asarray(curvatures, dtype=float), mu, v, m, np.arange(ratios.size),
                                                      indexing="ij"))
    t0 = time.perf_counter()
    p, sur = np.empty(M.size), np.empty(M.size, dtype=bool)
    for k in range(0, M.size, ratios.size):
        verdict = b.evaluate(paths, ratios, M[k], V[k], P[k], road_curvature=K[k])
        sur[k:k + ratios.size] = verdict.feasible
        p[k:k + ratios.size] = verdict.failure_probability
    surrogate_s = time.perf_counter() - t0
    f = b.model.predict(np.column_stack([M, V, P, K, np.ones(M.size), ratios[R]]))
    t0 = time.perf_counter()
    ltr, ok = _physics(paths, R, V, M, P, K, chunk)
    physics_s = time.perf_counter() - t0
    phys = (ltr < 0.9) & ok
    out = {"levels": levels, "conditions": M.size // ratios.size, "q": b.q, "surrogate_seconds": surrogate_s,
           "physics_seconds": physics_s, **_verdict_figures(sur, phys, ltr, f, f + b.q, p, ok)}
    out["by_curvature"] = {f"{k:.6g}": _verdict_figures(sur[K == k], phys[K == k], ltr[K == k], f[K == k],
                                                         f[K == k] + b.q, p[K == k], ok[K == k]) for k in np.unique(K)}
    return out


def plan_time(repeats: int = 300) -> dict:
    from stplan.cluster import load_cluster
    from stplan.planner import Planner

    planner = Planner(load_cluster(), boundary="surrogate")
    rng = np.random.default_rng(0)
    conds = [(rng.uniform(0.2, 1.0), rng.uniform(50, 110) / 3.6, rng.uniform(0, 40_000)) for _ in range(repeats)]
    kappas = rng.uniform(-1 / 500, 1 / 500, repeats)
    for c in conds[:5]:
        planner.plan(*c)  # warm-up
    times = []
    for c in conds:
        t0 = time.perf_counter()
        planner.plan(*c)
        times.append(time.perf_counter() - t0)
    b = planner.boundary
    ratios = np.asarray(planner.ratios, dtype=float)
    Xn = b.pack(ratios)[1]
    t_fwd, t_curve = [], []
    for c, k in zip(conds, kappas):
        t0 = time.perf_counter()
        b.model.raw(Xn, batch=len(Xn))
        t1 = time.perf_counter()
        b.evaluate(planner.paths, ratios, *c, road_curvature=k)
        t_curve.append(time.perf_counter() - t1)
        t_fwd.append(t1 - t0)
    return {"calls": repeats, "median_ms": 1e3 * statistics.median(times), "p95_ms": 1e3 * float(np.percentile(times, 95)),
            "forward_median_ms": 1e3 * statistics.median(t_fwd), "boundary_curved_median_ms": 1e3 * statistics.median(t_curve)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--levels", type=int, default=5, help="levels per condition axis (levels^3 conditions)")
    ap.add_argument("--curvatures", default=DEFAULT_CURVATURES, help="comma-separated kappa_rel values [1/m] (fractions allowed)")
    ap.add_argument("--repeats", type=int, default=300, help="timed plan() calls")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    curvatures = [float(Fraction(c)) for c in args.curvatures.split(",")]
    a = agreement(args.levels, curvatures)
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
    print("| kappa_rel [1/m] | verdicts | agreement | false-safe | conservative | physics-infeasible | RMSE | coverage |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for k, r in a["by_curvature"].items():
        print(f"| {k} | {r['candidates']} | {100 * r['agreement']:.2f} % | {r['false_safe']} | {r['conservative_rejections']} | "
              f"{100 * r['physics_infeasible_share']:.1f} % | {r['rmse_vs_physics_no_failure']:.4f} | "
              f"{100 * r['coverage_no_failure']:.2f} % |")
    print(f"time for all verdicts: surrogate {a['surrogate_seconds']:.2f} s, physics {a['physics_seconds']:.1f} s "
          f"({a['physics_seconds'] / max(a['surrogate_seconds'], 1e-9):.0f}x)")
    print(f"plan() with the surrogate boundary: median {t['median_ms']:.3f} ms, p95 {t['p95_ms']:.3f} ms over {t['calls']} calls "
          f"(goal <= 1 ms); one forward pass of {len(load_ratios())} candidates {t['forward_median_ms']:.3f} ms; "
          f"the boundary on a curve {t['boundary_curved_median_ms']:.3f} ms")


def load_ratios():
    from stplan.cluster import load_cluster

    return load_cluster().ratios


if __name__ == "__main__":
    main()
