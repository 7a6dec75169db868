"""Road-level traffic outputs (docs/fleet.md#road-level-traffic): E2 detectors per segment and lane, traffic.parquet,
the summary's trips, delay, throughput and capacity.

The maths on small synthetic detector outputs; the run on the real SUMO with background traffic.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from sumo_bridge import load_scenario, run_scenario
from sumo_bridge.detectors import TRAFFIC_COLUMNS, capacity, detector_xml, read_e2, segments, traffic_figures


def test_segments_cover_the_road_and_a_short_rest_joins_the_last_segment():
    s = segments(2000.0, 500.0)
    assert [(g.station_from_m, g.station_to_m) for g in s] == [(0, 500), (500, 1000), (1000, 1500), (1500, 2000)]
    s = segments(2100.0, 500.0)  # a 100 m rest is no segment of its own
    assert len(s) == 4 and s[-1].station_to_m == 2100.0 and s[-1].station_to_m - s[-1].station_from_m == 600.0
    s = segments(2300.0, 500.0)  # a 300 m rest is
    assert len(s) == 5 and s[-1].station_from_m == 2000.0
    assert segments(300.0, 500.0)[0].station_to_m == 300.0  # a road shorter than a segment: one


def test_detectors_lie_inside_every_lane_and_scale_with_a_curved_lanes_length():
    segs = segments(1000.0, 500.0)
    xml = detector_xml("hw", (1000.0, 1010.0), 1000.0, segs, 60.0)
    assert xml.count("<laneAreaDetector") == 4 and 'period="60"' in xml
    assert 'lane="hw_1" pos="505.000" endPos="1009.900"' in xml  # the same share of the longer lane, short of its end
    assert 'lane="hw_0" pos="0.000" endPos="500.000"' in xml


E2 = """<detector>
  <interval begin="0.00" end="60.00" id="e2_s0_l0" sampledSeconds="600.00" nVehEntered="20" meanSpeed="25.00"/>
  <interval begin="0.00" end="60.00" id="e2_s0_l1" sampledSeconds="0.00" nVehEntered="0" meanSpeed="-1.00"/>
  <interval begin="60.00" end="90.00" id="e2_s0_l0" sampledSeconds="150.00" nVehEntered="5" meanSpeed="20.00"/>
  <interval begin="0.00" end="60.00" id="other" sampledSeconds="9.00" nVehEntered="1" meanSpeed="1.00"/>
</detector>
"""


def test_edies_definitions_give_flow_equal_density_times_speed(tmp_path):
    (tmp_path / "e2.xml").write_text(E2)
    # lanes 500.1 m long: the area ends 0.1 m short of the lane's end, 500 m long
    df = read_e2(tmp_path / "e2.xml", (500.1, 500.1), 500.1, segments(500.1, 500.0))
    assert list(df.columns) == list(TRAFFIC_COLUMNS) and len(df) == 3  # a detector of no segment is left out
    a = df.iloc[0]
    # 600 vehicle-seconds on 500 m over 60 s: 0.02 veh/m = 20 veh/km; at 25 m/s = 90 km/h: 1800 veh/h
    assert a["density_veh_km"] == pytest.approx(20.0) and a["speed_kmh"] == pytest.approx(90.0)
    assert a["flow_veh_h"] == pytest.approx(1800.0) == a["density_veh_km"] * a["speed_kmh"]
    empty = df[(df["lane"] == 1)].iloc[0]  # no vehicle: no flow, no density, no speed (SUMO's -1)
    assert empty["flow_veh_h"] == 0.0 and empty["density_veh_km"] == 0.0 and math.isnan(empty["speed_kmh"])
    assert df.iloc[2]["end_s"] - df.iloc[2]["begin_s"] == 30.0 and df.iloc[2]["n_entered"] == 5
    assert read_e2(tmp_path / "missing.xml", (500.0,), 500.0, segments(500.0, 500.0)).empty


def _table(flows_by_segment: dict[int, list[float]], period=60.0, partial_last=None):
    rows = []
    for seg, flows in flows_by_segment.items():
        for i, q in enumerate(flows):
            for lane in (0, 1):
                rows.append({"begin_s": i * period, "end_s": (i + 1) * period, "segment": seg, "lane": lane,
                             "flow_veh_h": q / 2})
        if partial_last is not None:
            n = len(flows)
            rows += [{"begin_s": n * period, "end_s": n * period + 10.0, "segment": seg, "lane": lane,
                      "flow_veh_h": partial_last / 2} for lane in (0, 1)]
    return pd.DataFrame(rows)


def test_capacity_is_the_highest_five_interval_flow_of_any_segment():
    t = _table({0: [1000, 2000, 3000, 4000, 5000, 1000], 1: [3000] * 6}, partial_last=99_000)
    c = capacity(t)  # segment 0: windows 3000 and 3000; segment 1: 3000 -> ties keep the first; the partial one never counts
    assert c["capacity_veh_h"] == pytest.approx(3000.0) and c["capacity_segment"] == 0
    t = _table({0: [1000] * 6, 1: [1000, 4000, 4000, 4000, 4000, 4000]})
    assert capacity(t) == {"capacity_veh_h": pytest.approx(4000.0), "capacity_segment": 1}
    short = capacity(_table({0: [1000] * 4}))  # fewer than 5 intervals: none
    assert math.isnan(short["capacity_veh_h"]) and short["capacity_segment"] == -1


SCENARIO = """
name = "traffic_outputs"
description = "background traffic on a 2 km road; the truck drives a quintic change"
[road]
length_m = 2000.0
lanes = 3
[traffic]
flow_veh_h_lane = 1200.0
warmup_s = 60.0
[ego]
mu = 0.8
payload_t = 20.0
speed_kmh = 90.0
lane = 0
depart_pos_m = 300.0
change_direction = "left"
[planner]
name = "quintic"
[simulation]
duration_s = 60.0
after_change_s = 60.0
seed = 3
[outputs]
traffic_period_s = 10.0
"""


@pytest.mark.sumo
@pytest.mark.timeout(300)
def test_a_run_writes_traffic_parquet_and_the_detectors_change_no_vehicles_motion(tmp_path):
    (tmp_path / "s.toml").write_text(SCENARIO)
    on = run_scenario(load_scenario(tmp_path / "s.toml"), tmp_path / "on")
    off = run_scenario(load_scenario(tmp_path / "s.toml", {"outputs.traffic": False}), tmp_path / "off")
    assert on["simulation"] == off["simulation"] == "ran"
    # the detectors observe only: the same motion of the truck and of every vehicle
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "on" / "timeseries.parquet"),
                                  pd.read_parquet(tmp_path / "off" / "timeseries.parquet"))
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "on" / "tripinfo.parquet"),
                                  pd.read_parquet(tmp_path / "off" / "tripinfo.parquet"))
    assert not (tmp_path / "off" / "traffic.parquet").exists() and "capacity_veh_h" not in off
    tr = pd.read_parquet(tmp_path / "on" / "traffic.parquet")
    assert list(tr.columns) == list(TRAFFIC_COLUMNS)
    full = tr[np.isclose(tr["end_s"] - tr["begin_s"], 10.0)]
    assert (full.groupby("begin_s").size() == 4 * 3).all()  # every segment and lane in every interval
    moving = full[full["density_veh_km"] > 0]
    np.testing.assert_allclose(moving["flow_veh_h"], moving["density_veh_km"] * moving["speed_kmh"], rtol=1e-9)
    # the entry segment carries about the demand (3 x 1200 veh/h: Poisson arrivals over 10 s intervals, wide margin)
    entry = full[full["segment"] == 0].groupby("begin_s")["flow_veh_h"].sum().mean()
    assert 0.5 * 3600 < entry < 1.5 * 3600
    assert 60.0 < full["speed_kmh"].median() < 140.0
    s = json.loads((tmp_path / "on" / "summary.json").read_text())
    assert s["trips"] >= 0 and 0.5 * 3600 < s["throughput_veh_h"] < 1.5 * 3600
    assert s["capacity_segment"] in range(4) and s["capacity_veh_h"] >= entry * 0.5
    fields = json.loads((tmp_path / "on" / "summary_fields.json").read_text())
    assert {"trips", "travel_time_mean_s", "delay_mean_s", "throughput_veh_h", "capacity_veh_h"} <= set(fields)


def test_traffic_figures_of_a_run_with_no_vehicle_are_zero_trips_not_an_error(tmp_path):
    """SUMO writes a tripinfo without columns when no vehicle ran (a run that ended at the truck's
    insertion, an invalid scenario): no trips, no travel time, no traffic table."""
    pd.DataFrame().to_parquet(tmp_path / "tripinfo.parquet")
    out = traffic_figures(tmp_path, 0.0, "ego")
    assert out["trips"] == 0 and math.isnan(out["travel_time_mean_s"]) and "capacity_veh_h" not in out
