"""Case studies on curved roads: the case tables of a scenario set without paper values, their
titles, the empty-road and curve-choice tables on the curve (real roll model), and one short
SUMO run of a curve case through ``stplan case-studies``."""
from __future__ import annotations

import shutil

import numpy as np
import pandas as pd
import pytest

from stplan.errors import InputError

from analysis import paper
from analysis.casestudies import CaseInfo, case_infos, case_tables, case_title, scenario_files, steering_reduction
from analysis.curves import CaseConditions, change_side, change_station, curvature_ahead, lane_curvature, road_text
from analysis.paths import scenario_dir

INSIDE = CaseConditions("curve1", mu=0.9, payload_t=40.0, speed_kmh=100.0, alignment="curve_r800")
OUTSIDE = CaseConditions("curve2", mu=0.9, payload_t=40.0, speed_kmh=100.0, alignment="curve_r800_right")
PAPER1_CURVED = CaseConditions("case1", mu=0.6, payload_t=40.0, speed_kmh=100.0, alignment="curve_r800")
PAPER2 = CaseConditions("case2", mu=0.9, payload_t=40.0, speed_kmh=100.0)


def _wide(labels) -> pd.DataFrame:
    rows = []
    for label in labels:
        for planner, steer, start in (("stplan", 8.0, 640.0), ("sigmoid", 10.0, 410.0)):
            rows.append({"run_id": f"{label}-{planner}", "scenario": label, "planner": planner, "finished": 1.0,
                         "avg_curvature": 0.0014, "ltr_max": 0.8, "avg_steer_deg": steer, "avg_yaw_rate_deg_s": 1.0,
                         "avg_lat_acc_g": 0.09, "outcome": "success", "lane_change_start_rear_x_m": start,
                         "speed_reduction_to_kmh": 93.6 if planner == "stplan" else np.nan})
    return pd.DataFrame(rows)


def _info(cond, paper_case=None) -> CaseInfo:
    return CaseInfo(key=paper_case or cond.label, label=cond.label, conditions=cond, paper=paper_case)


def test_where_a_curve_case_changes_lanes():
    # the run-in starts where the arc starts (400 m), one lead-in (1 s of travel + 10 m) before the path
    assert change_station(INSIDE) == pytest.approx(400.0 + 100.0 / 3.6 + 10.0)
    s0 = change_station(INSIDE)
    # lane 0 lies 9.375 m right of the reference line (the left edge): outside it on a left curve
    assert 1.0 / lane_curvature(INSIDE, s0) == pytest.approx(800.0 + 9.375)
    assert change_side(INSIDE, s0) == "inside" and change_side(OUTSIDE, s0) == "outside"
    assert change_side(PAPER2, 500.0) == "straight" and not PAPER2.curved
    # the planner is handed the start lane centre's curvature over the change, as by the bridge:
    # R 809.4 m on the left curve (lane 0 is its outer lane), R 790.6 m on the right one
    assert curvature_ahead(INSIDE, s0, INSIDE.speed_mps) == (pytest.approx(1.0 / 809.375),)
    assert curvature_ahead(OUTSIDE, s0, OUTSIDE.speed_mps) == (pytest.approx(-1.0 / 790.625),)
    lo, hi = curvature_ahead(INSIDE, 300.0, INSIDE.speed_mps)  # from the clothoid: both ends of the range
    assert 0.0 < lo < hi == pytest.approx(1.0 / 809.375)
    assert road_text(INSIDE) == "curve_r800 (arc R 800 m left, 400-1000 m)" and road_text(PAPER2) == "straight road"


def test_case_tables_of_curve_cases_and_of_paper_cases_on_a_curve():
    infos = [_info(PAPER1_CURVED, 1), _info(PAPER2, 2), _info(INSIDE)]
    tables = case_tables(_wide(["case1", "case2", "curve1"]), infos)
    assert list(tables) == [1, 2, "curve1"]
    # no paper values for a case the paper does not have
    assert list(tables["curve1"].columns) == ["metric", "stplan", "sigmoid"]
    # on the curve the paper's columns say what they are
    curved_cols = list(tables[1].columns)
    assert curved_cols[3:] == ["paper, straight road (TruckSim): ours", "paper, straight road (TruckSim): Sigmoid"]
    assert list(tables[2].columns)[3:] == ["paper: ours", "paper: Sigmoid"]
    t1, t2 = tables[1].set_index("metric"), tables[2].set_index("metric")
    assert paper.CURVED_CURVATURE_LABEL in t1.index and paper.METRICS["avg_curvature"] in t2.index
    assert t1.loc[paper.METRICS["ltr_max"], "paper, straight road (TruckSim): ours"] == 0.73249
    # the curve's own rows: where the change started and how curved the lane was there
    r = next(label for label in t1.index if label.startswith("Start lane's radius"))
    assert t1.loc[r, "stplan"] == pytest.approx(809.375) and t1.loc[r, "sigmoid"] == pytest.approx(809.375)
    assert t1.loc[next(lb for lb in t1.index if lb.startswith("Speed the truck slowed")), "stplan"] == 93.6
    assert not any(label.startswith("Start lane's radius") for label in t2.index)  # the straight table is as before
    red = steering_reduction(tables, infos).set_index("case")
    assert red.loc["curve1", "vs sigmoid [%]"] == pytest.approx(20.0)
    assert np.isnan(red.loc["curve1", "paper, straight road (TruckSim): ours vs Sigmoid [%]"])
    assert red.loc[1, "paper, straight road (TruckSim): ours vs Sigmoid [%]"] == pytest.approx(21.24, abs=0.01)


def test_titles_say_the_road_and_the_side_of_the_change():
    assert case_title(_info(PAPER2, 2)) == "Case study 2 (paper table 6): mu = 0.9, payload 40 t, 100 km/h"
    t = case_title(_info(PAPER1_CURVED, 1))
    assert t.startswith("Case study 1 (paper table 5): curve_r800 (arc R 800 m left, 400-1000 m), change left to the inside")
    assert "mu = 0.6, payload 40 t, 100 km/h" in t and "straight-road TruckSim" in t
    assert case_title(_info(OUTSIDE), "figure") == ("curve2: curve_r800_right (arc R 800 m right, 400-1000 m), change left to "
                                                    "the outside; mu = 0.9, 40 t, 100 km/h")
    assert "path from station 438 m" in case_title(_info(INSIDE), "empty")
    # a case whose scenario could not be read is named by its label
    assert case_title(CaseInfo("curve9", "curve9", None, None)) == "curve9"


def test_scenario_sets_and_case_selection(tmp_path):
    shipped = scenario_dir()
    assert [p.name for p in scenario_files(shipped)] == [f"case{i}.toml" for i in (1, 2, 3, 4)]
    curves = scenario_files(shipped / "curves")
    assert [p.name for p in curves] == [f"curve{i}.toml" for i in (1, 2, 3, 4)]
    assert scenario_files(shipped / "curves", [2, "curve4"]) == [curves[1], curves[3]]
    assert scenario_files(shipped, ["3"]) == [shipped / "case3.toml"]
    with pytest.raises(InputError, match="the paper has cases 1-4"):
        scenario_files(shipped, [5])
    with pytest.raises(InputError, match="no scenario file"):
        scenario_files(shipped / "curves", ["nothere"])
    # a sweep beside the scenarios is not a case
    shutil.copy(curves[0], tmp_path / "a1.toml")
    (tmp_path / "sweep.toml").write_text('name = "s"\nbase = "a1.toml"\n')
    assert [p.name for p in scenario_files(tmp_path)] == ["a1.toml"]


def test_case_conditions_come_from_the_runs_and_decide_the_paper_case(tmp_path):
    from sumo_bridge.scenario import dump_toml, load_scenario, scenario_to_dict

    wide = _wide(["case1", "curve1"])
    for rid, src, overrides in (("case1-stplan", "case1.toml", {"ego.mu": 0.3}), ("curve1-stplan", "curves/curve1.toml", {})):
        sc = load_scenario(scenario_dir() / src, overrides)
        (tmp_path / "runs" / rid).mkdir(parents=True)
        (tmp_path / "runs" / rid / "scenario.toml").write_text(dump_toml(scenario_to_dict(sc)))
    infos = {i.label: i for i in case_infos(wide, tmp_path)}
    assert infos["curve1"].conditions.alignment == "curve_r800" and infos["curve1"].curved and infos["curve1"].paper is None
    # case1.toml at another friction is not the paper's case 1: no paper values beside it
    assert infos["case1"].conditions.mu == 0.3 and infos["case1"].paper is None and infos["case1"].key == "case1"
    # without the runs a case is a paper case by its name
    assert [i.key for i in case_infos(wide)] == [1, "curve1"]


def test_curve_choice_shows_the_straight_plan_lifting_a_wheel_and_the_curve_aware_one_not():
    # curve case 1 with the real roll model: inside of R 800 m, mu 0.9, 40 t, 100 km/h
    from analysis.curves import curve_choice_table

    row = curve_choice_table([INSIDE, PAPER2], straight_boundary="physics").set_index("case").loc["curve1"]
    assert row["straight_ltr_max_on_curve"] >= 0.95 and row["straight_ge_0_9_on_curve"]
    assert row["curve_speed_reason"] == "slow_down" and 85.0 < row["curve_speed_kmh"] < 99.0
    assert 0.8 < row["curve_ltr_max_on_curve"] < 0.9 and not row["curve_wheel_lift_on_curve"]
    assert row["planner_changed"] in ("speed", "path and speed")


def test_empty_road_table_on_the_curve_drives_the_curve():
    from analysis.exact import exact_table

    straight = exact_table(PAPER2, paper_case=2).set_index("metric")
    curve = exact_table(CaseConditions("case2", mu=0.9, payload_t=40.0, speed_kmh=100.0, alignment="curve_r800"),
                        paper_case=2).set_index("metric")
    ltr = paper.METRICS["ltr_max"]
    assert "paper, straight road (TruckSim): ours" in curve.columns and "paper: ours" in straight.columns
    # the quintic follows the same path on both roads: on the curve it adds the cornering load
    assert curve.loc[ltr, "quintic"] > straight.loc[ltr, "quintic"] + 0.1
    # stplan keeps the boundary on the curve too (slower, or a longer path)
    assert curve.loc[ltr, "stplan"] < 0.9
    # the world curve's average curvature: about the lane's own (the manoeuvre adds in one half, takes off in the other)
    assert 0.9 / 809.375 < curve.loc[paper.CURVED_CURVATURE_LABEL, "quintic"] < 1.0 / 809.375 + straight.loc[
        paper.METRICS["avg_curvature"], "quintic"]


@pytest.mark.sumo
@pytest.mark.timeout(300)
def test_a_curve_case_through_case_studies(tmp_path, capsys):
    from stplan.cli import main

    out = tmp_path / "cs"
    rc = main(["case-studies", "--scenarios", str(scenario_dir() / "curves"), "--cases", "curve2", "--planners", "quintic",
               "--workers", "1", "--set", "simulation.lateral_mode=fast", "--set", "traffic.flow_veh_h_lane=0",
               "--set", "simulation.duration_s=30", "--out", str(out), "--no-progress"])
    assert rc == 0, capsys.readouterr().err
    t = pd.read_csv(out / "tables" / "curve2.csv").set_index("metric")
    assert list(t.columns) == ["quintic"]
    start = t.loc[next(lb for lb in t.index if lb.startswith("Rear axle at the start")), "quintic"]
    assert 400.0 < start < 900.0  # the change starts on the arc
    r = t.loc[next(lb for lb in t.index if lb.startswith("Start lane's radius")), "quintic"]
    assert r == pytest.approx(-790.625)  # towards the outside
    md = (out / "tables" / "curve2.md").read_text()
    assert "curve_r800_right (arc R 800 m right, 400-1000 m), change left to the outside" in md
    assert (out / "figures" / "curve2.png").stat().st_size > 10_000
    assert "empty road" in (out / "tables" / "curve2_empty_road.md").read_text()
    choice = pd.read_csv(out / "tables" / "curve_choice.csv")
    assert list(choice["case"]) == ["curve2"] and choice["curve_ltr_max_on_curve"].iloc[0] < 0.9
    assert not (out / "tables" / "case1.md").exists()


def test_shipped_curve_files_load():
    from sumo_bridge.scenario import load_scenario

    from analysis.sweep import expand, load_sweep

    for i in (1, 2, 3, 4):
        sc = load_scenario(scenario_dir() / "curves" / f"curve{i}.toml")
        assert sc.name == f"curve{i}" and sc.road.alignment in ("curve_r800", "curve_r800_right")
        assert sc.vehicles[0].speed_kmh < sc.ego.speed_kmh and sc.ego.payload_t == 40.0
    sweep = load_sweep(scenario_dir() / "density_sweep_scurve.toml")
    runs = expand(sweep)
    assert len(runs) == 12 and all(r.overrides["road.alignment"] == "s_curve_r800" for r in runs)
