"""Emergencies in the bridge (issue 24): SUMO-driven braking up to the truck's capacity, a collision
ends the run, safe insertion, the braking metrics, and benchmarks/eval_emergency.py's input errors.

Real SUMO, short runs, the quintic planner (no surrogate to load) unless said.
"""
from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import pandas as pd
import pytest

from sumo_bridge import load_scenario, run_scenario
from sumo_bridge.demand import ego_vtype_xml, truck_brake_capacity, EgoGeometry
from sumo_bridge.insertion import insertion_gap_needed
from sumo_bridge.summary import SUMMARY_FIELDS

ROOT = Path(__file__).resolve().parents[2]
EMERGENCY = ROOT / "scenarios" / "emergency"
CASE1 = ROOT / "scenarios" / "case1.toml"

NEW_FIELDS = ("mean_decel_mps2", "braking_time_s", "time_above_service_s", "brake_capacity_mps2", "decel_over_capacity",
              "min_stopping_margin_m", "min_stopping_margin_time_s", "stop_gap_m", "max_articulation_deg",
              "max_articulation_rate_deg_s", "evasions", "evasion_ltr_max", "hard_brakes_caused_braking",
              "collision_time_s", "impact_speed_mps", "relative_speed_mps", "collision_victim", "collision_collider",
              "collision_other", "collision_type", "collision_other_speed_mps")


def _events(run: Path, kind: str | None = None) -> list[dict]:
    ev = [json.loads(line) for line in (run / "events.jsonl").read_text().splitlines()]
    return [e for e in ev if kind is None or e["event"] == kind]


def _wall(scenario: Path) -> str:
    """The scenario with stopped cars beside its obstacle in lanes 1 and 2: no way round it."""
    return scenario.read_text() + "".join(
        f'\n[[vehicles]]\nid = "wall{lane}"\ntype = "car"\nlane = {lane}\noffset_m = 120.0\nspeed_kmh = 0.0\n'
        'hazard = true\n' for lane in (1, 2))


def _eval_module():
    spec = importlib.util.spec_from_file_location("eval_emergency", ROOT / "benchmarks" / "eval_emergency.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


# ---------------------------------------------------------------------------- without SUMO
def test_brake_capacity_is_the_roll_models_and_the_vtype_carries_it():
    from stplan.vehicle.braking import max_decel

    sc = load_scenario(EMERGENCY / "stopped_car.toml")  # mu 0.6, 40 t
    cap = truck_brake_capacity(sc)
    assert cap == pytest.approx(max_decel(0.6, 40000.0, None))
    assert 0.75 * 0.6 * 9.81 <= cap <= 0.6 * 9.81  # what ABS brakes give, never more than the road
    assert truck_brake_capacity(load_scenario(EMERGENCY / "stopped_car.toml", {"ego.mu": 1.2})) == 8.0  # the paper's eq 6
    wet = load_scenario(EMERGENCY / "stopped_car.toml", {"ego.mu": 0.3})
    xml = ego_vtype_xml(wet, EgoGeometry())
    # below the service braking the road gives: SUMO plans with what the road gives, too
    wet_cap = truck_brake_capacity(wet)
    assert wet_cap < 3.0 and f'emergencyDecel="{wet_cap:.6f}"' in xml and f' decel="{wet_cap:.6f}"' in xml
    assert ' decel="3.000000"' in ego_vtype_xml(sc, EgoGeometry()) and 'apparentDecel="3.000"' in ego_vtype_xml(sc, EgoGeometry())


def test_insertion_gap_is_the_stopping_distance_at_service_braking():
    v = 100 / 3.6
    assert insertion_gap_needed(v, 3.0, 0.0, 4.5) == pytest.approx(v * v / 6 + 2.5)  # 131 m
    assert insertion_gap_needed(v, 3.0, 8.0, 4.5) == pytest.approx(v * v / 6 - 64 / 9 + 2.5)  # 124 m
    assert insertion_gap_needed(10.0, 3.0, 30.0, 4.5) == 2.5  # a faster leader: the minGap


def test_too_close_scripted_vehicle_is_an_invalid_scenario_with_the_reason(tmp_path):
    over = {"vehicles[0].offset_m": 48.5, "vehicles[1].offset_m": 60.5, "vehicles[2].offset_m": 72.5}
    sc = load_scenario(EMERGENCY / "queue_at_insertion.toml", over)
    s = run_scenario(sc, tmp_path / "r")
    assert s["simulation"] == "ran" and s["outcome"] == "invalid_scenario"
    assert s["invalid_reason"].startswith("the truck at 27.8 m/s cannot stop at 3.0 m/s^2 behind q1 44 m ahead (needs 124 m")
    assert s["end_reason"] == "invalid_scenario" and s["collisions"] == 0
    assert [e["reason"] for e in _events(tmp_path / "r", "invalid_scenario")] == [s["invalid_reason"]]
    # on ice too: the placement is judged at the service braking, not at what the road gives
    s = run_scenario(load_scenario(EMERGENCY / "queue_at_insertion.toml", {**over, "ego.mu": 0.1}), tmp_path / "ice")
    assert s["invalid_reason"] == run_scenario(sc, tmp_path / "again")["invalid_reason"]


# ---------------------------------------------------------------------------- real SUMO runs
@pytest.mark.sumo
@pytest.mark.timeout(240)
def test_a_collision_ends_the_run_with_its_fields(tmp_path):
    """Stopped cars 120 m ahead in every lane at mu 0.3: the truck cannot stop (2.6 m/s^2) nor swerve round."""
    out = tmp_path / "c"
    (tmp_path / "wall.toml").write_text(_wall(EMERGENCY / "stopped_car.toml"))
    s = run_scenario(load_scenario(tmp_path / "wall.toml", {"planner.name": "quintic", "ego.mu": 0.3}), out)
    assert s["simulation"] == "ran" and s["outcome"] == "collision" and s["end_reason"] == "collision"
    assert s["collisions"] == 1 and s["collision_collider"] == "ego" and s["collision_victim"] == "obstacle"
    assert s["collision_other"] == "obstacle" and s["collision_type"] == "collision"
    assert 5.0 < s["impact_speed_mps"] < 27.8 and s["collision_other_speed_mps"] == 0.0
    assert s["relative_speed_mps"] == pytest.approx(s["impact_speed_mps"])
    assert s["simulated_s"] == pytest.approx(s["collision_time_s"])  # nothing after it
    ev = _events(out)
    col = [e for e in ev if e["event"] == "collision"]
    assert len(col) == 1 and col[0]["relative_speed"] == pytest.approx(s["relative_speed_mps"])
    assert ev[-1] == {"event": "end", "time": col[0]["time"], "reason": "collision"}
    ts = pd.read_parquet(out / "timeseries.parquet")
    assert ts["time"].max() == pytest.approx(col[0]["time"]) and (ts["min_gap"].dropna() > -1.0).all()
    # it braked (in the roll model: air-brake lag, ABS, friction) about as hard as the road allows, and no harder
    assert 0.9 * s["brake_capacity_mps2"] <= s["max_decel_mps2"] <= 0.3 * 9.81
    assert s["min_stopping_margin_m"] < 0.0


@pytest.mark.sumo
@pytest.mark.timeout(240)
@pytest.mark.parametrize("planner", ["quintic", "sumo"])
def test_sumo_driven_truck_brakes_beyond_service_up_to_its_capacity(tmp_path, planner):
    """Stopped cars 120 m ahead in every lane (no way round), mu 0.6: SUMO's car following of the truck
    brakes harder than the service 3 m/s^2 (capped there before: the truck hit them) and never beyond
    the capacity, and stops behind them."""
    (tmp_path / "wall.toml").write_text(_wall(EMERGENCY / "stopped_car.toml"))
    sc = load_scenario(tmp_path / "wall.toml", {"planner.name": planner, "simulation.duration_s": 12.0})
    s = run_scenario(sc, tmp_path / planner)
    assert s["simulation"] == "ran" and s["collisions"] == 0 and s["outcome"] == "no_change", s.get("error")
    cap = truck_brake_capacity(sc)
    assert s["brake_capacity_mps2"] == pytest.approx(cap)
    # SUMO brakes at most at the capacity it was given; the policy's roll model at what its tyres give
    assert 3.5 < s["max_decel_mps2"] <= (cap + 1e-5 if planner == "sumo" else 0.6 * 9.81)
    assert s["time_above_service_s"] > 0.5 and s["mean_decel_mps2"] > 2.0 and s["emergency_brakes"] >= 1
    assert 0.0 < s["min_stopping_margin_m"] < 10.0  # it came close to what it can


@pytest.mark.sumo
@pytest.mark.timeout(300)
def test_a_take_over_from_sumos_braking_keeps_the_brakes_applied_and_stops_behind_the_leader(tmp_path):
    """A leader brakes to a stop on a wet road (capacity = service braking) with the other lane blocked:
    SUMO brakes the truck first, then the policy takes the brakes in the roll model. The model starts
    with its brakes applied at SUMO's braking (they started at rest, the 0.4 s lag was paid again
    and the truck hit the car at 7 km/h), full braking gives the capacity, and the truck stops
    behind the car at about the standstill gap."""
    out = tmp_path / "boxed"
    s = run_scenario(load_scenario(EMERGENCY / "leader_brakes_wet_boxed.toml", {"simulation.duration_s": 14.0}), out)
    assert s["simulation"] == "ran" and s["collisions"] == 0 and s["outcome"] == "no_change", s.get("error")
    ts = pd.read_parquet(out / "timeseries.parquet")
    decel = -ts["speed"].diff() / ts["time"].diff()
    own = ts["braking"].fillna(0.0) > 0.0
    starts = ts.index[own & ~own.shift(1, fill_value=False)]
    assert len(starts) >= 1  # the policy took the brakes
    for i in starts:  # no dip in the braking at a take-over: the model goes on decelerating as SUMO did
        assert decel[i - 1] > 2.0 and decel[i + 1] >= 0.9 * decel[i - 1], (ts.loc[i, "time"], decel[i - 1:i + 2].tolist())
    assert s["min_gap_m"] > 1.5 and s["max_decel_mps2"] <= s["brake_capacity_mps2"] * 1.02


@pytest.mark.sumo
@pytest.mark.timeout(300)
def test_the_replay_of_sumos_emergency_lane_change_brakes_as_sumos_truck_did(tmp_path):
    """SUMO's own lane change past a stopped car brakes its kinematic truck at up to 5.6 m/s^2; the roll
    model that replays it after the run asks its brakes for that (one brake lag ahead) instead of
    tracking the speed with at most service braking, which left it 8.4 m/s faster than SUMO's truck
    along SUMO's path (and rolled it over on placements of our own)."""
    out = tmp_path / "near"
    s = run_scenario(load_scenario(EMERGENCY / "stopped_car_near.toml", {"planner.name": "sumo"}), out)
    assert s["simulation"] == "ran" and s["vehicle_status"] == "ok" and s["collisions"] == 0
    ts = pd.read_parquet(out / "timeseries.parquet").dropna(subset=["speed", "obs_speed"])
    braking = ts[ts["obs_accel"] < -0.5]
    assert len(braking) > 40 and -braking["obs_accel"].min() > 4.0  # SUMO braked well beyond service braking
    assert (braking["speed"] - braking["obs_speed"]).abs().max() < 2.5


@pytest.mark.sumo
@pytest.mark.timeout(300)
def test_background_traffic_the_truck_cannot_stop_behind_is_cleared(tmp_path):
    """Dense 30 km/h background trucks: the truck is inserted only where it can stop at service braking."""
    out = tmp_path / "q"
    s = run_scenario(load_scenario(EMERGENCY / "queue_background.toml",
                                   {"planner.name": "quintic", "simulation.duration_s": 3.0}), out)
    assert s["simulation"] == "ran" and s["outcome"] != "invalid_scenario" and s["collisions"] == 0
    assert _events(out, "insertion_zone_cleared")[0]["removed"]
    ts = pd.read_parquet(out / "timeseries.parquet")
    first = ts.iloc[0]
    assert math.isfinite(first["origin_leader_gap"])  # there is a queue ahead, beyond the stopping distance
    assert first["origin_leader_gap"] >= insertion_gap_needed(first["obs_speed"], 3.0, first["origin_leader_speed"], 4.5) - 3.0
    assert s["max_decel_mps2"] <= 3.0 + 1e-6 and s["min_stopping_margin_m"] > 0.0


@pytest.mark.sumo
@pytest.mark.timeout(240)
def test_new_summary_fields_are_described_and_sane_on_a_normal_run(tmp_path):
    sc = load_scenario(CASE1, {"traffic.flow_veh_h_lane": 0.0, "planner.name": "quintic", "simulation.duration_s": 30.0,
                               "simulation.after_change_s": 2.0})
    s = run_scenario(sc, tmp_path / "n")
    assert s["simulation"] == "ran" and s["outcome"] == "success", s.get("error")
    for k in NEW_FIELDS:
        assert k in s and k in SUMMARY_FIELDS, k
    for k in ("mean_decel_mps2", "braking_time_s", "time_above_service_s", "min_stopping_margin_m",
              "max_articulation_deg", "max_articulation_rate_deg_s", "decel_over_capacity"):
        assert math.isfinite(s[k]) and s[k] >= 0.0, k
    assert s["brake_capacity_mps2"] == pytest.approx(truck_brake_capacity(load_scenario(EMERGENCY / "stopped_car.toml")))
    assert s["time_above_service_s"] == 0.0 and s["max_decel_mps2"] <= 3.0 + 1e-6
    assert 0.0 < s["max_articulation_deg"] < 10.0 and s["max_articulation_rate_deg_s"] < 20.0
    assert s["min_stopping_margin_m"] > 20.0  # behind the 70 km/h lead truck with room to stop
    assert s["evasions"] == 0 and math.isnan(s["evasion_ltr_max"]) and s["hard_brakes_caused_braking"] == 0
    assert math.isnan(s["collision_time_s"]) and s["collision_victim"] == "" and s["end_reason"] != "collision"


# ---------------------------------------------------------------------------- eval_emergency
@pytest.mark.parametrize("argv, message", [
    (["{missing}", "--out", "{out}"], "scenario folder"),
    (["{empty}", "--out", "{out}"], "no scenario files"),
    (["{dir}", "--out", "{out}", "--planners", "stplan,warp"], "unknown planner 'warp'"),
    (["{dir}", "--out", "{out}", "--set", "ego.mu"], "is not KEY=VALUE"),
    (["{dir}", "--out", "{out}", "--set", "ego.mu=7"], "mu"),
    (["{dir}", "--out", "{out}", "--set", "ego.nope=1"], "nope"),
    (["{dir}", "--out", "{out}", "--placements", "0"], "--placements must be at least 1"),
    (["{dir}", "--out", "{out}", "--jitter-m", "nan"], "--jitter-m"),
    (["--from", "{empty}"], "not an eval_emergency folder"),
])
def test_eval_emergency_bad_input_is_one_line_and_exit_2(tmp_path, capsys, argv, message):
    (tmp_path / "empty").mkdir()
    fmt = {"missing": str(tmp_path / "nope"), "empty": str(tmp_path / "empty"), "dir": str(EMERGENCY),
           "out": str(tmp_path / "out")}
    rc = _eval_module().main([a.format(**fmt) for a in argv])
    err = capsys.readouterr().err
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("eval_emergency: error: ") and message in lines[0], err
    assert not (tmp_path / "out").exists()


def test_eval_emergency_placements_move_the_vehicles_ahead_together(tmp_path):
    mod = _eval_module()
    files = [EMERGENCY / "queue_at_insertion.toml", EMERGENCY / "target_leader_brakes.toml"]
    placed = mod._placed(files, {}, 3, 5, 40.0, tmp_path)
    assert len(placed) == 6 and all(p.parent == tmp_path for p in placed)
    base = load_scenario(files[0])
    shifts = set()
    for p in placed[:3]:
        sc = load_scenario(p)
        d = [v.offset_m - b.offset_m for v, b in zip(sc.vehicles, base.vehicles)]
        assert max(d) - min(d) < 0.02 and abs(d[0]) <= 40.0  # the queue moves as one
        shifts.add(round(d[0], 2))
    assert len(shifts) == 3
    tl_base = load_scenario(files[1])
    for p in placed[3:]:
        sc = load_scenario(p)  # the target-lane car is not in the truck's lane: it stays
        assert sc.vehicles[1].offset_m == tl_base.vehicles[1].offset_m
    again = [load_scenario(p).vehicles[0].offset_m for p in mod._placed(files, {}, 3, 5, 40.0, tmp_path / "again")]
    assert again == [load_scenario(p).vehicles[0].offset_m for p in placed]  # seeded


@pytest.mark.sumo
@pytest.mark.timeout(300)
@pytest.mark.parametrize("scenario", ["stopped_car.toml", "curve_stopped_car.toml"])
def test_a_stopped_car_with_a_free_lane_beside_it_is_evaded_on_the_path_the_roll_model_checked(tmp_path, scenario):
    """stplan, a car standing ahead, the left lane free: an evasion, driven below the boundary at exactly
    the LTR the roll model found for it when it was checked (braking and steering together)."""
    out = tmp_path / "e"
    s = run_scenario(load_scenario(EMERGENCY / scenario), out)
    assert s["simulation"] == "ran" and s["outcome"] == "evaded" and s["collisions"] == 0, s.get("error")
    start = _events(out, "evasion_start")
    assert len(start) == 1 and _events(out, "evasion_end")
    checked = [c for c in start[0]["evasion_candidates"] if c["feasible"]]
    assert checked and all(c["ltr_max"] < 0.9 and c["status"] == "ok" for c in checked)
    # the shortest admitted candidate is the one driven; the run's evasion LTR is the checked one
    assert s["evasions"] == 1 and s["evasion_ltr_max"] == pytest.approx(checked[0]["ltr_max"], abs=1e-6)
    assert s["evasion_ltr_max"] < 0.9 and not s["wheel_lift"]
    assert s["max_decel_mps2"] <= s["brake_capacity_mps2"] + 1e-6 and s["max_articulation_deg"] < 10.0
