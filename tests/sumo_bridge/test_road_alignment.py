"""Road alignments in scenario files (no SUMO): the default departure on the shipped table, road.alignment and
[[road.segments]] validated with one-line errors that name the key, overrides, round trips."""
from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from stplan.alignments import ALIGNMENTS, LEAD_STRAIGHT_M, road_alignment
from stplan.cli import main
from stplan.errors import InputError
from sumo_bridge import load_scenario
from sumo_bridge.scenario import EgoConfig, RoadConfig, dump_toml, scenario_from_dict, scenario_to_dict

ROOT = Path(__file__).resolve().parents[2]
CASE1 = ROOT / "scenarios" / "case1.toml"


def test_shipped_alignments_put_the_default_departure_before_and_a_lane_change_inside_the_arc():
    depart = EgoConfig().depart_pos_m
    for name, al in ALIGNMENTS.items():
        if name == "straight":
            continue
        s_k, _ = al.knots()
        assert depart < LEAD_STRAIGHT_M
        start, end = [(s_k[2 * i], s_k[2 * i + 1]) for i, seg in enumerate(al.segments) if seg.kind == "arc"][0]
        # the truck at 100 km/h reaches the arc within 10 s and a 4 s / 120 m change after
        # another 10 s of closing in still ends inside it
        assert start - depart < 10 * 27.8 and start + 10 * 27.8 + 120 < end


def test_set_road_alignment_on_the_command_line(capsys):
    assert main(["scenario", str(CASE1), "--set", "road.alignment=s_curve_r800"]) == 0
    text = capsys.readouterr().out
    assert tomllib.loads(text)["road"]["alignment"] == "s_curve_r800"
    assert load_scenario(CASE1, {"road.alignment": "s_curve_r800"}).road.alignment == "s_curve_r800"


def _custom(*segments, length_m=3000.0) -> dict:
    return {"road": {"length_m": length_m, "alignment": "custom", "segments": [dict(s) for s in segments]}}


CUSTOM = _custom({"kind": "straight", "length_m": 250.0}, {"kind": "clothoid", "length_m": 150.0},
                 {"kind": "arc", "length_m": 600.0, "radius_m": 800.0, "direction": "left"}, {"kind": "clothoid", "length_m": 150.0})


def test_custom_segments_round_trip_and_match_the_shipped_curve():
    sc = scenario_from_dict(CUSTOM)
    assert sc.road.road_alignment().segments == road_alignment("curve_r800", 3000.0).segments
    text = dump_toml(scenario_to_dict(sc))
    assert text.count("[[road.segments]]") == 4
    assert scenario_from_dict(tomllib.loads(text)) == sc
    assert scenario_to_dict(scenario_from_dict({}))["road"]["segments"] == []
    # an element of the array overridden, or the whole array
    sc2 = sc.replace(**{"road.segments[2].radius_m": 600.0})
    assert sc2.road.road_alignment().segments == road_alignment("curve_r600", 3000.0).segments
    sc3 = sc.replace(**{"road.alignment": "straight", "road.segments": []})
    assert sc3.road == RoadConfig(length_m=3000.0)


def _seg(i: int, **changes) -> dict:
    segs = [dict(s) for s in CUSTOM["road"]["segments"]]
    segs[i].update(changes)
    for k in [k for k, v in changes.items() if v is None]:
        del segs[i][k]
    return _custom(*segs)


@pytest.mark.parametrize(
    "raw, key",
    [
        ({"road": {"alignment": "curve_r700"}}, "road.alignment"),
        ({"road": {"alignment": "custom"}}, "road.segments"),
        ({"road": {"alignment": "curve_r800", "segments": [{"kind": "straight", "length_m": 10.0}]}}, "road.segments"),
        ({"road": {"alignment": "s_curve_r800", "length_m": 1800.0}}, "road.length_m"),
        (_custom({"kind": "straight", "length_m": 3100.0}), "road.length_m"),
        ({"road": {"alignment": "custom", "segments": 5}}, "road.segments"),
        ({"road": {"alignment": "custom", "segments": [5]}}, "road.segments[0]"),
        (_seg(2, radius=800.0), "road.segments[2].radius"),
        (_seg(2, kind="spiral"), "road.segments[2].kind"),
        (_seg(2, radius_m=None), "road.segments[2].radius_m"),
        (_seg(2, radius_m=40.0), "road.segments[2].radius_m"),
        (_seg(2, radius_m=-800.0), "road.segments[2].radius_m"),
        (_seg(2, direction="up"), "road.segments[2].direction"),
        (_seg(1, radius_m=800.0), "road.segments[1].radius_m"),
        (_seg(0, length_m=None), "road.segments[0].length_m"),
        (_seg(0, length_m=0.0), "road.segments[0].length_m"),
        (_seg(0, length_m="long"), "road.segments[0].length_m"),
        (_seg(2, kind="clothoid", radius_m=0.0), "road.segments[2]"),  # two clothoids in a row
    ],
)
def test_bad_alignments_are_one_line_errors_naming_the_key(raw, key):
    with pytest.raises(InputError) as err:
        scenario_from_dict(raw)
    msg = str(err.value)
    assert key in msg and "\n" not in msg


def test_an_arc_tighter_than_twice_the_road_width_is_refused():
    raw = _seg(2, radius_m=50.0)
    raw["road"]["lanes"], raw["road"]["lane_width_m"] = 6, 5.0  # 30 m wide
    with pytest.raises(InputError, match=r"road.segments\[2\].radius_m .* twice the road's width \(60 m\)"):
        scenario_from_dict(raw)


@pytest.mark.parametrize("text", [
    "[road]\nalignment = \"curve_r700\"\n",
    "[road]\nalignment = \"custom\"\n[[road.segments]]\nkind = \"arc\"\nlength_m = 100.0\n",
    "[road]\nalignment = \"custom\"\n[[road.segments]]\nkind = \"straight\"\nlength = 100.0\n",
])
def test_cli_bad_alignment_exits_2_with_one_line(tmp_path, capsys, text):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    assert main(["scenario", str(p)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "road." in err[0]
    assert main(["simulate", str(p), "--out", str(tmp_path / "run")]) == 2
    assert not (tmp_path / "run").exists()


def test_positions_are_checked_against_the_lanes_sumo_length():
    # on curve_r600_right SUMO's lanes are 2992.97 m long (road.length_m = 3000): a vehicle at 2995 m is off the road
    base = {"ego": {"depart_pos_m": 2000.0}, "vehicles": [{"id": "v", "lane": 1, "offset_m": 995.0}]}
    scenario_from_dict(base)
    with pytest.raises(InputError, match=r"vehicles\[0\].offset_m"):
        scenario_from_dict({**base, "road": {"alignment": "curve_r600_right"}})
    assert RoadConfig(alignment="curve_r600_right").lane_length_m == pytest.approx(3000.0 - 5.625 * 1.25)
