"""Metrics, tables, case-study tables and the report on small synthetic inputs."""
from __future__ import annotations

import math
import re

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from analysis import paper
from analysis.casestudies import case_tables, steering_reduction
from analysis.metrics import brake_onsets, timeseries_metrics
from analysis.tables import density_summary, mean_ci, to_markdown, wilson_ci


def test_brake_onsets_counts_episodes_per_vehicle():
    ids = ["a", "a", "a", "a", "b", "b", "", "c"]
    acc = [-1, -5, -6, -1, -5, -5, -9, -4.5]
    # a brakes once (two steps), b starts braking as a new follower, "" is no vehicle, c once
    assert brake_onsets(ids, acc) == 3
    assert brake_onsets(ids, acc, threshold=10.0) == 0


def _ts(n=100, dt=0.1, v_ego=25.0, v_lead=20.0, gap0=60.0, t_change=(5.0, 8.0)):
    t = np.arange(n) * dt
    gap = gap0 - (v_ego - v_lead) * t
    # lateral position: origin lane centre -9.375, a 3.75 m change to the left between t_change
    s = np.clip((t - t_change[0]) / (t_change[1] - t_change[0]), 0, 1)
    y = -9.375 + 3.75 * (s - np.sin(2 * np.pi * s) / (2 * np.pi))
    return pd.DataFrame({
        "time": t, "obs_speed": np.full(n, v_ego), "obs_y": y,
        "origin_leader_gap": gap, "origin_leader_speed": np.full(n, v_lead),
        "origin_follower_gap": np.full(n, np.nan), "origin_follower_speed": np.full(n, np.nan),
        "origin_follower_id": [""] * n, "origin_follower_accel": np.zeros(n),
        "target_leader_gap": np.full(n, 5.0), "target_leader_speed": np.full(n, 0.0),
        "target_follower_gap": np.full(n, 30.0), "target_follower_speed": np.full(n, 30.0),
        "target_follower_id": ["f"] * n, "target_follower_accel": np.where(t > 7.0, -6.0, 0.0),
    })


def test_timeseries_metrics_leave_ttc_and_caused_braking_to_the_bridge():
    m = timeseries_metrics(_ts(), t_start=5.0)
    assert "min_ttc_s" not in m and "hard_brakes_caused" not in m  # one definition each: summary.json
    assert m["neighbour_mean_speed_mps"] > 0.0


def test_markdown_formatter():
    df = pd.DataFrame({"planner": ["stplan", "sig|moid"], "ltr": [0.73249, math.nan], "n": [3, 12]})
    md = to_markdown(df)
    lines = md.strip().splitlines()
    assert lines[0].startswith("| planner") and len(lines) == 4
    assert re.match(r"^\|-+\|-+:\|-+:\|$", lines[1])
    assert "0.7325" in md and "sig\\|moid" in md
    assert all(len(l) == len(lines[0]) for l in lines)


def test_confidence_intervals():
    m, lo, hi, n = mean_ci([1.0, 2.0, 3.0, 4.0])
    # t(0.975, 3) = 3.182; sd = 1.291 -> half width 2.054
    assert (m, n) == (2.5, 4) and hi - m == pytest.approx(3.1824 * 1.2910 / 2, rel=1e-3)
    assert math.isnan(mean_ci([1.0])[1])
    p, lo, hi, n = wilson_ci([1, 1, 1, 1, 1])
    assert p == 1.0 and hi == pytest.approx(1.0) and 0.5 < lo < 0.6  # Wilson: 0.566 for 5/5


@settings(max_examples=40, deadline=None)
@given(st.lists(st.booleans(), min_size=1, max_size=60))
def test_wilson_interval_contains_the_share_and_stays_in_0_1(xs):
    p, lo, hi, n = wilson_ci(np.array(xs, float))
    assert 0.0 <= lo <= p <= hi <= 1.0 + 1e-12 and n == len(xs)


def test_density_summary_per_flow_and_planner():
    rows = []
    for flow in (400, 2200):
        for planner in ("stplan", "sumo"):
            for seed in range(4):
                rows.append({"flow_veh_h_lane": flow, "planner": planner, "seed": seed, "finished": 1.0, "simulation": "ran",
                             "wheel_lift": float(planner == "sumo" and seed == 1 and flow == 2200),
                             "lane_change_executed": float(flow == 400 or seed < 2), "collisions": float(planner == "sumo" and seed == 0),
                             "ltr_max": 0.3 + 0.1 * seed, "min_gap_m": 10.0 + seed, "postponed": float(flow == 2200)})
    rows.append({"flow_veh_h_lane": 400, "planner": "stplan", "seed": 9, "finished": 0.0, "simulation": "not_finished"})
    rows.append({"flow_veh_h_lane": 400, "planner": "stplan", "seed": 10, "finished": 1.0, "simulation": "failed"})
    s = density_summary(pd.DataFrame(rows)).set_index(["flow_veh_h_lane", "planner"])
    assert s.loc[(400, "stplan"), "runs"] == 6 and s.loc[(400, "stplan"), "ran"] == 4
    assert s.loc[(400, "stplan"), "success_rate"] == 1.0
    assert s.loc[(400, "sumo"), "success_rate"] == 0.75  # one collision
    assert s.loc[(2200, "stplan"), "success_rate"] == 0.5
    assert s.loc[(2200, "sumo"), "success_rate"] == 0.0  # seed 0 collided, seed 1 lifted a wheel, 2-3 not completed
    assert s.loc[(2200, "stplan"), "postponed_per_run"] == 1.0
    assert s.loc[(400, "stplan"), "ltr_max_max"] == pytest.approx(0.6)
    assert s.loc[(400, "stplan"), "ltr_max_p95"] == pytest.approx(np.quantile([0.3, 0.4, 0.5, 0.6], 0.95))
    assert s.loc[(400, "stplan"), "min_gap_m_min"] == 10.0


def test_case_tables_carry_the_paper_values_and_the_steering_reduction():
    rows = []
    for case in (1, 4):
        for planner, steer, outcome in (("stplan", 8.0, "success"), ("sigmoid", 10.0, "off_path"), ("quintic", 16.0, "success")):
            rows.append({"scenario": f"case{case}", "planner": planner, "finished": 1.0, "avg_curvature": 0.002,
                         "ltr_max": 0.5, "avg_steer_deg": steer, "avg_yaw_rate_deg_s": 1.0, "avg_lat_acc_g": 0.04,
                         "lane_change_executed": True, "outcome": outcome})
    tables = case_tables(pd.DataFrame(rows))
    assert sorted(tables) == [1, 4]
    t = tables[1].set_index("metric")
    assert list(t.columns) == ["stplan", "sigmoid", "quintic", "paper: ours", "paper: Sigmoid"]
    assert t.loc[paper.METRICS["ltr_max"], "paper: ours"] == 0.73249
    assert t.loc[paper.METRICS["avg_steer_deg"], "paper: Sigmoid"] == 12.39901
    # a change driven to its end that lost the path is not "completed"
    done = next(label for label in t.index if label.startswith("Lane change completed"))
    assert t.loc[done, "stplan"] == 1.0 and t.loc[done, "sigmoid"] == 0.0
    red = steering_reduction(tables).set_index("case")
    assert red.loc[1, "vs sigmoid [%]"] == pytest.approx(20.0)
    assert red.loc[4, "vs quintic [%]"] == pytest.approx(50.0)
    # the paper's own reductions: 21.2 / 14.9 / 18.1 / 56.7 %
    assert red.loc[1, "paper: ours vs Sigmoid [%]"] == pytest.approx(21.24, abs=0.01)
    assert paper.paper_steering_reduction_pct(4) == pytest.approx(56.72, abs=0.01)


def test_summary_and_event_rows_formatting():
    from analysis.report import event_rows, summary_rows

    df = summary_rows({"a": 1.23456789, "b": True, "c": None, "d": {"x": 2, "y": [1]}, "e": [1, 2], "f": "text"},
                      {"a": "meaning of a", "d": {"meaning": "a table", "unit": "m"}})
    assert list(df["key"]) == ["a", "b", "c", "d.x", "f"]
    assert list(df["value"]) == ["1.23457", "yes", "", "2", "text"]
    assert list(df["meaning"]) == ["meaning of a", "", "", "a table; m", ""]
    ev = event_rows([{"event": "start", "time": 5.0, "x": 1.0, "path": {"k": 1}, "ids": ["u", "v"], "none": None},
                     {"event": "end", "time": 7.5, "rows": list(range(9))}], t0=5.0)
    assert list(ev.columns) == ["SUMO time [s]", "since departure [s]", "event", "details"]
    assert list(ev["since departure [s]"]) == [0.0, 2.5]
    assert list(ev["details"]) == ["x=1, path={1 keys}, ids=[u, v]", "rows=[9 items]"]
    assert pd.api.types.is_numeric_dtype(ev["SUMO time [s]"])
