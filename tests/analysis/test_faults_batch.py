"""Fault injection for batches, case studies and reports (issue 10; the table is docs/faults.md).

Real processes for the lock (a batch and a concurrent --resume, a batch whose parent is
killed), real file damage for the resume; the runs are the synthetic task (a run folder
without a simulator) except where a pre-flight of the SUMO task is the point.
"""
from __future__ import annotations

import errno
import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from stplan.cli import main

from analysis.batch import read_manifest
from analysis.lock import LOCK_FILE, lock_holder

STPLAN = Path(sys.executable).with_name("stplan")
ROOT = Path(__file__).resolve().parents[2]

SWEEP = """
name = "syn"
base = "base.toml"
task = "synthetic"
replicates = 2
base_seed = 7
[axes]
"planner.name" = ["stplan", "sigmoid", "sumo"]
[fixed]
"synthetic.work_s" = {work}
"""


def _project(tmp: Path, work: float = 0.0, extra: str = "") -> Path:
    (tmp / "base.toml").write_text("[ego]\nmu = 0.6\n")
    p = tmp / "sweep.toml"
    p.write_text(SWEEP.format(work=work) + extra)
    return p


def _runs(out: Path) -> dict[str, bytes]:
    return {p.name: (p / "summary.json").read_bytes() for p in (out / "runs").iterdir() if (p / "summary.json").is_file()}


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    stat = Path(f"/proc/{pid}/stat")
    return not (stat.is_file() and stat.read_text().split(") ")[-1].startswith("Z"))  # a zombie is dead


def test_concurrent_resume_is_refused_and_the_batch_finishes_intact(one_error, wait_for, tmp_path):
    sweep = _project(tmp_path, work=1.0)
    out = tmp_path / "out"
    first = subprocess.Popen([str(STPLAN), "batch", str(sweep), "--out", str(out), "--workers", "1", "--no-progress"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_for(lambda: (lock_holder(out) or {}).get("pid") == first.pid, "the first batch to hold the lock")
        second = subprocess.run([str(STPLAN), "batch", str(sweep), "--out", str(out), "--resume", "--no-progress"],
                                capture_output=True, text=True, timeout=120)
        assert second.returncode == 2
        msg = one_error(second.stderr)
        assert f"is in use by process {first.pid}" in msg and str(out) in msg
        _, err = first.communicate(timeout=180)
    finally:
        if first.poll() is None:
            first.kill()
    assert first.returncode == 0, err
    m = read_manifest(out)
    assert all(r["simulation"] == "ran" and r["attempts"] == 1 for r in m["runs"])  # each run ran once
    assert len(_runs(out)) == 6 and not list((out / "runs").glob("*.partial"))
    assert (out / LOCK_FILE).read_text() == ""  # released


def test_killed_parent_lock_is_taken_over_and_its_workers_are_gone(wait_for, tmp_path):
    sweep = _project(tmp_path, work=1.0)
    out = tmp_path / "out"
    proc = subprocess.Popen([str(STPLAN), "batch", str(sweep), "--out", str(out), "--workers", "2", "--no-progress"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        wait_for(lambda: (out / "runs").is_dir() and len(_runs(out)) >= 2, "two finished runs")
        workers = list(json.loads((out / "running.json").read_text())["runs"].values())
        os.kill(proc.pid, signal.SIGKILL)  # the parent alone: its workers must not write on
        proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
    wait_for(lambda: not any(_alive(pid) for pid in workers), "the workers of the killed parent to die")
    before = _runs(out)
    assert lock_holder(out)["pid"] == proc.pid  # its record is left behind
    res = subprocess.run([str(STPLAN), "batch", str(sweep), "--out", str(out), "--resume", "--no-progress"],
                         capture_output=True, text=True, timeout=180)
    assert res.returncode == 0, res.stderr
    warns = [ln for ln in res.stderr.splitlines() if ln.startswith("warning:")]
    assert any(f"locked by process {proc.pid}" in w and "no longer runs" in w and "taking the lock over" in w for w in warns)
    after = _runs(out)
    assert len(after) == 6 and all(after[k] == before[k] for k in before)  # finished runs untouched


def test_failed_runs_exit_1_with_the_first_errors(one_error, tmp_path, capsys):
    sweep = _project(tmp_path)
    sweep.write_text(sweep.read_text().replace('[fixed]', '"synthetic.fail" = [false, true]\n[fixed]'))
    out = tmp_path / "out"
    assert main(["batch", str(sweep), "--out", str(out), "--workers", "2", "--no-progress"]) == 1
    err = capsys.readouterr().err
    msg = one_error(err)
    assert "6 of 12 runs did not end ok (6 failed, 0 not finished" in msg and "--resume --retry-failed" in msg
    firsts = [ln for ln in err.splitlines() if ln.startswith("  run ")]
    assert len(firsts) == 3 and all("failed: synthetic run asked to fail" in ln for ln in firsts)


@pytest.mark.parametrize("damage", ["summary", "parquet"])
def test_damaged_run_folder_is_named_and_rerun_by_retry_failed(one_error, tmp_path, capsys, damage):
    sweep = _project(tmp_path)
    out = tmp_path / "out"
    assert main(["batch", str(sweep), "--out", str(out), "--workers", "1", "--no-progress"]) == 0
    victim = sorted(_runs(out))[0]
    if damage == "summary":
        (out / "runs" / victim / "summary.json").write_text('{"simulation": "ran", "ltr_ma')  # cut off mid-write
    else:
        (out / "runs" / victim / "timeseries.parquet").write_bytes(b"")  # "Parquet file size is 0 bytes"
    others = {k: v for k, v in _runs(out).items() if k != victim}
    capsys.readouterr()
    assert main(["batch", str(sweep), "--out", str(out), "--resume", "--no-progress"]) == 1
    err = capsys.readouterr().err
    warns = [ln for ln in err.splitlines() if ln.startswith("warning:")]
    assert any(f"run {victim}: damaged run folder" in w and str(out / "runs" / victim) in w for w in warns), err
    assert "1 failed" in one_error(err)
    assert main(["batch", str(sweep), "--out", str(out), "--resume", "--retry-failed", "--no-progress"]) == 0
    after = _runs(out)
    assert json.loads(after[victim])["simulation"] == "ran"
    assert all(after[k] == v for k, v in others.items())
    assert len(list((out / "runs" / ".stale").iterdir())) == 1  # the damaged folder is kept aside


def test_resume_from_a_moved_copy_with_the_same_content(one_error, tmp_path, capsys):
    src = tmp_path / "a" / "project"
    src.mkdir(parents=True)
    sweep = _project(src)
    assert main(["batch", str(sweep), "--out", str(src / "out"), "--workers", "1", "--no-progress"]) == 0
    dst = tmp_path / "b" / "moved"
    shutil.copytree(src, dst)
    shutil.rmtree(src)
    before = _runs(dst / "out")
    capsys.readouterr()
    assert main(["batch", str(dst / "sweep.toml"), "--out", str(dst / "out"), "--resume", "--json", "--no-progress"]) == 0
    o = json.loads(capsys.readouterr().out)
    assert o["n_skipped"] == 6 and o["n_ok"] == 6 and _runs(dst / "out") == before
    # a changed base scenario is still refused, by content
    (dst / "base.toml").write_text("[ego]\nmu = 0.7\n")
    assert main(["batch", str(dst / "sweep.toml"), "--out", str(dst / "out"), "--resume", "--no-progress"]) == 2
    assert "base.toml differs in content" in one_error(capsys.readouterr().err)


def test_damaged_manifest_report_names_it_and_resume_rebuilds_it(one_error, tmp_path, capsys):
    sweep = _project(tmp_path)
    out = tmp_path / "out"
    assert main(["batch", str(sweep), "--out", str(out), "--workers", "1", "--no-progress"]) == 0
    before = _runs(out)
    (out / "manifest.json").write_text('{"kind": "stplan-batch", "runs": [')
    capsys.readouterr()
    assert main(["report", str(out)]) == 2
    msg = one_error(capsys.readouterr().err)
    assert str(out / "manifest.json") in msg and "damaged" in msg and "--resume" in msg
    assert main(["batch", str(sweep), "--out", str(out), "--resume", "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert any("manifest.json was damaged" in ln for ln in err.splitlines() if ln.startswith("warning:"))
    assert read_manifest(out)["kind"] == "stplan-batch" and _runs(out) == before
    assert list(out.glob("manifest.json.damaged-*"))  # the damaged file is kept


def test_batch_over_a_foreign_folder_is_refused(one_error, tmp_path, capsys):
    sweep = _project(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    (out / "thesis.tex").write_text("\\documentclass{article}")
    assert main(["batch", str(sweep), "--out", str(out), "--no-progress"]) == 2
    assert "is not empty and is not the output of an stplan command" in one_error(capsys.readouterr().err)
    assert sorted(p.name for p in out.iterdir()) == ["thesis.tex"]


def test_batch_overwrite_keeps_the_old_batch_until_the_new_one_has_run(one_error, tmp_path, capsys, monkeypatch):
    sweep = _project(tmp_path)
    out = tmp_path / "out"
    assert main(["batch", str(sweep), "--out", str(out), "--workers", "1", "--no-progress"]) == 0
    before = _runs(out)
    inodes = {p.name: (p / "summary.json").stat().st_ino for p in (out / "runs").iterdir()}
    assert main(["batch", str(sweep), "--out", str(out), "--no-progress"]) == 2
    assert "--overwrite" in one_error(capsys.readouterr().err)

    import analysis.batch

    def interrupted(*args, **kwargs):  # the new batch is interrupted half-way
        raise KeyboardInterrupt

    monkeypatch.setattr(analysis.batch, "_run_local", interrupted)
    assert main(["batch", str(sweep), "--out", str(out), "--overwrite", "--no-progress"]) == 130
    assert _runs(out) == before  # the old batch is as it was
    monkeypatch.undo()
    capsys.readouterr()
    assert main(["batch", str(sweep), "--out", str(out), "--overwrite", "--workers", "1", "--no-progress"]) == 0
    assert "continuing the replacement batch" in capsys.readouterr().err  # the interrupted one goes on
    assert set(_runs(out)) == set(before) and not (tmp_path / "out.partial").exists()
    # new run folders (made while the old ones still existed, so no inode number is reused)
    assert all((out / "runs" / k / "summary.json").stat().st_ino != ino for k, ino in inodes.items())


def test_batch_preflight_refuses_a_corrupt_artefact_before_any_run(one_error, tmp_path, capsys):
    model = tmp_path / "model"
    shutil.copytree(ROOT / "stplan" / "data" / "surrogate", model, ignore=shutil.ignore_patterns("ltr_dataset*"))
    doc = json.loads((model / "model.json").read_text())
    doc["conformal"]["q"] = -1.0
    (model / "model.json").write_text(json.dumps(doc))
    base = tmp_path / "base.toml"
    base.write_text((ROOT / "scenarios" / "case1.toml").read_text().replace('boundary = "auto"', 'boundary = "surrogate"')
                    + "")
    sweep = tmp_path / "sweep.toml"
    sweep.write_text(f'name = "s"\nbase = "base.toml"\n[fixed]\n"planner.surrogate" = "{model}"\n'
                     '"simulation.duration_s" = 5\n"traffic.flow_veh_h_lane" = 0\n')
    out = tmp_path / "out"
    assert main(["batch", str(sweep), "--out", str(out), "--no-progress"]) == 2
    msg = one_error(capsys.readouterr().err)
    assert "conformal.q = -1.0" in msg and str(model / "model.json") in msg
    assert not (out / "runs").exists()


@pytest.mark.parametrize("option", ["--cases", "--planners"])
def test_case_studies_empty_list_is_an_error(one_error, tmp_path, capsys, option):
    assert main(["case-studies", "--out", str(tmp_path / "cs"), option, "", "--no-progress"]) == 2
    assert "needs at least one value" in one_error(capsys.readouterr().err)
    assert not (tmp_path / "cs").exists()


def test_results_tables_survive_a_damaged_run(tmp_path):
    """The tables of a batch are rebuilt from the run folders; a damaged one is a row that says so."""
    from analysis.tables import write_batch_tables

    sweep = _project(tmp_path)
    out = tmp_path / "out"
    assert main(["batch", str(sweep), "--out", str(out), "--workers", "1", "--no-progress"]) == 0
    victim = sorted(_runs(out))[0]
    (out / "runs" / victim / "summary.json").write_text("{")
    wide, _ = write_batch_tables(out, read_manifest(out))
    row = wide.set_index("run_id").loc[victim]
    assert row["simulation"] == "failed" and "damaged run folder" in row["error"] and row["finished"] == 0
    assert len(pd.read_parquet(out / "results_wide.parquet")) == 6


PARENT = """
import multiprocessing as mp, sys, time

def worker(ready):
    from analysis.lock import die_with_parent
    die_with_parent()
    open(ready, "w").close()
    time.sleep(600)

if __name__ == "__main__":
    p = mp.get_context("spawn").Process(target=worker, args=(sys.argv[1],))
    p.start()
    print(p.pid, flush=True)
    time.sleep(600)
"""


def test_workers_die_with_their_parent(wait_for, tmp_path):
    """A killed batch parent leaves no worker that would go on writing run folders (PR_SET_PDEATHSIG)."""
    script = tmp_path / "parent.py"
    script.write_text(PARENT)
    ready = tmp_path / "ready"
    parent = subprocess.Popen([sys.executable, str(script), str(ready)], stdout=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        child = int(parent.stdout.readline())
        wait_for(ready.exists, "the worker to be set up")  # past its prctl; it would sleep 600 s now
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait(30)
        wait_for(lambda: not _alive(child), "the worker to die with its parent", timeout=60)
    finally:
        if parent.poll() is None:
            parent.kill()


@pytest.mark.sumo
@pytest.mark.timeout(300)
def test_batch_prints_each_fallback_warning_of_its_runs_once(tmp_path, capsys):
    """A fallback inside the workers (a surrogate of another roll model: physics instead) reaches
    the terminal as one warning line with its run count, and every run's summary records it."""
    model = tmp_path / "other_model"
    shutil.copytree(ROOT / "stplan" / "data" / "surrogate", model, ignore=shutil.ignore_patterns("ltr_dataset*"))
    doc = json.loads((model / "model.json").read_text())
    doc["roll_model_hash"] = "0" * 16
    (model / "model.json").write_text(json.dumps(doc))
    shutil.copy(ROOT / "scenarios" / "case1.toml", tmp_path / "base.toml")
    sweep = tmp_path / "sweep.toml"
    sweep.write_text(f'name = "w"\nbase = "base.toml"\nreplicates = 2\n[fixed]\n"planner.surrogate" = "{model}"\n'
                     '"simulation.duration_s" = 5\n"traffic.flow_veh_h_lane" = 0\n"simulation.lateral_mode" = "fast"\n')
    out = tmp_path / "out"
    assert main(["batch", str(sweep), "--out", str(out), "--workers", "1", "--no-progress"]) == 0
    warns = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("warning:")]
    assert len(warns) == 1 and "surrogate not used" in warns[0] and warns[0].endswith("(2 runs)")
    for rec in read_manifest(out)["runs"]:
        s = json.loads((out / "runs" / rec["run_id"] / "summary.json").read_text())
        assert s["boundary"] == "physics" and any("surrogate not used" in w for w in s["warnings"])
        assert rec["warnings"] == s["warnings"]


# ---------------------------------------------------------------- issue 23: outcomes first


def test_batch_counts_outcomes_in_its_closing_line_progress_bar_and_report(tmp_path, capsys):
    """Runs that roll over or collide are results: exit 0, but the closing line, the progress bar and the
    report say how many (it said "12 runs (12 ok)")."""
    sweep = _project(tmp_path)
    sweep.write_text(sweep.read_text().replace('[fixed]', '"synthetic.outcome" = ["success", "rollover"]\n[fixed]'))
    out = tmp_path / "out"
    assert main(["batch", str(sweep), "--out", str(out), "--workers", "1"]) == 0  # with the progress bar
    err = capsys.readouterr().err
    assert "12 runs: 6 success, 6 rollover (simulations: 12 ran, 0 failed, 0 not finished" in err, err
    assert "success=6, rollover=6" in err  # the progress bar's counts, outcomes in their order
    assert {r["outcome"] for r in read_manifest(out)["runs"]} == {"success", "rollover"}
    assert main(["report", str(out)]) == 0
    md = (out / "report.md").read_text()
    first_table = md.split("## Outcomes", 1)[1].split("\n## ", 1)[0]
    assert md.index("## Outcomes") < md.index("## Batch")  # the report starts with it
    assert "| planner " in first_table and "| rollover " in first_table and "success" in first_table
    assert first_table.index("| success ") < first_table.index("| rollover ")  # outcomes in their order
    assert "12 runs: 6 success, 6 rollover (simulations: 12 ran)" in md  # the batch's headline


def test_failed_and_unfinished_runs_are_outcomes_of_their_own(tmp_path, capsys):
    sweep = _project(tmp_path)
    sweep.write_text(sweep.read_text().replace('[fixed]', '"synthetic.fail" = [false, true]\n[fixed]'))
    out = tmp_path / "out"
    assert main(["batch", str(sweep), "--out", str(out), "--workers", "1", "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert "12 runs: " in err and ", 6 failed (simulations: 6 ran, 6 failed, 0 not finished" in err, err


def test_report_swaps_its_figures_in_and_an_interrupted_one_keeps_the_old(tmp_path, monkeypatch, capsys):
    import analysis.report as report

    sweep = _project(tmp_path)
    out = tmp_path / "out"
    assert main(["batch", str(sweep), "--out", str(out), "--workers", "1", "--no-progress"]) == 0
    assert main(["report", str(out)]) == 0
    before = {p.name: p.read_bytes() for p in (out / "report_files").iterdir()}
    md_before = (out / "report.md").read_bytes()
    assert before, "the report must have figures for this test to mean anything"

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(report, "_render_html", interrupted)  # Ctrl-C after the figures were drawn
    assert main(["report", str(out)]) == 130
    assert {p.name: p.read_bytes() for p in (out / "report_files").iterdir()} == before
    assert (out / "report.md").read_bytes() == md_before
    assert not [p for p in out.iterdir() if p.name.startswith(".report_files")]


def test_empty_road_table_names_outcomes_not_a_status():
    from analysis.exact import EXTRA, roll_outcome

    assert "status" not in EXTRA and EXTRA["outcome"].startswith("Outcome")
    assert roll_outcome("ok", False) == "success" and roll_outcome("ok", True) == "wheel_lift"
    assert roll_outcome("rollover", True) == "rollover" and roll_outcome("diverged", False) == "off_path"


# ---------------------------------------------------------------- issue 23: output safety


def test_unreachable_scheduler_leaves_nothing_behind(one_error, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr("analysis.batch.DASK_CONNECT_TIMEOUT", "1s")
    sweep = _project(tmp_path)
    out = tmp_path / "out"
    assert main(["batch", str(sweep), "--out", str(out), "--scheduler", "tcp://127.0.0.1:1", "--no-progress"]) == 2
    msg = one_error()
    assert "cannot reach the Dask scheduler at 'tcp://127.0.0.1:1'" in msg and "nothing was written" in msg
    assert not out.exists() and not Path(f"{out}.partial").exists()  # was a batch folder with empty tables


def test_full_disk_in_a_batch_names_the_file(one_error, tmp_path, capsys, monkeypatch):
    """A write on a full disk fails in write()/fsync(), which name no file: the error names the one being written."""
    real_fsync = os.fsync

    def full(fd):
        if "manifest" in os.readlink(f"/proc/self/fd/{fd}"):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))  # as the kernel reports it: no file name
        return real_fsync(fd)

    sweep = _project(tmp_path)
    out = tmp_path / "out"
    monkeypatch.setattr(os, "fsync", full)
    assert main(["batch", str(sweep), "--out", str(out), "--workers", "1", "--no-progress"]) == 2
    msg = one_error()
    assert f"{out / 'manifest.json'}: No space left on device (the disk is full)" in msg, msg


# ---------------------------------------------------------------- issue 23: messages made true


def test_changed_sweep_on_resume_names_the_sweep_and_what_changed(one_error, tmp_path, capsys):
    sweep = _project(tmp_path)
    out = tmp_path / "out"
    assert main(["batch", str(sweep), "--out", str(out), "--workers", "1", "--no-progress"]) == 0
    before = _runs(out)
    text = sweep.read_text()
    (tmp_path / "other.toml").write_text("[ego]\nmu = 0.5\n")
    sweep.write_text(text.replace('base = "base.toml"\n', '').replace('[axes]\n', '[axes]\nscenario = ["base.toml", "other.toml"]\n'))
    assert main(["batch", str(sweep), "--out", str(out), "--resume", "--no-progress"]) == 2
    msg = one_error(capsys.readouterr().err)
    assert f"the sweep {sweep.resolve()} differs" in msg and "base scenarios added: other.toml" in msg, msg
    assert "base.toml differs in content" not in msg  # was: the unchanged base named as changed
    sweep.write_text(text.replace('"synthetic.work_s" = 0.0', '"synthetic.work_s" = 0.01'))
    assert main(["batch", str(sweep), "--out", str(out), "--resume", "--no-progress"]) == 2
    msg = one_error(capsys.readouterr().err)
    assert "changed: fixed.synthetic.work_s" in msg and str(sweep.resolve()) in msg, msg
    assert _runs(out) == before


def test_synthetic_task_is_marked_as_a_test_task_in_every_table(tmp_path, capsys):
    sweep = _project(tmp_path)
    out = tmp_path / "out"
    assert main(["batch", str(sweep), "--out", str(out), "--workers", "1", "--no-progress"]) == 0
    assert "warning: task 'synthetic' is a test task" in capsys.readouterr().err
    for name in ("results_wide.csv", "results_long.csv"):
        df = pd.read_csv(out / name)
        assert list(df.columns)[:2] == ["run_id", "task"] and df["task"].str.contains("test task").all(), name
    assert main(["report", str(out)]) == 0
    md = (out / "report.md").read_text()
    assert "(test task: made-up runs)" in md.split("## Batch")[0]  # in the outcome table
    assert "**Test task `synthetic`" in md


def test_eval_traffic_closes_with_the_outcome_counts(tmp_path, capsys):
    import importlib.util

    spec = importlib.util.spec_from_file_location("eval_traffic", ROOT / "benchmarks" / "eval_traffic.py")
    ev = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ev)
    sweep = _project(tmp_path)
    sweep.write_text(sweep.read_text().replace('[fixed]', '"traffic.flow_veh_h_lane" = [400, 800]\n'
                                                          '"synthetic.outcome" = ["success", "collision"]\n[fixed]'))
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # percentiles of the synthetic runs' infinite TTCs
        assert ev.main([str(sweep), "--out", str(tmp_path / "out"), "--workers", "1"]) == 0
    err = capsys.readouterr().err
    assert "24 runs: 12 success, 12 collision (simulations: 24 ran" in err, err


def test_outcome_table_orders_outcomes_whatever_run_comes_first():
    from analysis.report import outcome_table

    groups = [("a", pd.DataFrame([{"planner": "sigmoid", "simulation": "ran", "outcome": "rollover"}])),
              ("b", pd.DataFrame([{"planner": "sumo", "simulation": "ran", "outcome": "success"},
                                  {"planner": "sumo", "simulation": "failed", "outcome": "collision"},
                                  {"planner": "sumo", "simulation": "not_finished", "outcome": None}]))]
    t = outcome_table(groups)
    assert list(t.columns) == ["results", "planner", "runs", "success", "rollover", "failed", "not finished"]
    assert t.iloc[1][["runs", "success", "failed", "not finished"]].tolist() == [3, 1, 1, 1]


# ---------------------------------------------------------------- issue 23: simulation, not status

def _as_earlier_version(out: Path) -> None:
    """Rewrite a batch folder as an earlier version wrote it: ``status`` ("ok", "failed", "error") for ``simulation``."""
    old = {"ran": "ok", "failed": "failed", "not_finished": "error", "pending": "pending"}
    m = json.loads((out / "manifest.json").read_text())
    for r in m["runs"]:
        r["status"] = old[r.pop("simulation")]
    (out / "manifest.json").write_text(json.dumps(m))
    for p in (out / "runs").glob("*/summary.json"):
        s = json.loads(p.read_text())
        s["status"] = old[s.pop("simulation")]
        p.write_text(json.dumps(s))
    wide = pd.read_parquet(out / "results_wide.parquet")
    wide.assign(simulation=wide["simulation"].map(old)).rename(columns={"simulation": "status"}).to_parquet(
        out / "results_wide.parquet", index=False)


def test_a_batch_of_an_earlier_version_with_status_is_resumed_and_reported(tmp_path):
    """Folders written before ``status`` became ``simulation`` still resume, tabulate and report; the new
    manifest and tables say ``simulation`` only."""
    from analysis.report import write_report
    from analysis.tables import read_wide

    from analysis.batch import run_batch
    from analysis.sweep import load_sweep

    p = _project(tmp_path)
    out = tmp_path / "out"
    n = run_batch(load_sweep(p), out, workers=1, progress=False).n_ok
    _as_earlier_version(out)
    assert read_wide(out)["simulation"].tolist() == ["ran"] * n  # an old table read as the current one
    o = run_batch(load_sweep(p), out, workers=1, resume=True, progress=False)
    assert (o.n_runs, o.n_skipped, o.n_ok, o.n_failed, o.n_error) == (n, n, n, 0, 0)
    m = read_manifest(out)
    assert all(r["simulation"] == "ran" and "status" not in r for r in m["runs"])
    md, _ = write_report(out)
    text = md.read_text()
    assert f"(simulations: {n} ran)" in text and "runs did not succeed" not in text and "did not run" not in text
    assert "status" not in pd.read_parquet(out / "results_wide.parquet").columns


def test_simulation_of_reads_the_current_and_the_earlier_key():
    from analysis.tables import current_columns
    from sumo_bridge.runfolder import simulation_of, simulation_ran

    assert simulation_of({"simulation": "ran", "outcome": "rollover"}) == "ran"
    assert [simulation_of({"status": s}) for s in ("ok", "failed", "error", "pending")] == ["ran", "failed", "not_finished", "pending"]
    assert simulation_of({}) is None and simulation_of({}, "ran") == "ran" and not simulation_ran({})
    assert simulation_ran({"status": "ok", "outcome": "collision"}) and not simulation_ran({"simulation": "failed"})
    old = pd.DataFrame({"run_id": ["a", "b", "c"], "status": ["ok", "failed", "error"], "ltr_max": [0.3, None, None]})
    new = current_columns(old)
    assert list(new.columns) == ["run_id", "simulation", "ltr_max"] and new["simulation"].tolist() == ["ran", "failed", "not_finished"]
