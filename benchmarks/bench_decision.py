"""Fuzzy lane-change decision: vectorised engine against skfuzzy.control, and one-call latency.

How it is measured: random highway situations (mu 0.1-1.2, truck 50-110 km/h, lead
30-110 km/h, gaps 5-200 m log-uniform, accelerations -3..1 m/s^2), the same inputs for
every engine; the whole chain FIS1 -> eq 5-6 -> FIS2 -> eq 7.

- ``stplan.decision.decide`` on arrays (all inputs in one call), best of ``--repeat``;
- ``skfuzzy.control.ControlSystemSimulation`` one situation per ``compute()`` call, both
  layers (how a co-simulation would use it), on the first ``--ref-n`` inputs;
- the same in skfuzzy's array mode (inputs handed over as arrays; its defuzzification
  still loops over the elements), on the first ``--ref-array-n`` inputs;
- the agreement of the engines on the common inputs (max |difference| of E_steer);
- the latency of one scalar ``decide(...)`` call with Python floats (median, p95), what the
  SUMO loop pays every step.

Goal: >= 1000x decisions per second against ControlSystemSimulation, < 100 us per scalar
call. Figures on a shared 2-core machine are pessimistic.

Usage: ``python benchmarks/bench_decision.py [--n 200000] [--ref-n 40] [--ref-array-n 1000] [--json]``
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from stplan import decision as D  # noqa: E402


def situations(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    return (
        rng.uniform(0.1, 1.2, n),
        rng.uniform(50, 110, n) / 3.6,
        rng.uniform(30, 110, n) / 3.6,
        np.exp(rng.uniform(np.log(5.0), np.log(200.0), n)),
        rng.uniform(-3.0, 1.0, n),
        rng.uniform(-3.0, 1.0, n),
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=200_000, help="situations for the vectorised engine")
    ap.add_argument("--ref-n", type=int, default=40, help="situations for ControlSystemSimulation, one per call")
    ap.add_argument("--ref-array-n", type=int, default=1000, help="situations for skfuzzy's array mode")
    ap.add_argument("--calls", type=int, default=5000, help="scalar decide() calls for the latency")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    args = ap.parse_args()

    X = situations(args.n)
    D.decide(*(a[:10] for a in X))  # warm-up: engine tables, imports
    times = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        vec = D.decide(*X)
        times.append(time.perf_counter() - t0)
    vec_rate = args.n / min(times)

    sub = [a[: args.ref_n] for a in X]
    ref = D.SkfuzzyReference(mode="scalar")
    ref.chain(*(a[:2] for a in sub))  # warm-up
    t0 = time.perf_counter()
    e_ref = ref.chain(*sub)
    ref_rate = args.ref_n / (time.perf_counter() - t0)
    diff = float(np.abs(e_ref - vec.E_steer[: args.ref_n]).max())

    sub = [a[: args.ref_array_n] for a in X]
    ref_a = D.SkfuzzyReference(mode="array")
    t0 = time.perf_counter()
    e_ref_a = ref_a.chain(*sub)
    ref_a_rate = args.ref_array_n / (time.perf_counter() - t0)
    diff = max(diff, float(np.abs(e_ref_a - vec.E_steer[: args.ref_array_n]).max()))

    calls = [tuple(float(a[k]) for a in X) for k in range(min(args.calls, args.n))]
    for c in calls[:200]:
        D.decide(*c)
    lat = []
    for c in calls:
        t0 = time.perf_counter()
        D.decide(*c)
        lat.append(time.perf_counter() - t0)
    lat_us = np.array(lat) * 1e6

    out = {
        "vectorised_decisions_per_s": vec_rate,
        "skfuzzy_per_call_decisions_per_s": ref_rate,
        "skfuzzy_array_mode_decisions_per_s": ref_a_rate,
        "speedup_vs_skfuzzy_per_call": vec_rate / ref_rate,
        "speedup_vs_skfuzzy_array_mode": vec_rate / ref_a_rate,
        "max_abs_diff_E_steer": diff,
        "scalar_call_median_us": float(statistics.median(lat_us)),
        "scalar_call_p95_us": float(np.percentile(lat_us, 95)),
        "scalar_calls_per_s": 1e6 / float(statistics.median(lat_us)),
        "n_vectorised": args.n,
        "n_skfuzzy_per_call": args.ref_n,
        "n_skfuzzy_array": args.ref_array_n,
    }
    if args.json:
        print(json.dumps(out))
        return
    print("fuzzy decision chain (FIS1 -> eq 5-6 -> FIS2 -> eq 7), same random highway situations")
    print(f"  vectorised decide() on arrays    {vec_rate:12,.0f} decisions/s   (n = {args.n:,}, best of {args.repeat})")
    print(f"  skfuzzy ControlSystemSimulation  {ref_rate:12,.1f} decisions/s   (one compute() per layer, n = {args.ref_n})")
    print(f"  skfuzzy array mode               {ref_a_rate:12,.1f} decisions/s   (n = {args.ref_array_n})")
    print(f"  speed-up vs ControlSystemSimulation {out['speedup_vs_skfuzzy_per_call']:10,.0f}x   (goal >= 1000x)")
    print(f"  speed-up vs skfuzzy array mode      {out['speedup_vs_skfuzzy_array_mode']:10,.0f}x")
    print(f"  max |E_steer difference|            {diff:10.1e}   (contract <= 1e-6)")
    print(f"  one scalar decide() call: median {out['scalar_call_median_us']:.1f} us, p95 {out['scalar_call_p95_us']:.1f} us "
          f"(goal < 100 us; {out['scalar_calls_per_s']:,.0f} calls/s)")


if __name__ == "__main__":
    main()
