"""Curved highway nets (real netconvert, sumolib): every shipped alignment builds and reads
back as its generator says, the straight road is today's net with today's cache key, a
custom alignment comes from a scenario file."""
from __future__ import annotations

import hashlib
import json
import math
import re
import subprocess

import numpy as np
import pytest

from stplan.errors import SimulationError
from sumo_bridge import load_scenario
from stplan.alignments import ALIGNMENTS, total_turn
from sumo_bridge.network import (CURVATURE_TOL, POSITION_TOL_M, _net_key, _netconvert_version, build_network,
                                 check_network, place_network, read_network, sumo_binary)
from sumo_bridge.scenario import RoadConfig, RoadSegment

pytestmark = [pytest.mark.sumo, pytest.mark.timeout(300)]


def _offset(road: RoadConfig, lane: int) -> float:
    return -(road.lanes - lane - 0.5) * road.lane_width_m


@pytest.mark.parametrize("name", list(ALIGNMENTS))
def test_every_shipped_alignment_builds_and_reads_back_as_its_generator(tmp_path, name):
    road = RoadConfig(alignment=name)
    net = build_network(road, cache=tmp_path)  # check_network inside: a mismatch raises
    alignment = net.alignment
    assert alignment.length == pytest.approx(road.length_m) and alignment.name == name
    turn = total_turn(alignment)
    gen = alignment.reference()
    # the node line ends where the generator does
    assert math.hypot(net.reference.x[-1] - gen.x[-1], net.reference.y[-1] - gen.y[-1]) < POSITION_TOL_M
    assert net.lane_centres_y == (-9.375, -5.625, -1.875)
    for i, line in enumerate(net.centrelines):
        d = _offset(road, i)
        # an offset line is shorter on the inside of the turn: L - d * total turn
        assert line.s_end == pytest.approx(road.length_m - d * turn, abs=0.01)
        # its end is the generator's end offset along the normal
        end = np.array([gen.x[-1] - d * math.sin(gen.heading[-1]), gen.y[-1] + d * math.cos(gen.heading[-1])])
        assert math.hypot(line.x[-1] - end[0], line.y[-1] - end[1]) < POSITION_TOL_M
        assert line.heading[-1] == pytest.approx(turn, abs=1e-3)
    # SUMO gives every lane one length, the mean of the lanes' own
    assert net.length == pytest.approx(np.mean([c.s_end for c in net.centrelines]), abs=0.01)
    assert net.length == pytest.approx(road.lane_length_m, abs=0.01)  # what the scenario checks positions against
    assert net.is_straight == (name == "straight")
    if name != "straight":
        # in the middle of the (first) arc: radius R - d on a left arc, R + d on a right one
        arc = next(seg for seg in alignment.segments if seg.kind == "arc")
        for i, line in enumerate(net.centrelines):
            k_arc = arc.curvature / (1.0 - _offset(road, i) * arc.curvature)
            s_mid = 700.0 * line.s_end / road.length_m  # station 700 m is mid-arc; close enough on the lane
            k = line.curvature[int(round(s_mid / line.ds))]
            assert k == pytest.approx(k_arc, abs=2 * CURVATURE_TOL)


_NOD = ('<nodes>\n  <node id="A" x="0" y="0" type="priority"/>\n  <node id="B" x="{L:.4f}" y="0" type="priority"/>\n'
        '</nodes>\n')
_EDG = ('<edges>\n  <edge id="hw" from="A" to="B" numLanes="{n}" speed="{v:.6f}" width="{w:.4f}" priority="10"/>\n'
        '</edges>\n')


def _body(path) -> str:
    """A net without netconvert's header comment (date and file names)."""
    return path.read_text().partition("-->")[2]


@pytest.mark.parametrize("road", [RoadConfig(), RoadConfig(length_m=2500.0), RoadConfig(length_m=1000.0, lanes=2, lane_width_m=3.5),
                                  RoadConfig(alignment="custom", segments=(RoadSegment("straight", 500.0),))])
def test_the_straight_road_is_the_net_and_the_cache_key_of_before(tmp_path, road):
    netconvert = sumo_binary("netconvert")
    # the key as it was computed before alignments existed
    old = json.dumps({"v": 1, "length": road.length_m, "lanes": road.lanes, "width": road.lane_width_m,
                      "speed": round(road.speed_limit_mps, 6), "netconvert": _netconvert_version(netconvert)}, sort_keys=True)
    assert _net_key(road, netconvert) == hashlib.sha256(old.encode()).hexdigest()[:16]
    net = build_network(road, cache=tmp_path / "cache")
    assert net.net_file.parent.name == f"highway_{hashlib.sha256(old.encode()).hexdigest()[:16]}"
    # the plain XML and the netconvert call of before give the same net
    before = tmp_path / "before"
    before.mkdir()
    (before / "hw.nod.xml").write_text(_NOD.format(L=road.length_m))
    (before / "hw.edg.xml").write_text(_EDG.format(n=road.lanes, v=road.speed_limit_mps, w=road.lane_width_m))
    assert (before / "hw.nod.xml").read_text() == (net.net_file.parent / "hw.nod.xml").read_text()
    assert (before / "hw.edg.xml").read_text() == (net.net_file.parent / "hw.edg.xml").read_text()
    subprocess.run([netconvert, "-n", str(before / "hw.nod.xml"), "-e", str(before / "hw.edg.xml"), "-o",
                    str(before / "hw.net.xml"), "--no-turnarounds", "true", "--precision", "4", "--no-warnings", "true"],
                   check=True, capture_output=True)
    assert _body(before / "hw.net.xml") == _body(net.net_file)
    head = net.net_file.read_text().partition("-->")[0]
    assert "offset.disable-normalization" not in head
    assert net.is_straight and all(c.is_straight for c in net.centrelines)
    assert net.length == road.length_m and net.centrelines[0].y[0] == net.lane_centres_y[0]


def test_curved_nets_have_their_own_key_and_a_placed_copy_is_checked(tmp_path, monkeypatch):
    monkeypatch.setenv("STPLAN_CACHE_DIR", str(tmp_path / "cache"))
    keys = {_net_key(RoadConfig(alignment=a), sumo_binary("netconvert")) for a in ALIGNMENTS}
    assert len(keys) == len(ALIGNMENTS)
    road = RoadConfig(alignment="curve_r600_right", length_m=2000.0)
    net = place_network(road, tmp_path / "run")
    assert net.net_file.parent == tmp_path / "run" / "nets" and net.alignment.name == "curve_r600_right"
    assert net.length < road.length_m  # a right curve: the lanes lie on its inside
    # a replay's copy is checked against the scenario's road
    again = place_network(road, tmp_path / "replay", source=net.net_file)
    assert [c.s_end for c in again.centrelines] == [c.s_end for c in net.centrelines]


def test_a_net_that_is_not_the_roads_alignment_is_a_one_line_simulation_error(tmp_path):
    net = read_network(build_network(RoadConfig(alignment="curve_r800"), cache=tmp_path).net_file)
    for other in (RoadConfig(alignment="curve_r600"), RoadConfig(), RoadConfig(alignment="curve_r800", lane_width_m=3.5)):
        with pytest.raises(SimulationError) as err:
            check_network(net, other)
        assert "\n" not in str(err.value) and re.search(r"lane \d", str(err.value))


@pytest.mark.parametrize("radius, direction", [(1000.0, "left"), (600.0, "right"), (300.0, "left")])
def test_a_straight_straight_into_an_arc_builds_and_reads_back_as_netconvert_built_it(tmp_path, radius, direction):
    """A curvature jump: netconvert's lane vertices lie on the offset lines (0.1 mm, its stored precision); the
    read-back rounds the jump over about 20 m either side, which the check allows for, and not more."""
    arc = RoadSegment(kind="arc", length_m=min(300.0, radius), radius_m=radius, direction=direction)
    road = RoadConfig(alignment="custom", length_m=1500.0, segments=(RoadSegment(kind="straight", length_m=300.0), arc))
    net = build_network(road, cache=tmp_path)  # checked: no error
    generator = road.road_alignment().reference()
    sign = 1.0 if direction == "left" else -1.0
    for i, (line, shape) in enumerate(zip(net.centrelines, net.lane_shapes)):
        pts = np.asarray(shape)
        s, d = generator.to_frenet(pts[:, 0], pts[:, 1])
        assert np.abs(d - _offset(road, i)).max() < 2e-4  # netconvert built it as asked
        k = sign / (radius - sign * _offset(road, i))  # the lane's own curvature on the arc
        s_line, _ = generator.to_frenet(line.x, line.y)
        on_straight = (s_line > 20.0) & (s_line < 270.0)
        on_arc = (s_line > 330.0) & (s_line < 300.0 + arc.length_m - 30.0)
        assert np.abs(line.curvature[on_straight]).max() < 2 * CURVATURE_TOL
        assert np.abs(line.curvature[on_arc] - k).max() < 2 * CURVATURE_TOL
        # next to the jump the read-back is the spline's rounding of it, not the alignment's step
        near = np.abs(s_line - 300.0) < 3.0
        assert np.abs(line.curvature[near]).min() > 0.1 * abs(k) and np.abs(line.curvature[near]).max() < 0.9 * abs(k)


def test_a_road_that_begins_in_an_arc_is_refused_netconvert_cuts_its_lanes_at_the_node(tmp_path):
    road = RoadConfig(alignment="custom", length_m=1500.0,
                      segments=(RoadSegment(kind="arc", length_m=300.0, radius_m=300.0, direction="left"),))
    with pytest.raises(SimulationError, match=r"lane 0 does not span the alignment: it runs from station 0\.051 to 1500\.000 m"):
        build_network(road, cache=tmp_path)


def test_a_custom_alignment_from_a_scenario_file(tmp_path):
    p = tmp_path / "custom.toml"
    p.write_text(
        "[road]\nlength_m = 1500.0\nalignment = \"custom\"\n"
        "[[road.segments]]\nkind = \"straight\"\nlength_m = 300.0\n"
        "[[road.segments]]\nkind = \"clothoid\"\nlength_m = 100.0\n"
        "[[road.segments]]\nkind = \"arc\"\nlength_m = 300.0\nradius_m = 500.0\ndirection = \"right\"\n"
        # an arc straight after an arc: a curvature jump, allowed and checked around it
        "[[road.segments]]\nkind = \"arc\"\nlength_m = 200.0\nradius_m = 1000.0\ndirection = \"right\"\n"
        "[[road.segments]]\nkind = \"clothoid\"\nlength_m = 100.0\n")
    sc = load_scenario(p)
    kinds = [seg.kind for seg in sc.road.road_alignment().segments]
    assert kinds == ["straight", "clothoid", "arc", "arc", "clothoid", "straight"]  # extended to 1500 m
    net = build_network(sc.road, cache=tmp_path / "cache")
    lane0 = net.centrelines[0]  # 9.375 m right of the reference line: on the inside of the right arcs
    for s_ref, radius in ((550.0, 500.0), (800.0, 1000.0)):
        s = s_ref - 9.375 * (s_ref - 350.0) / 500.0  # roughly the lane's station (shorter on the inside)
        assert lane0.curvature[int(round(s / lane0.ds))] == pytest.approx(-1.0 / (radius - 9.375), abs=2 * CURVATURE_TOL)
    # a sweep over the arc's radius is one override away
    sc2 = load_scenario(p, {"road.segments[2].radius_m": 700.0})
    assert sc2.road.segments[2].radius_m == 700.0
    assert _net_key(sc2.road, "x") != _net_key(sc.road, "x")
