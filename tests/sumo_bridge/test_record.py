"""The run record: every event reaches its sink the moment it happens, and an invalid scenario ends the run."""
import math

from sumo_bridge.record import RunRecord
from sumo_bridge.rows import step_row
from sumo_bridge.summary import TIMESERIES_COLUMNS, timeseries_frame
from stplan.traffic.observation import NONE, Neighbour, Observation


def test_events_go_to_the_sink_at_once_and_stay_in_order():
    seen = []
    rec = RunRecord("ego", sink=lambda kind, t, **data: seen.append((kind, t, data)))
    rec.event("decision", 1.0, gap=50.0)
    rec.event("lane_change_start", 2.0, x=10.0)
    rec.event("decision", 3.0, gap=40.0)
    assert seen[0] == ("decision", 1.0, {"gap": 50.0}) and len(seen) == 3
    assert [e["time"] for e in rec.events_of("decision")] == [1.0, 3.0]
    assert rec.events[1] == {"event": "lane_change_start", "time": 2.0, "x": 10.0}


def test_an_invalid_scenario_ends_the_run_at_its_departure():
    rec = RunRecord("ego")
    rec.set_invalid("SUMO refused car1", 12.5)
    assert rec.invalid == "SUMO refused car1" and rec.end_reason == "invalid_scenario"
    assert rec.t_depart == rec.t_end == 12.5
    assert rec.events == [{"event": "invalid_scenario", "time": 12.5, "reason": "SUMO refused car1"}]
    rec2 = RunRecord("ego", t_depart=10.0)
    rec2.set_invalid("overlap", 12.5)  # the truck had departed: that time stays
    assert rec2.t_end == 10.0


def test_a_row_has_the_documented_columns_in_their_order():
    lead = Neighbour("car1", 42.0, 20.0, -0.5)
    obs = Observation(time=5.0, x=100.0, y=-5.6, speed=25.0, accel=0.0, lane=1, leaders=(NONE, lead, NONE),
                      followers=(NONE, NONE, NONE), n_vehicles=1, min_gap=42.0, min_ttc=8.4, min_ttc_id="car1",
                      min_ttc_role="follower", max_drac=0.3)
    truck = {"x": 95.0, "y": -5.6, "speed": 25.0}
    row = step_row(5.05, obs, {"policy_mode": "approach", "E_r": 0.4}, truck, {"car1": -0.7},
                   (("origin", 1), ("target", 2)))
    assert row["state"] == "approach" and row["E_r"] == 0.4 and math.isnan(row["E_ra"]) and row["change"] is False
    assert row["origin_leader_id"] == "car1" and row["origin_leader_gap"] == 42.0
    assert row["origin_leader_accel"] == -0.7 and row["origin_leader_accel_trend"] == -0.5  # measured and trend
    assert row["target_leader_id"] == "" and math.isnan(row["target_leader_gap"])
    df = timeseries_frame([row, row])
    documented = [c for c in df.columns if c in TIMESERIES_COLUMNS]
    assert documented == [c for c in TIMESERIES_COLUMNS if c in row]  # in the documented order
    assert list(df.columns[:len(documented)]) == documented  # ... and first
    assert len(df) == 2
