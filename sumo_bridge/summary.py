"""A finished run in numbers: ``summary.json``, its field descriptions, the run's outcome.

``simulation`` says whether the software ran the simulation to its end ("ran" / "failed"),
whatever happened to the truck: a run that rolled over *ran*. ``outcome`` says what happened
to the truck, in this order of precedence::

    failed            the software failed (see "error")
    invalid_scenario  the road did not look as the scenario says after the insertion
    collision         the truck touched another vehicle
    rollover          the roll model rolled over
    off_path          the truck lost its path (rear axle > 3 m off, jackknife or divergence)
    wheel_lift        a wheel lifted (an axle's LTR reached 0.99) without a rollover
    success           the lane change was completed
    evaded            no planned change, but an evasive one (an emergency lane change) was completed
    aborted           a change was started and aborted, none completed
    no_change         no change was started (``no_change_reason`` says why)

Earlier versions wrote ``status`` ("ok" / "failed") instead of ``simulation``, a name readers
took for the outcome (a rollover had ``status: ok``); :func:`simulation_of` reads either, so run
and batch folders written before still resume, report and replay.

Times in the summary (``*_time_s``) count from the truck's departure, ``t_depart_s`` is
that moment in SUMO time; ``timeseries.parquet`` and ``events.jsonl`` use SUMO time.
``summary_fields.json`` in every run folder gives the meaning and unit of every key.
"""
from __future__ import annotations

import math
import platform
from typing import Any

import numpy as np

from stplan.units import G, mps_to_kmh

from .detectors import traffic_figures
from .fleet import FLEET_FIELDS, fleet_figures
from .record import RunRecord
from .runfolder import SIMULATION_STATES, simulation_of, simulation_ran
from .safety import (HARD_BRAKE_MPS2, articulation_figures, brake_onsets, braking_figures, evasion_figures, min_of,
                     ssm_figures)
from .setup import RunSetup

__all__ = ["TIMESERIES_COLUMNS", "SUMMARY_FIELDS", "OUTCOMES", "SIMULATION_STATES", "simulation_of", "simulation_ran", "summarise", "failed_summary", "classify_outcome", "versions",
           "brake_onsets", "HARD_BRAKE_MPS2", "timeseries_frame"]

OUTCOMES = ("success", "evaded", "no_change", "aborted", "wheel_lift", "rollover", "off_path", "collision", "invalid_scenario", "failed")

#: Columns of ``timeseries.parquet`` (one row per SUMO step, values at the end of the step).
#: Written to every run folder as ``columns.json``. Poses are SUMO's world frame: x along the
#: road [m], y to the left [m]; "origin"/"target" are the lanes of the manoeuvre, fixed for the run.
TIMESERIES_COLUMNS: dict[str, str] = {
    "time": "SUMO time [s]",
    "state": "policy state: cruise, approach (holding speed behind a slower leader), follow (SUMO's car following "
             "behind it), changing, aborting, done; sumo for the sumo planner (docs/traffic_policy.md)",
    "x": "tractor rear-axle (drive-tandem) centre: station along the road [m] (world x on the straight road; docs/road.md)",
    "y": "tractor rear-axle centre: lateral offset from the road's reference line, + = left [m] (world y on the straight road)",
    "heading": "tractor heading relative to the road, 0 = along the road, + = left [rad]",
    "world_x": "tractor rear-axle centre, world x [m]", "world_y": "tractor rear-axle centre, world y [m]",
    "road_curvature": "curvature of the road's reference line at the rear axle's station, + = turning left [1/m]",
    "front_x": "tractor front-bumper centre, station [m]", "front_y": "tractor front-bumper centre, offset [m]",
    "speed": "truck speed [m/s]",
    "steer": "front road-wheel angle [rad]", "steer_wheel_deg": "steering-wheel angle (road-wheel x steering ratio) [deg]",
    "yaw_rate": "tractor yaw rate [rad/s]", "yaw_rate_trailer": "semitrailer yaw rate [rad/s]",
    "lat_acc": "tractor lateral acceleration [m/s^2]", "lat_acc_trailer": "semitrailer lateral acceleration [m/s^2]",
    "articulation": "tractor heading - trailer heading [rad]",
    "roll_tractor": "tractor sprung-mass roll angle [rad]", "roll_trailer": "trailer sprung-mass roll angle [rad]",
    "ltr_tractor": "load transfer ratio of the tractor, signed [-]", "ltr_trailer": "LTR of the semitrailer [-]",
    "ltr_total": "LTR of the whole vehicle [-]", "ltr_rear_axle": "LTR of the rearmost trailer axle [-]",
    "ltr_max_abs": "max(|LTR tractor|, |trailer|, |total|), capped at 1 [-]", "wheel_lift": "an axle has lifted [bool]",
    "cross_track": "rear-axle distance to the reference path, + = path to the left [m]",
    "trailer_x": "trailer-tandem centre, station [m]", "trailer_y": "trailer-tandem centre, offset [m]",
    "ref_y": "reference path y at the rear axle's x during a manoeuvre [m] (NaN otherwise)",
    "lane": "SUMO lane index of the ego's front-bumper centre",
    "obs_x": "SUMO front-bumper station at the start of the step [m]", "obs_y": "SUMO front-bumper offset at the start of the step [m]",
    "obs_speed": "SUMO speed at the start of the step [m/s]", "obs_accel": "SUMO acceleration at the start of the step [m/s^2]",
    "E_r": "FIS1 risk factor [-]", "E_ra": "risk-avoidance factor, eq 5 [-]", "E_steer": "FIS2 decision factor [-]",
    "D_safe": "safety distance, eq 6 [m]", "D_sp": "start distance, eq 7, of the start reading in use [m]",
    "change": "the decision wants a lane change [bool] (decision values only near a slower leader; NaN otherwise)",
    "brake_point_gap": "gap to the slower leader at which the truck must brake if it does not change [m]",
    "start_gap_needed": "gap the chosen path needed at the start (start row only) [m]",
    "progress": "share of the lateral offset the rear axle has covered during a manoeuvre [-]",
    "braking": "deceleration the policy commands: during a manoeuvre, or on the approach to the following gap once a change is wanted [m/s^2]",
    "origin_leader_gap": "bumper gap to the origin-lane leader [m] (NaN: none within the sensing range)",
    "origin_leader_speed": "[m/s]", "origin_leader_accel": "SUMO's acceleration of the step [m/s^2]",
    "origin_leader_accel_trend": "the acceleration the policy predicts it with (1-s average; braking beyond 3 m/s^2 at once) [m/s^2]",
    "origin_leader_id": "SUMO id",
    "origin_follower_gap": "[m]", "origin_follower_speed": "[m/s]", "origin_follower_accel": "[m/s^2]",
    "origin_follower_accel_trend": "[m/s^2]", "origin_follower_id": "",
    "target_leader_gap": "[m]", "target_leader_speed": "[m/s]", "target_leader_accel": "[m/s^2]",
    "target_leader_accel_trend": "[m/s^2]", "target_leader_id": "",
    "target_follower_gap": "[m]", "target_follower_speed": "[m/s]", "target_follower_accel": "[m/s^2]",
    "target_follower_accel_trend": "[m/s^2]", "target_follower_id": "",
    "min_gap": "smallest bumper gap to any vehicle whose footprint overlaps the truck's laterally [m]",
    "ttc": "smallest time to collision with such a vehicle [s] (NaN: none closing in; docs/traffic_policy.md)",
    "ttc_id": "SUMO id of that vehicle", "ttc_role": "follower: the truck closes in on it; leader: it closes in on the truck",
    "drac": "largest deceleration rate to avoid a crash over those vehicles [m/s^2]",
    "n_neighbours": "vehicles within the sensing radius",
    "sumo_x": "sumo planner: SUMO front-bumper x [m]", "sumo_y": "sumo planner: SUMO front-bumper y [m]",
    "sumo_angle": "sumo planner: SUMO angle (0 = north, clockwise) [deg]",
}

_T = "time from the truck's departure [s]"
#: Meaning and unit of every key of ``summary.json`` (written to every run folder).
SUMMARY_FIELDS: dict[str, str] = {
    "simulation": "did the software run the simulation to its end: ran | failed (whatever happened to the truck: "
                  "see outcome; earlier versions wrote status: ok | failed)",
    "error": "why it failed (failed runs only)",
    "outcome": "what happened to the truck: " + " | ".join(OUTCOMES) + " (sumo_bridge/summary.py)",
    "no_change_reason": "why no change was started (outcome no_change)",
    "planner": "planner", "boundary": "roll-stability boundary actually used: surrogate | physics | surrogate+physics (candidates "
                "outside the surrogate's training ranges judged by the physics boundary) | unconstrained | none",
    "boundary_fallback_candidates": "candidates judged by the physics fallback of the surrogate [count]",
    "warnings": "every fallback of the run (also printed by stplan simulate / batch / case-studies), one line each",
    "start_mode": "start reading: path (default) | paper", "lateral_mode": "sublane | fast", "seed": "SUMO seed",
    "mu": "road friction [-]", "payload_t": "payload [t]", "speed_kmh": "set speed [km/h]",
    "flow_veh_h_lane": "background flow [veh/h/lane]",
    "lane_change_executed": "a lane change was started and completed [bool]",
    "lane_change_decided": "the decision asked for a change [bool]",
    "lane_change_success": "completed, no collision, the roll model upright [bool]",
    "collisions": "collisions of the truck (also in a failed run once they happened) [count]",
    "collisions_other": "collisions between other vehicles from the truck's insertion on [count] (those of the "
                        "warm-up are in the saved state's state.json)",
    "ltr_max": "largest of |LTR| tractor, trailer, whole vehicle over the run, 1 after a rollover or loss of path [-]",
    "ltr_bound_by": "which of tractor / trailer / total gave ltr_max; the roll model's status (rollover, diverged, ...) when that set it to 1",
    "ltr_total_max": "largest |LTR| of the whole vehicle (the paper's eq 17) [-]",
    "ltr_tractor_max": "largest |LTR| of the tractor [-]", "ltr_trailer_max": "largest |LTR| of the semitrailer [-]",
    "avg_curvature_u": "mean |curvature| of the planned B-spline averaged over its parameter u (the PSO fitness term) [1/m]",
    "payload_cg_m": "height of the payload's centre of gravity above the ground [m]",
    "ltr_max_window": "ltr_max over the lane-change window [-]", "ltr_rear_axle_max": "largest |LTR| of the rearmost axle [-]",
    "wheel_lift": "an axle lifted (|LTR| >= 0.99) [bool]", "vehicle_status": "roll model: ok | rollover | off_path | jackknife | diverged",
    "avg_curvature": "mean |curvature| of the planned path, averaged over its stations (x on the straight road) [1/m]; "
                     "on a curve that of the world curve, road and manoeuvre together (docs/road.md)",
    "avg_steer_deg": "mean |steering-wheel angle| over the lane-change window [deg]",
    "avg_yaw_rate_deg_s": "mean |yaw rate| over the window [deg/s]", "avg_lat_acc_g": "mean |lateral acceleration| over the window [g]",
    "max_cross_track_m": "largest rear-axle distance to the path over the window [m]",
    "min_gap_m": "smallest bumper gap to a laterally overlapping vehicle [m]",
    "min_ttc_s": "smallest time to collision with a laterally overlapping vehicle over the run [s] (NaN: none closing in)",
    "min_ttc_role": "follower (the truck closed in) | leader (the other closed in on the truck)",
    "min_ttc_vehicle": "SUMO id of that vehicle", "min_ttc_time_s": _T,
    "min_ttc_as_follower_s": "smallest TTC with the truck closing in on a vehicle ahead [s]",
    "min_ttc_as_leader_s": "smallest TTC with a vehicle closing in on the truck from behind [s]",
    "min_ttc_change_s": "smallest TTC during the lane-change window [s]",
    "min_ttc_target_follower_s": "smallest TTC of the target-lane follower on the truck while the truck's footprint "
                                 "occupies the target lane during the change [s]",
    "max_drac_mps2": "largest deceleration rate to avoid a crash [m/s^2]",
    "ssm_min_ttc_s": "SUMO SSM device: smallest TTC [s] (judged by the lane of the truck's front-bumper centre)",
    "ssm_max_drac_mps2": "SUMO SSM device: largest DRAC [m/s^2]", "ssm_min_pet_s": "SUMO SSM device: smallest PET [s]",
    "ssm_conflicts": "SUMO SSM device: encounters logged [count]",
    "trips": "vehicles (the truck left out) that entered after the truck's insertion and left the road before the end "
             "(SUMO tripinfo) [count]",
    "travel_time_mean_s": "mean travel time of those trips [s] (NaN: none)",
    "delay_mean_s": "mean delay of those trips (SUMO timeLoss: the time lost against driving at the desired speed) [s]",
    "throughput_veh_h": "mean all-lane flow of the road's last segment over the full intervals of traffic.parquet [veh/h]",
    "capacity_veh_h": "highest all-lane flow of any segment averaged over 5 consecutive full intervals of traffic.parquet "
                      "(the highest 5-minute flow at the default 60 s) [veh/h]; NaN: the run has fewer intervals",
    "capacity_segment": "the segment of capacity_veh_h (-1: none)",
    **FLEET_FIELDS,
    "max_decel_mps2": "largest deceleration of the truck after its departure [m/s^2]",
    "mean_decel_mps2": "mean deceleration of the truck over the time it braked (deceleration > 0.5 m/s^2) [m/s^2]",
    "braking_time_s": "time the truck braked (deceleration > 0.5 m/s^2) [s]",
    "time_above_service_s": "time the truck braked harder than its service braking (policy.service_decel_mps2) [s]",
    "brake_capacity_mps2": "the truck's braking capacity on the run's road (sumo_bridge.demand.truck_brake_capacity: "
                           "SUMO's emergencyDecel of the truck) [m/s^2]",
    "decel_over_capacity": "max_decel_mps2 / brake_capacity_mps2 [-]",
    "min_stopping_margin_m": "smallest distance that would have been left to the leader in the truck's lane had the truck "
                             "braked to a stop at its capacity from that step, its leader braking to a stop at 4.5 m/s^2: "
                             "gap + v_l^2/(2 x 4.5) - v^2/(2 capacity); negative: no braking could avoid it from there; "
                             "NaN: never a leader within the sensing range [m]",
    "min_stopping_margin_time_s": _T + " of that smallest margin",
    "stop_gap_m": "gap to the leader when the truck first stood still (speed < 0.1 m/s) [m]; NaN: it did not stop behind one",
    "max_articulation_deg": "largest |articulation angle| tractor - trailer (jackknife) [deg]",
    "max_articulation_rate_deg_s": "largest |rate of the articulation angle| [deg/s]",
    "evasions": "evasive manoeuvres of the policy (events evasion_start) [count]",
    "evasion_ltr_max": "largest |LTR| (tractor, trailer, whole vehicle) during the evasions [-]; NaN: none",
    "hard_brakes_caused_braking": "onsets of braking harder than 4 m/s^2 of the truck's follower in its lane, less than "
                                  "3 s behind it, while the truck braked harder than its service braking and 5 s after "
                                  "[count] (hard_brakes_caused counts those of a lane change)",
    "emergency_brakes": "braking episodes beyond the service braking (events emergency_braking) [count]",
    "hard_brakes_caused": "onsets of braking harder than 4 m/s^2 of the truck's followers from the moment its footprint "
                          "entered the target lane until 5 s after that manoeuvre ended, by followers less than 3 s behind it, "
                          "one per vehicle while its hard steps are < 1 s apart: the target lane's throughout, the "
                          "origin lane's while the footprint overlaps it [count]",
    "decision_time_s": _T, "decision_gap_m": "gap to the leader at the decision [m]",
    "decision_E_steer": "E_steer at the decision [-]", "decision_D_sp_m": "D_sp at the decision [m]",
    "lane_change_start_time_s": _T + " (the attempt that completed, else the first)",
    "lane_change_start_x_m": "front-bumper x at that start [m]", "lane_change_start_rear_x_m": "rear-axle x at that start [m]",
    "lane_change_start_gap_m": "gap to the slower leader at that start [m]",
    "lane_change_start_gap_needed_m": "gap the chosen path needed there (path-aware start distance) [m]",
    "lane_change_start_speed_kmh": "truck speed at that start [km/h]",
    "lane_change_end_time_s": _T, "lane_change_end_x_m": "rear-axle x at the end of the path [m]",
    "lane_change_duration_s": "start to end [s]", "lane_change_distance_m": "rear-axle x at the end minus at the start [m]",
    "decision_to_end_s": "[s]", "settle_time_s": "end of the path to the roll model settled on the lane centre [s]",
    "speed_reduction_to_kmh": "speed the roll boundary had the truck slow to before the change (no candidate was feasible "
                              "at its speed; speed as part of the plan, docs/road.md) [km/h]; NaN: none",
    "speed_reduction_reason": "why (the planner's speed choice)",
    "attempts": "lane changes started [count]", "aborted": "aborts [count]",
    "cancelled": "changes called off before the truck had moved sideways (no abort manoeuvre) [count]",
    "postponed": "postponements [count]",
    "postponed_s": "time between the first postponement and the start (or the end of the run) [s]",
    "lane_conflicts": "predicted conflicts during a manoeuvre that did not abort it [count]",
    "target_lane_closed": "same as lane_conflicts (older name) [count]",
    "time_loss_s": "travel time minus distance / set speed [s]", "simulated_s": "simulated time from the departure [s]",
    "steps": "rows of timeseries.parquet",
    "end_reason": "duration | after_change | road_end | stopped | collision (a collision of the truck ends the run) | "
                  "vehicle_* | invalid_scenario",
    "collision_time_s": "first collision of the truck: " + _T + " (NaN: none)",
    "collision_type": "SUMO's collision type of it (collision = rear-end, side, frontal ...)",
    "collision_collider": "SUMO id of the vehicle that ran into the other (the truck: ego)",
    "collision_victim": "SUMO id of the vehicle that was hit",
    "collision_other": "SUMO id of the vehicle the truck touched (collider or victim)",
    "impact_speed_mps": "the truck's speed at that collision [m/s]",
    "collision_other_speed_mps": "the other vehicle's speed at that collision [m/s]",
    "relative_speed_mps": "|collider speed - victim speed| at that collision [m/s]",
    "t_depart_s": "SUMO time of the truck's departure [s]",
    "plan_chosen": "cluster index of the chosen candidate", "plan_compute_s": "time of the planning calls [s]",
    "plan_calls": "planner calls (cached per rounded speed) [count]",
    "plan_checks": "roll-model checks of options about to be committed (the plan-level guarantee; 0 on a physics boundary) [count]",
    "plan_checks_rejected": "of those, options the roll model rejected (the next option was taken) [count]",
    "plan_check_s": "wall-clock time of those checks [s]", "plan_speed_kmh": "speed the chosen plan was made for [km/h]",
    "plan_feasible": "candidates inside the boundary [count]", "plan_candidates": "candidates [count]",
    "plan_boundary": "boundary of the plan", "plan_ltr_predicted": "boundary's LTR_max estimate of the chosen path [-]",
    "plan_ltr_upper": "its conformal upper bound [-]", "plan_ratio": "w2/w1 of the chosen path",
    "path_length_m": "arc length of the chosen path [m]", "path_x_length_m": "its length along the road [m]",
    "abort_checks": "abort paths simulated from the truck's state [count]", "wall_s": "wall-clock seconds of the phases",
    "wall_time_s": "wall-clock seconds of the run", "run_dir": "where this run folder was written (OUT, or OUT.failed for a failed rerun beside a successful run)", "scenario": "scenario name",
    "error_type": "exception class of a failure", "traceback": "a bug's traceback (failed runs only)",
    "warmup_source": "where the background traffic at the truck's insertion came from: state (a saved SUMO state of "
                     "the warm-up, simulated once per traffic configuration and loaded) | none (no warm-up)",
    "net_file": "the net the run used, relative to the run folder", "net_sha256": "sha256 of that net file",
    "state_file": "the saved warm-up state the run loaded, relative to the run folder (sumo_bridge/traffic_state.py)",
    "state_key": "hash of the traffic configuration the state belongs to: runs with the same key met the same traffic",
    "state_sha256": "sha256 of the state file", "state_time_s": "SUMO time of the saved state: the end of the warm-up [s]",
}


def versions(extra: dict[str, Any]) -> dict[str, Any]:
    import stplan

    from .session import sumo_version

    out = {"stplan": stplan.__version__, "sumo": sumo_version(), "python": platform.python_version(),
           "numpy": np.__version__, "platform": platform.platform()}
    try:
        import pandas

        out["pandas"] = pandas.__version__
    except ImportError:
        pass
    try:
        from stplan.vehicle import MODEL_HASH

        out["vehicle_model_hash"] = MODEL_HASH
    except Exception:  # noqa: BLE001 - informational
        pass
    out.update(extra)
    return out


def classify_outcome(simulation: str, invalid: str, collisions: int, vehicle_status: str, wheel_lift: bool,
                     executed: bool, aborts: int, evaded: bool = False) -> str:
    """The run's outcome (see the module docstring for the precedence).

    ``evaded``: the truck made an evasive lane change (an emergency, not the planned change) and
    made no planned one.
    """
    if simulation != "ran":
        return "failed"
    if invalid:
        return "invalid_scenario"
    if collisions:
        return "collision"
    if vehicle_status == "rollover":
        return "rollover"
    if vehicle_status != "ok":
        return "off_path"
    if wheel_lift:
        return "wheel_lift"
    if executed:
        return "success"
    if evaded:
        return "evaded"
    return "aborted" if aborts else "no_change"


def _no_change_reason(rec: RunRecord) -> str:
    if rec.invalid:
        return ""
    if rec.end_reason == "stopped":
        return "the truck came to a stop"
    if not rec.events_of("decision"):
        slower = any(e["event"] == "decision_cancelled" for e in rec.events)
        return ("the leader was no longer slower" if slower else
                "no slower leader, or the decision never asked for a change before the truck had to follow")
    post = rec.events_of("lane_change_postponed")
    if post:
        return f"postponed until the end of the run: {post[-1]['reason']}"
    return "the decision asked for a change, but the start window was not reached before the end of the run"


def _window(df, t_s: float, t_e: float):
    if not math.isfinite(t_s) or not len(df):
        return df.iloc[0:0]
    t_w = t_e if math.isfinite(t_e) else float(df["time"].iloc[-1])
    return df[(df["time"] >= t_s) & (df["time"] <= t_w)]


def _mean_abs(win, col: str, scale: float = 1.0) -> float:
    return float(np.mean(np.abs(win[col].to_numpy(dtype=float))) * scale) if len(win) else math.nan


def _ltr(df, win, vehicle_status: str) -> dict[str, Any]:
    cols = ["ltr_tractor", "ltr_trailer", "ltr_total"]
    out: dict[str, Any] = {"ltr_max": math.nan, "ltr_bound_by": "", **{f"{c}_max": math.nan for c in cols},
                           "ltr_max_window": math.nan, "ltr_rear_axle_max": math.nan, "wheel_lift": False}
    if len(df) and "ltr_total" in df:
        vals = df[cols].abs().max()
        out.update(ltr_max=float(min(vals.max(), 1.0)), ltr_bound_by=str(vals.idxmax()).replace("ltr_", ""),
                   **{f"{c}_max": float(min(vals[c], 1.0)) for c in cols},
                   ltr_rear_axle_max=float(df["ltr_rear_axle"].abs().max()), wheel_lift=bool(df["wheel_lift"].any()))
    if len(win):
        out["ltr_max_window"] = float(min(win[cols].abs().max().max(), 1.0))
    if vehicle_status != "ok":
        out["ltr_max"] = 1.0  # rollover / jackknife / lost path: the stability limit was reached
        out["ltr_bound_by"] = vehicle_status  # what set it to 1, not the unit with the largest LTR before
    return out


def _ttc(rec: RunRecord, df, win) -> dict[str, Any]:
    """TTC figures from the time series (the project's one definition; docs/traffic_policy.md)."""
    out: dict[str, Any] = {"min_ttc_s": math.nan, "min_ttc_role": "", "min_ttc_vehicle": "", "min_ttc_time_s": math.nan,
                           "min_ttc_as_follower_s": math.nan, "min_ttc_as_leader_s": math.nan,
                           "min_ttc_change_s": math.nan, "min_ttc_target_follower_s": math.nan, "max_drac_mps2": math.nan}
    if not len(df) or "ttc" not in df:
        return out
    ttc = df["ttc"]
    if ttc.notna().any():
        i = ttc.idxmin()
        out.update(min_ttc_s=float(ttc[i]), min_ttc_role=str(df.at[i, "ttc_role"]), min_ttc_vehicle=str(df.at[i, "ttc_id"]),
                   min_ttc_time_s=float(df.at[i, "time"]) - rec.t_depart)
    out["min_ttc_as_follower_s"] = min_of(ttc[df["ttc_role"] == "follower"])
    out["min_ttc_as_leader_s"] = min_of(ttc[df["ttc_role"] == "leader"])
    out["min_ttc_change_s"] = min_of(win["ttc"]) if len(win) else math.nan
    out["max_drac_mps2"] = float(df["drac"].replace(np.inf, np.nan).max()) if df["drac"].notna().any() else math.nan
    if len(win) and "ttc_id" in win:
        # the target-lane follower closing in on the truck: the same TTC, restricted to it
        w = win[(win["ttc_role"] == "leader") & (win["ttc_id"] == win["target_follower_id"]) & (win["ttc_id"] != "")]
        out["min_ttc_target_follower_s"] = min_of(w["ttc"])
    return out


def _collision(rec: RunRecord) -> dict[str, Any]:
    """The truck's first collision: when, who, how fast (the run ends with it)."""
    if not rec.collisions:
        return {"collision_time_s": math.nan, "collision_type": "", "collision_collider": "", "collision_victim": "",
                "collision_other": "", "impact_speed_mps": math.nan, "collision_other_speed_mps": math.nan,
                "relative_speed_mps": math.nan}
    c = rec.collisions[0]
    ego = c["collider"] == rec.truck_id
    return {"collision_time_s": c["time"] - rec.t_depart, "collision_type": str(c["type"]),
            "collision_collider": c["collider"], "collision_victim": c["victim"], "collision_other": c["other"],
            "impact_speed_mps": float(c["ego_speed"]),
            "collision_other_speed_mps": float(c["victim_speed"] if ego else c["collider_speed"]),
            "relative_speed_mps": float(c["relative_speed"])}


def _speed_reduction(rec: RunRecord) -> dict[str, Any]:
    """The last speed the roll boundary asked the truck to slow to before a change, and why."""
    red = rec.events_of("speed_reduction")
    if not red:
        return {"speed_reduction_to_kmh": math.nan, "speed_reduction_reason": ""}
    return {"speed_reduction_to_kmh": mps_to_kmh(red[-1]["to"]), "speed_reduction_reason": str(red[-1].get("reason", ""))}


def _lane_change(rec: RunRecord) -> tuple[dict[str, Any], dict | None, dict | None]:
    """Decision, start and end figures (the start of the attempt that completed, else the first)."""
    t0 = rec.t_depart
    dec = rec.events_of("decision")
    starts, ends = rec.events_of("lane_change_start"), rec.events_of("lane_change_end")
    end = ends[0] if ends else None
    start = ([s for s in starts if s["time"] <= end["time"]][-1] if end else starts[0]) if starts else None
    d = dec[0] if dec else None
    nan = math.nan
    out = {
        "lane_change_executed": bool(start and end), "lane_change_decided": d is not None,
        "decision_time_s": d["time"] - t0 if d else nan, "decision_gap_m": d["gap"] if d else nan,
        "decision_E_steer": d["E_steer"] if d else nan, "decision_D_sp_m": d.get("D_sp_start", d["D_sp"]) if d else nan,
        "lane_change_start_time_s": start["time"] - t0 if start else nan,
        "lane_change_start_x_m": start["x"] if start else nan,
        "lane_change_start_rear_x_m": start.get("rear_x", nan) if start else nan,
        "lane_change_start_gap_m": start.get("gap_leader", nan) if start else nan,
        "lane_change_start_gap_needed_m": start.get("start_gap_needed", nan) if start else nan,
        "lane_change_start_speed_kmh": mps_to_kmh(start["speed"]) if start else nan,
        "lane_change_end_time_s": end["time"] - t0 if end else nan, "lane_change_end_x_m": end["x"] if end else nan,
        "lane_change_duration_s": end["time"] - start["time"] if start and end else nan,
        "lane_change_distance_m": end["x"] - start.get("rear_x", nan) if start and end else nan,
        "decision_to_end_s": end["time"] - d["time"] if end and d else nan,
        "attempts": len(starts), "aborted": len(rec.events_of("lane_change_abort")),
        "cancelled": len(rec.events_of("lane_change_cancelled")),
        "postponed": len(rec.events_of("lane_change_postponed")),
        "lane_conflicts": len(rec.events_of("lane_conflict")),
    }
    out.update(_speed_reduction(rec))
    post = rec.events_of("lane_change_postponed")
    t_stop = start["time"] if start else rec.t_end
    out["postponed_s"] = (t_stop - post[0]["time"]) if post and post[0]["time"] <= t_stop else 0.0
    out["target_lane_closed"] = out["lane_conflicts"]
    settled = [e for e in rec.events_of("settled") if e.get("manoeuvre") == "lane_change"]
    out["settle_time_s"] = settled[0]["time"] - end["time"] if settled and end else nan
    return out, start, end


def _plan(rec: RunRecord, start) -> dict[str, Any]:
    plans = rec.events_of("plan")
    chk = rec.planning.check
    out: dict[str, Any] = {"plan_calls": rec.planning.calls, "plan_compute_s": rec.planning.compute_s,
                           "plan_checks": chk.get("checks", 0), "plan_checks_rejected": chk.get("rejected", 0),
                           "plan_check_s": chk.get("seconds", 0.0),
                           # one event carries the candidates of each abort check (the policy's events)
                           "abort_checks": sum("abort_candidates" in e for e in rec.events)}
    plan = [p for p in plans if start is not None and p["time"] <= start["time"]]
    if not plan:
        return out
    p = plan[-1]
    ch = p.get("chosen")
    out.update(plan_chosen=ch, plan_speed_kmh=mps_to_kmh(p["planned_speed"]), plan_boundary=p.get("boundary"))
    cands = p.get("candidates") or []
    if cands:
        out.update(plan_feasible=int(sum(1 for c in cands if c.get("feasible"))), plan_candidates=len(cands))
        if ch is not None and ch < len(cands):
            out.update(plan_ltr_predicted=cands[ch].get("ltr_max"), plan_ltr_upper=cands[ch].get("ltr_upper"),
                       plan_ratio=cands[ch].get("ratio"))
    path = start.get("path") or {}
    out["path_length_m"] = path.get("length", math.nan)
    out["path_x_length_m"] = path.get("x_length", math.nan)
    return out


def _path_curvature(setup: RunSetup, rec: RunRecord, start, end, executed: bool) -> float:
    """Mean |curvature| of the planned path over its stations: on a curve that of the world curve,
    road and manoeuvre together (docs/road.md); the path's own in the road frame on the straight road."""
    curved = not setup.frame.straight
    if setup.sc.planner.name == "sumo":
        rp = rec.replay_path
        if rp is None or not executed:
            return math.nan
        xs = np.linspace(start["rear_x"], end["x"], 400)
        if curved:
            from stplan.frenet import FrenetPath

            return float(np.mean(np.abs(FrenetPath(setup.net.reference, rp).at(xs).curvature)))
        return float(np.mean(np.abs(rp.curvature_at(xs))))
    if curved:
        return float(rec.path_world_curvature) if start else math.nan
    path = (start or {}).get("path") or {}
    return float(path.get("mean_abs_curvature", math.nan))


def _path_curvature_u(sc, start) -> float:
    """The B-spline's u-average of |curvature| (the PSO fitness term; stplan.vehicle.metrics)."""
    params = ((start or {}).get("path") or {}).get("params") or {}
    if sc.planner.name == "sumo" or "k1" not in params or "k2" not in params:
        return math.nan
    from stplan.path import bspline_metrics

    m = bspline_metrics(float(params["k1"]), float(params["k2"]), float(params.get("lateral_offset", 3.75)))
    return float(m.u_mean_abs_curvature)


def _vehicle_params(sc):
    from stplan.vehicle import make_params

    return make_params(sc.ego.payload_kg, payload_cg_m=sc.ego.payload_cg_m or None)


def timeseries_frame(rows: list[dict[str, Any]]):
    """The run's rows as ``timeseries.parquet``'s table: the documented columns first, in their order."""
    import pandas as pd

    df = pd.DataFrame(rows)
    if len(df):
        df = df[[c for c in TIMESERIES_COLUMNS if c in df] + [c for c in df if c not in TIMESERIES_COLUMNS]]
    return df


def summarise(setup: RunSetup, rec: RunRecord, df) -> dict[str, Any]:
    """The summary of a finished run (everything but ``simulation`` and the wall-clock extras).

    ``df``: the run's time series (:func:`timeseries_frame` of ``rec.rows``).
    """
    sc = setup.sc
    lc, start, end = _lane_change(rec)
    executed = lc["lane_change_executed"]
    t_s = start["time"] if start else math.nan
    win = _window(df, t_s, end["time"] if end else math.nan)
    ltr = _ltr(df, win, rec.vehicle_status)
    dist = (rec.x_end - rec.x_depart) if math.isfinite(rec.x_end) else math.nan
    travel = rec.t_end - rec.t_depart
    out: dict[str, Any] = {
        "planner": sc.planner.name, "boundary": rec.paths.boundary_name if rec.paths is not None else "none",
        "start_mode": sc.planner.start if sc.planner.name != "sumo" else "sumo",
        "lateral_mode": sc.simulation.lateral_mode, "seed": sc.simulation.seed,
        "mu": sc.ego.mu, "payload_t": sc.ego.payload_t, "speed_kmh": sc.ego.speed_kmh,
        "flow_veh_h_lane": sc.traffic.flow_veh_h_lane, **lc,
        "collisions": len(rec.collisions), "collisions_other": rec.other_collisions, **_collision(rec),
        **ltr, "vehicle_status": rec.vehicle_status,
        "avg_curvature": _path_curvature(setup, rec, start, end, executed),
        "avg_curvature_u": _path_curvature_u(sc, start),
        "payload_cg_m": float(_vehicle_params(sc).payload_cg_m),
        "avg_steer_deg": _mean_abs(win, "steer_wheel_deg"),
        "avg_yaw_rate_deg_s": _mean_abs(win, "yaw_rate", 180.0 / math.pi),
        "avg_lat_acc_g": _mean_abs(win, "lat_acc", 1.0 / G),
        "max_cross_track_m": float(np.abs(win["cross_track"]).max()) if len(win) else math.nan,
        "min_gap_m": min_of(df["min_gap"]) if len(df) else math.nan,
        **_ttc(rec, df, win), **ssm_figures(setup.run_dir, rec.truck_id), **braking_figures(setup, rec, df),
        **articulation_figures(sc, df), **evasion_figures(rec, df),
        **traffic_figures(setup.run_dir, rec.t_depart, rec.truck_id),
        **fleet_figures(rec.fleet),
        "time_loss_s": travel - dist / sc.ego.speed_mps if math.isfinite(dist) else math.nan,
        "simulated_s": travel, "steps": len(df), "end_reason": rec.end_reason, "t_depart_s": rec.t_depart,
        **(_plan(rec, start) if sc.planner.name != "sumo" else {}),
    }
    out["lane_change_success"] = bool(executed and rec.vehicle_status == "ok" and not rec.collisions)
    out["outcome"] = classify_outcome("ran", rec.invalid, len(rec.collisions), rec.vehicle_status, ltr["wheel_lift"],
                                      executed, lc["aborted"], evaded=bool(rec.events_of("evasion_end")))
    out["no_change_reason"] = _no_change_reason(rec) if out["outcome"] == "no_change" else ""
    if rec.invalid:
        out["invalid_reason"] = rec.invalid
    out["wall_s"] = dict(rec.wall)
    out.update(rec.inputs)  # the run's inputs: net, saved warm-up state (sumo_bridge.setup.input_keys)
    return out


def failed_summary(sc, rec: RunRecord, error: str, kind: str) -> dict[str, Any]:
    """Summary of a run whose software failed; what the run had recorded until then is kept."""
    out = {"planner": sc.planner.name, "lateral_mode": sc.simulation.lateral_mode, "seed": sc.simulation.seed,
           "simulation": "failed", "outcome": "collision" if rec.collisions else "failed", "error": error, "error_type": kind,
           "lane_change_executed": False, "collisions": len(rec.collisions), "ltr_max": None, "avg_curvature": None,
           "avg_steer_deg": None, "avg_yaw_rate_deg_s": None, "avg_lat_acc_g": None, "min_gap_m": None}
    if rec.collisions:
        out["collision_times_s"] = [c["time"] for c in rec.collisions]
        out.update(_collision(rec))
    out.update(rec.inputs)
    return out
