"""Automated trucks of the flow (issue 22, docs/fleet.md): the pure rules, then real SUMO runs.

The runs are case study 1 in denser traffic with every flow truck automated: the trucks are
adopted, each drives with its own controller and roll model, one of them overtakes, every one
gets a row of ``trucks.parquet`` and its events carry its id; a smaller share adopts a subset of
the same trucks (the draw is nested), and the ego's run is the single-truck run it was.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import pandas as pd
import pytest

from sumo_bridge.demand import BG_TRUCK_TYPE
from sumo_bridge.fleet import TRUCK_COLUMNS, fleet_figures, is_automated
from sumo_bridge.fleetrun import Tally, fleet_target, set_speed

ROOT = Path(__file__).resolve().parents[2]
CASE1 = ROOT / "scenarios" / "case1.toml"
FLEET = {"traffic.flow_veh_h_lane": 800, "traffic.truck_share": 0.2, "simulation.duration_s": 120,
         "traffic.automated_payload_t": [10.0, 40.0]}


def test_a_fleet_truck_asks_for_the_lane_on_its_left_and_from_the_leftmost_for_its_right():
    assert [fleet_target(lane, 3) for lane in range(3)] == [1, 2, 1]
    assert [fleet_target(lane, 2) for lane in range(2)] == [1, 0]
    with pytest.raises(ValueError):
        fleet_target(0, 1)


def test_the_set_speed_is_the_type_top_speed_or_the_limit_times_the_speed_factor():
    assert set_speed(25.0, 33.3, 1.1) == 25.0
    assert set_speed(25.0, 20.0, 1.1) == pytest.approx(22.0)


def test_a_tally_keeps_the_largest_ltr_capped_at_one_any_wheel_lift_and_the_smallest_ttc():
    t = Tally()
    t.add({}, math.nan)
    assert (t.ltr_max, t.wheel_lift, t.min_ttc_s) == (0.0, False, math.inf)
    t.add({"ltr_tractor": -0.4, "ltr_trailer": 0.3, "ltr_total": 0.2, "wheel_lift": False}, 7.0)
    t.add({"ltr_tractor": 0.1, "ltr_trailer": -1.3, "ltr_total": 0.2, "wheel_lift": True}, 9.0)
    assert (t.ltr_max, t.wheel_lift, t.min_ttc_s) == (1.0, True, 7.0)


def test_the_fleet_figures_add_up_the_rows_and_are_empty_without_any():
    empty = fleet_figures([])
    assert empty["fleet_trucks"] == 0 and math.isnan(empty["fleet_ltr_max"]) and empty["fleet_km"] == 0.0
    base = dict.fromkeys(TRUCK_COLUMNS, 0)
    rows = [{**base, "distance_km": 1.5, "changes_wanted": 2, "changes_made": 1, "ltr_max": 0.5, "min_ttc_s": 6.0,
             "wheel_lift": False, "outcome": "success"},
            {**base, "distance_km": 0.5, "changes_wanted": 1, "changes_made": 1, "ltr_max": 0.95, "min_ttc_s": math.nan,
             "wheel_lift": False, "outcome": "rollover", "collisions": 1}]
    f = fleet_figures(rows)
    assert f["fleet_trucks"] == 2 and f["fleet_km"] == 2.0 and f["fleet_changes_wanted"] == 3
    assert f["fleet_changes_made"] == 2 and f["fleet_collisions"] == 1 and f["fleet_wheel_lifts"] == 1
    assert f["fleet_ltr_max"] == 0.95 and f["fleet_ltr_over_0_9"] == 1 and f["fleet_min_ttc_s"] == 6.0


def _run(tmp_path: Path, name: str, share: float):
    from sumo_bridge import load_scenario, run_scenario

    sc = load_scenario(CASE1, {**FLEET, "traffic.automated_truck_share": share})
    summary = run_scenario(sc, tmp_path / name)
    run = Path(summary["run_dir"])
    events = [json.loads(line) for line in (run / "events.jsonl").read_text().splitlines()]
    return sc, summary, run, events


@pytest.fixture(scope="module")
def fleet_run(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("fleet"), "all", 1.0)


def test_every_automated_truck_gets_its_row_and_its_events_carry_its_id(fleet_run):
    sc, summary, run, events = fleet_run
    assert summary["simulation"] == "ran", summary.get("error")
    table = pd.read_parquet(run / "trucks.parquet")
    assert list(table.columns) == list(TRUCK_COLUMNS) and table["truck_id"].is_unique
    ego = table.iloc[0]  # the ego's row first, from its summary
    assert (ego["role"], ego["truck_id"], ego["outcome"]) == ("ego", "ego", summary["outcome"])
    assert ego["ltr_max"] == pytest.approx(summary["ltr_max"]) and ego["changes_made"] == int(summary["lane_change_executed"])
    trucks = table.iloc[1:]
    assert len(trucks) >= 10 and (trucks["role"] == "fleet").all()
    adopted = {e["truck"] for e in events if e["event"] == "fleet_adopted"}
    finished = {e["truck"] for e in events if e["event"] == "fleet_finished"}
    assert adopted == finished == set(trucks["truck_id"])
    assert all(tid.startswith("bg") for tid in adopted)  # the flow's vehicles, never the ego or a scripted one
    # payloads drawn in the range; the set speed is SUMO's draw (the flow trucks' top speed here)
    assert trucks["payload_t"].between(10.0, 40.0).all() and trucks["payload_t"].nunique() > 5
    assert (trucks["set_speed_kmh"] <= sc.traffic.truck_max_speed_kmh + 1e-6).all()
    # every one is finished at the road's end or at the run's end, after driving forward
    assert set(trucks["leave_reason"]) <= {"road_end", "end", "arrived"} and (trucks["distance_km"] > 0).all()
    # the ego's own events carry no truck key: its run is the single-truck run
    assert not any("truck" in e for e in events if e["event"] in ("ego_inserted", "end"))


def _fleet_rows(run: Path) -> pd.DataFrame:
    table = pd.read_parquet(run / "trucks.parquet")
    return table[table["role"] == "fleet"]


def test_the_fleet_trucks_are_safe_and_one_of_them_overtakes(fleet_run):
    _, summary, run, events = fleet_run
    trucks = _fleet_rows(run)
    assert trucks["collisions"].sum() == 0 and (trucks["ltr_max"] < 0.9).all() and not trucks["wheel_lift"].any()
    made = trucks[trucks["changes_made"] > 0]
    assert len(made) >= 1 and (made["ltr_max"] > 0.1).all()  # a change was driven by the roll model
    starts = [e for e in events if e["event"] == "lane_change_start" and "truck" in e]
    assert {e["truck"] for e in starts} >= set(made["truck_id"])
    assert summary["fleet_trucks"] == len(trucks) and summary["fleet_changes_made"] == trucks["changes_made"].sum()
    assert summary["fleet_collisions"] == 0 and summary["fleet_ltr_max"] == pytest.approx(trucks["ltr_max"].max())


def test_the_trucks_that_depart_during_the_run_carry_sumos_ssm_device_and_the_ego_keeps_its_own(fleet_run):
    """SSM on every automated truck SUMO builds after the run's start (the type parameter); the ego's SSM
    figures are its own device's, the fleet's conflicts counted per truck from the same log."""
    _, summary, run, events = fleet_run
    trucks = _fleet_rows(run)
    ssm = pd.read_parquet(run / "ssm.parquet")
    departed = trucks["x_enter_m"] < 50.0  # adopted at the road's entry
    assert departed.any() and (~departed).any()
    assert trucks.loc[departed, "ssm"].all() and not trucks.loc[~departed, "ssm"].any()
    assert trucks.loc[departed, "conflicts"].notna().all() and trucks.loc[~departed, "conflicts"].isna().all()
    assert summary["ssm_conflicts"] == int((ssm["ego"] == "ego").sum())
    mine = ssm[ssm["ego"].isin(set(trucks.loc[departed, "truck_id"])) & (ssm["min_ttc_s"] < 3.0)]
    assert trucks["conflicts"].sum() == len(mine)
    km = trucks.loc[departed, "distance_km"].sum()
    assert summary["fleet_conflicts_per_km"] == pytest.approx(len(mine) / km)


def test_a_smaller_share_adopts_some_of_the_same_trucks(fleet_run, tmp_path):
    sc, _, run, _ = fleet_run
    all_ids = set(_fleet_rows(run)["truck_id"])
    _, summary, half, _ = _run(tmp_path, "half", 0.5)
    half_ids = set(_fleet_rows(half)["truck_id"])
    # the same trucks (a truck inserted at the road's entry a step later in one run may be missing in the other)
    assert half_ids and len(half_ids) < len(all_ids) and len(half_ids - all_ids) <= 1
    assert all(is_automated(v, BG_TRUCK_TYPE, sc.simulation.seed, 0.5) for v in half_ids)
    assert summary["fleet_trucks"] == len(half_ids)


def test_a_benchmark_cap_adopts_at_most_that_many_trucks(tmp_path):
    from sumo_bridge import load_scenario, run_scenario

    sc = load_scenario(CASE1, {**FLEET, "simulation.duration_s": 20, "traffic.automated_truck_share": 1.0})
    summary = run_scenario(sc, tmp_path / "cap", fleet_cap=3)
    trucks = _fleet_rows(Path(summary["run_dir"]))
    assert summary["simulation"] == "ran" and len(trucks) == 3 == summary["fleet_trucks"]
    assert (trucks["plan_s"] >= 0.0).all()


def test_the_report_of_a_fleet_run_shows_its_automated_trucks(fleet_run, tmp_path):
    import shutil

    from analysis.report import write_report

    _, _, run, _ = fleet_run
    copy = tmp_path / "run"
    shutil.copytree(run, copy)
    md, html = write_report(copy)
    text = md.read_text()
    n = len(_fleet_rows(run))
    assert "Automated trucks (`trucks.parquet`)" in text and f"{n} automated trucks of the flow" in text
    assert "Automated trucks" in html.read_text()
