"""Evasive paths: roll-checked by the real roll model with braking and steering together (no SUMO)."""
from __future__ import annotations

import math

import pytest

from stplan.boundary import LTR_THRESHOLD, TRACKING_LIMIT_M
from stplan.vehicle import TruckModel
from stplan.evasion import EVASION_DURATIONS_S, EvasionPaths
from stplan.transitions import with_straight_tail

V = 100 / 3.6
LANE = 3.75


def _truck(payload_kg: float, mu: float, speed: float = V) -> TruckModel:
    truck = TruckModel(payload_kg=payload_kg, mu=mu)
    truck.reset(100.0, 0.0, 0.0, speed)
    return truck


def _drive(truck: TruckModel, path, decel: float, seconds: float) -> tuple[float, str, float]:
    """Drive a copy along ``path`` braking at ``decel``: (LTR_max, status, final lateral position)."""
    twin = truck.copy()
    twin.set_path(with_straight_tail(path))
    ltr, st = 0.0, twin.state()
    for _ in range(int(seconds / 0.05)):
        st = twin.advance(0.05, decel=decel)
        ltr = max(ltr, abs(st.ltr_tractor), abs(st.ltr_trailer), abs(st.ltr_total))
        if st.status != "ok":
            break
    return ltr, st.status, st.y


def test_evasive_paths_are_feasible_short_first_and_end_in_the_next_lane():
    truck = _truck(40_000.0, 0.9)
    before = truck.state()
    plan = EvasionPaths(LTR_THRESHOLD, TRACKING_LIMIT_M)(truck, LANE, 3.0)
    assert plan.options, plan.reason
    costs = [o.cost for o in plan.options]
    assert costs == sorted(costs) and set(costs) <= set(EVASION_DURATIONS_S)
    for o in plan.options:
        assert o.path.x[0] == pytest.approx(before.x) and o.path.y[0] == pytest.approx(0.0, abs=1e-9)
        assert o.path.y[-1] == pytest.approx(LANE)
    # every candidate the model admitted stayed inside the boundary, every one it refused did not
    for rec in plan.info["evasion_candidates"]:
        inside = rec["ltr_max"] < LTR_THRESHOLD and rec["status"] == "ok" and rec["cross_track_m"] <= TRACKING_LIMIT_M
        assert rec["feasible"] == inside
        if rec["feasible"]:  # (a refused one stops where it failed)
            assert rec["speed_end"] < V - 5.0  # it braked throughout
    assert truck.state() == before  # the truck itself was never moved


def test_the_path_driven_is_the_path_checked():
    truck = _truck(40_000.0, 0.6)
    paths = EvasionPaths(LTR_THRESHOLD, TRACKING_LIMIT_M)
    plan = paths(truck, LANE, 2.5)
    assert plan.options
    first = plan.options[0]
    rec = next(r for r in plan.info["evasion_candidates"] if r["duration_s"] == first.cost)
    ltr, status, y_end = _drive(truck, first.path, 2.5, rec["length_m"] / V + 2.0)
    assert status == "ok" and ltr == pytest.approx(rec["ltr_max"], abs=1e-6) and ltr < LTR_THRESHOLD
    assert abs(y_end - LANE) < 0.3


def test_a_laden_truck_on_ice_has_no_short_evasion_and_every_refusal_is_physical():
    """mu 0.2, 40 t, 100 km/h, braking at what the road gives: a 2 s swerve slides off its path."""
    truck = _truck(40_000.0, 0.2)
    plan = EvasionPaths(LTR_THRESHOLD, TRACKING_LIMIT_M)(truck, LANE, 1.5)
    tried = {r["duration_s"]: r for r in plan.info["evasion_candidates"]}
    assert not tried[2.0]["feasible"]
    assert tried[2.0]["status"] != "ok" or tried[2.0]["cross_track_m"] > TRACKING_LIMIT_M or tried[2.0]["ltr_max"] >= 0.9
    assert all(o.cost > 2.0 for o in plan.options)
    if not plan.options:
        assert plan.reason


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_left_and_right_evasions_are_mirror_images(side):
    truck = _truck(20_000.0, 0.8)
    plan = EvasionPaths(LTR_THRESHOLD, TRACKING_LIMIT_M)(truck, side * LANE, 2.0)
    mirror = EvasionPaths(LTR_THRESHOLD, TRACKING_LIMIT_M)(truck, -side * LANE, 2.0)
    a = plan.info["evasion_candidates"]
    b = mirror.info["evasion_candidates"]
    assert [r["feasible"] for r in a] == [r["feasible"] for r in b]
    assert all(math.isclose(x["ltr_max"], y["ltr_max"], rel_tol=1e-6, abs_tol=1e-9) for x, y in zip(a, b))
