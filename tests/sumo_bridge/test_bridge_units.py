"""Pure parts of the bridge: lane sorting of neighbours, run folders."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from sumo_bridge.network import Network
from sumo_bridge.observe import sort_into_lanes
from sumo_bridge.runfolder import RunFolder

NET = Network(net_file=Path("x"), edge_id="hw", length=2000.0, lane_centres_y=(-9.375, -5.625, -1.875),
              lane_widths=(3.75, 3.75, 3.75), speed_limit=33.3)


def test_straddling_vehicle_counts_in_both_lanes_and_gaps_are_bumper_to_bumper():
    ego_front, ego_len = 500.0, 20.0
    others = [
        ("a", 540.0, -9.375, 4.5, 1.8, 20.0, 0.0),  # ahead in lane 0: gap 540 - 4.5 - 500
        ("b", 470.0, -7.5, 4.5, 1.8, 30.0, -1.0),  # behind, straddling lanes 0 and 1
        ("c", 505.0, -5.625, 16.5, 2.55, 27.0, 0.0),  # alongside in lane 1: negative gap
        ("d", 700.0, -1.875, 4.5, 1.8, 33.0, 0.0),
    ]
    lead, foll, lead_a, foll_a, slowest = sort_into_lanes(NET, ego_front, ego_len, others)
    assert lead[0].id == "a" and lead[0].gap == pytest.approx(35.5)
    assert foll[0].id == "b" and foll[0].gap == pytest.approx(480.0 - 470.0)
    assert foll[1].id == "b"  # the straddler is also lane 1's follower
    assert lead[1].id == "c" and lead[1].gap < 0  # blocks the lane
    assert lead[2].id == "d" and not foll[2].present and math.isinf(foll[2].gap)
    assert (lead_a, foll_a) == (lead, foll)  # nobody signals
    assert slowest == (20.0, 27.0, 33.0)  # the slowest vehicle ahead per lane (c straddles nothing)
    assert all(math.isinf(nb.max_speed) for nb in (*lead, *foll))  # no top speed given: none assumed
    # a top speed (the observer asks SUMO for each vehicle's once) reaches the neighbours
    limited = [(*o, 0, 0.0, 25.0) for o in others]
    lead, foll, *_ = sort_into_lanes(NET, ego_front, ego_len, limited)
    assert lead[1].max_speed == 25.0 and foll[0].max_speed == 25.0


def test_a_vehicle_about_to_enter_a_lane_counts_there_only_when_announced():
    ego_front, ego_len = 500.0, 20.0
    right, left = 1, 2  # SUMO blinker bits
    near_line = -1.875 - 1.875 + 0.9 + 0.3  # lane 2, its right edge 0.3 m from the line to lane 1
    others = [("e", 520.0, near_line, 4.5, 1.8, 30.0, 0.0, right, -0.5),  # moving into lane 1
              ("f", 600.0, -1.875 + 0.5, 4.5, 1.8, 30.0, 0.0, right, -0.5),  # signals and moves, but far from the line
              ("g", 560.0, -9.375 + 0.5, 4.5, 1.8, 30.0, 0.0, left, 0.0),  # signals, near the line, not moving
              ("h", 650.0, near_line, 4.5, 1.8, 30.0, 0.0, 0, -0.5)]  # moves towards the line, no blinker
    lead, foll, lead_a, foll_a, slowest = sort_into_lanes(NET, ego_front, ego_len, others)
    assert not lead[1].present  # physically nobody in lane 1
    assert lead_a[1].id == "e" and lead_a[1].gap == pytest.approx(15.5)
    assert lead_a[2].id == "e" and lead_a[0].id == "g"  # each still counts where it is
    assert all(lead_a[i].id != x for i in range(3) for x in ("f",) if i != 2)


def test_failed_run_folder_is_complete_and_says_why(tmp_path):
    out = tmp_path / "run"
    f = RunFolder(out)
    f.event("decision", 1.0, E_steer=0.7)
    assert (tmp_path / "run.partial").is_dir() and not out.exists()
    f.finish({"simulation": "failed", "error": "boom"})
    assert not (tmp_path / "run.partial").exists()
    assert json.loads((out / "summary.json").read_text())["simulation"] == "failed"
    assert json.loads((out / "events.jsonl").read_text().splitlines()[0])["event"] == "decision"


def test_hard_brakes_caused_count_the_origin_lane_only_while_the_truck_overlaps_it():
    from types import SimpleNamespace

    import pandas as pd

    from sumo_bridge.record import RunRecord
    from sumo_bridge.safety import brakes_caused

    # the truck (2.55 m wide) moves from lane 0 (y -9.375) to lane 1 (y -5.625) from 10 s to 15 s
    t = np.round(np.arange(0.0, 30.0, 0.05), 2)
    y = np.interp(t, [10.0, 15.0], [-9.375, -5.625])
    df = pd.DataFrame({"time": t, "obs_y": y, "origin_follower_id": "o", "origin_follower_accel": 0.0,
                       "origin_follower_gap": 20.0, "origin_follower_speed": 25.0,
                       "target_follower_id": "f", "target_follower_accel": 0.0,
                       "target_follower_gap": 30.0, "target_follower_speed": 25.0})

    def pulse(tag, t0):
        df.loc[(df["time"] >= t0) & (df["time"] < t0 + 0.3), f"{tag}_follower_accel"] = -4.5

    pulse("target", 12.0)  # the target-lane follower brakes as the truck enters its lane: caused
    pulse("origin", 12.5)  # the origin-lane follower while the body still overlaps its lane: caused
    pulse("origin", 17.0)  # the origin-lane follower after the truck has left its lane: its own braking
    pulse("target", 19.0)  # the target-lane follower 4 s after the end: caused
    pulse("target", 25.0)  # ... 10 s after the end: not
    setup = SimpleNamespace(net=NET, sc=SimpleNamespace(ego=SimpleNamespace(lane=0)), geom=SimpleNamespace(width=2.55))
    rec = RunRecord("ego", events=[{"event": "lane_change_end", "time": 15.0}])
    assert brakes_caused(setup, rec, df) == 3.0
    # pulses of one vehicle less than 1 s apart are one episode
    pulse("target", 12.5)
    pulse("target", 13.2)
    assert brakes_caused(setup, rec, df) == 3.0
    pulse("target", 14.6)  # 1.1 s after the last hard step: a new episode
    assert brakes_caused(setup, rec, df) == 4.0
    # a follower more than 3 s behind the truck brakes for reasons of its own
    assert brakes_caused(setup, rec, df.assign(target_follower_gap=80.0, origin_follower_gap=80.0)) == 0.0
    # a truck that never leaves its lane caused none
    assert brakes_caused(setup, rec, df.assign(obs_y=-9.375)) == 0.0


def test_a_run_records_the_surrogate_it_used():
    """versions.json names the surrogate of a run (its ONNX file's hash, seed, kernel, margins); no SUMO needed."""
    import warnings

    from stplan.stability.artefact import default_model_dir
    from sumo_bridge import load_scenario
    from stplan.services import PathSource

    sc = load_scenario(Path(__file__).resolve().parents[2] / "scenarios" / "case1.toml", {"planner.boundary": "surrogate"})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        source = PathSource(sc.planner, 3.75)
    rec = source.artefacts["surrogate"]
    doc = json.loads((default_model_dir() / "model.json").read_text())
    assert source.boundary_name == "surrogate" and rec["path"] == "shipped"
    assert rec["onnx_sha256"] == doc["onnx_sha256"] and rec["seed"] == doc["training"]["config"]["seed"]
    assert 0.0 <= rec["failure_threshold"] <= 1.0 and rec["q"] == doc["conformal"]["q"]
    json.dumps(rec)  # it goes into versions.json as it is


def test_only_the_runner_names_the_ego():
    """The ego's SUMO id is the runner's choice: below it (insertion, observer, controllers, roll-model
    drive, collisions, the record, the set-up) every part takes the id of its truck as an argument."""
    import ast

    bridge = Path(__file__).resolve().parents[2] / "sumo_bridge"
    naming = sorted(p.name for p in bridge.glob("*.py")
                    if any(isinstance(n, ast.Name) and n.id == "EGO_ID" or isinstance(n, ast.alias) and n.name == "EGO_ID"
                           for n in ast.walk(ast.parse(p.read_text()))))
    assert naming == ["demand.py", "loop.py"]  # where it is defined, and the runner that picks it
