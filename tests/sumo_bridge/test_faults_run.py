"""Fault injection for `stplan simulate` (issue 10; the table is docs/faults.md).

Each test provokes one fault the issue lists and asserts the exit code, the one-line message
and that nothing that existed before was lost. Runs are real, short SUMO runs (no background
traffic, 5 s, fast lateral mode); a full or read-only disk is a real tmpfs when the tests run
as root (else the file system's error is injected at the write call).
"""
from __future__ import annotations

import errno
import json
import os
import shutil
from pathlib import Path

import pytest

from stplan.cli import main
from stplan.errors import SimulationError

pytestmark = [pytest.mark.sumo, pytest.mark.timeout(240)]

ROOT = Path(__file__).resolve().parents[2]
CASE1 = ROOT / "scenarios" / "case1.toml"
SHORT = ["--set", "traffic.flow_veh_h_lane=0", "--set", "simulation.duration_s=5", "--lateral-mode", "fast", "--no-progress"]


@pytest.fixture(scope="module")
def good_run(tmp_path_factory) -> Path:
    """A finished, successful run folder (copied by the tests that need one)."""
    out = tmp_path_factory.mktemp("good") / "run"
    assert main(["simulate", str(CASE1), "--out", str(out), *SHORT]) == 0
    return out


def _copy_run(good_run: Path, where: Path) -> Path:
    dst = where / "run"
    shutil.copytree(good_run, dst)
    return dst


def test_out_with_other_files_is_refused_and_kept(file_tree, one_error, tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("my notes")
    before = file_tree(out)
    assert main(["simulate", str(CASE1), "--out", str(out), *SHORT]) == 2
    msg = one_error()
    assert "is not empty and is not the output of an stplan command" in msg and str(out) in msg
    assert file_tree(out) == before


def test_out_holding_the_scenario_is_refused(file_tree, one_error, tmp_path, capsys):
    scen = tmp_path / "study" / "case1.toml"
    scen.parent.mkdir()
    shutil.copy(CASE1, scen)
    before = file_tree(scen.parent)
    assert main(["simulate", str(scen), "--out", str(scen.parent), *SHORT]) == 2
    assert "holds an input of this command" in one_error()
    assert file_tree(scen.parent) == before


@pytest.mark.parametrize("out", [".", ".."])
def test_out_dot_and_dotdot_are_refused(file_tree, one_error, tmp_path, monkeypatch, capsys, out):
    work = tmp_path / "work"
    work.mkdir()
    (work / "data.csv").write_text("1,2\n")
    (tmp_path / "sibling.txt").write_text("keep me")
    before = file_tree(tmp_path)
    monkeypatch.chdir(work)
    assert main(["simulate", str(CASE1), "--out", out, *SHORT]) == 2
    msg = one_error()
    assert "working directory" in msg
    assert file_tree(tmp_path) == before


def test_out_below_a_file_is_one_line(one_error, tmp_path, capsys):
    (tmp_path / "afile").write_text("x")
    assert main(["simulate", str(CASE1), "--out", str(tmp_path / "afile" / "sub"), *SHORT]) == 2
    assert "afile is a file, not a folder" in one_error()
    assert (tmp_path / "afile").read_text() == "x"


def test_out_in_a_pseudo_file_system_is_one_line(one_error, capsys):
    assert main(["simulate", str(CASE1), "--out", "/proc/stplan-run", *SHORT]) == 2
    assert "/proc is a proc pseudo file system" in one_error()


def test_binary_scenario_is_one_line(one_error, tmp_path, capsys):
    bad = tmp_path / "bin.toml"
    bad.write_bytes(b"\xff\xfe\x00\x01binary")
    assert main(["simulate", str(bad), "--out", str(tmp_path / "o"), *SHORT]) == 2
    assert "is not a UTF-8 text file" in one_error()
    assert not (tmp_path / "o").exists()


def test_rerun_refuses_without_overwrite_and_replaces_with_it(file_tree, one_error, good_run, tmp_path, capsys):
    run = _copy_run(good_run, tmp_path)
    before = file_tree(run)
    assert main(["simulate", str(CASE1), "--out", str(run), *SHORT]) == 2
    assert "pass --overwrite to replace it" in one_error()
    assert file_tree(run) == before
    assert main(["simulate", str(CASE1), "--out", str(run), "--overwrite", *SHORT]) == 0
    assert json.loads((run / "summary.json").read_text())["simulation"] == "ran"
    assert not (tmp_path / "run.partial").exists() and not list(tmp_path.glob(".run.old-*"))


def test_gui_without_display_keeps_the_good_run(file_tree, one_error, good_run, tmp_path, capsys, monkeypatch):
    run = _copy_run(good_run, tmp_path)
    before = file_tree(run)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["simulate", str(CASE1), "--out", str(run), "--overwrite", "--gui", *SHORT]) == 2
    assert "--gui needs a display" in one_error()
    assert file_tree(run) == before and not (tmp_path / "run.partial").exists()


def test_corrupt_artefact_named_in_the_scenario_is_a_preflight_error(file_tree, one_error, good_run, tmp_path, capsys):
    model = tmp_path / "model"
    shutil.copytree(ROOT / "stplan" / "data" / "surrogate", model, ignore=shutil.ignore_patterns("ltr_dataset*"))
    (model / "model.onnx").write_bytes((model / "model.onnx").read_bytes()[:-100])  # truncated network (the file the planner runs)
    run = _copy_run(good_run, tmp_path)
    before = file_tree(run)
    assert main(["simulate", str(CASE1), "--out", str(run), "--overwrite", "--set", f"planner.surrogate={model}", *SHORT]) == 2
    msg = one_error()
    assert "model.onnx" in msg and "corrupted" in msg
    assert file_tree(run) == before and not (tmp_path / "run.partial").exists()


def test_failed_rerun_never_replaces_a_good_run(file_tree, one_error, good_run, tmp_path, capsys, monkeypatch):
    run = _copy_run(good_run, tmp_path)
    before = file_tree(run)

    def netconvert_fails(*args, **kwargs):  # a failure inside the run, after its pre-flight
        raise SimulationError("netconvert failed: injected fault (test)")

    monkeypatch.setattr("sumo_bridge.setup.place_network", netconvert_fails)
    assert main(["simulate", str(CASE1), "--out", str(run), "--overwrite", *SHORT]) == 1
    msg = one_error()
    assert "injected fault" in msg and "run.failed" in msg and "is unchanged" in msg
    assert file_tree(run) == before
    failed = json.loads((tmp_path / "run.failed" / "summary.json").read_text())
    assert failed["simulation"] == "failed" and failed["run_dir"] == str(tmp_path / "run.failed")


def test_full_disk_leaves_no_partial_and_keeps_the_earlier_run(file_tree, one_error, small_fs, good_run, tmp_path, capsys, monkeypatch):
    fs = small_fs(512)
    if fs is not None:  # a real tmpfs: fill it so that the probe passes and the run's outputs do not fit
        assert main(["simulate", str(CASE1), "--out", str(fs / "run"), *SHORT]) == 0
        capsys.readouterr()
        st = os.statvfs(fs)
        with open(fs / "filler", "wb") as fh:
            fh.write(b"\0" * max(st.f_bavail * st.f_frsize - 24 * 1024, 0))
        run = fs / "run"
    else:  # not root: the file system's error at the call that writes the time series
        run = _copy_run(good_run, tmp_path)

        def full(self, name, df):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(self.dir / name))

        monkeypatch.setattr("sumo_bridge.runfolder.RunFolder.write_table", full)
    before = file_tree(run)
    assert main(["simulate", str(CASE1), "--out", str(run), "--overwrite", *SHORT]) == 2
    msg = one_error()
    assert "cannot write the run folder" in msg and "No space left on device" in msg and str(run) in msg
    assert file_tree(run) == before
    assert not run.with_name("run.partial").exists() and not run.with_name("run.failed").exists()


def test_read_only_file_system_is_one_line(one_error, read_only_dir, capsys):
    fs = read_only_dir
    assert main(["simulate", str(CASE1), "--out", str(fs / "run"), *SHORT]) == 2
    msg = one_error()
    assert "read-only file system" in msg.lower() and str(fs / "run") in msg
    assert not (fs / "run").exists()


def _surrogate_of_another_roll_model(tmp_path: Path) -> Path:
    model = tmp_path / "other_model"
    shutil.copytree(ROOT / "stplan" / "data" / "surrogate", model, ignore=shutil.ignore_patterns("ltr_dataset*"))
    doc = json.loads((model / "model.json").read_text())
    doc["roll_model_hash"] = "0" * 16  # trained on another version of the roll model
    (model / "model.json").write_text(json.dumps(doc))
    return model


def test_roll_model_mismatch_fallback_is_a_warning_and_recorded(tmp_path, capsys):
    model = _surrogate_of_another_roll_model(tmp_path)
    out = tmp_path / "run"
    assert main(["simulate", str(CASE1), "--out", str(out), "--set", f"planner.surrogate={model}", *SHORT]) == 0
    err = capsys.readouterr().err
    warns = [ln for ln in err.splitlines() if ln.startswith("warning:")]
    assert len(warns) == 1 and "surrogate not used" in warns[0] and "roll model" in warns[0]
    s = json.loads((out / "summary.json").read_text())
    assert s["boundary"] == "physics" and any("surrogate not used" in w for w in s["warnings"])


def test_out_of_range_physics_fallback_is_a_warning_and_the_boundary_used(tmp_path, capsys):
    # mu 0.05 lies below the surrogate's training range: the physics boundary judges the candidates
    lead = '{id = "lead", type = "truck", lane = 0, offset_m = 120.0, speed_kmh = 70.0}'
    out = tmp_path / "run"
    assert main(["simulate", str(CASE1), "--out", str(out), "--set", "ego.mu=0.05", "--set", f"vehicles=[{lead}]",
                 "--set", "traffic.flow_veh_h_lane=0", "--set", "simulation.duration_s=12", "--lateral-mode", "fast",
                 "--no-progress"]) == 0
    err = capsys.readouterr().err
    s = json.loads((out / "summary.json").read_text())
    assert s["plan_calls"] >= 1, "the scenario must make at least one plan"
    assert s["boundary"] == "physics" and s["boundary_fallback_candidates"] > 0
    warns = [ln for ln in err.splitlines() if ln.startswith("warning:")]
    assert any("mu 0.05" in w and "judged by the physics boundary" in w for w in warns), err
    assert all("m/s" not in w for w in warns)  # command-line units, not SI
    assert any("judged by the physics boundary" in w for w in s["warnings"])


def test_progress_bar_counts_to_the_real_end():
    from sumo_bridge import load_scenario
    from sumo_bridge.loop import ROAD_END_MARGIN
    from sumo_bridge.progress import RunProgress, expected_end_s

    sc = load_scenario(CASE1, {"simulation.duration_s": 36000.0, "traffic.flow_veh_h_lane": 0.0})
    v = sc.ego.speed_mps
    x0 = sc.ego.depart_pos_m
    road_end = (sc.road.length_m - ROAD_END_MARGIN - x0) / v
    assert expected_end_s(sc, 0.0, x0, v, None, ROAD_END_MARGIN) == pytest.approx(road_end)  # not 36000 s
    assert expected_end_s(sc, 20.0, x0 + 20 * v, v, 18.0, ROAD_END_MARGIN) == pytest.approx(18.0 + sc.simulation.after_change_s)

    class Recorded:  # what the loop records while it runs (rows, events, departure time)
        t_depart = 60.0
        rows = [{"time": 70.0, "front_x": x0 + 10 * v, "speed": v}]
        events = []

    prog = RunProgress(Recorded(), sc, ROAD_END_MARGIN)
    with prog:
        prog._update()
        assert prog.bar.total == pytest.approx(road_end, abs=0.1) and prog.bar.n == pytest.approx(10.0)


# ---------------------------------------------------------------- issue 23: refused at load, nothing written

_CUSTOM = ["--set", "road.alignment=\"custom\"", "--set", "road.length_m=2000.0"]


def _segments(tmp_path: Path, *segments: str) -> Path:
    """case1 on a custom alignment of ``segments`` (TOML tables), as a scenario file."""
    text = CASE1.read_text(encoding="utf-8").replace("[road]", "[road]\nalignment = \"custom\"", 1)
    path = tmp_path / "custom.toml"
    path.write_text(text + "".join(f"\n[[road.segments]]\n{s}\n" for s in segments), encoding="utf-8")
    return path


@pytest.mark.parametrize("sets, expected", [
    (["vehicles[0].speed_kmh=121.0"], "vehicles[0].speed_kmh = 121 exceeds road.speed_limit_kmh (120 km/h)"),
    (["vehicles[0].change_at_s=3.0"], "vehicles[0].change_at_s is given without vehicles[0].change_to_kmh"),
    (["vehicles[0].change_to_kmh=30.0"], "vehicles[0].change_to_kmh is given without vehicles[0].change_at_s"),
    (["vehicles[0].change_at_s=3.0", "vehicles[0].change_to_kmh=130.0"], "vehicles[0].change_to_kmh = 130 exceeds"),
    (["ego.payload_cg_m=1.0"], "ego.payload_cg_m = 1.0 is out of range (1.25, 2.6] (or 0: the default rule)"),
    (["road.lanes=3.0"], "road.lanes must be an integer, got 3.0"),
])
def test_scenario_faults_found_after_the_run_are_refused_at_load(one_error, tmp_path, capsys, sets, expected):
    out = tmp_path / "run"
    argv = ["simulate", str(CASE1), "--out", str(out), *SHORT]
    for s in sets:
        argv += ["--set", s]
    assert main(argv) == 2
    assert expected in one_error()
    assert not list(tmp_path.iterdir())  # no run folder, no .partial, no .failed


def test_scripted_speed_at_the_limit_is_accepted_and_the_schema_says_so():
    from sumo_bridge import load_scenario
    from sumo_bridge.scenario import scripted_max_kmh

    sc = load_scenario(CASE1, {"vehicles[0].speed_kmh": 120.0, "vehicles[0].lane": 1})
    assert sc.vehicles[0].speed_kmh == 120.0 == scripted_max_kmh("car", sc.road.speed_limit_kmh)[0]
    assert scripted_max_kmh("truck", 250.0)[0] == 144.0  # the scripted truck type's maxSpeed (40 m/s)


def test_an_alignment_that_runs_into_itself_is_refused_at_load(one_error, tmp_path, capsys):
    scen = _segments(tmp_path, 'kind = "straight"\nlength_m = 300.0',
                     'kind = "arc"\nlength_m = 300.0\nradius_m = 60.0\ndirection = "left"')
    out = tmp_path / "run"
    assert main(["simulate", str(scen), "--out", str(out), *SHORT]) == 2
    msg = one_error()
    assert "road.segments: the carriageway (11.25 m wide) runs into itself" in msg and "286 deg" in msg
    assert not out.exists() and not Path(f"{out}.partial").exists()


@pytest.mark.parametrize("radius", [1000.0, 600.0, 300.0])
def test_a_straight_straight_into_an_arc_is_accepted_at_load(tmp_path, capsys, radius):
    """A curvature jump is allowed (docs/scenario.md) and netconvert builds it: its lanes lie within 0.14 mm of the
    alignment's offset lines. The check refused it: the read-back's smoothing spline rounds the jump past 20 m."""
    scen = _segments(tmp_path, 'kind = "straight"\nlength_m = 300.0',
                     f'kind = "arc"\nlength_m = 300.0\nradius_m = {radius}\ndirection = "left"')
    assert main(["scenario", str(scen)]) == 0, capsys.readouterr().err


def test_an_alignment_netconvert_cannot_build_is_refused_before_any_folder(one_error, tmp_path, capsys):
    # a road that begins in an arc: netconvert cuts the lanes at the entry node, lane 0 (inside) 5 cm into the road
    scen = _segments(tmp_path, 'kind = "arc"\nlength_m = 300.0\nradius_m = 300.0\ndirection = "left"')
    out = tmp_path / "run"
    assert main(["simulate", str(scen), "--out", str(out), *SHORT]) == 2
    msg = one_error()
    assert msg.startswith("error: road: netconvert cannot build this alignment as asked: lane 0"), msg
    assert "does not span the alignment: it runs from station 0.051 to 2500.000 m of 2500.000 m" in msg, msg
    assert ".net.xml" not in msg  # the cache's file means nothing to the user
    assert not out.exists() and not Path(f"{out}.partial").exists() and not Path(f"{out}.failed").exists()
    assert main(["scenario", str(scen)]) == 2  # checking the file finds it too
    assert one_error().startswith("error: road: netconvert cannot build this alignment as asked")


# ---------------------------------------------------------------- issue 22: automated trucks in the flow

@pytest.mark.parametrize("value, expected", [
    ("traffic.automated_truck_share=1.5", "traffic.automated_truck_share = 1.5 is out of range [0, 1]"),
    ("traffic.automated_truck_share=-0.1", "traffic.automated_truck_share = -0.1 is out of range [0, 1]"),
    ("traffic.automated_payload_t=[10, 50]", "traffic.automated_payload_t = [10, 50] is out of range: low and high "
                                             "must each lie in [0, 40]"),
    ("traffic.automated_payload_t=[-1, 10]", "traffic.automated_payload_t = [-1, 10] is out of range"),
    ("traffic.automated_payload_t=[30, 10]", "traffic.automated_payload_t = [30, 10] is reversed: low must not exceed high"),
    ("traffic.automated_payload_t=[10]", "traffic.automated_payload_t = [10] must be two numbers [low, high]"),
    ("traffic.automated_payload_t=20", "traffic.automated_payload_t must be an array of two numbers [low, high]"),
])
def test_automated_truck_keys_out_of_range_are_refused_at_load(one_error, tmp_path, value, expected):
    out = tmp_path / "run"
    assert main(["simulate", str(CASE1), "--out", str(out), *SHORT, "--set", value]) == 2
    assert expected in one_error()
    assert not list(tmp_path.iterdir())  # no run folder, no .partial, no .failed


@pytest.mark.parametrize("value, why", [("traffic.truck_share=0", "traffic.truck_share = 0"),
                                        ("traffic.flow_veh_h_lane=0", "traffic.flow_veh_h_lane = 0")])
def test_an_automated_share_without_trucks_in_the_flow_is_refused_at_load(one_error, tmp_path, value, why):
    out = tmp_path / "run"
    argv = ["simulate", str(CASE1), "--out", str(out), "--no-progress", "--set", "traffic.automated_truck_share=0.25"]
    assert main([*argv, "--set", value]) == 2
    msg = one_error()
    assert f"traffic.automated_truck_share = 0.25 needs trucks in the flow, but there are none ({why})" in msg, msg
    assert not list(tmp_path.iterdir())


def test_an_automated_share_with_the_sumo_planner_is_refused_until_its_fleet_is_built(one_error, tmp_path):
    """A share above 0 is never silently ignored: SUMO-driven automated trucks (the comparison, issue 22) do not
    exist yet, so the sumo planner with a share is refused by every command that loads the scenario, a batch
    before its first run included."""
    expected = ('traffic.automated_truck_share = 0.1 with planner.name = "sumo": SUMO-driven automated trucks '
                "(the comparison) are not implemented yet (docs/fleet.md); use a policy planner")
    share = ["--set", "traffic.automated_truck_share=0.1", "--set", "planner.name=sumo"]
    out = tmp_path / "run"
    assert main(["simulate", str(CASE1), "--out", str(out), "--no-progress", *share]) == 2
    assert expected in one_error()
    assert main(["scenario", str(CASE1), *share]) == 2
    assert expected in one_error()
    shutil.copy(CASE1, tmp_path / "base.toml")
    sweep = tmp_path / "sweep.toml"
    sweep.write_text('name = "fleet"\nbase = "base.toml"\n[axes]\n"traffic.automated_truck_share" = [0.0, 0.1]\n'
                     '[fixed]\n"simulation.duration_s" = 5\n"planner.name" = "sumo"\n')
    assert main(["batch", str(sweep), "--out", str(tmp_path / "batch"), "--workers", "1", "--no-progress"]) == 2
    assert expected in one_error()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["base.toml", "sweep.toml"]  # nothing ran, nothing written


# ---------------------------------------------------------------- issue 23: outcomes first

@pytest.mark.parametrize("outcome", ["rollover", "collision", "success"])
def test_simulate_line_leads_with_the_outcome_and_exits_0_for_every_result(tmp_path, capsys, monkeypatch, outcome):
    import sumo_bridge

    out = tmp_path / "run"

    def ran(sc, out_dir, **kwargs):  # a simulation that ran; what happened to the truck is its result
        return {"simulation": "ran", "outcome": outcome, "planner": sc.planner.name, "run_dir": str(out_dir), "ltr_max": 1.0}

    monkeypatch.setattr(sumo_bridge, "run_scenario", ran)
    assert main(["simulate", str(CASE1), "--out", str(out), *SHORT]) == 0
    line = capsys.readouterr().err.strip()
    assert line.startswith(f"{out}: outcome={outcome} (simulation ran) planner=stplan"), line
    assert "status=" not in line and " ok " not in line


# ---------------------------------------------------------------- issue 23: output safety

def test_symlinked_out_is_written_through_the_link_and_never_loses_a_run(good_run, tmp_path, capsys):
    target = tmp_path / "store" / "run"
    target.parent.mkdir()
    target.mkdir()
    link = tmp_path / "LINK"
    link.symlink_to(target, target_is_directory=True)
    assert main(["simulate", str(CASE1), "--out", str(link), *SHORT]) == 0  # was: exit 2 after the run, the run lost
    assert link.is_symlink() and (target / "summary.json").is_file()
    first = (target / "summary.json").read_bytes()
    # a rerun with --overwrite replaces the target's run; the link stays a link, nothing hidden is left
    assert main(["simulate", str(CASE1), "--out", str(link), "--overwrite", *SHORT]) == 0
    assert link.is_symlink() and link.resolve() == target.resolve()
    assert json.loads((target / "summary.json").read_bytes())["simulation"] == "ran" and first
    assert sorted(p.name for p in tmp_path.iterdir()) == ["LINK", "store"]
    assert sorted(p.name for p in target.parent.iterdir()) == ["run"]


def test_a_link_to_nothing_is_refused_before_the_run(one_error, tmp_path, capsys):
    link = tmp_path / "LINK"
    link.symlink_to(tmp_path / "gone", target_is_directory=True)
    assert main(["simulate", str(CASE1), "--out", str(link), *SHORT]) == 2
    assert "is a symbolic link to" in one_error() and not (tmp_path / "gone").exists()


def test_a_folder_that_appears_during_the_run_never_costs_the_run(tmp_path):
    from stplan.errors import EnvironmentFault
    from sumo_bridge.runfolder import RunFolder

    out = tmp_path / "run"
    folder = RunFolder(out)
    folder.event("start", 0.0)
    out.mkdir()
    (out / "theirs.txt").write_text("someone else's")
    with pytest.raises(EnvironmentFault, match="the new run is kept in") as info:
        folder.finish({"simulation": "ran", "outcome": "success"})
    folder.discard()  # what run_scenario does after the error
    kept = Path(str(info.value).rsplit("kept in ", 1)[1])
    assert json.loads((kept / "summary.json").read_text())["outcome"] == "success"  # was: named a .partial, then deleted
    assert (out / "theirs.txt").read_text() == "someone else's"


# ---------------------------------------------------------------- issue 23: SUMO outputs

def test_tripinfo_columns_are_numbers_with_sumos_sentinels_missing(good_run):
    import pandas as pd

    from sumo_bridge.outputs import numeric_tripinfo

    trip = pd.read_parquet(good_run / "tripinfo.parquet")
    times = ["depart", "arrival", "duration", "timeLoss", "waitingTime", "departDelay", "stopTime"]
    for name in times:  # were strings ("0.00", "-1.00")
        assert pd.api.types.is_float_dtype(trip[f"tripinfo_{name}"]), (name, trip[f"tripinfo_{name}"].dtype)
    ego = trip.set_index("tripinfo_id").loc["ego"]
    assert ego["tripinfo_duration"] > 0 and ego["tripinfo_depart"] >= 0
    # a 5 s run: nobody arrived; SUMO's -1 is a missing value, not a time or a position
    assert trip["tripinfo_arrival"].isna().all() and trip["tripinfo_arrivalSpeed"].isna().all()
    assert trip["tripinfo_arrivalLane"].isna().all() and trip["tripinfo_id"].tolist()[0] == "ego"
    # SUMO's own text table, as it writes it: an arrived vehicle keeps its values
    raw = pd.DataFrame({"tripinfo_id": ["1", "b"], "tripinfo_arrival": ["12.50", "-1.00"], "tripinfo_arrivalPos": [300.0, -1.0],
                        "tripinfo_arrivalLane": ["hw_0", ""], "tripinfo_timeLoss": ["0.40", "1.10"], "tripinfo_vType": ["car", "car"]})
    out = numeric_tripinfo(raw)
    assert out["tripinfo_arrival"].tolist()[0] == 12.5 and pd.isna(out["tripinfo_arrival"].tolist()[1])
    assert out["tripinfo_arrivalPos"].tolist()[0] == 300.0 and pd.isna(out["tripinfo_arrivalPos"].tolist()[1])
    assert out["tripinfo_arrivalLane"].tolist() == ["hw_0", None] and out["tripinfo_id"].tolist() == ["1", "b"]
    assert out["tripinfo_timeLoss"].tolist() == [0.4, 1.1] and out["tripinfo_vType"].tolist() == ["car", "car"]


# ---------------------------------------------------------------- issue 23: the sumo planner's changes

def _trace(*legs, dt=0.1, speed=25.0):
    """A lateral trace through lane-centre offsets ``legs`` [(y, seconds held or moving)], 3 lanes 3.75 m wide."""
    import numpy as np

    ts, ys = [0.0], [legs[0][0]]
    for y, secs in legs[1:]:
        n = max(1, int(round(secs / dt)))
        ys += list(np.linspace(ys[-1], y, n + 1)[1:])
        ts += [ts[-1] + dt * (i + 1) for i in range(n)]
    return ts, [speed * t for t in ts], ys


CENTRES = (-9.375, -5.625, -1.875)  # lanes 0, 1, 2 (y to the left)


def test_sumo_change_detection_keeps_changes_apart_and_reports_the_requested_one():
    from sumo_bridge.sumo_changes import detect_changes

    # asked for a right change from lane 1: SUMO went 1 -> 2 -> 1 -> 0 (the run of the issue, "one right change of 35 s")
    c0, c1, c2 = CENTRES
    t, x, y = _trace((c1, 0), (c1, 5), (c2, 4), (c2, 10), (c1, 4), (c1, 8), (c0, 4), (c0, 5))
    changes, requested = detect_changes(t, x, y, CENTRES, origin=1, target=0)
    assert [(c.from_lane, c.to_lane) for c in changes] == [(1, 2), (2, 1), (1, 0)]
    assert requested is changes[-1] and requested.direction == "right"
    assert 3.5 < requested.t_end - requested.t_start < 4.5  # its own duration, not 1 -> 0 from the first departure
    # two changes with no pause between them (through the middle lane's centre) are two changes, not one
    t, x, y = _trace((c0, 0), (c0, 2), (c1, 4), (c2, 4), (c2, 3))
    changes, requested = detect_changes(t, x, y, CENTRES, origin=0, target=1)
    assert [(c.from_lane, c.to_lane) for c in changes] == [(0, 1), (1, 2)] and requested is changes[0]
    # a start towards the target given up (back in the origin lane), then made
    t, x, y = _trace((c0, 0), (c0, 2), (c0 + 1.0, 1), (c0, 1), (c0, 3), (c1, 4), (c1, 2))
    changes, requested = detect_changes(t, x, y, CENTRES, origin=0, target=1)
    assert [(c.from_lane, c.to_lane, c.returned) for c in changes] == [(0, 0, True), (0, 1, False)] and requested is changes[1]
    # only to the wrong side: no requested change
    t, x, y = _trace((c1, 0), (c1, 2), (c2, 4), (c2, 3))
    changes, requested = detect_changes(t, x, y, CENTRES, origin=1, target=0)
    assert [(c.from_lane, c.to_lane) for c in changes] == [(1, 2)] and requested is None


def test_sumo_tracker_events_and_lane_change_modes():
    from sumo_bridge.sumo_changes import SUMO_DEFAULT_LC_MODE, SumoChangeTracker, closed_lanes, lane_change_mode

    assert lane_change_mode(False) == SUMO_DEFAULT_LC_MODE  # SUMO's own model chooses when (the side: closed lanes)
    assert lane_change_mode(True) == 0  # only one change
    # the lanes on the other side of the origin are closed to the truck; those beyond the target stay open
    assert closed_lanes(3, 1, 0) == (2,) and closed_lanes(3, 1, 2) == (0,) and closed_lanes(4, 2, 3) == (0, 1)
    assert closed_lanes(3, 0, 1) == () and closed_lanes(3, 2, 1) == () and closed_lanes(4, 1, 0) == (2, 3)
    for bad in ((3, 1, 1), (3, 0, 2), (3, 3, 2)):
        with pytest.raises(ValueError):
            closed_lanes(*bad)
    c0, c1, c2 = CENTRES
    tr = SumoChangeTracker(CENTRES, origin=0, target=1)
    t, x, y = _trace((c0, 0), (c0, 1), (c1, 4), (c1, 1), (c2, 4), (c2, 1))
    steps = [tr.update(*p) for p in zip(t, x, y)]
    assert steps[0].lc_mode == lane_change_mode(False)
    assert sum(s.start for s in steps) == 1 and sum(s.end for s in steps) == 1 and not any(s.abort for s in steps)
    end = next(i for i, s in enumerate(steps) if s.end)
    assert steps[end].lc_mode == 0 and all(s.lc_mode is None for s in steps[end + 1:])
    assert [s.finished.to_lane for s in steps if s.finished] == [1, 2]  # a second change is seen, never merged


SIDE = {"id": "side", "type": "truck", "lane": 0, "offset_m": 200.0, "speed_kmh": 80.0}
SLOW = {"id": "lead", "type": "truck", "lane": 1, "offset_m": 250.0, "speed_kmh": 70.0}


def _events(run: Path, kind: str) -> list[dict]:
    return [e for e in map(json.loads, (run / "events.jsonl").read_text().splitlines()) if e["event"] == kind]


def _quiet_sumo(**overrides):
    """Case 1 with the sumo planner, no background traffic (deterministic, short)."""
    from sumo_bridge import load_scenario

    return load_scenario(CASE1, {"traffic.flow_veh_h_lane": 0.0, "planner.name": "sumo", "simulation.after_change_s": 6.0,
                                 "simulation.duration_s": 60.0, **overrides})


def _asked_right_from_the_middle(tmp_path, mode: str, name: str):
    """The sumo planner asked for a right change from lane 1 behind a 70 km/h truck, an 80 km/h truck
    ahead in lane 0 and the left lane free: SUMO's own model finds the left lane the attractive one."""
    import pandas as pd

    from sumo_bridge import run_scenario

    sc = _quiet_sumo(**{"ego.lane": 1, "ego.change_direction": "right", "simulation.lateral_mode": mode,
                        "vehicles": [SLOW, SIDE]})
    s = run_scenario(sc, tmp_path / name)
    return s, _events(tmp_path / name, "sumo_lane_change"), pd.read_parquet(tmp_path / name / "timeseries.parquet")


@pytest.mark.parametrize("mode", ["sublane", "fast"])
def test_sumo_planner_asked_right_never_enters_the_attractive_left_lane_and_changes_once(tmp_path, mode, monkeypatch):
    """Lane permissions hold SUMO to the requested side; SUMO's own lane-change model still chooses when."""
    s, changes, ts = _asked_right_from_the_middle(tmp_path, mode, "asked")
    assert s["outcome"] == "success" and s["lane_change_executed"], s
    assert [(c["from_lane"], c["to_lane"]) for c in changes] == [(1, 0)], changes  # exactly one change, to the right
    # never in the left lane, not even partly: the body's left side stays right of the lane 1 / lane 2 line
    assert (ts["lane"] != 2).all() and (ts["obs_y"] + 1.3 <= -3.75 + 0.01).all()
    assert set(ts["lane"].unique()) == {0, 1} and (ts["lane"].iloc[-20:] == 0).all()
    closed = _events(tmp_path / "asked", "sumo_lanes_closed")
    assert [(e["lanes"], e["vclass"]) for e in closed] == [([2], "custom1")]
    # the same run with every lane left open to the truck: SUMO's model takes it left first (the attraction is real)
    import sumo_bridge.controller as controller

    monkeypatch.setattr(controller, "closed_lanes", lambda lanes, origin, target: ())
    _, changes, ts = _asked_right_from_the_middle(tmp_path, mode, "open")
    assert changes and (changes[0]["from_lane"], changes[0]["to_lane"]) == (1, 2) and (ts["lane"] == 2).any()


@pytest.mark.parametrize("mode", ["sublane", "fast"])
def test_sumo_planner_asked_left_from_lane_0_stops_in_the_target_lane_where_the_next_is_free(tmp_path, mode, monkeypatch):
    """Lanes beyond the target stay open (closing them changed SUMO's own choice of the change), and
    lane-change mode 0 once the truck is in the target lane keeps it there: one change, not 0 -> 1 -> 2."""
    import pandas as pd

    import sumo_bridge.sumo_changes as sumo_changes
    from sumo_bridge import run_scenario

    slow_in_1 = {"id": "slow1", "type": "truck", "lane": 1, "offset_m": 320.0, "speed_kmh": 75.0}

    def run(name):
        sc = _quiet_sumo(**{"simulation.lateral_mode": mode, "vehicles": [{**SLOW, "lane": 0}, slow_in_1],
                            "simulation.after_change_s": 30.0, "simulation.duration_s": 90.0})
        s = run_scenario(sc, tmp_path / name)
        return s, _events(tmp_path / name, "sumo_lane_change"), pd.read_parquet(tmp_path / name / "timeseries.parquet")

    s, changes, ts = run("asked")
    assert s["outcome"] == "success" and [(c["from_lane"], c["to_lane"]) for c in changes] == [(0, 1)], changes
    assert (ts["lane"] != 2).all() and (ts["lane"].iloc[-20:] == 1).all()
    assert _events(tmp_path / "asked", "sumo_lanes_closed")[0]["lanes"] == []  # nothing on the other side of lane 0
    # SUMO's own model left in its default mode after the change goes on into the free lane 2
    monkeypatch.setattr(sumo_changes, "lane_change_mode", lambda done: sumo_changes.SUMO_DEFAULT_LC_MODE)
    _, changes, _ = run("free")
    assert [(c["from_lane"], c["to_lane"]) for c in changes][:2] == [(0, 1), (1, 2)], changes


def test_sumo_planner_lane_permissions_change_nothing_but_the_class(tmp_path):
    """The truck's type parameters are the same after the class change; the closed lane is closed to it alone."""
    from sumo_bridge.controller import keep_to_the_requested_side
    from sumo_bridge.demand import EGO_ID
    from sumo_bridge.insertion import insert_vehicles
    from sumo_bridge.loop import warm_up
    from sumo_bridge.record import CollisionWatch, RunRecord
    from sumo_bridge.runfolder import RunFolder
    from sumo_bridge.session import SumoSession
    from sumo_bridge.setup import prepare_run
    from sumo_bridge.truckspec import TruckSpec

    getters = ("getMaxSpeed", "getSpeedFactor", "getSpeedDeviation", "getAccel", "getDecel", "getEmergencyDecel",
               "getApparentDecel", "getTau", "getImperfection", "getMinGap", "getLength", "getWidth", "getHeight",
               "getMaxSpeedLat", "getLateralAlignment", "getMinGapLat", "getActionStepLength", "getEmissionClass",
               "getShapeClass", "getMass", "getAllowedSpeed", "getLaneChangeMode", "getSpeedMode")
    lc = ("lcStrategic", "lcCooperative", "lcSpeedGain", "lcKeepRight", "lcSublane", "lcAssertive", "lcSigma",
          "lcAccelLat", "lcSpeedGainRight", "lcLookaheadLeft")
    sc = _quiet_sumo(**{"ego.lane": 1, "ego.change_direction": "right", "vehicles": [SLOW]})
    folder = RunFolder(tmp_path / "perm")
    rec = RunRecord(EGO_ID)
    setup = prepare_run(sc, folder.dir, rec)
    with SumoSession(list(setup.sumo_args), log=setup.log) as api:
        warm_up(api, setup, rec, CollisionWatch(EGO_ID))
        assert insert_vehicles(api, setup, rec, CollisionWatch(EGO_ID), EGO_ID), rec.invalid
        v = api.vehicle

        def params():
            return ({g: getattr(v, g)(EGO_ID) for g in getters},
                    {k: v.getParameter(EGO_ID, f"laneChangeModel.{k}") for k in lc})

        before, cls = params(), v.getVehicleClass(EGO_ID)
        assert keep_to_the_requested_side(api, setup, TruckSpec.of_ego(sc, EGO_ID)) == (2,)  # a right change from the middle lane
        assert cls == "trailer" and v.getVehicleClass(EGO_ID) == "custom1" and params() == before
        assert api.lane.getDisallowed("hw_2") == ("custom1",)
        assert api.lane.getDisallowed("hw_0") == api.lane.getDisallowed("hw_1") == ()
        assert {"passenger", "trailer"} <= set(api.lane.getAllowed("hw_2"))  # the background traffic as before
    folder.finish({"simulation": "ran", "test": True})


def test_summary_ltr_bound_by_names_the_end_of_a_run_that_set_ltr_max_to_1():
    import pandas as pd

    from sumo_bridge.summary import _ltr

    df = pd.DataFrame({"ltr_tractor": [0.05, 0.08], "ltr_trailer": [0.1, 0.115], "ltr_total": [0.07, 0.09],
                       "ltr_rear_axle": [0.1, 0.1], "wheel_lift": [False, False], "time": [0.0, 0.1]})
    assert _ltr(df, df, "ok")["ltr_bound_by"] == "trailer"
    off = _ltr(df, df, "diverged")
    assert off["ltr_max"] == 1.0 and off["ltr_bound_by"] == "diverged" and off["ltr_trailer_max"] == 0.115


# ---------------------------------------------------------------- issue 23: messages made true

def test_replay_of_a_broken_net_names_the_parse_error(good_run, one_error, tmp_path, capsys):
    run = _copy_run(good_run, tmp_path)
    net = run / json.loads((run / "summary.json").read_text())["net_file"]
    net.write_bytes(net.read_bytes()[: len(net.read_bytes()) // 2])  # cut in the middle
    before = (run / "summary.json").read_bytes()
    assert main(["replay", str(run), "--no-progress"]) == 2
    msg = one_error()
    assert f"the run's net {net} is not the file the run used" in msg and "not valid XML" in msg, msg
    assert "differs" not in msg.split("(its sha256")[0] and "keys" not in msg  # was "differs in 96 of 102 keys"
    assert (run / "summary.json").read_bytes() == before


def test_report_of_a_run_whose_time_series_was_deleted_says_so(good_run, tmp_path, capsys):
    run = _copy_run(good_run, tmp_path)
    (run / "timeseries.parquet").unlink()
    assert main(["report", str(run)]) == 0
    md = (run / "report.md").read_text()
    assert "`timeseries.parquet` is missing from the run folder (the run recorded one" in md
    assert "recorded no time series" not in md


# ---------------------------------------------------------------- issue 23: sumo-gui

@pytest.mark.parametrize("extra, stays", [([], True), (["--screenshot", "v.png"], False),
                                          (["--screenshot", "v.png", "--keep-open"], True)])
def test_replay_screenshot_closes_the_window_unless_keep_open(good_run, tmp_path, monkeypatch, extra, stays):
    import sumo_bridge.replay as replay

    seen = {}

    def fake_replay(run_dir, out_dir, gui=None, progress=False, overwrite=False):
        seen["gui"] = gui
        raise SystemExit(0)  # the options are what is checked; no sumo-gui here

    monkeypatch.setattr(replay, "replay_run", fake_replay)
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit):
        main(["replay", str(good_run), "--gui", *extra])
    assert seen["gui"].keep_open is stays  # xvfb-run ... --screenshot F never returned
    if extra:
        from sumo_bridge.session import SCREENSHOT_WINDOW_PX

        assert seen["gui"].window_size == SCREENSHOT_WINDOW_PX


def test_replay_help_states_the_pictures_size(capsys):
    assert main(["replay", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "The picture is 1200 x 600 px" in text and "1230 x 855 px" in text and "--keep-open" in text
    assert "1190 x 385" not in text


def test_fit_screenshot_cuts_the_view_to_the_pictures_size(tmp_path):
    """sumo-gui's view (larger than the picture: its window is) is cut about its centre; a smaller one says so."""
    from PIL import Image

    from sumo_bridge.session import SCREENSHOT_PX, fit_screenshot

    big = tmp_path / "view.png"
    img = Image.new("RGB", (1220, 640), "white")
    img.putpixel((610, 320), (255, 102, 0))  # the view's centre
    img.save(big)
    assert fit_screenshot(big) == ""
    with Image.open(big) as out:
        assert out.size == SCREENSHOT_PX == (1200, 600) and out.getpixel((600, 300)) == (255, 102, 0)
    assert fit_screenshot(big) == "" and Image.open(big).size == SCREENSHOT_PX  # already the size: unchanged
    small = tmp_path / "small.png"
    Image.new("RGB", (1190, 700), "white").save(small)
    note = fit_screenshot(small)
    assert "1190 x 700 px, smaller than the 1200 x 600 px picture" in note and "\n" not in note
    assert Image.open(small).size == (1190, 600)


def test_a_run_folder_of_an_earlier_version_with_status_replays_and_reports(good_run, tmp_path, capsys):
    """A summary.json written before ``status`` became ``simulation`` ("ok" = ran) still replays (the key is
    compared under its current name) and reports; the run folder is the same otherwise."""
    from analysis.report import write_report
    from sumo_bridge.runfolder import is_good_run

    run = _copy_run(good_run, tmp_path)
    s = json.loads((run / "summary.json").read_text())
    assert s.pop("simulation") == "ran" and "status" not in s
    (run / "summary.json").write_text(json.dumps({"status": "ok", **s}))
    assert is_good_run(run)
    assert main(["replay", str(run), "--no-progress"]) == 0, capsys.readouterr().err
    md, _ = write_report(run)
    assert f"outcome **{s['outcome']}** (the simulation ran)" in md.read_text()
