"""Scenario files: validation errors name the key, overrides, resolved round trip, CLI exit 2."""
from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from stplan.cli import main
from stplan.errors import InputError
from sumo_bridge import load_scenario
from sumo_bridge.scenario import dump_toml, scenario_from_dict, scenario_to_dict

ROOT = Path(__file__).resolve().parents[2]
CASES = [ROOT / "scenarios" / f"case{i}.toml" for i in (1, 2, 3, 4)]
TABLE4 = {1: (0.6, 40.0, 100.0), 2: (0.9, 40.0, 100.0), 3: (0.9, 40.0, 70.0), 4: (0.6, 0.0, 100.0)}


@pytest.mark.parametrize("i", [1, 2, 3, 4])
def test_case_files_carry_table4_conditions_and_a_slower_leader(i):
    sc = load_scenario(CASES[i - 1])
    assert (sc.ego.mu, sc.ego.payload_t, sc.ego.speed_kmh) == TABLE4[i]
    leads = [v for v in sc.vehicles if v.lane == sc.ego.lane and v.offset_m > 0]
    assert leads and all(v.speed_kmh < sc.ego.speed_kmh - 10 for v in leads)
    assert sc.simulation.lateral_mode == "sublane"


def _write(tmp_path, text: str) -> Path:
    p = tmp_path / "bad.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    "text, key",
    [
        ("[traffic]\nflwo_veh_h_lane = 3\n", "traffic.flwo_veh_h_lane"),
        ("[ego]\nmu = 'wet'\n", "ego.mu"),
        ("[ego]\nmu = 1.7\n", "ego.mu"),
        ("[ego]\nlane = 1.5\n", "ego.lane"),
        ("[simulation]\nlateral_mode = 'sideways'\n", "simulation.lateral_mode"),
        ("[planner]\nname = 'magic'\n", "planner.name"),
        ("[outputs]\nfcd = 1\n", "outputs.fcd"),
        ("extra = 3\n", "extra"),
        ("[[vehicles]]\nid = 'a'\nspeed_kmh = -5\n", "vehicles[0].speed_kmh"),
        ("[[vehicles]]\nid = 'a'\nlane = 0\nofset_m = 5\n", "vehicles[0].ofset_m"),
        ("[ego]\nlane = 2\nchange_direction = 'left'\n[road]\nlanes = 3\n", "ego.change_direction"),
        ("[ego]\nlane = 4\n", "ego.lane"),
    ],
)
def test_bad_values_name_the_key(tmp_path, text, key):
    with pytest.raises(InputError) as err:
        load_scenario(_write(tmp_path, text))
    assert key in str(err.value)
    assert "\n" not in str(err.value)


def test_overrides_are_validated_and_applied():
    sc = load_scenario(CASES[0], {"traffic.flow_veh_h_lane": 800, "planner.name": "sigmoid", "simulation.seed": 3,
                                  "vehicles[0].speed_kmh": 60})
    assert sc.traffic.flow_veh_h_lane == 800.0 and sc.planner.name == "sigmoid" and sc.simulation.seed == 3
    assert sc.vehicles[0].speed_kmh == 60.0
    with pytest.raises(InputError, match="traffic.flow"):
        load_scenario(CASES[0], {"traffic.flow": 1})
    with pytest.raises(InputError, match="simulation.seed"):
        load_scenario(CASES[0], {"simulation.seed": -1})


def test_resolved_scenario_round_trips_through_toml():
    sc = load_scenario(CASES[2], {"simulation.lateral_mode": "fast"})
    text = dump_toml(scenario_to_dict(sc))
    again = scenario_from_dict(tomllib.loads(text))
    assert again == sc


def test_missing_file_and_syntax_error(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        load_scenario(tmp_path / "nope.toml")
    with pytest.raises(InputError, match="TOML"):
        load_scenario(_write(tmp_path, "[ego\nmu = 1"))


@pytest.mark.parametrize(
    "text, key",
    [("[road]\nlanse = 3\n", "road.lanse"), ("[ego]\npayload_t = 'heavy'\n", "ego.payload_t"), ("[ego]\nspeed_kmh = 500\n", "ego.speed_kmh")],
)
def test_cli_bad_scenario_exits_2_with_one_line(tmp_path, capsys, text, key):
    code = main(["simulate", str(_write(tmp_path, text)), "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("error: ") and key in err and err.count("\n") == 1
    assert not (tmp_path / "run").exists()


def test_payload_cg_is_a_scenario_input_with_the_default_rule_as_zero():
    from stplan.vehicle import make_params

    base = load_scenario(CASES[0])
    assert base.ego.payload_cg_m == 0.0  # the default rule (2.60 m at 40 t)
    sc2 = load_scenario(CASES[0], {"ego.payload_cg_m": 2.1})
    assert make_params(sc2.ego.payload_kg, payload_cg_m=sc2.ego.payload_cg_m).payload_cg_m == pytest.approx(2.1)
    with pytest.raises(InputError, match="ego.payload_cg_m"):
        load_scenario(CASES[0], {"ego.payload_cg_m": 3.0})


def test_policy_section_maps_onto_the_policy_config():
    from stplan.traffic import ENTER, KEEP, PolicyConfig
    from sumo_bridge.controller import policy_config

    assert policy_config(load_scenario(CASES[0])) == PolicyConfig()  # the file's defaults are the policy's
    sc = load_scenario(CASES[0], {"policy.enter_ttc_s": 4.0, "policy.keep_follower_decel_mps2": 5.0, "planner.start": "paper"})
    cfg = policy_config(sc)
    assert cfg.start == "paper" and cfg.enter.ttc_s == 4.0 and cfg.keep.follower_decel == 5.0
    assert cfg.enter.standstill_gap_m == ENTER.standstill_gap_m and cfg.keep.headway_s == KEEP.headway_s
    with pytest.raises(InputError, match="hysteresis"):
        load_scenario(CASES[0], {"policy.keep_ttc_s": 3.5})  # keep stricter than enter


def test_cli_simulate_line_says_the_outcome_and_why_no_change(tmp_path, capsys):
    # 5 s after the departure the change is not due yet: outcome no_change, with its reason on the line
    code = main(["simulate", str(CASES[0]), "--out", str(tmp_path / "run"), "--no-progress", "--lateral-mode", "fast",
                 "--set", "traffic.flow_veh_h_lane=0", "--set", "simulation.duration_s=5"])
    err = capsys.readouterr().err
    assert code == 0 and err.count("\n") == 1
    assert ": outcome=no_change (simulation ran) planner=" in err and "start_mode=path" in err and 'no_change_reason="' in err


def test_automated_truck_keys_default_to_none_and_the_egos_payload_and_round_trip(tmp_path):
    """traffic.automated_truck_share is 0 unless given; the payload range defaults to the ego's payload; a
    range given is kept through the resolved file (refusals: tests/sumo_bridge/test_faults_run.py)."""
    sc = load_scenario(CASES[0])
    assert sc.traffic.automated_truck_share == 0.0 and sc.traffic.automated_payload_t == ()
    assert sc.traffic.automated_payload_range_t(sc.ego.payload_t) == (40.0, 40.0)
    sc = load_scenario(CASES[0], {"traffic.automated_payload_t": [0, 40], "ego.payload_t": 20.0})
    assert sc.traffic.automated_payload_t == (0.0, 40.0) and sc.traffic.automated_payload_range_t(20.0) == (0.0, 40.0)
    assert load_scenario(CASES[0], {"traffic.automated_payload_t": [25, 25]}).traffic.automated_payload_t == (25.0, 25.0)
    for s in (sc, load_scenario(CASES[0])):
        text = dump_toml(scenario_to_dict(s))
        assert scenario_from_dict(tomllib.loads(text)) == s
