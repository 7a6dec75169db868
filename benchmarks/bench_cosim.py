"""Co-simulation step cost against plain SUMO on the same scenario, demand and lateral mode.

For each lateral mode, one co-simulation run (observation, decision, planning, roll model,
pose injection, recording) and one run of plain SUMO (the same net, route file, seed, warm-up
and inserted vehicles; the ego is then an ordinary SUMO vehicle and the loop only calls
``simulationStep``) over the same number of steps after the warm-up: as many as the
co-simulation ran (it goes on after the change up to the road's end). Reported:
milliseconds per step and their ratio. The planning calls (physics boundary, or surrogate) is reported apart and excluded from the
per-step figure; so is the writing of the run folder. Each repeat runs plain SUMO and the
co-simulation back to back and takes their ratio; the median ratio over the repeats is
reported (goals: <= 1.15x sublane, <= 1.6x fast).

With ``--alignment NAME`` (a shipped curved alignment, e.g. ``s_curve_r800``) it measures
instead the co-simulation on that curved road against the same co-simulation on the
straight road (paired repeats; goal <= 1.2x): what the road frame, the steady-cornering rows
and the curvature hand-over cost per step (the planning calls excluded, as above).

With ``--trucks N [N ...]`` it measures the fleet (issue 22, docs/fleet.md#benchmark-bench_cosim---trucks-n):
the penetration road (6 km, 3 lanes, sublane mode, 240 s warm-up) at ``--flow`` with ``--truck-share``
trucks, every flow truck automated and at most N of them adopted, against plain SUMO on the same
saved state with the same number of trucks given the automated trucks' SUMO parameters and SUMO
driving them; per step over the whole run, the planning calls excluded (goals: 30 trucks <= 2.0x,
100 <= 4x).

Usage: ``python benchmarks/bench_cosim.py [--flow 1500] [--steps 1200] [--repeat 11] [--alignment s_curve_r800]``,
``python benchmarks/bench_cosim.py --trucks 1 10 30 100 --flow 2000 --steps 400 --repeat 3``.
Figures measured on a shared 2-core machine are pessimistic.
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sumo_bridge import load_scenario, run_scenario  # noqa: E402
from sumo_bridge.demand import EGO_ID  # noqa: E402
from sumo_bridge.insertion import insert_vehicles  # noqa: E402
from sumo_bridge.loop import warm_up  # noqa: E402
from sumo_bridge.record import CollisionWatch, RunRecord  # noqa: E402
from sumo_bridge.runfolder import RunFolder  # noqa: E402
from sumo_bridge.session import SumoSession  # noqa: E402
from sumo_bridge.setup import prepare_run  # noqa: E402
from sumo_bridge.traffic_state import RunInputs  # noqa: E402


def plain_sumo(sc, steps: int, tmp: Path, name: str = "plain") -> float:
    """Seconds per step of plain SUMO after the same warm-up and insertion.

    The truck is an ordinary SUMO vehicle there (SUMO's own car following and lane-change
    model, like the ``sumo`` planner), so the traffic around it evolves the same way: a truck
    stuck behind the slow leader would make the plain run's traffic, and its cost, different.
    """
    sc = sc.replace(**{"planner.name": "sumo"})
    folder = RunFolder(tmp / name)
    rec = RunRecord(EGO_ID)
    setup = prepare_run(sc, folder.dir, rec, RunInputs(shared_dir=tmp / "shared"))
    args = list(setup.sumo_args)
    if "--lanechange.duration" in args:  # same lateral model as the co-simulation run
        i = args.index("--lanechange.duration")
        del args[i:i + 2]
    with SumoSession(args, log=setup.log) as api:
        collisions = CollisionWatch(EGO_ID)
        warm_up(api, setup, rec, collisions)
        if not insert_vehicles(api, setup, rec, collisions, EGO_ID):
            raise SystemExit(f"plain SUMO: the scenario cannot be realised: {rec.invalid}")
        t0 = time.perf_counter()
        for _ in range(steps):
            api.simulationStep()
        dt = time.perf_counter() - t0
    folder.finish({"simulation": "ran", "bench": True})
    return dt / steps


def plain_fleet(sc, steps: int, tmp: Path, name: str, n_trucks: int) -> tuple[float, int]:
    """Seconds per step of plain SUMO with up to ``n_trucks`` flow trucks given the automated trucks' parameters."""
    from sumo_bridge.fleet import is_automated
    from sumo_bridge.fleetrun import fleet_spec, give_footprint

    sc = sc.replace(**{"planner.name": "sumo", "traffic.automated_truck_share": 0.0})
    folder = RunFolder(tmp / name)
    rec = RunRecord(EGO_ID)
    setup = prepare_run(sc, folder.dir, rec, RunInputs(shared_dir=tmp / "shared"))
    with SumoSession(list(setup.sumo_args), log=setup.log) as api:
        collisions = CollisionWatch(EGO_ID)
        warm_up(api, setup, rec, collisions)
        if not insert_vehicles(api, setup, rec, collisions, EGO_ID):
            raise SystemExit(f"plain SUMO: the scenario cannot be realised: {rec.invalid}")
        given = 0
        for vid in api.vehicle.getIDList():
            if given < n_trucks and is_automated(vid, api.vehicle.getTypeID(vid), sc.simulation.seed, 1.0):
                give_footprint(api, setup, fleet_spec(api, setup, vid), sumo_driven=True)
                given += 1
        t0 = time.perf_counter()
        for _ in range(steps):
            api.simulationStep()
        dt = time.perf_counter() - t0
    folder.finish({"simulation": "ran", "bench": True})
    return dt / steps, given


def fleet_vs_plain(args) -> int:
    """``--trucks N ...``: the co-simulation of N automated trucks against plain SUMO with N such trucks."""
    import pandas as pd

    results = {}
    with tempfile.TemporaryDirectory(prefix="bench_cosim_") as tmpd:
        tmp = Path(tmpd)
        sc = load_scenario(args.scenario, {
            "road.length_m": 6000.0, "road.lanes": 3, "traffic.flow_veh_h_lane": args.flow,
            "traffic.truck_share": args.truck_share, "traffic.automated_truck_share": 1.0, "traffic.warmup_s": 240.0,
            "simulation.duration_s": args.steps * 0.05, "simulation.after_change_s": 3600.0,
            "simulation.lateral_mode": "sublane", "outputs.traffic": False})
        for n in args.trucks:
            ratios, cos, plains, trucks = [], [], [], []
            for r in range(args.repeat):
                s = run_scenario(sc, tmp / f"fleet_{n}_{r}", inputs=RunInputs(shared_dir=tmp / "shared"), fleet_cap=n)
                if s["simulation"] != "ran":
                    raise SystemExit(f"co-simulation failed: {s.get('error')}")
                table = pd.read_parquet(Path(s["run_dir"]) / "trucks.parquet")
                co = (s["wall_s"]["loop_s"] - float(table["plan_s"].sum())) / s["steps"]
                plain, given = plain_fleet(sc, s["steps"], tmp, f"plain_{n}_{r}", n)
                ratios.append(co / plain)
                cos.append(co)
                plains.append(plain)
                trucks.append(int((table["role"] == "fleet").sum()))
            goal = {30: 2.0, 100: 4.0}.get(n)
            results[n] = {"trucks_adopted": trucks, "plain_trucks": given, "plain_ms_per_step": 1e3 * statistics.median(plains),
                          "cosim_ms_per_step": 1e3 * statistics.median(cos), "ratio": statistics.median(ratios),
                          "ratios": ratios, "goal": goal, "steps": s["steps"]}
    if args.json:
        print(json.dumps(results, indent=2))
        return 0
    print(f"fleet co-simulation vs plain SUMO, 6 km 3-lane road, {args.flow:.0f} veh/h/lane, {args.truck_share:.0%} trucks, "
          f"{args.steps} steps of 0.05 s (median of {args.repeat} paired repeats; planning calls excluded)")
    for n, r in results.items():
        goal = f"(goal <= {r['goal']}x)" if r["goal"] else ""
        print(f"  N = {n:3d}: adopted {r['trucks_adopted']} (plain: {r['plain_trucks']})  plain {r['plain_ms_per_step']:.2f} ms/step  "
              f"co-sim {r['cosim_ms_per_step']:.2f} ms/step  ratio {r['ratio']:.2f}x {goal}")
    return 0


def cosim(sc, tmp: Path, name: str) -> tuple[float, dict]:
    s = run_scenario(sc, tmp / name, inputs=RunInputs(shared_dir=tmp / "shared"))  # the same saved warm-up
    if s["simulation"] != "ran":
        raise SystemExit(f"co-simulation failed: {s.get('error')}")
    w = s["wall_s"]
    per_step = (w["loop_s"] - s.get("plan_compute_s", 0.0)) / s["steps"]
    return per_step, s


def curved_vs_straight(args) -> int:
    """Per-step cost of the co-simulation on a curved alignment against the straight road."""
    results = {}
    with tempfile.TemporaryDirectory(prefix="bench_cosim_") as tmpd:
        tmp = Path(tmpd)
        for mode in ("sublane", "fast"):
            base = {"traffic.flow_veh_h_lane": args.flow, "simulation.lateral_mode": mode,
                    "simulation.duration_s": args.steps * 0.05, "simulation.after_change_s": 3600.0}
            straight = load_scenario(args.scenario, base)
            curved = load_scenario(args.scenario, {**base, "road.alignment": args.alignment})
            ratios, per = [], {"straight": [], "curved": []}
            for r in range(args.repeat):
                a, _ = cosim(straight, tmp, f"straight_{mode}_{r}")
                b, summary = cosim(curved, tmp, f"curved_{mode}_{r}")
                per["straight"].append(a)
                per["curved"].append(b)
                ratios.append(b / a)
            results[mode] = {"straight_ms_per_step": 1e3 * statistics.median(per["straight"]),
                             "curved_ms_per_step": 1e3 * statistics.median(per["curved"]),
                             "ratio": statistics.median(ratios), "ratios": ratios, "goal": 1.2,
                             "boundary_curved": summary.get("boundary"), "outcome_curved": summary.get("outcome")}
    if args.json:
        print(json.dumps(results, indent=2))
        return 0
    print(f"co-simulation on {args.alignment} vs the straight road, {Path(args.scenario).name}, {args.flow:.0f} veh/h/lane, "
          f"{args.steps} steps (median of {args.repeat} paired repeats; planning calls excluded)")
    for mode, r in results.items():
        print(f"  {mode:8s} straight {r['straight_ms_per_step']:.3f} ms/step  curved {r['curved_ms_per_step']:.3f} ms/step  "
              f"ratio {r['ratio']:.2f}x (goal <= {r['goal']}x)  [{r['boundary_curved']}, {r['outcome_curved']}]")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "case1.toml"))
    ap.add_argument("--flow", type=float, default=1500.0, help="background flow [veh/h/lane]")
    ap.add_argument("--steps", type=int, default=1200, help="duration of the co-simulation after the warm-up [steps] (it goes on after the change to the road's end; plain SUMO runs as many steps as it did)")
    ap.add_argument("--repeat", type=int, default=11, help="repetitions (their median is reported; steps on this shared machine scatter by +-20 %%)")
    ap.add_argument("--alignment", default=None, help="measure this curved alignment against the straight road")
    ap.add_argument("--trucks", type=int, nargs="+", default=None,
                    help="measure the fleet: at most N automated trucks per run, for each N given")
    ap.add_argument("--truck-share", type=float, default=0.3, help="--trucks: share of trucks in the flow")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    if args.trucks:
        return fleet_vs_plain(args)
    if args.alignment:
        return curved_vs_straight(args)
    results = {}
    with tempfile.TemporaryDirectory(prefix="bench_cosim_") as tmpd:
        tmp = Path(tmpd)
        for mode in ("sublane", "fast"):
            sc = load_scenario(args.scenario, {
                "traffic.flow_veh_h_lane": args.flow, "simulation.lateral_mode": mode,
                "simulation.duration_s": args.steps * 0.05, "simulation.after_change_s": 3600.0,
                "simulation.step_s": 0.05})
            plains, cos, ratios, summary = [], [], [], None
            for r in range(args.repeat):
                co, summary = cosim(sc, tmp, f"co_{mode}_{r}")
                # plain SUMO over exactly the steps the co-simulation ran: a run goes on after the
                # change until the road's end (up to 30 s past the duration), and SUMO's step
                # costs more later on (measured: +5-15 % fast, +15-100 % sublane in steps
                # 1200-1700 against the first 1200), so fewer plain steps flattered plain SUMO
                plain = plain_sumo(sc, summary["steps"], tmp, f"plain_{mode}_{r}")
                plains.append(plain)
                cos.append(co)
                ratios.append(co / plain)  # paired: the two runs of a repeat see the same machine load
            steps = summary["steps"]
            results[mode] = {
                "plain_ms_per_step": 1e3 * statistics.median(plains),
                "cosim_ms_per_step": 1e3 * statistics.median(cos),
                # what the runner adds per step for its one controlled truck (paired differences)
                "truck_ms_per_step": 1e3 * statistics.median(c - p for c, p in zip(cos, plains)),
                "ratio": statistics.median(ratios),
                "ratios": ratios,
                "goal": 1.15 if mode == "sublane" else 1.6,
                "cosim_steps": steps,
                "plan_s": summary.get("plan_compute_s", 0.0),
                "boundary": summary.get("boundary"),
                "lane_change_executed": summary["lane_change_executed"],
                "flow_veh_h_lane": args.flow,
            }
    if args.json:
        print(json.dumps(results, indent=2))
    else:
        print(f"co-simulation vs plain SUMO, {Path(args.scenario).name}, {args.flow:.0f} veh/h/lane, "
              f"{args.steps} steps of 0.05 s (median of {args.repeat} paired repeats)")
        for mode, r in results.items():
            print(f"  {mode:8s} plain {r['plain_ms_per_step']:.3f} ms/step  co-sim {r['cosim_ms_per_step']:.3f} ms/step  "
                  f"ratio {r['ratio']:.2f}x (goal <= {r['goal']}x)  per controlled truck {r['truck_ms_per_step']:.3f} ms/step  one-off plan {r['plan_s']:.2f} s [{r['boundary']}]  "
                  f"lane change {'yes' if r['lane_change_executed'] else 'no'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
