"""Case studies on curved roads: a case's conditions, where its change lies on the road, and
the curve-choice table.

A case study on a curve (``stplan case-studies --set road.alignment=curve_r800``, or the curve
set ``scenarios/curves/``) needs more of its scenario than the paper's table 4 gives: the
road's alignment, the lane the truck starts in, the side it changes to. :class:`CaseConditions`
holds that (from a scenario, :func:`conditions_from_scenario`), and the helpers here say where
on the road the empty-road runs of the case put their lane change:

- :func:`change_station`: the path starts ``lead_in(v)`` after the start of the first arc the
  truck meets after its departure, so that the roll model's run-in starts on the arc, in
  steady cornering, and the change and its settling lie on the arc (the shipped arcs are
  600 m long; a change with its run-in and settling covers at most about 300 m at 100 km/h);
- :func:`curvature_ahead`: the road's curvature range over the stretch a change would cover,
  by the bridge's own rule (:func:`stplan.transitions.change_stretch`: from the path's start over the longest
  candidate plus the settling after it), so the planner here sees what it sees in SUMO;
- the runs drive the real alignment: the road's reference line (its left edge) with the
  path laid at the start lane's offset, so the lane's own curvature ``kappa / (1 - kappa d)``
  is what the truck follows (the planner, like the bridge, is handed the reference line's).

:func:`curve_choice_table` shows what the curve changes in the plan: per case, the plan the
planner makes for the straight road at the start speed, driven on the curve, beside the plan
it makes knowing the curve (its path, and its speed when nothing is feasible at the start
speed: docs/road.md#speed-as-part-of-the-plan), driven on the curve too. Both are measured
with the roll model directly (no SUMO).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from stplan.boundary import LTR_THRESHOLD
from stplan.errors import InputError
from stplan.units import kmh_to_mps

__all__ = [
    "CaseConditions",
    "conditions_from_scenario",
    "road_text",
    "change_station",
    "lane_curvature",
    "change_side",
    "curvature_ahead",
    "place_path",
    "curve_choice_row",
    "curve_choice_table",
    "curve_choice_by_case",
    "write_curve_choice",
]

SIDE_TOL = 1e-9  # |curvature| below this is a straight [1/m]


@dataclass(frozen=True)
class CaseConditions:
    """What the tables of one case study need of its scenario."""

    label: str  # the scenario's label in the batch tables (its file stem)
    mu: float  # tyre-road friction [-]
    payload_t: float  # semitrailer payload [t]
    speed_kmh: float  # the truck's cruise speed [km/h]
    alignment: str = "straight"  # road.alignment (stplan/alignments.py, or "custom")
    segments: tuple = ()  # stplan.road.Segment of a custom alignment
    road_length_m: float = 2500.0  # length of the road's reference line [m]
    lanes: int = 3
    lane_width_m: float = 3.75  # [m]
    lane: int = 0  # lane the truck departs in (0 = rightmost)
    change_direction: str = "left"  # "left" (lane + 1) or "right"
    depart_pos_m: float = 300.0  # the truck's front bumper at its departure [m]
    after_change_s: float = 8.0  # simulated time after the change [s]
    description: str = field(default="", compare=False)

    @property
    def speed_mps(self) -> float:
        return kmh_to_mps(self.speed_kmh)

    @property
    def payload_kg(self) -> float:
        return 1000.0 * self.payload_t

    @property
    def sign(self) -> float:
        """+1 for a change to the left, -1 to the right."""
        return 1.0 if self.change_direction == "left" else -1.0

    @property
    def lane_offset_m(self) -> float:
        """Offset of the start lane's centre from the road's reference line (its left edge) [m]."""
        return -(self.lanes - self.lane - 0.5) * self.lane_width_m

    def road_alignment(self):
        """The road's alignment from its entry to its end (:func:`stplan.alignments.road_alignment`)."""
        return _alignment(self.alignment, float(self.road_length_m), tuple(self.segments))

    @property
    def curved(self) -> bool:
        from stplan.alignments import is_straight

        return not is_straight(self.road_alignment())

    def reference(self):
        """The road's reference line (:class:`stplan.road.RoadReference`), built once per road."""
        return _reference(self.alignment, float(self.road_length_m), tuple(self.segments))


@functools.lru_cache(maxsize=32)
def _alignment(name: str, length_m: float, segments: tuple):
    from stplan.alignments import road_alignment

    return road_alignment(name, length_m, segments)


@functools.lru_cache(maxsize=8)
def _reference(name: str, length_m: float, segments: tuple):
    return _alignment(name, length_m, segments).reference()


def conditions_from_scenario(sc, label: str | None = None) -> CaseConditions:
    """The :class:`CaseConditions` of a loaded scenario (``sumo_bridge.scenario.Scenario``)."""
    return CaseConditions(
        label=str(label or sc.name), mu=float(sc.ego.mu), payload_t=float(sc.ego.payload_t), speed_kmh=float(sc.ego.speed_kmh),
        alignment=str(sc.road.alignment), segments=tuple(seg.segment() for seg in sc.road.segments),
        road_length_m=float(sc.road.length_m), lanes=int(sc.road.lanes), lane_width_m=float(sc.road.lane_width_m),
        lane=int(sc.ego.lane), change_direction=str(sc.ego.change_direction), depart_pos_m=float(sc.ego.depart_pos_m),
        after_change_s=float(sc.simulation.after_change_s), description=str(sc.description))


def road_text(cond: CaseConditions) -> str:
    """The road in a few words: ``"curve_r800 (arc R 800 m left, 400-1000 m)"``, or ``"straight road"``."""
    if not cond.curved:
        return "straight road"
    arcs, s = [], 0.0
    for seg in cond.road_alignment().segments:
        if seg.kind == "arc":
            arcs.append(f"arc R {seg.radius_m:g} m {seg.direction}, {s:g}-{s + seg.length_m:g} m")
        s += seg.length_m
    return f"{cond.alignment} ({'; '.join(arcs) or 'clothoids only'})"


def change_station(cond: CaseConditions) -> float:
    """Station where the empty-road runs of a case start their path [m] (module docstring).

    ``lead_in(v)`` after the start of the first arc that ends after the truck's departure (or
    after the departure itself, when that is on the arc or no arc follows).
    """
    from stplan.vehicle import lead_in

    s = 0.0
    start = cond.depart_pos_m
    for seg in cond.road_alignment().segments:
        end = s + seg.length_m
        if seg.kind == "arc" and end > cond.depart_pos_m:
            start = max(s, cond.depart_pos_m)
            break
        s = end
    return float(start + lead_in(cond.speed_mps))


def lane_curvature(cond: CaseConditions, s: float) -> float:
    """Curvature of the start lane's centre at station ``s`` in the change's frame [1/m]: + = the
    change goes to the inside of the curve."""
    return float(cond.sign * cond.reference().offset_curvature(float(s), cond.lane_offset_m))


def change_side(cond: CaseConditions, s: float) -> str:
    """``"inside"``, ``"outside"`` or ``"straight"``: where a change at station ``s`` goes."""
    k = lane_curvature(cond, s)
    return "inside" if k > SIDE_TOL else ("outside" if k < -SIDE_TOL else "straight")


def curvature_ahead(cond: CaseConditions, s_path: float, speed: float) -> tuple[float, ...]:
    """The curvatures the bridge hands the planner for a change starting at ``s_path`` at ``speed``
    [m/s]: the start lane centre's over the stretch the change covers (:mod:`stplan.transitions`)."""
    from stplan.road import curvature_range
    from stplan.transitions import change_curvatures, change_stretch

    lo, hi = change_stretch(s_path, speed, cond.after_change_s)
    return change_curvatures(curvature_range(cond.reference(), lo, hi), cond.lane_offset_m)


def place_path(path, cond: CaseConditions, s_path: float, road_curvature=(0.0,)):
    """A canonical change (from (0, 0), to ``+-lateral_offset``) laid along the road as the bridge lays
    it: from station ``s_path`` at the start lane's offset, scaled to the lane width, stretched to the
    reference line's stations for the start lane's curvatures ``road_curvature``."""
    from stplan.path import ReferencePath
    from stplan.transitions import lane_stretch, stretched

    scale = cond.lane_width_m / abs(float(path.lateral_offset))
    if not math.isclose(scale, 1.0, rel_tol=1e-9):
        path = ReferencePath.from_xy(path.x, path.y * scale, name=path.name, params={**path.params, "lateral_scale": scale})
    path = stretched(path, lane_stretch(road_curvature, cond.lane_offset_m))
    return path.translated(s_path, cond.lane_offset_m)


def _changed(straight, aware) -> str:
    if aware.chosen is None:
        return "no change (nothing feasible down to the speed floor)"
    path = straight.chosen != aware.chosen
    speed = aware.speed_choice is not None and aware.speed_choice.reason == "slow_down"
    return {(True, True): "path and speed", (True, False): "path", (False, True): "speed"}.get((path, speed), "nothing")


def curve_choice_row(cond: CaseConditions, straight_planner, curve_planner) -> dict:
    """One case of the curve-choice table (:func:`curve_choice_table`).

    ``straight_planner`` plans for the straight road (road_curvature = 0) at the start speed;
    ``curve_planner`` (physics boundary) plans with the road's curvature over the change and
    its speed choice. Both plans are driven on the curve by the roll model at their speeds.
    """
    from stplan.vehicle import simulate_lane_changes

    v, mu, m = cond.speed_mps, cond.mu, cond.payload_kg
    off = math.copysign(abs(float(curve_planner.cluster.lateral_offset)), cond.sign)
    s0 = change_station(cond)
    kappa = curvature_ahead(cond, s0, v)
    straight = straight_planner.plan(mu, v, m, lateral_offset=off)
    aware = curve_planner.plan_speed(mu, v, m, lateral_offset=off, road_curvature=kappa)
    runs = [(p.chosen_path, p.speed) for p in (straight, aware) if p.chosen is not None]
    res = None
    if runs:
        res = simulate_lane_changes([place_path(p, cond, s0, kappa) for p, _ in runs], [sp for _, sp in runs], mu, m,
                                    road=cond.reference(), keep_series=False)
    measured = iter(range(len(runs)))

    def driven(p) -> dict:
        if p.chosen is None:
            return {"index": None, "ratio": math.nan, "predicted": math.nan, "ltr": math.nan, "lift": None, "status": ""}
        i = next(measured)
        return {"index": int(p.chosen), "ratio": int(round(p.candidates[p.chosen].ratio)), "predicted": float(p.candidates[p.chosen].ltr_max),
                "ltr": float(res.ltr_max[i]), "lift": bool(res.wheel_lift[i]), "status": str(res.status[i])}

    a, b = driven(straight), driven(aware)
    k0 = lane_curvature(cond, s0)
    choice = aware.speed_choice
    return {
        "case": cond.label, "road": road_text(cond), "change": f"{cond.change_direction}, to the {change_side(cond, s0)}",
        "mu": cond.mu, "payload_t": cond.payload_t, "start_speed_kmh": cond.speed_kmh,
        "path_start_station_m": s0, "lane_radius_m": 1.0 / k0 if k0 else math.inf,
        "straight_boundary": straight.boundary, "straight_index": a["index"], "straight_ratio": a["ratio"],
        "straight_ltr_predicted_straight_road": a["predicted"], "straight_ltr_max_on_curve": a["ltr"],
        "straight_ge_0_9_on_curve": None if a["index"] is None else bool(a["ltr"] >= LTR_THRESHOLD or a["lift"]),
        "straight_wheel_lift_on_curve": a["lift"], "straight_status_on_curve": a["status"],
        "curve_boundary": aware.boundary, "curve_index": b["index"], "curve_ratio": b["ratio"],
        "curve_speed_kmh": math.nan if choice.speed is None else choice.speed * 3.6, "curve_speed_reason": choice.reason,
        "curve_speed_choice": choice.describe(), "curve_ltr_predicted": b["predicted"], "curve_ltr_max_on_curve": b["ltr"],
        "curve_wheel_lift_on_curve": b["lift"], "curve_status_on_curve": b["status"], "planner_changed": _changed(straight, aware),
    }


#: column -> label of the Markdown table (one row per quantity, one column per case)
CHOICE_LABELS = {
    "road": "Road",
    "change": "Change",
    "mu": "mu [-]",
    "payload_t": "Payload [t]",
    "start_speed_kmh": "Start speed [km/h]",
    "path_start_station_m": "Path start, station along the road [m]",
    "lane_radius_m": "Radius of the start lane there [m] (+ = the change goes to the inside, - = to the outside)",
    "straight_boundary": "Straight-road plan: boundary",
    "straight_index": "Straight-road plan: candidate",
    "straight_ratio": "Straight-road plan: weight ratio w2/w1",
    "straight_ltr_predicted_straight_road": "Straight-road plan: LTR_max on the straight road (boundary) [-]",
    "straight_ltr_max_on_curve": "Straight-road plan: LTR_max driven on the curve [-]",
    "straight_ge_0_9_on_curve": "Straight-road plan: LTR_max >= 0.9 or wheel lift on the curve",
    "straight_wheel_lift_on_curve": "Straight-road plan: wheel lift on the curve",
    "straight_status_on_curve": "Straight-road plan: roll model's status on the curve",
    "curve_boundary": "Curve-aware plan: boundary",
    "curve_index": "Curve-aware plan: candidate",
    "curve_ratio": "Curve-aware plan: weight ratio w2/w1",
    "curve_speed_kmh": "Curve-aware plan: speed [km/h]",
    "curve_speed_reason": "Curve-aware plan: speed choice",
    "curve_ltr_predicted": "Curve-aware plan: LTR_max by its boundary (on the arc) [-]",
    "curve_ltr_max_on_curve": "Curve-aware plan: LTR_max driven on the curve [-]",
    "curve_wheel_lift_on_curve": "Curve-aware plan: wheel lift on the curve",
    "curve_status_on_curve": "Curve-aware plan: roll model's status on the curve",
    "planner_changed": "What the curve changed",
}


def curve_choice_table(conditions, straight_boundary: str | None = None, cluster=None) -> pd.DataFrame:
    """Per case on a curved road: the straight-road plan against the curve-aware plan, both
    driven on the curve by the roll model (one row per case; cases on a straight road are left out).

    Parameters
    ----------
    conditions : sequence of CaseConditions
    straight_boundary : str, optional
        Boundary of the straight-road plan; default the planner's on a straight road
        (:func:`stplan.boundaries.default_boundary_name`: the shipped surrogate). The curve-aware
        plan always uses the physics boundary, as ``planner.boundary = "auto"`` does on a curve
        until the surrogate has a curvature input.
    cluster : PathCluster, optional
        Candidate paths (the shipped cluster by default).

    Returns
    -------
    DataFrame
        Columns of :data:`CHOICE_LABELS` after ``case``; ``curve_speed_choice`` says why in words.
    """
    from stplan.cluster import load_cluster
    from stplan.boundaries import default_boundary_name
    from stplan.planner import Planner

    curved = [c for c in conditions if c.curved]
    if not curved:
        return pd.DataFrame()
    cluster = cluster or load_cluster()
    straight = Planner(cluster=cluster, boundary=straight_boundary or default_boundary_name())
    aware = Planner(cluster=cluster, boundary="physics")
    return pd.DataFrame([curve_choice_row(c, straight, aware) for c in curved])


def write_curve_choice(table: pd.DataFrame, stem, title: str | None = None) -> None:
    """``stem.csv`` (one row per case) and ``stem.md`` (one column per case, easier to read)."""
    from stplan.io import atomic_path, atomic_write_text

    from analysis.tables import to_markdown

    if table.empty:
        raise InputError("the curve-choice table is empty (no case on a curved road)")
    with atomic_path(f"{stem}.csv") as tmp:
        table.to_csv(tmp, index=False)
    wide = curve_choice_by_case(table)
    notes = ("\n" + "\n".join(f"- {row['case']}: {row['curve_speed_choice']}" for _, row in table.iterrows()) + "\n")
    atomic_write_text(f"{stem}.md", (f"### {title}\n\n" if title else "") + to_markdown(wide) + notes)


def curve_choice_by_case(table: pd.DataFrame) -> pd.DataFrame:
    """The curve-choice table turned: one row per quantity (labelled), one column per case."""
    cols = [c for c in CHOICE_LABELS if c in table.columns]
    wide = pd.DataFrame({"quantity": [CHOICE_LABELS[c] for c in cols]})
    for _, row in table.iterrows():
        wide[str(row["case"])] = [_cell(row[c]) for c in cols]
    return wide


def _cell(v):
    if v is None:
        return ""
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (float, np.floating)) and math.isfinite(v) and not float(v).is_integer():
        return float(f"{v:.4g}")
    return v
