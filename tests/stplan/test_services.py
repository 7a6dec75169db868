"""Planning services on a curve (stplan.services, no SUMO): roll-checked aborts on the road, cached curvatures."""
from __future__ import annotations

import math

import pytest

from stplan.boundary import LTR_THRESHOLD, TRACKING_LIMIT_M
from stplan.path import bspline_path
from stplan.road import RoadReference
from stplan.traffic import Manoeuvre, PathProfile
from stplan.vehicle import TruckModel
from stplan.services import AbortPaths, PathSource, _quantised
from stplan.transitions import lane_stretch, stretched

V = 90 / 3.6
D_ORIGIN = -9.375  # lane 0's centre, right of the road's reference line (its left edge)


def _on_curve(kappa: float):
    """A truck 40 m into a lane change on an arc (reference line curvature kappa), and its manoeuvre."""
    road = RoadReference.arc(kappa, 1500.0, s0=-200.0)
    k_lane = kappa / (1.0 - kappa * D_ORIGIN)
    path = stretched(bspline_path(30.0, 60.0, 3.75), lane_stretch((k_lane,), D_ORIGIN)).translated(50.0, D_ORIGIN)
    truck = TruckModel(payload_kg=20_000.0, mu=0.9)
    x, y = road.to_world(0.0, D_ORIGIN)[:2]
    truck.reset(float(x), float(y), float(road.at(0.0).heading), V, curvature=k_lane)
    truck.set_path(path, road=road)
    for _ in range(int(round(3.6 / 0.05))):  # 3.6 s: the rear axle is about a third across
        st = truck.advance(0.05, V)
    man = Manoeuvre("lane_change", path, PathProfile.of(path, D_ORIGIN), V, D_ORIGIN, D_ORIGIN + 3.75, 0.0, 0.0, 22)
    return road, truck, st, man


@pytest.mark.parametrize("kappa", [1 / 800, -1 / 800])
def test_an_abort_on_a_curve_is_planned_from_the_road_state_and_checked_on_the_road(kappa):
    road, truck, st, man = _on_curve(kappa)
    assert 0.2 < (st.offset - D_ORIGIN) / 3.75 < 0.6 and abs(st.cross_track) < 0.05
    aborts = AbortPaths(truck, LTR_THRESHOLD, TRACKING_LIMIT_M, road=road)
    res = aborts(man, None, 3.6)
    back, tried = res.path, res.candidates
    assert back is not None and tried[-1]["feasible"], tried
    # planned in the road frame from where the rear axle is: its station and offset, back to the origin lane
    assert back.x[0] == pytest.approx(st.station, abs=1e-9)
    assert back.y[0] == pytest.approx(float(man.path.y_at(st.station)), abs=1e-9)
    assert back.y[-1] == pytest.approx(D_ORIGIN)
    # the what-if run drove the curve: steady cornering keeps LTR well above zero, yet below the boundary
    assert 0.1 < tried[-1]["ltr_max"] < LTR_THRESHOLD and tried[-1]["cross_track_m"] <= TRACKING_LIMIT_M
    assert truck.state().station == st.station  # the truck itself is not moved by the check


def test_curvature_ranges_are_cached_widened_outwards():
    assert _quantised((1 / 809.375,)) == (1 / 809.375,)  # an arc keeps its own curvature
    lo, hi = _quantised((1.1e-4, 1 / 809.375))
    assert lo <= 1.1e-4 and hi >= 1 / 809.375 and math.isclose(hi - 1 / 809.375, 1.45e-5, abs_tol=1e-5)
    assert _quantised((-1.3e-3, 1e-4)) == (pytest.approx(-1.3e-3), pytest.approx(1e-4))


class _Planner:
    """The fields of the scenario's planner table that PathSource reads (sumo_bridge.scenario_tables.PlannerConfig)."""

    def __init__(self, boundary: str):
        self.name, self.cluster, self.surrogate, self.boundary = "stplan", "", "", boundary


def test_surrogate_options_carry_the_roll_model_check_and_physics_options_none():
    src = PathSource(_Planner("surrogate"), 3.75)
    options, info = src.candidates(0.3, 100 / 3.6, 40_000.0)
    assert options and all(o.check is not None for o in options) and info["checked_by"] is None
    first = options[0].check()
    assert set(first) >= {"index", "ok", "ltr_max", "status"} and first["index"] == options[0].index
    assert first["ok"] == (first["ltr_max"] < LTR_THRESHOLD and first["status"] == "ok")
    assert src.check_stats()["checks"] == 1
    options[0].check()  # memoised: no second simulation
    assert src.check_stats()["checks"] == 1
    phys = PathSource(_Planner("physics"), 3.75)
    assert all(o.check is None for o in phys.candidates(0.3, 100 / 3.6, 40_000.0)[0]) and phys.check_stats() is None
