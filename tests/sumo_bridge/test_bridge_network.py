"""The highway net (real netconvert) and the background demand (real SUMO)."""
from __future__ import annotations

import pytest

from sumo_bridge import load_scenario
from sumo_bridge.demand import EgoGeometry, write_routes
from sumo_bridge.network import build_network
from sumo_bridge.scenario import RoadConfig
from sumo_bridge.session import SumoSession

pytestmark = [pytest.mark.sumo, pytest.mark.timeout(120)]


def test_lane_centres_read_back_exactly_and_the_net_is_cached(tmp_path):
    road = RoadConfig(length_m=1000.0, lanes=3, lane_width_m=3.75)
    net = build_network(road, cache=tmp_path)
    # --precision 4: the centres are exact (two decimals would put them 5 mm off)
    assert net.lane_centres_y == (-9.375, -5.625, -1.875)
    assert net.lane_widths == (3.75, 3.75, 3.75) and net.length == pytest.approx(1000.0)
    mtime = net.net_file.stat().st_mtime_ns
    again = build_network(road, cache=tmp_path)
    assert again.net_file == net.net_file and again.net_file.stat().st_mtime_ns == mtime
    other = build_network(RoadConfig(length_m=1000.0, lanes=2, lane_width_m=3.5), cache=tmp_path)
    assert other.net_file != net.net_file and other.lane_centres_y == (-5.25, -1.75)


def test_background_flow_reaches_the_asked_flow(tmp_path):
    """departSpeed="avg": 2000 veh/h/lane are inserted (SUMO's default departSpeed caps near 1144)."""
    flow, seconds = 2000.0, 300.0
    sc = load_scenario(
        __import__("pathlib").Path(__file__).resolve().parents[2] / "scenarios" / "case1.toml",
        {"traffic.flow_veh_h_lane": flow, "simulation.lateral_mode": "fast", "simulation.duration_s": seconds},
    )
    net = build_network(sc.road, cache=tmp_path)
    routes = write_routes(tmp_path / "r.rou.xml", sc, net, EgoGeometry())
    with SumoSession(["-n", str(net.net_file), "-r", str(routes), "--step-length", "0.05", "--seed", "7",
                      "--no-step-log", "true", "--no-warnings", "true"]) as api:
        departed = 0
        while api.simulation.getTime() < seconds:
            api.simulationStep()
            departed += api.simulation.getDepartedNumber()
        backlog = len(api.simulation.getPendingVehicles())
    expected = flow * net.lanes * seconds / 3600.0  # 500
    assert departed == pytest.approx(expected, rel=0.12)  # Poisson arrivals: sd ~ 4.5 %
    assert backlog < 0.05 * expected
