"""Case studies at their exact conditions on an empty road (the TruckSim-style comparison).

In SUMO the truck meets the lane change wherever traffic lets it: behind a slower leader it
may have to slow down before a roll-feasible path clears the leader, so the speed at the
start of the change can be below the table-4 speed (the SUMO case tables report it). The
paper's own comparison was path tracking at exactly the table-4 friction, payload and
speed. This module reproduces that: for each case and planner, the planner's path is
tracked closed loop by the same driver and roll model at exactly those conditions, and the
table 5-8 metrics are taken over the same lane-change window as
``stplan vehicle lane-change`` uses.

On a curved road (:class:`analysis.curves.CaseConditions` with a curved alignment) the runs
drive the road itself: the road's reference line with every path laid at the start lane's
offset, from the station :func:`analysis.curves.change_station` (the run-in starts where the
first arc after the truck's departure starts, so change and settling lie on the arc, in
steady cornering before the change). The ``stplan`` planner there sees the road's curvature
over the change (physics boundary, as ``planner.boundary = "auto"`` on a curve) and chooses
its speed too (``Planner.plan_speed``); it drives at the speed it chose, every other planner
at the case's speed. The average curvature is then the world curve's, road and manoeuvre
together, as in the SUMO tables (docs/road.md#what-along-s-means).

Planners: ``stplan`` (the cluster, the default roll-stability boundary, the cost),
``stplan-unconstrained`` (no boundary), ``sigmoid`` and ``quintic`` (stplan.baselines).
SUMO's own lane change needs traffic and is only in the SUMO tables.
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd

from analysis import paper

__all__ = ["EXACT_PLANNERS", "exact_case_tables", "exact_table", "paper_conditions"]

EXACT_PLANNERS = ("stplan", "sigmoid", "quintic", "stplan-unconstrained")
EXTRA = {
    "x_length_m": "Lane-change length along the road [m]",
    "ltr_bound_by": "LTR_max bound by (tractor / trailer / total)",
    "ltr_rear_axle_max": "Rearmost-axle LTR_max [-]",
    "max_cross_track_m": "Max path-following error [m]",
    "outcome": "Outcome on the empty road (success, wheel_lift, rollover, off_path; as in summary.json)",
}
# rows of a curved road only, after EXTRA
CURVE_EXTRA = {
    "change_speed_kmh": "Speed of the change [km/h] (stplan: the speed it chose)",
    "path_start_m": "Path start, station along the road's reference line [m]",
    "lane_radius_m": "Radius of the start lane there [m] (+ = the change goes to the inside, - = to the outside)",
}


def roll_outcome(vehicle_status: str, wheel_lift: bool) -> str:
    """The roll model's result of one path on the empty road named as a run's outcome
    (:data:`sumo_bridge.summary.OUTCOMES`): a table row never says "status" for what happened to the truck."""
    from sumo_bridge.summary import classify_outcome

    return classify_outcome("ran", "", 0, vehicle_status, wheel_lift, True, 0)


def paper_conditions(case: int):
    """The :class:`analysis.curves.CaseConditions` of paper case ``case`` on the straight road (table 4)."""
    from analysis.curves import CaseConditions

    c = paper.CASES[case]
    return CaseConditions(label=f"case{case}", mu=c["mu"], payload_t=c["payload_t"], speed_kmh=c["speed_kmh"])


def _straight_paths(mu: float, v: float, m: float, boundary: str | None):
    from stplan import baselines
    from stplan.cluster import load_cluster
    from stplan.boundaries import default_boundary_name, make_boundary
    from stplan.planner import Planner

    cluster = load_cluster()
    paths, notes = {}, {}
    for name, bnd in (("stplan", boundary or default_boundary_name()), ("stplan-unconstrained", "unconstrained")):
        if bnd == "surrogate":  # as plan, simulate and lane-change: outside its training ranges the physics boundary judges
            bnd = make_boundary("surrogate", fallback=make_boundary("physics"))
        plan = Planner(cluster=cluster, boundary=bnd).plan(mu, v, m)
        if plan.chosen is None:
            notes[name] = f"no feasible candidate ({plan.boundary} boundary)"
            continue
        paths[name] = plan.chosen_path
        notes[name] = f"{plan.boundary} boundary, ratio {plan.candidates[plan.chosen].ratio:.0f}"
    paths["sigmoid"] = baselines.sigmoid_path(v)
    paths["quintic"] = baselines.quintic_path(v)
    return paths, notes, (mu, v, m)


def _curve_paths(cond, boundary: str | None):
    """Paths (laid along the road), speeds and notes of every planner on a curved road."""
    from stplan import baselines
    from stplan.cluster import load_cluster
    from stplan.planner import Planner

    from analysis.curves import change_station, curvature_ahead, place_path

    v, mu, m = cond.speed_mps, cond.mu, cond.payload_kg
    cluster = load_cluster()
    off = math.copysign(abs(float(cluster.lateral_offset)), cond.sign)
    s0 = change_station(cond)
    canonical, speeds, notes = {}, {}, {}
    kappa = curvature_ahead(cond, s0, v)
    plan = Planner(cluster=cluster, boundary=boundary or "physics").plan_speed(mu, v, m, lateral_offset=off, road_curvature=kappa)
    if plan.chosen is None:
        notes["stplan"] = f"{plan.boundary} boundary: {plan.speed_choice.describe()}"
    else:
        canonical["stplan"], speeds["stplan"] = plan.chosen_path, plan.speed
        sc = plan.speed_choice
        how = f"slowed from {sc.requested * 3.6:.1f} to {sc.speed * 3.6:.1f} km/h" if sc.reason == "slow_down" else "at the case's speed"
        notes["stplan"] = f"{plan.boundary} boundary, ratio {plan.candidates[plan.chosen].ratio:.0f}, {how}"
    free = Planner(cluster=cluster, boundary="unconstrained").plan(mu, v, m, lateral_offset=off)
    canonical["stplan-unconstrained"] = free.chosen_path
    notes["stplan-unconstrained"] = f"unconstrained boundary, ratio {free.candidates[free.chosen].ratio:.0f}"
    canonical["sigmoid"] = baselines.sigmoid_path(v, lateral_offset=off)
    canonical["quintic"] = baselines.quintic_path(v, lateral_offset=off)
    for name in canonical:
        speeds.setdefault(name, v)
    return {n: place_path(p, cond, s0, kappa) for n, p in canonical.items()}, speeds, notes, s0


def _cell(val):
    # 4 significant digits: the table mixes numbers and words, so it is not reformatted later
    return float(f"{val:.4g}") if isinstance(val, (float, np.floating)) and math.isfinite(val) else val


def _table(metrics: dict, paths: dict, notes: dict, extra: dict, paper_case: int | None, curved: bool) -> pd.DataFrame:
    rows = []
    ours_col, sig_col = paper.reference_columns(curved)
    for key, label, pkey in paper.metric_rows(extra, curved=curved):
        row = {"metric": label}
        for n in EXACT_PLANNERS:
            val = metrics.get(n, {}).get(key, np.nan if n in paths else notes.get(n, ""))
            row[n] = _cell(val)
        if paper_case is not None:
            row[ours_col], row[sig_col] = paper.PAPER_TABLES[paper_case].get(pkey, (np.nan, np.nan))
        rows.append(row)
    path_row = {"metric": "Path", **{n: notes.get(n, paths[n].name if n in paths else "") for n in EXACT_PLANNERS}}
    if paper_case is not None:
        path_row[ours_col], path_row[sig_col] = "", ""
    rows.append(path_row)
    return pd.DataFrame(rows)


def exact_table(cond, boundary: str | None = None, paper_case: int | None = None) -> pd.DataFrame:
    """Table 5-8 metrics of every planner at the exact conditions of one case, on an empty road.

    Parameters
    ----------
    cond : analysis.curves.CaseConditions
        The case: friction, payload, speed and the road (straight, or curved: module docstring).
    boundary : str, optional
        Roll-stability boundary of the ``stplan`` planner (default: the planner's default on a
        straight road, the physics boundary on a curve).
    paper_case : int, optional
        Paper case whose values go into two reference columns (labelled as the paper's
        straight-road TruckSim values on a curve).

    Returns
    -------
    DataFrame
        Rows = metrics (the paper's five with their companion rows, u-average curvature and
        whole-vehicle LTR, then diagnostics), columns = planners (+ the paper's values).
    """
    from stplan.frenet import FrenetPath
    from stplan.vehicle import simulate_lane_changes
    from stplan.vehicle.metrics import lane_change_metrics

    from analysis.curves import lane_curvature

    curved = cond.curved
    if curved:
        paths, speeds, notes, s0 = _curve_paths(cond, boundary)
    else:
        paths, notes, (mu, v, m) = _straight_paths(cond.mu, cond.speed_mps, cond.payload_kg, boundary)
        speeds = {n: v for n in paths}
        if cond.sign < 0:
            paths = {n: p.mirrored() for n, p in paths.items()}
    names = [p for p in EXACT_PLANNERS if p in paths]
    road = {"road": cond.reference()} if curved else {}
    res = simulate_lane_changes([paths[n] for n in names], [speeds[n] for n in names], cond.mu, cond.payload_kg,
                                keep_series=True, **road)
    metrics = {}
    for i, n in enumerate(names):
        metrics[n] = lane_change_metrics(res, i, paths[n], speeds[n])
        metrics[n]["x_length_m"] = float(paths[n].x_length)
        if metrics[n].get("status", "ok") != "ok":  # LTR_max is 1 because the run ended, not a unit's LTR
            metrics[n]["ltr_bound_by"] = metrics[n]["status"]
        metrics[n]["outcome"] = roll_outcome(metrics[n].get("status", "ok"), bool(metrics[n].get("wheel_lift")))
        if curved:
            k = lane_curvature(cond, s0)
            metrics[n].update(avg_curvature=float(FrenetPath(cond.reference(), paths[n]).mean_abs_curvature),
                              change_speed_kmh=speeds[n] * 3.6, path_start_m=s0, lane_radius_m=1.0 / k if k else math.inf)
    extra = {**EXTRA, **CURVE_EXTRA} if curved else EXTRA
    return _table(metrics, paths, notes, extra, paper_case, curved)


def exact_case_tables(cases=(1, 2, 3, 4), boundary: str | None = None) -> dict[int, pd.DataFrame]:
    """Per paper case: table 5-8 metrics of every planner at the exact table-4 conditions (straight road).

    Parameters
    ----------
    cases : sequence of int
    boundary : str, optional
        Roll-stability boundary of the ``stplan`` planner (default: the planner's default).

    Returns
    -------
    dict of DataFrame
        :func:`exact_table` of each case, with the paper's values ("paper: ours",
        "paper: Sigmoid").
    """
    return {case: exact_table(paper_conditions(case), boundary=boundary, paper_case=case) for case in cases}
