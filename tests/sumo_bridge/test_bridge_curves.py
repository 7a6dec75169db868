"""The co-simulation on curved nets, with the real SUMO (libsumo): road frame, steady cornering, speed choice."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sumo_bridge import load_scenario, run_scenario

pytestmark = [pytest.mark.sumo, pytest.mark.timeout(300)]

ROOT = Path(__file__).resolve().parents[2]
CASE1 = ROOT / "scenarios" / "case1.toml"


def _shipped_surrogate_is_current() -> bool:
    from stplan.stability import load_surrogate
    from stplan.vehicle import MODEL_HASH

    return load_surrogate(check_hash=False).roll_model_hash == MODEL_HASH


def _case1_on(alignment: str, **overrides):
    base = {"traffic.flow_veh_h_lane": 0.0, "simulation.after_change_s": 3.0, "simulation.duration_s": 40.0,
            "road.alignment": alignment}
    base.update(overrides)
    return load_scenario(CASE1, base)


def _events(run: Path, kind: str) -> list[dict]:
    return [e for e in map(json.loads, (run / "events.jsonl").read_text().splitlines()) if e["event"] == kind]


@pytest.fixture(scope="module")
def inside(tmp_path_factory):
    """Case 1 (mu 0.6, 40 t, 100 km/h) changing left in the left-hand R = 800 m curve: to the inside."""
    out = tmp_path_factory.mktemp("curve") / "inside"
    return out, run_scenario(_case1_on("curve_r800"), out)


def test_a_change_in_a_curve_slows_down_to_stay_inside_the_roll_boundary(inside):
    out, s = inside
    assert s["simulation"] == "ran" and s["outcome"] == "success", s.get("error")
    # the shipped surrogate has the road curvature among its inputs; "auto" does not use one trained on
    # another roll model (e.g. right after a MODEL_VERSION bump, until it is retrained): physics then
    assert s["boundary"] == ("surrogate" if _shipped_surrogate_is_current() else "physics")
    assert s["ltr_max"] < 0.9 and not s["wheel_lift"] and s["collisions"] == 0
    # at 100 km/h no candidate is feasible in this curve (the straight-road plan lifts a wheel here):
    # the planner proposes a lower speed, the truck slows at the service deceleration and changes there
    assert s["speed_reduction_to_kmh"] < 99.0 and "highest feasible speed" in s["speed_reduction_reason"]
    assert s["lane_change_start_speed_kmh"] == pytest.approx(s["speed_reduction_to_kmh"], abs=1.0)
    assert s["max_decel_mps2"] < 3.05 and s["emergency_brakes"] == 0
    assert _events(out, "speed_reduction")


def test_the_time_series_is_in_the_road_frame_with_the_world_beside_it(inside):
    out, s = inside
    df = pd.read_parquet(out / "timeseries.parquet")
    lanes = (-9.375, -5.625)  # lane 0 and lane 1 centres: offsets from the road's left edge
    # stations increase, offsets stay on the two lanes, and the change ends on the target-lane centre
    assert np.all(np.diff(df["x"]) > 0)
    assert df["y"].between(lanes[0] - 0.3, lanes[1] + 0.3).all()
    assert df["y"].iloc[-1] == pytest.approx(lanes[1], abs=0.1)
    # world coordinates leave the x axis in the curve; the road curvature is the arc's there
    arc = df[(df["x"] > 450) & (df["x"] < 950)]
    assert (arc["road_curvature"] - 1 / 800).abs().max() < 2e-5
    assert (np.abs(df["world_y"] - df["y"]) > 5.0).any()
    # SUMO drives on the arc before the change: steady cornering, not straight running (a loaded
    # truck uses a large share of its rollover threshold just to follow the curve)
    cruise = arc[arc["state"].isin(["cruise", "approach", "follow"])]
    assert len(cruise) and (cruise["ltr_max_abs"] > 0.2).all() and (cruise["yaw_rate"] > 0).all()
    assert s["ltr_max"] > cruise["ltr_max_abs"].max()  # the change adds to the curve's load


def test_fast_mode_runs_on_a_curved_net(tmp_path):
    s = run_scenario(_case1_on("curve_r800_right", **{"simulation.lateral_mode": "fast"}), tmp_path / "fast")
    assert s["simulation"] == "ran" and s["outcome"] == "success", s.get("error")
    assert s["ltr_max"] < 0.9 and s["collisions"] == 0 and s["min_gap_m"] > 10.0
