"""Throughput of the yaw-roll model: batched closed-loop runs, single-vehicle substeps, numba compile.

Goals (issues 3 and 12): >= 100 closed-loop 10-second runs per second batched; <= 50 us per
5-ms substep for one vehicle in the SUMO loop (model version 4: 32 states, axle roll, tyre
relaxation, speed, brakes and pitch load transfer included; version 3, 27 states: docs/roll_model.md#braking-figures).

How it is measured:

* compile: a fresh interpreter with an empty ``NUMBA_CACHE_DIR`` imports the model and runs one
  batch and one TruckModel step (cold: everything compiled), then a second fresh interpreter
  with the same cache dir does the same (warm: loaded from the cache). Wall time of each.
* batched: ``simulate_lane_changes`` over ``--runs`` (200) closed-loop 10-s runs of cluster-like
  B-spline lane changes at 100 km/h, 20 t, mu 0.6 (summaries only, then with 10-ms series);
  median (and best) of ``--repeat``. The batch is a numba ``prange`` loop over runs (all cores).
  The same runs on a curved road (``road_curvature`` = 1/1500 m, summaries): the driver's
  projection onto the road and its mapped preview points cost extra there only.
* single: ``TruckModel.advance(0.05)`` (10 substeps of 5 ms, state object included) in a loop,
  and the bare kernel ``advance_one``; microseconds per substep, median (and best) of ``--repeat``.

The machine is shared by other jobs while the project is built: medians of repeats, and the
load average is printed with the figures.

Usage::

    python benchmarks/bench_vehicle.py [--runs 200] [--repeat 3] [--json]
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

COLD = """
import time
t0 = time.perf_counter()
from stplan.path import bspline_path
from stplan.vehicle import TruckModel, simulate_lane_changes
t1 = time.perf_counter()
simulate_lane_changes([bspline_path(12.0, 40.0)], 25.0, 0.9, 0.0, t_end=0.1)
m = TruckModel(0.0); m.reset(0.0, 0.0, 0.0, 25.0); m.advance(0.05)
from stplan.vehicle.srt import static_rollover_threshold
from stplan.vehicle import simulate_open_loop
simulate_open_loop([0.0, 0.0], 1.0, 25.0, 0.9, 0.0, t_end=0.1)
t2 = time.perf_counter()
print(t1 - t0, t2 - t1)
"""


def _compile_times() -> dict:
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache, PYTHONPATH=str(ROOT))
        out = {}
        for label in ("cold", "warm"):
            t0 = time.perf_counter()
            res = subprocess.run([sys.executable, "-c", COLD], env=env, capture_output=True, text=True, check=True)
            wall = time.perf_counter() - t0
            imp, first = (float(v) for v in res.stdout.split())
            out[label] = {"wall_s": wall, "import_s": imp, "first_calls_s": first}
    return out


def _batched(report: dict, paths, u: float, repeat: int) -> None:
    """Batched closed-loop runs: summaries, 10-ms series, and summaries on a 1500-m arc."""
    from stplan.vehicle import simulate_lane_changes

    n = len(paths)
    for keep in (False, True):
        walls, cpus = [], []
        for _ in range(repeat):
            t0 = time.perf_counter()
            c0 = time.process_time()
            simulate_lane_changes(paths, u, 0.6, 20_000.0, t_end=10.0, keep_series=keep)
            walls.append(time.perf_counter() - t0)
            cpus.append(time.process_time() - c0)
        suffix = "_with_series" if keep else ""
        report["batched_runs_per_s" + suffix] = n / statistics.median(walls)
        report["batched_runs_per_s_best" + suffix] = n / min(walls)
        # CPU time summed over the threads: what one free core does, whatever the load
        report["batched_runs_per_cpu_s" + suffix] = n / statistics.median(cpus)

    walls = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        res = simulate_lane_changes(paths, u, 0.6, 20_000.0, t_end=10.0, keep_series=False, road_curvature=1 / 1500)
        walls.append(time.perf_counter() - t0)
    report["batched_runs_per_s_curve"] = n / statistics.median(walls)
    report["curve_runs_ok"] = int((res.status == "ok").sum())


def _single(report: dict, path, u: float, repeat: int) -> None:
    """One vehicle: ``TruckModel.advance`` in a loop, then the bare kernel ``advance_one``."""
    import numpy as np

    from stplan.vehicle import DT, TruckModel
    from stplan.vehicle import _kernels as K

    m = TruckModel(payload_kg=20_000.0, mu=0.6)
    m.reset(-40.0, 0.0, 0.0, u)
    m.set_path(path)
    m.advance(0.05)
    n_calls = 400
    walls = []
    for _ in range(repeat):
        m.reset(-40.0, 0.0, 0.0, u)
        m.set_path(path)
        t0 = time.perf_counter()
        for _ in range(n_calls):
            m.advance(0.05, u)
        walls.append(time.perf_counter() - t0)
    report["single_us_per_substep"] = statistics.median(walls) / (n_calls * 10) * 1e6
    report["single_us_per_substep_best"] = min(walls) / (n_calls * 10) * 1e6
    c0 = time.process_time()
    for _ in range(n_calls):
        m.advance(0.05, u)
    report["single_cpu_us_per_substep"] = (time.process_time() - c0) / (n_calls * 10) * 1e6
    # bare kernel: 1000 substeps in one call
    y = m._y.copy()
    x0, dx, yy, sl, n = m._path
    aux = np.zeros(K.NX)
    summ = np.zeros(K.NM)
    K.advance_one(y.copy(), m._ps, m._pa, m.mu, u, m._drv, m._gt, m._road.table, x0, dx, yy, sl, n, DT, 10, aux, summ)
    walls = []
    for _ in range(repeat):
        yc = y.copy()
        t0 = time.perf_counter()
        K.advance_one(yc, m._ps, m._pa, m.mu, u, m._drv, m._gt, m._road.table, x0, dx, yy, sl, n, DT, 1000, aux, summ)
        walls.append(time.perf_counter() - t0)
    report["kernel_us_per_substep"] = statistics.median(walls) / 1000 * 1e6


def _print(report: dict, repeat: int, runs: int) -> None:
    print(f"batched closed-loop 10-s runs (median of {repeat}): {report['batched_runs_per_s']:.0f} runs/s (summaries; "
          f"best {report['batched_runs_per_s_best']:.0f}), {report['batched_runs_per_s_with_series']:.0f} runs/s (10-ms series); "
          f"{report['threads']} threads; goal >= 100")
    print(f"  per CPU-second (load-independent, one core): {report['batched_runs_per_cpu_s']:.0f} runs "
          f"(summaries), {report['batched_runs_per_cpu_s_with_series']:.0f} runs (series)")
    print(f"  on a 1500-m arc: {report['batched_runs_per_s_curve']:.0f} runs/s (summaries; {report['curve_runs_ok']} of "
          f"{runs} runs ok)")
    print(f"single vehicle (median): {report['single_us_per_substep']:.1f} us per 5-ms substep via TruckModel.advance "
          f"(best {report['single_us_per_substep_best']:.1f}), "
          f"{report['kernel_us_per_substep']:.1f} us bare kernel ({report['single_cpu_us_per_substep']:.1f} us CPU); goal <= 50")
    if "compile" in report:
        c = report["compile"]
        print(f"numba: cold start {c['cold']['wall_s']:.1f} s (compile {c['cold']['first_calls_s']:.1f} s), "
              f"warm start from cache {c['warm']['wall_s']:.1f} s (first calls {c['warm']['first_calls_s']:.2f} s)")
    print(f"(1-min load average {report['load_average']:.1f} on {os.cpu_count()} cores: figures are lower bounds)")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--no-compile", action="store_true", help="skip the cold/warm compile measurement")
    args = ap.parse_args(argv)

    import numba
    import numpy as np

    from stplan.path import bspline_path
    from stplan.vehicle import DT, simulate_lane_changes

    rng = np.random.default_rng(1)
    paths = [bspline_path(float(k1), float(k2)) for k1, k2 in zip(rng.uniform(8, 20, args.runs), rng.uniform(20, 50, args.runs))]
    u = 100 / 3.6
    simulate_lane_changes(paths[:2], u, 0.6, 20_000.0, t_end=0.5)  # compile / load
    report: dict = {"runs": args.runs, "t_end_s": 10.0, "dt_s": DT, "threads": numba.get_num_threads()}
    _batched(report, paths, u, args.repeat)
    _single(report, paths[0], u, args.repeat)
    if not args.no_compile:
        report["compile"] = _compile_times()
    report["goals"] = {"batched_runs_per_s": ">= 100", "single_us_per_substep": "<= 50"}
    report["load_average"] = os.getloadavg()[0]
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        _print(report, args.repeat, args.runs)
    return 0


if __name__ == "__main__":
    sys.exit(main())
