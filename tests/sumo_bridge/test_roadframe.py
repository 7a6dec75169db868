"""The bridge's road frame on real nets: SUMO lane positions and world points as (station, offset) and back."""
import math

import numpy as np
import pytest

from sumo_bridge.network import build_network
from sumo_bridge.roadframe import RoadFrame
from sumo_bridge.scenario import RoadConfig


@pytest.fixture(scope="module")
def curve(tmp_path_factory):
    return build_network(RoadConfig(alignment="s_curve_r800"), cache=tmp_path_factory.mktemp("nets"))


def test_the_straight_road_frame_is_the_identity(tmp_path):
    rf = RoadFrame(build_network(RoadConfig(), cache=tmp_path))
    assert rf.straight
    assert rf.of_lane(1, 512.25, 0.3) == (512.25, rf.offsets[1] + 0.3)
    assert rf.of_world(512.25, -5.0, hint=0.0) == (512.25, -5.0) and rf.lane_position(2, 77.0) == 77.0
    assert rf.curvature(300.0) == 0.0 and rf.curvature_range(0.0, 900.0) == (0.0, 0.0)


def test_lane_positions_map_to_the_stations_of_their_cross_section(curve):
    rf = RoadFrame(curve)
    ref = curve.reference
    for lane, line in enumerate(curve.centrelines):
        factor = (line.s_end - line.s0) / curve.length
        for p in (100.0, 650.5, 1150.0, 1600.25, 2200.0):
            at = line.at(line.s0 + p * factor)
            exact = ref.to_frenet(np.array([at.x]), np.array([at.y]))
            s, d = rf.of_lane(lane, p, 0.0)
            assert s == pytest.approx(float(exact.s[0]), abs=2e-3)
            assert d == pytest.approx(float(exact.d[0]), abs=2e-3)
            assert rf.lane_position(lane, s) == pytest.approx(p, abs=2e-3)
    # SUMO's lane positions disagree across lanes on the curve (docs/sumo_notes.md#curved-roads); stations do not
    s0, s2 = rf.of_lane(0, 900.0, 0.0)[0], rf.of_lane(2, 900.0, 0.0)[0]
    assert abs(s0 - s2) > 1.0


def test_world_points_round_trip_through_the_road_frame(curve):
    rf = RoadFrame(curve)
    for s, d in ((300.0, -2.0), (700.0, -9.4), (1150.0, -5.6), (1600.0, 1.0), (2100.0, -11.0)):
        x, y, heading = rf.to_world(s, d)
        s2, d2 = rf.of_world(x, y, hint=s - 4.0)
        assert s2 == pytest.approx(s, abs=1e-3) and d2 == pytest.approx(d, abs=1e-3)
        assert heading == pytest.approx(float(curve.reference.at(s).heading), abs=1e-3)
    k_lo, k_hi = rf.curvature_range(400.0, 1900.0)
    assert k_lo == pytest.approx(-1 / 800, rel=0.02) and k_hi == pytest.approx(1 / 800, rel=0.02)
    assert math.isclose(rf.curvature(700.0), 1 / 800, rel_tol=0.02)
