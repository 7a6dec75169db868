"""Batch machinery on the synthetic task (no simulator): ids, seeds, failure isolation,
worker death, interruption and resume, Dask. The same machinery against the real SUMO
bridge is in test_analysis_batch_sumo.py."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from stplan.cli import main
from stplan.errors import InputError

from analysis.batch import read_manifest, run_batch
from analysis.sweep import SEED_KEY, derive_seeds, expand, load_sweep, sweep_from_dict

STPLAN = Path(sys.executable).with_name("stplan")


def _write(tmp: Path, text: str, name: str = "sweep.toml") -> Path:
    (tmp / "base.toml").write_text("[ego]\nmu = 0.6\n")
    p = tmp / name
    p.write_text(text)
    return p


SWEEP = """
name = "syn"
base = "base.toml"
task = "synthetic"
replicates = 2
base_seed = 7
[axes]
"traffic.flow_veh_h_lane" = [400, 1600]
"planner.name" = ["stplan", "sigmoid", "sumo"]
[fixed]
"synthetic.work_s" = {work}
"""


def test_expand_ids_stable_and_seeds_shared(tmp_path):
    p = _write(tmp_path, SWEEP.format(work=0.0))
    runs = expand(load_sweep(p))
    assert len(runs) == 2 * 3 * 2
    assert len({r.run_id for r in runs}) == len(runs)
    # axis order in the file does not change the ids
    q = _write(tmp_path, SWEEP.format(work=0.0).replace(
        '"traffic.flow_veh_h_lane" = [400, 1600]\n"planner.name" = ["stplan", "sigmoid", "sumo"]',
        '"planner.name" = ["sumo", "stplan", "sigmoid"]\n"traffic.flow_veh_h_lane" = [1600, 400]'), "other.toml")
    assert {r.run_id for r in expand(load_sweep(q))} == {r.run_id for r in runs}
    # common random numbers: every planner of one flow and replicate sees the same seed
    seeds = {(r.axes["flow_veh_h_lane"] if "flow_veh_h_lane" in r.axes else r.axes["traffic.flow_veh_h_lane"], r.axes["replicate"], r.overrides[SEED_KEY]) for r in runs}
    assert len(seeds) == 2 * 2
    assert sorted({r.overrides[SEED_KEY] for r in runs}) == sorted(derive_seeds(7, 2))
    # another base seed gives other seeds and other ids
    r2 = expand(load_sweep(_write(tmp_path, SWEEP.format(work=0.0).replace("base_seed = 7", "base_seed = 8"), "s8.toml")))
    assert not {r.run_id for r in r2} & {r.run_id for r in runs}


@pytest.mark.parametrize(
    "text, msg",
    [
        ('base = "base.toml"\ncolour = 1\n', "unknown key 'colour'"),
        ('base = "base.toml"\n[batch]\nworker = 2\n', "unknown key batch.worker"),
        ('base = "nope.toml"\n', "not found"),
        ('base = "base.toml"\n[axes]\n"ego.mu" = []\n', "non-empty list"),
        ('base = "base.toml"\n[axes]\n"ego.mu" = [0.5, 0.5]\n', "duplicate"),
        ('base = "base.toml"\nreplicates = 0\n', "replicates"),
        ('base = "base.toml"\n[fixed]\n"simulation.seed" = 3\n', "seeds come from"),
        ('base = "base.toml"\ntask = "synthetic"\n[fixed]\n"synthetic.sleep" = 3\n', "unknown key 'synthetic.sleep'"),
    ],
)
def test_bad_sweep_is_one_line_exit_2(tmp_path, capsys, text, msg):
    p = _write(tmp_path, text)
    rc = main(["batch", str(p), "--out", str(tmp_path / "out"), "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert err.startswith("error: ") and "\n" not in err and msg in err
    assert not (tmp_path / "out" / "manifest.json").exists()


def test_failures_are_recorded_and_do_not_stop_the_others(tmp_path):
    _write(tmp_path, "")
    # one run kills its own worker process (os._exit, like a native crash); two runs raise
    crash = sweep_from_dict(
        {"name": "crash", "base": "base.toml", "task": "synthetic", "axes": {"synthetic.exit_code": [3]}, "fixed": {"synthetic.work_s": 0.05}},
        path=tmp_path / "c.toml",
    )
    raising = sweep_from_dict(
        {"name": "raise", "base": "base.toml", "task": "synthetic", "axes": {"synthetic.raise": [True, False], "planner.name": ["stplan", "sigmoid"]}},
        path=tmp_path / "r.toml",
    )
    o = run_batch(raising, tmp_path / "r", workers=2, progress=False)
    assert (o.n_runs, o.n_ok, o.n_error) == (4, 2, 2)
    wide = pd.read_parquet(tmp_path / "r" / "results_wide.parquet")
    assert len(wide) == 4 and wide["run_id"].is_unique
    bad = wide[wide["simulation"] == "not_finished"]
    assert bad["error"].str.contains("RuntimeError: synthetic run asked to fail").all()
    assert (wide.loc[wide["simulation"] == "ran", "finished"] == 1).all()

    o = run_batch(crash, tmp_path / "c", workers=1, progress=False, retries=1)
    m = read_manifest(tmp_path / "c")
    (rec,) = m["runs"]
    assert rec["simulation"] == "not_finished" and "exited with code 3" in rec["error"] and rec["attempts"] == 2


def _snapshot(out: Path) -> dict:
    return {p.name: ((p / "summary.json").read_bytes(), (p / "summary.json").stat().st_mtime_ns)
            for p in (out / "runs").iterdir() if (p / "summary.json").is_file()}


def test_killed_worker_then_resume_loses_and_duplicates_nothing(wait_for, tmp_path):
    p = _write(tmp_path, SWEEP.format(work=0.6))
    out = tmp_path / "out"
    proc = subprocess.Popen([str(STPLAN), "batch", str(p), "--out", str(out), "--workers", "2", "--retries", "0", "--no-progress"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        def victim():
            done = len(_snapshot(out)) if (out / "runs").is_dir() else 0
            if done < 2 or not (out / "running.json").is_file():
                return None
            running = json.loads((out / "running.json").read_text())["runs"]
            # a worker inside its run: the run's partial folder exists, its summary not yet
            return next(((rid, pid) for rid, pid in running.items()
                         if (out / "runs" / f"{rid}.partial").is_dir() and not (out / "runs" / rid).exists()), None)
        run_id, pid = wait_for(victim, "a worker mid-batch", 60)
        os.kill(pid, signal.SIGKILL)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1, err
    m = read_manifest(out)
    rec = {r["run_id"]: r for r in m["runs"]}
    assert rec[run_id]["simulation"] == "not_finished" and "SIGKILL" in rec[run_id]["error"]
    before = _snapshot(out)
    assert run_id not in before and len(before) == 11

    rc = subprocess.run([str(STPLAN), "batch", str(p), "--out", str(out), "--workers", "2", "--resume", "--no-progress"],
                        capture_output=True, text=True, timeout=120)
    assert rc.returncode == 0, rc.stderr
    after = _snapshot(out)
    assert set(after) == {r.run_id for r in expand(load_sweep(p))}
    assert all(after[k] == before[k] for k in before)  # finished runs untouched
    wide = pd.read_parquet(out / "results_wide.parquet")
    assert len(wide) == 12 and wide["run_id"].is_unique and (wide["simulation"] == "ran").all()
    long = pd.read_parquet(out / "results_long.parquet")
    assert long.groupby(["run_id", "metric"]).size().max() == 1
    assert set(long["run_id"]) == set(after)
    assert rec[run_id]["attempts"] == 1 and read_manifest(out)["runs"][0]["attempts"] >= 1


def test_interrupted_batch_resumes_and_refuses_without_resume(wait_for, tmp_path):
    p = _write(tmp_path, SWEEP.format(work=0.4))
    out = tmp_path / "out"
    proc = subprocess.Popen([str(STPLAN), "batch", str(p), "--out", str(out), "--workers", "2", "--no-progress"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        wait_for(lambda: (out / "runs").is_dir() and len(_snapshot(out)) >= 3, "three finished runs", 60)
        os.killpg(proc.pid, signal.SIGKILL)  # the whole batch dies, like a machine reset
        proc.wait(10)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    before = _snapshot(out)
    assert 3 <= len(before) < 12
    with pytest.raises(InputError, match="--resume"):
        run_batch(load_sweep(p), out, workers=2, progress=False)
    o = run_batch(load_sweep(p), out, workers=2, resume=True, progress=False)
    assert o.n_skipped == len(before) and o.n_ok == 12 and o.n_error == 0
    after = _snapshot(out)
    assert all(after[k] == before[k] for k in before)
    # a changed sweep is not mixed into an existing batch
    q = _write(tmp_path, SWEEP.format(work=0.4).replace("[400, 1600]", "[400, 1600, 2200]"), "bigger.toml")
    with pytest.raises(InputError, match="sweep .* differs"):
        run_batch(load_sweep(q), out, resume=True, progress=False)


def test_dask_local_cluster_same_table_as_local_pool(tmp_path):
    from dask.distributed import LocalCluster

    p = _write(tmp_path, SWEEP.format(work=0.05))
    sweep = load_sweep(p)
    run_batch(sweep, tmp_path / "local", workers=2, progress=False)
    with LocalCluster(n_workers=2, processes=True, threads_per_worker=1, dashboard_address=None) as cluster:
        rc = main(["batch", str(p), "--out", str(tmp_path / "dask"), "--scheduler", cluster.scheduler_address, "--no-progress"])
        assert rc == 0
        m = read_manifest(tmp_path / "dask")
        pids = {r["worker_pid"] for r in m["runs"]}
        assert len(pids) == 2 and os.getpid() not in pids  # really ran in the two worker processes
    cols = ["run_id", "metric", "value"]
    a = pd.read_parquet(tmp_path / "local" / "results_long.parquet")
    b = pd.read_parquet(tmp_path / "dask" / "results_long.parquet")
    a, b = (x[x["metric"] != "wall_time_s"][cols].sort_values(cols[:2]).reset_index(drop=True) for x in (a, b))
    pd.testing.assert_frame_equal(a, b)


def test_unreachable_scheduler_is_one_line_error(tmp_path, capsys, monkeypatch):
    import analysis.batch

    monkeypatch.setattr(analysis.batch, "DASK_CONNECT_TIMEOUT", "2s")
    p = _write(tmp_path, SWEEP.format(work=0.0))
    rc = main(["batch", str(p), "--out", str(tmp_path / "o"), "--scheduler", "tcp://127.0.0.1:9", "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err.startswith("error: cannot reach the Dask scheduler") and "\n" not in err


def test_retry_failed_keeps_the_old_folder(tmp_path):
    _write(tmp_path, "")
    sweep = sweep_from_dict(
        {"name": "f", "base": "base.toml", "task": "synthetic", "axes": {"synthetic.fail": [False, True]}},
        path=tmp_path / "f.toml",
    )
    out = tmp_path / "out"
    o = run_batch(sweep, out, workers=1, progress=False)
    assert (o.n_ok, o.n_failed, o.n_error) == (1, 1, 0)
    wide = pd.read_parquet(out / "results_wide.parquet")
    failed_id = wide.loc[wide["simulation"] == "failed", "run_id"].item()
    assert "synthetic.fail" in wide.loc[wide["simulation"] == "failed", "error"].item()
    ok_before = _snapshot(out)
    # a plain resume keeps the failed run as it is (a finished run is not rerun)
    assert run_batch(sweep, out, workers=1, resume=True, progress=False).n_skipped == 2
    with pytest.raises(InputError, match="--resume"):
        run_batch(sweep, tmp_path / "other", retry_failed=True, progress=False)
    o = run_batch(sweep, out, workers=1, resume=True, retry_failed=True, progress=False)
    assert o.n_skipped == 1 and o.n_failed == 1  # deterministic: it fails again
    stale = list((out / "runs" / ".stale").iterdir())
    assert len(stale) == 1 and stale[0].name.startswith(failed_id) and (stale[0] / "summary.json").is_file()
    after = _snapshot(out)
    ok_id = next(k for k in ok_before if k != failed_id)
    assert after[ok_id] == ok_before[ok_id]
    assert len(pd.read_parquet(out / "results_wide.parquet")) == 2

