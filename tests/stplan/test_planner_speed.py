"""Speed as part of the plan (issue 14): the highest speed with a feasible candidate, and the road curvature hand-over."""
from dataclasses import dataclass, field

import numpy as np
import pytest

from stplan.cluster import load_cluster
from stplan.errors import InputError
from stplan.planner import BoundaryVerdict, Planner, SpeedSearch


@dataclass
class LateralAccelerationBoundary:
    """Deterministic test boundary: a candidate is feasible iff v^2 (|kappa_max| + kappa_road) < a_limit.

    It has the structure of the real roll boundary (a change towards the inside of a curve
    is relieved by it, one towards the outside loaded by it) without the roll model, so the
    planner's search and hand-over can be tested exactly. It records the calls it gets.
    """

    a_limit: float  # [m/s^2]
    name: str = "lateral-acceleration-test"
    threshold: float = 0.9
    calls: list = field(default_factory=list)

    def evaluate(self, paths, ratios, mu, speed, payload_kg, **kw):
        self.calls.append((speed, kw))
        # the canonical paths change left: a road turning right (kappa < 0) pushes them outwards
        kappa_road = -kw.get("road_curvature", 0.0)
        a = speed**2 * (np.array([p.max_abs_curvature for p in paths]) + kappa_road)
        est = 0.9 * a / self.a_limit
        return BoundaryVerdict(ltr_max=est, upper=est, feasible=est < self.threshold)


@pytest.fixture(scope="module")
def cluster():
    return load_cluster()


def _limit_speed(cluster, a_limit, kappa_road=0.0):
    """The exact highest feasible speed of the test boundary [m/s]."""
    kmin = min(p.max_abs_curvature for p in cluster.paths())
    return float(np.sqrt(a_limit / (kmin + kappa_road)))


def test_feasible_at_the_requested_speed_is_planned_there(cluster):
    b = LateralAccelerationBoundary(a_limit=5.0)
    p = Planner(cluster, b).plan_speed(0.9, 20.0, 40_000)
    assert p.chosen is not None and p.speed == 20.0
    assert p.speed_choice.reason == "feasible" and p.speed_choice.reduction == 0.0
    assert len(b.calls) == 1 and b.calls[0][1] == {}  # straight road: no curvature keyword


def test_slow_down_finds_the_highest_feasible_speed_to_the_resolution(cluster):
    a_limit = 0.35
    exact = _limit_speed(cluster, a_limit)
    search = SpeedSearch()
    start = exact + 7.0
    p = Planner(cluster, LateralAccelerationBoundary(a_limit=a_limit)).plan_speed(0.9, start, 40_000, search=search)
    c = p.speed_choice
    assert c.reason == "slow_down" and p.chosen is not None
    assert exact - search.resolution_mps <= p.speed < exact
    assert c.speed == p.speed and c.reduction == pytest.approx(start - p.speed)
    assert p.candidates[p.chosen].feasible
    assert "slow down" in c.describe() and c.to_dict()["speed_mps"] == p.speed


def test_nothing_feasible_above_the_floor_means_no_change(cluster):
    search = SpeedSearch(floor_mps=30.0)
    p = Planner(cluster, LateralAccelerationBoundary(a_limit=0.01)).plan_speed(0.9, 35.0, 40_000, search=search)
    c = p.speed_choice
    assert c.reason == "none" and c.speed is None and p.chosen is None and p.speed == 35.0
    assert min(v for v, _ in c.tried) == pytest.approx(30.0)
    assert "do not change lanes" in c.describe()


def test_road_curvature_reaches_the_boundary_in_the_canonical_frame(cluster):
    b = LateralAccelerationBoundary(a_limit=5.0)
    planner = Planner(cluster, b)
    base = abs(planner.paths[0].lateral_offset)
    planner.plan(0.9, 20.0, 40_000, lateral_offset=base, road_curvature=1 / 800)
    planner.plan(0.9, 20.0, 40_000, lateral_offset=-base, road_curvature=1 / 800)
    # left change in a left curve: to the inside (+); right change in a left curve: the mirror of a
    # left change in a right curve, to the outside (-)
    assert [kw["road_curvature"] for _, kw in b.calls] == [pytest.approx(1 / 800), pytest.approx(-1 / 800)]


def test_a_change_to_the_outside_of_a_curve_is_planned_slower(cluster):
    a_limit = 0.5
    planner = Planner(cluster, LateralAccelerationBoundary(a_limit=a_limit))
    base = abs(planner.paths[0].lateral_offset)
    inside = planner.plan_speed(0.9, 30.0, 40_000, lateral_offset=base, road_curvature=1 / 800)
    outside = planner.plan_speed(0.9, 30.0, 40_000, lateral_offset=-base, road_curvature=1 / 800)
    straight = planner.plan_speed(0.9, 30.0, 40_000, lateral_offset=base)
    assert outside.speed + 1.0 < straight.speed <= inside.speed
    assert outside.speed == pytest.approx(_limit_speed(cluster, a_limit, 1 / 800), abs=0.3)
    assert outside.road_curvature == 1 / 800 and outside.to_dict()["conditions"]["road_curvature_1_m"] == 1 / 800


@pytest.mark.parametrize("kappa", [float("nan"), float("inf")])
def test_bad_road_curvature_is_an_input_error(cluster, kappa):
    with pytest.raises(InputError, match="road curvature"):
        Planner(cluster, LateralAccelerationBoundary(a_limit=5.0)).plan(0.9, 20.0, 40_000, road_curvature=kappa)


def test_speed_search_config_is_checked():
    with pytest.raises(InputError, match="step_mps"):
        SpeedSearch(step_mps=0.0)


def test_cli_plans_on_a_curve_at_the_highest_feasible_speed(capsys):
    """stplan plan on R = 600 m with the physics boundary: 40 t at 100 km/h is outside, a lower speed inside."""
    import json

    from stplan.cli import main

    args = ["plan", "--mu", "0.9", "--load", "40", "--speed", "100", "--boundary", "physics", "--curve-radius", "600",
            "--direction", "right", "--json"]
    assert main(args) == 0
    out = json.loads(capsys.readouterr().out)
    choice = out["speed_choice"]
    assert choice["reason"] == "slow_down" and 60 / 3.6 < choice["speed_mps"] < 100 / 3.6
    assert out["conditions"]["road_curvature_1_m"] == pytest.approx(1 / 600)
    assert out["chosen"] is not None and out["conditions"]["speed_mps"] == pytest.approx(choice["speed_mps"])
    assert main(args + ["--fixed-speed"]) == 0
    fixed = json.loads(capsys.readouterr().out)
    assert fixed["chosen"] is None and fixed["speed_choice"] is None
