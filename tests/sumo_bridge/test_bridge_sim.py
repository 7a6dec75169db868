"""Integration tests with the real SUMO (libsumo): short runs, no background traffic unless said."""
from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from stplan.cli import main
from stplan.errors import InputError
from sumo_bridge import load_scenario, run_scenario
from sumo_bridge.summary import OUTCOMES, SUMMARY_FIELDS

pytestmark = [pytest.mark.sumo, pytest.mark.timeout(240)]

ROOT = Path(__file__).resolve().parents[2]
CASE1 = ROOT / "scenarios" / "case1.toml"
LANE_LINE_0_1 = -7.5  # y of the line between lanes 0 and 1 of the default 3 x 3.75 m road
LEAD = {"id": "lead", "type": "truck", "lane": 0, "offset_m": 250.0, "speed_kmh": 70.0}


def _events(run: Path, kind: str | None = None) -> list[dict]:
    ev = [json.loads(line) for line in (run / "events.jsonl").read_text().splitlines()]
    return [e for e in ev if kind is None or e["event"] == kind]


def _quiet_case1(**overrides):
    """Case 1 without background traffic (deterministic, short)."""
    base = {"traffic.flow_veh_h_lane": 0.0, "simulation.after_change_s": 3.0, "simulation.duration_s": 40.0}
    base.update(overrides)
    return load_scenario(CASE1, base)


def test_case1_changes_lanes_at_speed_below_the_roll_boundary(tmp_path):
    """Case 1 as shipped (light traffic): the change starts at the table-4 speed, inside the boundary."""
    out = tmp_path / "c1"
    s = run_scenario(load_scenario(CASE1, {"simulation.after_change_s": 3.0}), out)
    assert s["simulation"] == "ran" and s["outcome"] == "success", s.get("error")
    assert s["lane_change_executed"] and s["collisions"] == 0 and s["aborted"] == 0
    assert s["lane_change_start_speed_kmh"] > 98.0  # table 4: 100 km/h
    assert s["lane_change_start_gap_m"] >= s["lane_change_start_gap_needed_m"] >= s["decision_D_sp_m"]
    assert s["min_ttc_s"] > 2.5 and s["max_decel_mps2"] < 3.05 and s["emergency_brakes"] == 0
    assert s["ltr_max"] < 0.9 and s["vehicle_status"] == "ok" and not s["wheel_lift"]
    assert s["ltr_total_max"] <= s["ltr_max"] and s["ltr_bound_by"] in ("tractor", "trailer", "total")
    # like for like: the boundary's largest-of-three and the whole vehicle's beside it
    assert s["ltr_max"] == pytest.approx(max(s["ltr_tractor_max"], s["ltr_trailer_max"], s["ltr_total_max"]))
    assert s["ltr_total_max"] <= s["ltr_trailer_max"]
    assert s["avg_curvature_u"] > s["avg_curvature"] > 0  # u- and x-averages of the same B-spline
    assert s["payload_cg_m"] == pytest.approx(2.6)  # the default payload rule at 40 t
    # the boundary's prediction for the chosen path is what the truck then does in traffic:
    # exactly for the physics boundary, within the surrogate's error and below its bound for the surrogate
    if s["plan_boundary"] == "physics":
        assert s["plan_ltr_predicted"] == pytest.approx(s["ltr_max"], abs=0.01)
    else:
        assert s["plan_boundary"] == "surrogate"
        assert s["plan_ltr_predicted"] == pytest.approx(s["ltr_max"], abs=0.05)
        assert s["ltr_max"] <= s["plan_ltr_upper"]
    for name in ("timeseries.parquet", "events.jsonl", "summary.json", "summary_fields.json", "columns.json",
                 "scenario.toml", "versions.json", "ssm.parquet", "tripinfo.parquet"):
        assert (out / name).is_file(), name
    assert not (tmp_path / "c1.partial").exists()
    kinds = [e["event"] for e in _events(out)]
    assert kinds.index("decision") < kinds.index("plan") < kinds.index("lane_change_start") < kinds.index("lane_change_end")
    ts = pd.read_parquet(out / "timeseries.parquet")
    assert len(ts) == s["steps"] and ts["time"].is_monotonic_increasing
    for col in ("x", "y", "heading", "speed", "steer", "yaw_rate", "lat_acc", "articulation", "ltr_tractor",
                "ltr_trailer", "ltr_total", "E_steer", "lane", "origin_leader_gap", "target_follower_gap", "ttc", "state"):
        assert col in ts
    # after the manoeuvre the truck keeps the target lane (residual tracking error only)
    after = ts[ts["time"] >= s["t_depart_s"] + s["lane_change_end_time_s"]]
    assert not after.empty and (after["lane"] == 1).all()
    assert (after["y"] - (-5.625)).abs().max() < (3.75 - 2.6) / 2  # the body stays inside the lane
    # the distance is measured between the same point (the rear axle) at the start and the end
    start = _events(out, "lane_change_start")[0]
    end = _events(out, "lane_change_end")[0]
    assert s["lane_change_distance_m"] == pytest.approx(end["x"] - start["rear_x"])
    versions = json.loads((out / "versions.json").read_text())
    assert versions["sumo"].startswith("SUMO 1.28")
    fields = json.loads((out / "summary_fields.json").read_text())
    assert set(s) <= set(fields) | {"invalid_reason"} and fields == SUMMARY_FIELDS


def _follower_run(tmp_path, mode: str, **policy):
    follower = {"id": "tf", "type": "car", "lane": 1, "offset_m": -120.0, "speed_kmh": 115.0}
    sc = _quiet_case1(**{"vehicles": [LEAD, follower], "simulation.lateral_mode": mode, "ego.payload_t": 10.0,
                         **{f"policy.{k}": v for k, v in policy.items()}})
    s = run_scenario(sc, tmp_path / mode)
    assert s["simulation"] == "ran", s.get("error")
    assert s["outcome"] == "success" and s["collisions"] == 0
    ts = pd.read_parquet(tmp_path / mode / "timeseries.parquet")
    t_cross = ts.loc[ts["obs_y"] > LANE_LINE_0_1, "time"].min()  # ego front-bumper centre crosses the line
    brake = ts[(ts["target_follower_id"] == "tf") & (ts["target_follower_accel"] < -0.5)]
    return s, ts, t_cross, brake


def test_target_lane_follower_brakes_for_the_straddling_truck_in_sublane_mode(tmp_path):
    # by default (no safe-gap check) the truck changes in front of the faster car, 47.7 m ahead of
    # it where SUMO's Krauss driver wants 59.5 m: it brakes for the truck
    s, ts, t_cross, brake = _follower_run(tmp_path, "sublane")
    assert not brake.empty, "the target-lane follower never braked"
    # it reacts to the truck's body entering its lane, before the truck's centre crosses the line
    assert brake["time"].min() < t_cross
    assert s["min_ttc_target_follower_s"] > 1.5 or pd.isna(s["min_ttc_target_follower_s"])


def test_the_truck_waits_until_it_is_outside_the_followers_safe_gap(tmp_path):
    # the same car with the optional safe-gap check: the truck lets it pass first and nobody brakes hard
    s, ts, t_cross, brake = _follower_run(tmp_path, "sublane", enter_follower_safe_decel_mps2=4.5)
    post = [e for e in _events(tmp_path / "sublane", "lane_change_postponed") if "tf" in e["reason"]]
    assert post and "safe gap" in post[0]["reason"]
    assert s["hard_brakes_caused"] == 0 and ts["target_follower_accel"].min() > -4.0


def test_fast_mode_hides_the_straddle_until_the_centre_crosses(tmp_path):
    s, ts, t_cross, brake = _follower_run(tmp_path, "fast")
    assert not brake.empty
    assert brake["time"].min() >= t_cross  # moveToXY: seen only once the front centre is in the lane


def test_blocked_target_lane_postpones_and_the_truck_follows(tmp_path):
    # a truck alongside in the target lane at the ego's speed blocks the lane when the change is due:
    # the change waits, SUMO brakes the truck behind its leader like a truck, and the change starts
    # once the blocker has moved on, with accepted gaps
    blocker = {"id": "blk", "type": "truck", "lane": 1, "offset_m": 5.0, "speed_kmh": 100.0}
    s = run_scenario(_quiet_case1(**{"vehicles": [LEAD, blocker], "simulation.duration_s": 40.0}), tmp_path / "blk")
    assert s["simulation"] == "ran", s.get("error")
    assert s["lane_change_decided"] and s["postponed"] >= 1 and s["collisions"] == 0
    post = _events(tmp_path / "blk", "lane_change_postponed")
    assert post[0]["target_lane"]["vehicle"] == "blk" and not post[0]["target_lane"]["ok"]
    assert len(post) == len({p["reason"].split(" predicted")[0] for p in post})  # logged once per cause
    ts = pd.read_parquet(tmp_path / "blk" / "timeseries.parquet")
    waiting = ts[ts["time"] < post[-1]["time"]]
    assert (waiting["obs_y"] < LANE_LINE_0_1).all()  # it stayed in its lane while the lane was blocked
    assert ts["obs_accel"].min() > -3.05 and s["emergency_brakes"] == 0  # SUMO brakes it like a truck
    assert s["outcome"] == "success" and s["min_ttc_s"] > 1.5
    start = _events(tmp_path / "blk", "lane_change_start")[0]
    assert start["time"] > post[0]["time"] and start["target_lane"]["ok"]
    assert start["target_lane"].get("leader_min_gap_m", 99.0) >= 5.0


def test_a_change_under_way_at_the_end_of_the_duration_is_finished(tmp_path):
    # quiet case 1 changes from 9.95 s to 15.2 s after the departure: a 12 s duration ends mid-change
    s = run_scenario(_quiet_case1(**{"simulation.duration_s": 12.0}), tmp_path / "short")
    assert s["outcome"] == "success" and s["end_reason"] == "after_change", s.get("no_change_reason")
    assert s["lane_change_end_time_s"] > 12.0 and not s["wheel_lift"]
    # without a change under way the duration is the end: 5 s is before the change starts
    s = run_scenario(_quiet_case1(**{"simulation.duration_s": 5.0}), tmp_path / "shorter")
    assert s["outcome"] == "no_change" and s["end_reason"] == "duration"


def test_fast_follower_after_the_start_aborts_on_a_roll_checked_path_then_retries(tmp_path):
    # a car at 200 km/h comes from beyond the sensing range right after the start; with a
    # stricter keep threshold on the follower's braking it is a predicted conflict: abort once
    fast = {"id": "fast", "type": "car", "lane": 1, "offset_m": -470.0, "speed_kmh": 200.0}
    sc = _quiet_case1(**{"vehicles": [LEAD, fast], "road.speed_limit_kmh": 210.0, "road.length_m": 4000.0,
                         "ego.depart_pos_m": 800.0, "policy.keep_follower_decel_mps2": 2.0,
                         "policy.enter_follower_decel_mps2": 1.5})
    s = run_scenario(sc, tmp_path / "abort")
    assert s["simulation"] == "ran", s.get("error")
    assert s["aborted"] == 1 and s["attempts"] == 2 and s["outcome"] == "success" and s["collisions"] == 0
    assert s["ltr_max"] < 0.9 and not s["wheel_lift"]
    ab = _events(tmp_path / "abort", "lane_change_abort")[0]
    assert ab["target_lane"]["vehicle"] == "fast" and 0.0 < ab["progress"] < 0.5
    # the shortest abort path would roll the truck beyond the boundary: a longer one is driven
    first, used = ab["abort_candidates"][0], ab["abort_candidates"][-1]
    assert not first["feasible"] and first["ltr_max"] >= 0.9
    assert used["feasible"] and used["ltr_max"] < 0.9 and used["duration_s"] > first["duration_s"]
    starts = _events(tmp_path / "abort", "lane_change_start")
    assert starts[1]["time"] > _events(tmp_path / "abort", "abort_end")[0]["time"]


def test_target_lane_leader_braking_mid_change_is_resolved_by_braking(tmp_path):
    # the target-lane car ahead brakes hard to 30 km/h once the truck is across: the truck
    # completes its change and brakes; a leader conflict never aborts
    veh = [LEAD, {"id": "tl", "type": "car", "lane": 1, "offset_m": 90.0, "speed_kmh": 100.0,
                  "change_at_s": 13.0, "change_to_kmh": 30.0}]
    s = run_scenario(_quiet_case1(vehicles=veh, **{"simulation.duration_s": 30.0}), tmp_path / "close")
    assert s["simulation"] == "ran", s.get("error")
    assert s["outcome"] == "success" and s["aborted"] == 0 and s["collisions"] == 0
    ts = pd.read_parquet(tmp_path / "close" / "timeseries.parquet")
    after = ts[ts["time"] > s["t_depart_s"] + 13.0]
    assert after["speed"].min() < 27.4 and after["braking"].max() > 0.5  # it braked for the braking car
    assert (ts["min_gap"].dropna() > 0).all()


def test_scenario_not_as_written_is_an_invalid_scenario(tmp_path):
    # a scripted car asked to drive 150 km/h on a 120 km/h road cannot: SUMO refuses its departure. The
    # loader refuses that scenario (issue 23); the loop's own check is what is tested here, on a scenario
    # changed after loading
    import dataclasses

    veh = [LEAD, {"id": "fast", "type": "car", "lane": 1, "offset_m": 60.0, "speed_kmh": 150.0}]
    with pytest.raises(InputError, match="exceeds road.speed_limit_kmh"):
        _quiet_case1(vehicles=veh)
    sc = _quiet_case1(vehicles=[LEAD, {**veh[1], "speed_kmh": 120.0}])
    sc = dataclasses.replace(sc, vehicles=(sc.vehicles[0], dataclasses.replace(sc.vehicles[1], speed_kmh=150.0)))
    s = run_scenario(sc, tmp_path / "inv")
    assert s["simulation"] == "ran" and s["outcome"] == "invalid_scenario" and "fast" in s["invalid_reason"]
    assert s["outcome"] in OUTCOMES and _events(tmp_path / "inv", "invalid_scenario")


def test_overlapping_scripted_vehicles_are_refused_with_one_line(tmp_path, capsys):
    clash = [{"id": "a", "type": "truck", "lane": 0, "offset_m": 120.0, "speed_kmh": 70.0},
             {"id": "b", "type": "truck", "lane": 0, "offset_m": 121.0, "speed_kmh": 70.0}]
    with pytest.raises(InputError, match="overlaps"):
        _quiet_case1(vehicles=clash)
    code = main(["simulate", str(CASE1), "--out", str(tmp_path / "x"), "--no-progress", "--set", "vehicles[0].offset_m=10.0"])
    err = capsys.readouterr().err
    assert code == 2 and "overlaps" in err and err.count("\n") == 1 and not (tmp_path / "x").exists()


def test_missing_artefact_is_a_preflight_error_that_writes_nothing(tmp_path, capsys):
    # found before SUMO starts: one line, exit 2, no (failed) run folder (issue 10)
    toml = tmp_path / "bad.toml"
    text = CASE1.read_text().replace('cluster = ""', 'cluster = "no_such_cluster"')
    toml.write_text(text)
    code = main(["simulate", str(toml), "--out", str(tmp_path / "bad"), "--no-progress", "--set", "traffic.flow_veh_h_lane=0"])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("error: path cluster:") and "no_such_cluster" in err and err.count("\n") == 1
    assert not (tmp_path / "bad").exists() and not (tmp_path / "bad.partial").exists()


def test_slow_lead_ahead_is_valid_and_never_loses_a_collision(tmp_path):
    # the case: a 20 km/h lead 120 m ahead of a 90 km/h, 25 t truck on mu 0.45
    veh = [{"id": "lead", "type": "truck", "lane": 0, "offset_m": 120.0, "speed_kmh": 20.0}]
    sc = _quiet_case1(vehicles=veh, **{"ego.payload_t": 25.0, "ego.mu": 0.45, "ego.speed_kmh": 90.0})
    s = run_scenario(sc, tmp_path / "slow")
    assert s["simulation"] == "ran", s.get("error")
    assert s["outcome"] in ("success", "no_change") and s["collisions"] == 0
    ins = _events(tmp_path / "slow", "ego_inserted")[0]
    assert ins["x"] == pytest.approx(300.0, abs=1.5)  # the truck departs where the scenario puts it
    if s["outcome"] == "success":
        assert s["ltr_max"] < 0.9


def test_gui_without_display_fails_with_one_line(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    code = main(["simulate", str(CASE1), "--out", str(tmp_path / "g"), "--gui", "--no-progress", "--set", "traffic.flow_veh_h_lane=0"])
    err = capsys.readouterr().err
    assert code == 2 and "display" in err.lower() and err.count("\n") == 1  # pre-flight: one line, nothing written
    assert not (tmp_path / "g").exists() and not (tmp_path / "g.partial").exists()


def test_footprint_ttc_equals_sumo_ssm_where_ssm_sees_the_following(tmp_path):
    """One TTC definition: where SUMO's SSM device reports a following conflict, the run's own
    time to collision (footprints overlapping laterally) is the same number at the same time."""
    # paper start: the truck closes in on the slower lead before it changes, a following conflict
    s = run_scenario(_quiet_case1(**{"vehicles": [LEAD], "planner.start": "paper"}), tmp_path / "ssm")
    assert s["simulation"] == "ran", s.get("error")
    ssm = pd.read_parquet(tmp_path / "ssm" / "ssm.parquet")
    following = ssm[(ssm["foe"] == "lead") & ssm["min_ttc_type"].isin(["1", "2"])]
    assert not following.empty and s["ssm_min_ttc_s"] == pytest.approx(following["min_ttc_s"].min())
    ts = pd.read_parquet(tmp_path / "ssm" / "timeseries.parquet")
    step = 0.05
    for _, c in following.iterrows():
        # a row holds the observation made at the start of its step, i.e. at time - step
        row = ts[(ts["time"] - step - c["min_ttc_time"]).abs() < 1e-6]
        assert len(row) == 1 and row["ttc_id"].iloc[0] == "lead"
        assert row["ttc"].iloc[0] == pytest.approx(c["min_ttc_s"], rel=0.03, abs=0.02)
    # and where SSM stops (the truck's front-bumper centre crossed the lane line) the footprints
    # may still overlap: the run's own minimum is never above SUMO's
    assert s["min_ttc_s"] <= s["ssm_min_ttc_s"] + 0.02


def test_the_observer_gives_each_neighbour_its_sumo_top_speed(tmp_path):
    """Background trucks carry their 90 km/h limiter into the prediction; cars their type's top speed."""
    from stplan.traffic.prediction import AccelTrend
    from sumo_bridge.demand import EGO_ID
    from sumo_bridge.insertion import insert_vehicles
    from sumo_bridge.loop import warm_up
    from sumo_bridge.observe import Observer
    from sumo_bridge.record import CollisionWatch, RunRecord
    from sumo_bridge.runfolder import RunFolder
    from sumo_bridge.session import SumoSession
    from sumo_bridge.setup import prepare_run

    sc = load_scenario(CASE1, {"traffic.flow_veh_h_lane": 1500.0, "traffic.truck_share": 0.5, "planner.name": "sumo"})
    folder = RunFolder(tmp_path / "obs")
    rec = RunRecord(EGO_ID)
    setup = prepare_run(sc, folder.dir, rec)
    seen: dict[str, float] = {}
    with SumoSession(list(setup.sumo_args), log=setup.log) as api:
        warm_up(api, setup, rec, CollisionWatch(EGO_ID))
        assert insert_vehicles(api, setup, rec, CollisionWatch(EGO_ID), EGO_ID), rec.invalid
        obs = Observer(api, setup.net, EGO_ID, 200.0, trend=AccelTrend(0.05))
        obs.subscribe()
        for _ in range(100):
            api.simulationStep()
            o = obs.observe()
            for nb in (*o.leaders, *o.followers):
                if nb.present:
                    assert nb.max_speed == pytest.approx(api.vehicle.getMaxSpeed(nb.id))
                    seen[api.vehicle.getTypeID(nb.id)] = nb.max_speed
    folder.finish({"simulation": "ran", "test": True})
    assert seen.get("bg_truck") == pytest.approx(sc.traffic.truck_max_speed_kmh / 3.6)
    assert seen.get("bg_car", 0.0) > 50.0


@pytest.mark.parametrize("planner", ["stplan", "sumo"])
def test_the_truck_under_another_sumo_id_drives_the_same_run(tmp_path, monkeypatch, planner):
    """Nothing below the runner assumes the ego's id: the truck inserted, observed, controlled,
    watched for collisions and recorded under another SUMO id gives the same run, field by field."""
    import sumo_bridge.loop as loop
    from sumo_bridge.replay import compare_summaries

    follower = {"id": "tf", "type": "car", "lane": 1, "offset_m": -120.0, "speed_kmh": 115.0}
    sc = _quiet_case1(**{"vehicles": [LEAD, follower], "planner.name": planner})
    runs = {}
    for vid in ("ego", "truck_7"):
        monkeypatch.setattr(loop, "EGO_ID", vid)
        s = run_scenario(sc, tmp_path / vid)
        assert s["simulation"] == "ran" and s["lane_change_executed"], s.get("error")
        runs[vid] = s, pd.read_parquet(tmp_path / vid / "timeseries.parquet"), _events(tmp_path / vid)
    (s0, ts0, ev0), (s1, ts1, ev1) = runs["ego"], runs["truck_7"]
    assert compare_summaries(s0, s1)[0] == []
    pd.testing.assert_frame_equal(ts0, ts1, check_exact=True)
    assert [(e["event"], e["time"]) for e in ev0] == [(e["event"], e["time"]) for e in ev1]
    ssm = pd.read_parquet(tmp_path / "truck_7" / "ssm.parquet")
    assert set(ssm["ego"]) <= {"truck_7"}  # SUMO's SSM device went on the truck under its id
    trip = pd.read_parquet(tmp_path / "truck_7" / "tripinfo.parquet")
    assert "truck_7" in set(trip["tripinfo_id"]) and "ego" not in set(trip["tripinfo_id"])
