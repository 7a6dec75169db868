"""Paired runs from one saved traffic state (real SUMO): the planners of one (flow, seed) in a
batch load the same warm-up state, made once, and meet identical traffic until their trucks
first drive differently, which covers the lane-change decision."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from analysis.batch import run_batch
from analysis.paths import scenario_dir
from analysis.sweep import expand, sweep_from_dict
from sumo_bridge import load_scenario, run_scenario
from sumo_bridge.replay import compare_summaries, replay_run

pytestmark = [pytest.mark.sumo, pytest.mark.timeout(400)]

PLANNERS = ["stplan", "sigmoid", "sumo"]
SWEEP = {
    "name": "paired", "base": "case1.toml", "replicates": 1, "base_seed": 7,
    "axes": {"traffic.flow_veh_h_lane": [1200], "planner.name": PLANNERS},
    "fixed": {"traffic.warmup_s": 20.0, "simulation.duration_s": 40.0, "simulation.after_change_s": 3.0,
              "vehicles[0].offset_m": 200.0, "simulation.lateral_mode": "sublane", "outputs.fcd": True},
}
FCD_COLS = ["vehicle_x", "vehicle_y", "vehicle_speed", "vehicle_lane", "vehicle_acceleration"]


def _summary(run: Path) -> dict:
    return json.loads((run / "summary.json").read_text())


def _events(run: Path) -> list[dict]:
    return [json.loads(line) for line in (run / "events.jsonl").read_text().splitlines()]


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("paired")
    shutil.copy(scenario_dir() / "case1.toml", tmp / "case1.toml")
    sweep = sweep_from_dict(SWEEP, path=tmp / "sweep.toml")
    out = tmp / "batch"
    o = run_batch(sweep, out, workers=2, progress=False)
    assert o.n_ok == len(PLANNERS)
    runs = {spec.overrides["planner.name"]: out / "runs" / spec.run_id for spec in expand(sweep)}
    return tmp, sweep, out, runs


def _fcd(run: Path) -> pd.DataFrame:
    df = pd.read_parquet(run / "fcd.parquet").dropna(subset=["vehicle_id"])
    return df.sort_values(["timestep_time", "vehicle_id"]).reset_index(drop=True)


def _first_difference(a: pd.DataFrame, b: pd.DataFrame, vehicle: str) -> float:
    """First FCD time at which ``vehicle`` is not at the same place at the same speed in both runs."""
    ea = a[a["vehicle_id"] == vehicle].set_index("timestep_time")[FCD_COLS[:3]]
    eb = b[b["vehicle_id"] == vehicle].set_index("timestep_time")[FCD_COLS[:3]]
    times = ea.index.union(eb.index)
    ea, eb = ea.reindex(times), eb.reindex(times)
    differs = ~((ea == eb).all(axis=1))
    return float(times[differs.to_numpy()][0]) if differs.any() else float(times[-1]) + 1.0


def _background(df: pd.DataFrame, before: float) -> pd.DataFrame:
    bg = df[(df["timestep_time"] < before) & df["vehicle_id"].str.startswith("bg")]
    return bg[["timestep_time", "vehicle_id", *FCD_COLS]].reset_index(drop=True)


def test_the_planners_of_one_flow_and_seed_load_one_state_made_once(batch):
    _, _, out, runs = batch
    states = [p for p in (out / "shared" / "states").iterdir() if p.is_dir()]
    assert len(states) == 1  # one (flow, seed): one saved warm-up
    nets = list((out / "shared" / "nets").iterdir())
    assert len(nets) == 1
    made = []
    for planner, run in runs.items():
        s = _summary(run)
        assert s["simulation"] == "ran", s.get("error")
        assert s["warmup_source"] == "state" and s["state_key"] == states[0].name
        assert (run / s["state_file"]).resolve() == (states[0] / "state.xml.gz").resolve()
        assert (run / s["net_file"]).resolve() == nets[0].resolve()
        assert not (run / "states").exists() and not (run / "nets").exists()  # shared, not copied per run
        made += [e["made"] for e in _events(run) if e["event"] == "traffic_state"]
    assert sorted(made) == [False, False, True]  # the warm-up was simulated once
    assert len({_summary(r)["state_sha256"] for r in runs.values()}) == 1


def test_traffic_is_identical_until_the_trucks_drive_differently(batch):
    """The background vehicles' FCD, bitwise.

    All planners: at the truck's insertion (the loaded state plus one step). stplan and
    sigmoid (the same truck type and policy until one of them starts its change): for as
    long as their trucks are at the same place at the same speed, which covers the decision.
    The ``sumo`` planner's truck is another SUMO vehicle type (SUMO's own speed limit and
    lane-change model), which other drivers may react to before the trucks' positions part
    (seen in 3 of the 70 (flow, seed) groups of scenarios/density_sweep.toml, a car 100 m
    behind drifting a few millimetres sideways), so it is compared at the insertion only.
    """
    _, _, _, runs = batch
    fcd = {p: _fcd(r) for p, r in runs.items()}
    summary = {p: _summary(r) for p, r in runs.items()}
    t_state = summary["stplan"]["state_time_s"]
    t_insert = summary["stplan"]["t_depart_s"]
    assert t_insert == pytest.approx(t_state + 0.05)
    first = {p: _background(f, t_insert + 0.01) for p, f in fcd.items()}
    assert len(first["stplan"]) > 20
    for p in ("sigmoid", "sumo"):
        pd.testing.assert_frame_equal(first["stplan"], first[p], check_exact=True)
    # the two planners that share the truck's policy drive the same truck until one of them
    # starts its change: the identical stretch covers the decision
    sa, sb = summary["stplan"], summary["sigmoid"]
    t_diff = _first_difference(fcd["stplan"], fcd["sigmoid"], "ego")
    bg_a, bg_b = _background(fcd["stplan"], t_diff), _background(fcd["sigmoid"], t_diff)
    assert len(bg_a) > 1000
    pd.testing.assert_frame_equal(bg_a, bg_b, check_exact=True)
    t_decision = sa["t_depart_s"] + sa["decision_time_s"]
    assert sa["decision_time_s"] == sb["decision_time_s"] and t_diff > t_decision
    # the truck's own view of its neighbours agrees too, up to the first lane-change start
    t_start = sa["t_depart_s"] + min(sa["lane_change_start_time_s"], sb["lane_change_start_time_s"])
    cols = [c for c in pd.read_parquet(runs["stplan"] / "timeseries.parquet").columns
            if c.startswith(("origin_", "target_")) or c in ("obs_x", "obs_y", "obs_speed", "n_neighbours", "ttc")]
    ts = {p: pd.read_parquet(runs[p] / "timeseries.parquet") for p in ("stplan", "sigmoid")}
    before = {p: t[t["time"] <= t_start][cols].reset_index(drop=True) for p, t in ts.items()}
    assert len(before["stplan"]) > 50 and np.isfinite(before["stplan"]["origin_leader_gap"]).any()
    pd.testing.assert_frame_equal(before["stplan"], before["sigmoid"], check_exact=True)


def test_a_single_run_is_the_same_run_as_in_the_batch(batch, tmp_path):
    tmp, sweep, _, runs = batch
    spec = next(s for s in expand(sweep) if s.overrides["planner.name"] == "stplan")
    single = tmp_path / "single"
    s = run_scenario(load_scenario(spec.scenario, spec.overrides), single)
    assert s["simulation"] == "ran"
    assert (single / "states" / s["state_key"]).is_dir()  # its own copy of the same state
    diffs, _ = compare_summaries(_summary(runs["stplan"]), _summary(single))
    assert diffs == []


def test_a_moved_batch_replays_and_a_resumed_batch_remakes_a_lost_state(batch, tmp_path):
    tmp, sweep, out, runs = batch
    moved = tmp_path / "moved"
    shutil.copytree(out, moved)
    r = replay_run(moved / "runs" / runs["sumo"].name)
    assert r.ok, r.differences
    # a resumed batch whose state was lost: the next run of the group makes it again, the same
    recorded = _summary(moved / "runs" / runs["sigmoid"].name)
    shutil.rmtree(moved / "shared" / "states")
    shutil.rmtree(moved / "runs" / runs["sigmoid"].name)
    o = run_batch(sweep, moved, workers=1, resume=True, progress=False)
    assert o.n_skipped == 2 and o.n_ok == 3
    again = _summary(moved / "runs" / runs["sigmoid"].name)
    assert compare_summaries(recorded, again)[0] == []


def test_the_same_warmup_gives_the_same_state_whatever_ran_before(batch, tmp_path):
    """A state is made in a fresh sumo process: libsumo keeps a draw count of its route-parsing
    random number generator across the simulations of one process, and --save-state.rng saves
    it, so a libsumo warm-up after another simulation saved a different state."""
    from sumo_bridge.network import place_network
    from sumo_bridge.traffic_state import ensure_state

    _, sweep, _, runs = batch
    spec = next(s for s in expand(sweep) if s.overrides["planner.name"] == "sigmoid")
    sc = load_scenario(spec.scenario, spec.overrides)
    # some other simulations in this process first (libsumo), with background traffic
    for i, flow in enumerate((300, 900)):
        other = load_scenario(spec.scenario, {**spec.overrides, "traffic.flow_veh_h_lane": flow, "simulation.duration_s": 2.0})
        assert run_scenario(other, tmp_path / f"other{i}")["simulation"] == "ran"
    state = ensure_state(sc, place_network(sc.road, tmp_path / "root"), tmp_path / "root")
    assert state.made and state.sha256 == _summary(runs["sigmoid"])["state_sha256"]
