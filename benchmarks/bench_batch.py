"""Batch throughput with 1 and 2 local workers on the same small sweep (goal: 2 workers >= 1.8x).

How it is measured: the same sweep (default: the shipped ``scenarios/density_sweep_small.toml``
that ``stplan demo`` runs, 18 co-simulations in traffic; ``--quick``: 12 shorter runs of case
study 1, 2 flows x 2 planners x 3 seeds, sublane mode, 60 s warm-up) is run by
``analysis.batch.run_batch`` into a fresh folder with ``workers=1`` and then ``workers=2``
(``--repeat`` times each, alternating, best of the repeats). Throughput = runs / wall time
of the whole ``run_batch`` call: worker start-up (spawn, imports), the runs, the manifest
and the tables, as a user sees it; this is the figure the goal applies to. Also printed:
the parallel efficiency (summed in-worker run time / (workers x wall time)) and the
steady-state ratio, which leaves out each worker's first run (it pays the imports of torch,
the surrogate and SUMO, several seconds, once per process).

On a 2-core machine that other jobs share, the ratio is a lower bound. The per-run wall and
CPU times tell why: a run whose wall time grows with 2 workers while its CPU time does not
was starved of CPU by other load, not held up by the batch runner.

Usage::

    python benchmarks/bench_batch.py [--repeat 1] [--quick | --synthetic | --sweep FILE] [--json]
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from analysis.batch import read_manifest, run_batch  # noqa: E402
from analysis.sweep import load_sweep  # noqa: E402

SUMO_SWEEP = """
name = "bench-batch"
base = "{case1}"
replicates = 3
base_seed = 5
[axes]
"traffic.flow_veh_h_lane" = [800, 1400]
"planner.name" = ["stplan", "sigmoid"]
[fixed]
"traffic.warmup_s" = 60.0
"simulation.duration_s" = 60.0
"simulation.lateral_mode" = "sublane"
"""

SYNTHETIC_SWEEP = """
name = "bench-batch-synthetic"
base = "{case1}"
task = "synthetic"
replicates = 4
[axes]
"planner.name" = ["stplan", "sigmoid"]
[fixed]
"synthetic.work_s" = 1.5
"""


def measure(sweep, workers: int, tmp: Path, tag: str) -> dict:
    out = tmp / f"{tag}-w{workers}"
    t0 = time.perf_counter()
    o = run_batch(sweep, out, workers=workers, progress=False)
    wall = time.perf_counter() - t0
    runs = read_manifest(out)["runs"]
    busy = sum(r.get("duration_s") or 0.0 for r in runs)
    # each worker's first run carries the process's imports: leave it out of the steady state
    first: dict = {}
    for r in sorted(runs, key=lambda r: r.get("finished_at") or ""):
        first.setdefault(r.get("worker_pid"), r["run_id"])
    steady = [r.get("duration_s") or 0.0 for r in runs if r["run_id"] not in first.values()]
    cpu = [r.get("cpu_s") or 0.0 for r in runs if r["run_id"] not in first.values()]
    return {"workers": workers, "runs": o.n_runs, "ok": o.n_ok, "wall_s": wall, "runs_per_min": 60.0 * o.n_runs / wall,
            "efficiency": busy / (workers * wall), "steady_s_per_run": sum(steady) / max(len(steady), 1) / workers,
            "run_wall_s": sum(steady) / max(len(steady), 1), "run_cpu_s": sum(cpu) / max(len(cpu), 1)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--synthetic", action="store_true", help="the CPU-bound stand-in task instead of SUMO")
    ap.add_argument("--quick", action="store_true", help="12 short SUMO runs instead of the demo's density sweep")
    ap.add_argument("--sweep", type=Path, default=None, help="another sweep file")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench_batch_") as d:
        tmp = Path(d)
        if args.sweep is not None:
            sweep_path = args.sweep
        elif not (args.quick or args.synthetic):
            sweep_path = ROOT / "scenarios" / "density_sweep_small.toml"
        else:
            sweep_path = tmp / "sweep.toml"
            text = SYNTHETIC_SWEEP if args.synthetic else SUMO_SWEEP
            sweep_path.write_text(text.format(case1=ROOT / "scenarios" / "case1.toml"))
        sweep = load_sweep(sweep_path)
        best: dict[int, dict] = {}
        for rep in range(args.repeat):
            for w in (1, 2):
                r = measure(sweep, w, tmp, f"r{rep}")
                if w not in best or r["wall_s"] < best[w]["wall_s"]:
                    best[w] = r
        ratio = best[1]["wall_s"] / best[2]["wall_s"]
        steady = best[1]["steady_s_per_run"] / best[2]["steady_s_per_run"]
    result = {"benchmark": "batch_throughput", "sweep": sweep.name, "runs": best[1]["runs"], "one_worker": best[1],
              "two_workers": best[2], "speedup_2_vs_1": ratio, "steady_state_speedup": steady, "goal": 1.8, "met": ratio >= 1.8}
    if args.json:
        print(json.dumps(result))
    else:
        print(f"sweep {sweep.name}: {best[1]['runs']} runs (best of {args.repeat})")
        for w in (1, 2):
            b = best[w]
            print(f"  {w} worker(s): {b['wall_s']:7.1f} s wall, {b['runs_per_min']:6.1f} runs/min, "
                  f"efficiency {b['efficiency']:.2f}, {b['ok']} ok; a run (not first): {b['run_wall_s']:.2f} s wall, "
                  f"{b['run_cpu_s']:.2f} s CPU")
        print(f"  speed-up 2 vs 1 workers: {ratio:.2f}x end to end (goal >= 1.8x: {'met' if ratio >= 1.8 else 'NOT met'}), "
              f"{steady:.2f}x in the steady state (first run of each worker left out)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
