"""`stplan batch` and `stplan case-studies` against the real SUMO bridge (short runs):
local pool, Dask LocalCluster, a worker killed mid-run and --resume, the report."""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from stplan.cli import main
from sumo_bridge.replay import NOT_COMPARED

from analysis.batch import read_manifest
from analysis.paths import scenario_dir
from analysis.sweep import expand, load_sweep

pytestmark = [pytest.mark.sumo, pytest.mark.timeout(240)]

STPLAN = Path(sys.executable).with_name("stplan")

# 4 short co-simulations (fast lateral mode, short warm-up and run) of case study 1
SWEEP = """
name = "sumo-small"
base = "case1.toml"
replicates = 1
base_seed = 11
[axes]
"traffic.flow_veh_h_lane" = [150, 600]
"planner.name" = ["stplan", "sumo"]
[fixed]
"traffic.warmup_s" = 20.0
"simulation.duration_s" = 40.0
"simulation.lateral_mode" = "fast"
"""

# measured, not asked: these change from run to run
_VOLATILE = set(NOT_COMPARED)  # wall-clock times and paths: the keys a replay does not compare either


def _sweep(tmp_path: Path) -> Path:
    # a private copy of the base scenario: a batch refuses to resume when its base changed,
    # and the shipped file may be edited while the tests run; relative artefact paths in it
    # keep working through the links
    shutil.copy(scenario_dir() / "case1.toml", tmp_path / "case1.toml")
    for extra in scenario_dir().iterdir():
        if extra.is_dir() and not (tmp_path / extra.name).exists():
            (tmp_path / extra.name).symlink_to(extra, target_is_directory=True)
    p = tmp_path / "sweep.toml"
    p.write_text(SWEEP)
    return p


def _long(out: Path) -> pd.DataFrame:
    df = pd.read_parquet(out / "results_long.parquet")
    df = df[~df["metric"].isin(_VOLATILE) & ~df["metric"].str.startswith("wall")]
    return df[["run_id", "metric", "value"]].sort_values(["run_id", "metric"]).reset_index(drop=True)


def _snapshot(out: Path) -> dict:
    return {p.name: (p / "summary.json").read_bytes() for p in (out / "runs").iterdir() if (p / "summary.json").is_file()}


@pytest.fixture(scope="module")
def local_batch(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sumo_batch")
    p = _sweep(tmp)
    out = tmp / "local"
    rc = main(["batch", str(p), "--out", str(out), "--workers", "2", "--no-progress"])
    return p, out, rc


def test_local_pool_runs_the_real_bridge(local_batch):
    p, out, rc = local_batch
    assert rc == 0
    wide = pd.read_parquet(out / "results_wide.parquet")
    assert len(wide) == 4 and wide["run_id"].is_unique
    assert set(wide["run_id"]) == {r.run_id for r in expand(load_sweep(p))}
    assert set(wide["simulation"]) == {"ran"}, wide[["simulation", "error"]]
    # what the bridge wrote and what the table says agree, run by run
    for _, row in wide.iterrows():
        s = json.loads((out / "runs" / row["run_id"] / "summary.json").read_text())
        assert s["planner"] == row["planner"] and s["flow_veh_h_lane"] == row["flow_veh_h_lane"]
        assert s["ltr_max"] == pytest.approx(row["ltr_max"])
        assert 0.0 <= row["ltr_max"] <= 1.0
    # the planners of one flow met the same traffic (common random numbers)
    assert wide.groupby("flow_veh_h_lane")["seed"].nunique().eq(1).all()
    long = pd.read_parquet(out / "results_long.parquet")
    assert {"ltr_max", "min_gap_m", "min_ttc_s", "time_loss_s", "finished"} <= set(long["metric"])
    assert long.groupby(["run_id", "metric"]).size().max() == 1
    # two worker processes, none of them this one
    pids = {r["worker_pid"] for r in read_manifest(out)["runs"]}
    assert len(pids) == 2 and os.getpid() not in pids


def test_dask_local_cluster_gives_the_same_table(local_batch, tmp_path):
    from dask.distributed import LocalCluster

    p, out, _ = local_batch
    if any(r["simulation"] != "ran" for r in read_manifest(out)["runs"]):
        pytest.skip("the local batch failed (see the test above)")
    with LocalCluster(n_workers=2, processes=True, threads_per_worker=1, dashboard_address=None) as cluster:
        rc = main(["batch", str(p), "--out", str(tmp_path / "dask"), "--scheduler", cluster.scheduler_address, "--no-progress"])
    assert rc == 0
    m = read_manifest(tmp_path / "dask")
    assert {r["simulation"] for r in m["runs"]} == {"ran"} and m["executor"]["scheduler"]
    # SUMO and the roll model are deterministic per seed: same numbers from either executor
    # (if this fails while someone edits sumo_bridge/stplan in the same tree, the code
    # changed between the two batches; rerun)
    pd.testing.assert_frame_equal(_long(out), _long(tmp_path / "dask"), check_exact=False, rtol=1e-9)


def test_killed_worker_mid_run_then_resume(tmp_path):
    p = _sweep(tmp_path)
    out = tmp_path / "out"
    proc = subprocess.Popen([str(STPLAN), "batch", str(p), "--out", str(out), "--workers", "2", "--retries", "0", "--no-progress"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    victim = None
    try:
        t_end = time.monotonic() + 150
        while victim is None and time.monotonic() < t_end and proc.poll() is None:
            running = out / "running.json"
            if running.is_file():
                runs = json.loads(running.read_text())["runs"]
                # a worker that is inside a SUMO run: its partial run folder exists
                for rid, pid in runs.items():
                    if (out / "runs" / f"{rid}.partial").is_dir() and not (out / "runs" / rid).exists():
                        victim = (rid, pid)
                        break
            time.sleep(0.02)
        assert victim is not None, "no worker caught mid-run"
        os.kill(victim[1], signal.SIGKILL)
        _, err = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1, err  # "1 of 4 runs did not finish"
    rec = {r["run_id"]: r for r in read_manifest(out)["runs"]}
    assert rec[victim[0]]["simulation"] == "not_finished" and "SIGKILL" in rec[victim[0]]["error"]
    before = _snapshot(out)
    assert len(before) == 3 and victim[0] not in before
    wide = pd.read_parquet(out / "results_wide.parquet")
    assert len(wide) == 4 and (wide["simulation"] == "not_finished").sum() == 1  # the dead run is in the table, with its error

    rc = main(["batch", str(p), "--out", str(out), "--workers", "2", "--resume", "--no-progress"])
    assert rc == 0
    after = _snapshot(out)
    assert set(after) == {r.run_id for r in expand(load_sweep(p))}
    assert all(after[k] == before[k] for k in before)  # finished runs were not rerun or rewritten
    wide = pd.read_parquet(out / "results_wide.parquet")
    assert len(wide) == 4 and wide["run_id"].is_unique and set(wide["simulation"]) == {"ran"}
    assert not list((out / "runs").glob("*.partial"))


def test_case_studies_and_report(tmp_path, capsys, check_in_browser):
    out = tmp_path / "cs"
    rc = main(["case-studies", "--out", str(out), "--cases", "1", "--planners", "stplan,sigmoid", "--workers", "2",
               "--set", "simulation.lateral_mode=fast", "--no-progress"])
    assert rc == 0, capsys.readouterr().err
    t = pd.read_csv(out / "tables" / "case1.csv")
    assert list(t.columns[:3]) == ["metric", "stplan", "sigmoid"] and "paper: ours" in t.columns
    assert t.loc[t["metric"].str.startswith("Maximum of LTR"), "paper: ours"].item() == 0.73249
    assert (out / "figures" / "case1.png").stat().st_size > 10_000 and (out / "figures" / "case1.svg").is_file()
    assert "Case study 1" in (out / "tables" / "case1.md").read_text()
    assert (out / "tables" / "steering_reduction.csv").is_file()
    # only the case that ran has tables (a single case has no scenario axis; its rows were
    # once copied into tables of cases 2-4)
    assert not any((out / "tables" / f"case{c}.csv").exists() for c in (2, 3, 4))
    assert list(pd.read_csv(out / "tables" / "steering_reduction.csv")["case"]) == [1]
    rc = main(["report", str(tmp_path)])
    assert rc == 0
    html = (tmp_path / "report.html").read_text()
    assert html.count("src='data:image/png;base64,") >= 1
    assert "http://" not in html and "https://" not in html and "<link" not in html and "<script" not in html
    md = (tmp_path / "report.md").read_text()
    assert "Case study 1" in md and "paper: ours" in md
    # in a real browser at 1280 px: no sideways scrolling, the case figure loaded
    found = check_in_browser(tmp_path / "report.html")
    assert len(found["images"]) >= 1 and found["tables"] >= 2


@pytest.mark.slow
def test_demo_command_end_to_end(tmp_path, monkeypatch, capsys, check_in_browser):
    # the demo's own wiring on shortened copies of the shipped files (the full demo is
    # `make demo`, about 3-4 minutes here): fast lateral mode, no background traffic
    import re as _re

    sdir = tmp_path / "scenarios"
    sdir.mkdir()
    for src in scenario_dir().iterdir():
        if src.is_dir():
            (sdir / src.name).symlink_to(src, target_is_directory=True)
    for i in (1, 2, 3, 4):
        text = (scenario_dir() / f"case{i}.toml").read_text()
        text = _re.sub(r'(?m)^lateral_mode = .*$', 'lateral_mode = "fast"', text)
        text = _re.sub(r'(?m)^flow_veh_h_lane = .*$', "flow_veh_h_lane = 0.0", text)
        (sdir / f"case{i}.toml").write_text(text)
    (sdir / "density_sweep_small.toml").write_text(
        'name = "density-small"\nbase = "case1.toml"\nreplicates = 1\n[axes]\n'
        '"traffic.flow_veh_h_lane" = [300]\n"planner.name" = ["stplan", "sumo"]\n'
        '[fixed]\n"traffic.warmup_s" = 20.0\n"simulation.duration_s" = 40.0\n"simulation.lateral_mode" = "fast"\n')
    monkeypatch.setenv("STPLAN_SCENARIOS", str(sdir))
    out = tmp_path / "demo"
    rc = main(["demo", "--out", str(out), "--workers", "2", "--no-progress"])
    captured = capsys.readouterr()
    print(captured.err)
    assert rc == 0, captured.err
    assert f"report: {out / 'report.html'}" in captured.out
    for case in (1, 2, 3, 4):
        assert (out / "case_studies" / "tables" / f"case{case}.md").is_file()
    md = (out / "report.md").read_text()
    assert "Case study 4" in md and "Batch `density-small`" in md
    found = check_in_browser(out / "report.html")  # every figure loads, nothing overflows at 1280 px
    assert len(found["images"]) >= 5
    # rerunning resumes: nothing is run again
    before = _snapshot(out / "density_small")
    rc = main(["demo", "--out", str(out), "--workers", "2", "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 0 and "20 already finished before)" in err and "2 already finished before)" in err
    assert _snapshot(out / "density_small") == before
