"""Batch runner: a sweep's runs in worker processes (local) or on a Dask cluster.

Layout of a batch folder ``OUT``::

    OUT/manifest.json          sweep, base-scenario hashes (by content), versions, one record per run
    OUT/sweep.toml             copy of the sweep file
    OUT/batch.lock             held while a batch runs here (analysis.lock); empty otherwise
    OUT/.stplan-output.json    marker: this folder is the output of stplan batch (stplan.outdir)
    OUT/runs/<run_id>/         run folders (timeseries.parquet, events.jsonl, summary.json, ...)
    OUT/shared/nets/           one copy of each net the runs use (run folders refer to it relatively)
    OUT/shared/states/<key>/   the saved warm-up of one traffic configuration (flow, seed, ...): made
                               once by the first run of its group, loaded by every planner's run
                               (sumo_bridge/traffic_state.py; a resumed batch finds or remakes it)
    OUT/running.json           runs in flight and the pid of the process running each
    OUT/batch_log.jsonl        one line per finished attempt (append-only)
    OUT/results_long.parquet   tidy table: run_id, axes..., simulation, metric, value (+ .csv)
    OUT/results_wide.parquet   one row per run: axes, simulation, outcome, error, every metric (+ .csv)

Each run's ``simulation`` (manifest, tables) says whether its simulation ran ("ran"), failed
("failed"), did not finish ("not_finished": the worker died, a timeout, an interruption) or is
"pending"; what happened to the truck is its ``outcome``. A manifest written by an earlier
version (``status``: "ok", "failed", "error", "pending") is read as the same
(:func:`sumo_bridge.runfolder.simulation_of`) and rewritten with ``simulation``.

A run is *finished* when its run folder is complete, i.e. holds ``summary.json`` (run
folders are written atomically, so a folder that exists is complete). A finished run is
never started again, rewritten or deleted; ``resume=True`` starts only the others.
A run that raises, or whose worker process dies, or that exceeds the sweep's
``run_timeout_s``, is recorded with its error and does not stop the other runs.

One batch at a time runs in a folder (an exclusive lock, :mod:`analysis.lock`); a second
``stplan batch`` or ``--resume`` there is a one-line error, and the lock of a killed batch is
taken over with a warning. On resume a damaged run folder (``summary.json`` that does not
parse, an unreadable parquet file) is named and counts as failed, and ``--retry-failed``
reruns it; a damaged ``manifest.json`` is set aside and rebuilt. The resume check compares
the base scenarios by content, so a moved copy of a project resumes.

Local executor. ``concurrent.futures.ProcessPoolExecutor`` marks the whole pool broken
when one worker dies, failing every run in flight on the other workers, and a run that
crashes its process deterministically (a native segfault) would break every
re-created pool again; ``multiprocessing.Pool`` waits forever for a task whose worker
died. So this module keeps its own small supervisor (written by hand for that reason):
N spawn-context worker processes, each fed one run at a time over a pipe; the parent
waits on the pipes and the process sentinels together, so it knows exactly which run
was on a worker that died, records that run alone, and starts a replacement worker.
Workers start libsumo only inside the run (spawn never copies a parent's libsumo).

Dask executor (``scheduler=ADDRESS``): each run is a task ``client.submit(...)`` on the
cluster; the workers must see ``OUT`` on a shared filesystem. Worker deaths are handled
by the scheduler (a task whose worker died is retried on another worker up to
``distributed.scheduler.allowed-failures`` times, then fails with ``KilledWorker``, which
is recorded like any error). The per-run timeout applies to the local executor only.
"""
from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import multiprocessing as mp
import multiprocessing.connection
import os
import shutil
import signal
import sys
import time
import traceback
import warnings
from collections import deque
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable, Iterable

from stplan.errors import InputError
from stplan.io import atomic_write_json, atomic_write_text, named_errors
from stplan.outdir import check_out_dir, clear_partial, output_kind, partial_path, replace_dir, write_marker

from analysis.paths import MANIFEST, RUNS_DIR
from sumo_bridge.runfolder import simulation_of, simulation_ran
from analysis.sweep import RunSpec, Sweep, expand, scenario_label

__all__ = ["run_batch", "BatchOutcome", "outcome_line", "count_outcomes", "run_outcome", "read_manifest", "is_finished", "inspect_run", "versions", "execute_one", "MANIFEST",
           "RUNS_DIR", "BatchWarning", "FIRST_ERRORS"]

MANIFEST_KIND = "stplan-batch"
MANIFEST_FORMAT = 2  # 2: base_sha256 keyed by the scenario's name relative to the sweep (1: absolute path)
FIRST_ERRORS = 3  # failed runs named in the outcome (and on the terminal)
_MANIFEST_EVERY_S = 2.0  # rewrite the manifest at most this often while runs complete
DASK_CONNECT_TIMEOUT = "10s"  # how long to try to reach a Dask scheduler


@dataclass(frozen=True)
class BatchOutcome:
    """What :func:`run_batch` did.

    Attributes
    ----------
    out : Path
        Batch folder.
    n_runs, n_skipped, n_ok, n_failed, n_error : int
        All runs; finished before this call (resume); finished, the simulation ran; finished
        with a failed simulation (or a damaged run folder); not finished (error, worker
        death, timeout).
    wall_s : float
        Wall time of this call [s].
    first_errors : tuple of (run_id, simulation, error)
        The first :data:`FIRST_ERRORS` runs whose simulation did not run ("failed", "not_finished"), with their errors.
    warnings : tuple of (message, n_runs)
        Every distinct warning of the runs (fallbacks), with how many runs gave it.
    damaged : tuple of (run_id, problem)
        Run folders found damaged on resume (file and cause).
    outcomes : tuple of (outcome, n_runs)
        What happened to the truck, every run counted once, in the order of
        :data:`sumo_bridge.summary.OUTCOMES` (``failed``: the simulation failed), then
        ``not finished``; outcomes no run had are left out.
    """

    out: Path
    n_runs: int
    n_skipped: int
    n_ok: int
    n_failed: int
    n_error: int
    wall_s: float
    first_errors: tuple = ()
    warnings: tuple = ()
    damaged: tuple = ()
    outcomes: tuple = ()

    @property
    def n_bad(self) -> int:
        """Runs whose simulation did not run (failed, damaged or not finished)."""
        return self.n_failed + self.n_error


NOT_FINISHED = "not finished"


def run_outcome(record: dict) -> str:
    """What one run of a batch says happened: its summary's outcome, ``failed`` when the simulation failed,
    ``not finished`` when no run folder was completed (pending, error, interrupted)."""
    sim = simulation_of(record)
    if sim == "ran":
        return str(record.get("outcome") or "unknown")  # a summary without an outcome is not a success
    return "failed" if sim == "failed" else NOT_FINISHED


def count_outcomes(outcomes: Iterable[str]) -> tuple:
    """``(outcome, n)`` pairs in the order of the outcomes (then any other, then ``not finished``), zeros left out."""
    n: dict[str, int] = {}
    for o in outcomes:
        n[o] = n.get(o, 0) + 1
    return ordered_counts(n)


def ordered_counts(n: dict[str, int]) -> tuple:
    """``{outcome: n}`` as ``(outcome, n)`` pairs in the order of :func:`count_outcomes`, zeros left out."""
    from sumo_bridge.summary import OUTCOMES

    order = [*OUTCOMES, *sorted(set(n) - set(OUTCOMES) - {NOT_FINISHED}), NOT_FINISHED]
    return tuple((o, n[o]) for o in order if n.get(o))


def outcome_line(o: "BatchOutcome") -> str:
    """The closing line of a batch, outcomes first: ``12 runs: 9 success, 2 rollover, 1 failed (simulations: ...)``."""
    counts = ", ".join(f"{n} {name}" for name, n in o.outcomes) or "none"
    return (f"{o.n_runs} runs: {counts} (simulations: {o.n_ok} ran, {o.n_failed} failed, {o.n_error} not finished; "
            f"{o.n_skipped} already finished before); {o.wall_s:.1f} s")


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def versions() -> dict:
    """Versions of the packages that shape the results."""
    from importlib import metadata

    out = {"python": sys.version.split()[0]}
    for dist in ("stplan", "eclipse-sumo", "libsumo", "numpy", "pandas", "dask", "distributed"):
        with contextlib.suppress(metadata.PackageNotFoundError):
            out[dist] = metadata.version(dist)
    return out


def is_finished(run_dir: Path) -> bool:
    """A run is finished when its (atomically written) folder holds ``summary.json``."""
    return (run_dir / "summary.json").is_file()


def read_manifest(out: Path) -> dict | None:
    """The batch manifest of ``out``, or None if there is none."""
    p = Path(out) / MANIFEST
    if not p.is_file():
        return None
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise InputError(f"{p}: not valid JSON ({exc}); the batch folder is damaged") from None
    if data.get("kind") != MANIFEST_KIND:
        raise InputError(f"{p} is not an stplan batch manifest")
    return data


# ---------------------------------------------------------------- one run (worker side)


def execute_one(task: str, run_id: str, scenario: str, overrides: dict, run_dir: str) -> dict:
    """Run one run in the current process; never raises for a failing run.

    Returns
    -------
    dict
        ``run_id``, ``simulation`` ("ran", "failed" when the simulation reported a failure in
        its summary, "not_finished" when no run folder was written), ``error``, ``summary``,
        ``metrics`` (see :func:`analysis.metrics.run_metrics`), ``duration_s``, ``worker_pid``.
    """
    from analysis import metrics, tasks

    t0 = time.perf_counter()
    c0 = time.process_time()
    rec = {"run_id": run_id, "worker_pid": os.getpid(), "summary": None, "metrics": {}, "error": None}
    try:
        summary = tasks.execute(task, scenario, overrides, run_dir)
        rec["summary"] = summary
        rec["metrics"] = metrics.run_metrics(Path(run_dir), summary)
        sim = simulation_of(summary, "ran")
        rec["simulation"] = "ran" if sim == "ran" else "failed"
        rec["outcome"] = str(summary.get("outcome") or ("success" if sim == "ran" else "failed"))
        if rec["simulation"] == "failed":
            rec["error"] = str(summary.get("error") or summary.get("reason") or f"simulation {sim}")
    except BaseException as exc:  # noqa: BLE001 - a run's failure is data, not a crash of the batch
        if isinstance(exc, KeyboardInterrupt):
            raise
        rec["simulation"] = "failed" if is_finished(Path(run_dir)) else "not_finished"
        tb = traceback.format_exception(type(exc), exc, exc.__traceback__)
        rec["error"] = f"{type(exc).__name__}: {' '.join(str(exc).split())}"
        rec["traceback"] = "".join(tb[-6:])
    rec["duration_s"] = time.perf_counter() - t0
    # CPU time of this process for the run: against duration_s it tells a starved worker
    # (other load on the machine) from one that waits on something
    rec["cpu_s"] = time.process_time() - c0
    return rec


def _worker_main(conn, task: str) -> None:
    """Loop of a local worker process: receive a run, execute it, send the record back."""
    # the parent handles Ctrl-C and stops the workers itself; a worker dies with its parent, so a
    # killed batch leaves no worker writing run folders while a --resume takes over the folder
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from analysis.lock import die_with_parent

    die_with_parent()
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):  # parent gone
            return
        if msg is None:
            return
        rec = execute_one(task, *msg)
        try:
            conn.send(rec)
        except (BrokenPipeError, OSError):
            return


# ---------------------------------------------------------------- local supervisor


class _Worker:
    def __init__(self, ctx, task: str):
        parent, child = ctx.Pipe(duplex=True)
        self.proc = ctx.Process(target=_worker_main, args=(child, task), name="stplan-batch-worker")
        self.proc.start()
        child.close()
        self.conn = parent
        self.job: RunSpec | None = None
        self.t_start = 0.0

    def assign(self, spec: RunSpec, run_dir: Path) -> None:
        self.job = spec
        self.t_start = time.monotonic()
        self.conn.send((spec.run_id, str(spec.scenario), spec.overrides, str(run_dir)))

    def stop(self, timeout: float = 5.0) -> None:
        with contextlib.suppress(OSError, BrokenPipeError):
            if self.proc.is_alive() and self.job is None:
                self.conn.send(None)
        self.proc.join(timeout)
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join(timeout)
        self.conn.close()

    def kill(self) -> None:
        if self.proc.is_alive():
            self.proc.kill()
        self.proc.join(10)
        self.conn.close()


def _death_message(exitcode: int | None) -> str:
    if exitcode is None:
        return "worker process vanished"
    if exitcode < 0:
        try:
            name = signal.Signals(-exitcode).name
        except ValueError:
            name = f"signal {-exitcode}"
        return f"worker process died ({name})"
    return f"worker process exited with code {exitcode}"


def _run_local(  # noqa: C901 - legacy, see tests/test_code_style.py
    specs: list[RunSpec],
    task: str,
    run_dir: Callable[[RunSpec], Path],
    workers: int,
    retries: int,
    timeout_s: float,
    on_result: Callable[[dict], None],
    on_running: Callable[[dict], None],
) -> None:
    ctx = mp.get_context("spawn")
    pending: deque[RunSpec] = deque(specs)
    attempts: dict[str, int] = {}
    pool: list[_Worker] = []

    def finish(w: _Worker, rec: dict) -> None:
        rec["attempts"] = attempts[w.job.run_id]
        w.job = None
        on_result(rec)

    try:
        pool = [_Worker(ctx, task) for _ in range(min(workers, len(pending)))]
        while pending or any(w.job is not None for w in pool):
            for i, w in enumerate(pool):
                if w.job is None and pending:
                    if not w.proc.is_alive():  # died while idle (killed from outside): replace it
                        w.kill()
                        pool[i] = w = _Worker(ctx, task)
                    spec = pending.popleft()
                    attempts[spec.run_id] = attempts.get(spec.run_id, 0) + 1
                    _prepare_run_dir(run_dir(spec))
                    w.assign(spec, run_dir(spec))
            on_running({w.job.run_id: w.proc.pid for w in pool if w.job is not None})
            busy = [w for w in pool if w.job is not None]
            ready = set(mp.connection.wait([w.conn for w in busy] + [w.proc.sentinel for w in busy], timeout=1.0))
            for i, w in enumerate(pool):
                spec = w.job
                if spec is None:
                    continue
                rec = None
                died = None
                if w.conn in ready or w.proc.sentinel in ready:
                    try:
                        if w.conn.poll():
                            rec = w.conn.recv()
                    except (EOFError, OSError):
                        pass
                    if rec is None:
                        w.proc.join(5)
                        died = _death_message(w.proc.exitcode)
                elif time.monotonic() - w.t_start > timeout_s:
                    died = f"timeout: the run took longer than run_timeout_s = {timeout_s:g} s and was killed"
                if rec is not None:
                    finish(w, rec)
                    if rec["simulation"] == "not_finished":
                        # a run that raised may leave libsumo half-started: go on in a fresh process
                        w.stop()
                        pool[i] = _Worker(ctx, task)
                    continue
                if died is None:
                    continue
                duration = time.monotonic() - w.t_start
                pid = w.proc.pid
                w.kill()
                finished = is_finished(run_dir(spec))
                if not finished and not died.startswith("timeout") and attempts[spec.run_id] <= retries:
                    # a killed worker (OOM killer, a flaky node) deserves another go, in a new process
                    w.job = None
                    pending.appendleft(spec)
                else:
                    if finished:  # the run itself completed before its worker died: its folder decides
                        sim = _summary_simulation(run_dir(spec))
                        died += " after its run folder was complete"
                    else:
                        sim = "not_finished"
                    finish(w, {
                        "run_id": spec.run_id,
                        "simulation": sim,
                        "error": died,
                        "summary": None,
                        "metrics": {},
                        "duration_s": duration,
                        "worker_pid": pid,
                    })
                pool[i] = _Worker(ctx, task)
    finally:
        for w in pool:
            if w.job is not None:
                w.kill()
            else:
                w.stop()
        on_running({})


def _prepare_run_dir(path: Path) -> None:
    """Clear what an interrupted attempt left; move an incomplete final-named folder aside."""
    partial = path.with_name(path.name + ".partial")
    if partial.exists():
        shutil.rmtree(partial, ignore_errors=True)
    if path.exists() and not is_finished(path):
        stale = path.parent / ".stale"
        stale.mkdir(exist_ok=True)
        os.replace(path, stale / f"{path.name}-{int(time.time())}")


# ---------------------------------------------------------------- Dask executor


def _dask_run(task: str, run_id: str, scenario: str, overrides: dict, run_dir: str) -> dict:
    _prepare_run_dir(Path(run_dir))
    return execute_one(task, run_id, scenario, overrides, run_dir)


def connect_scheduler(address: str):
    """A Dask client of the scheduler at ``address``; :class:`InputError` (one line) when it cannot be reached.

    :func:`run_batch` connects before it creates anything, so that an unreachable scheduler leaves no
    batch folder behind."""
    try:
        from dask.distributed import Client
    except ImportError as exc:  # pragma: no cover - dask is a declared dependency
        raise InputError(f"--scheduler needs dask.distributed ({exc})") from None
    try:
        return Client(address, timeout=DASK_CONNECT_TIMEOUT, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise InputError(f"cannot reach the Dask scheduler at {address!r}: {' '.join(str(exc).split())}; "
                         "nothing was written") from None


def _run_dask(
    specs: list[RunSpec],
    task: str,
    run_dir: Callable[[RunSpec], Path],
    address: str,
    on_result: Callable[[dict], None],
    client=None,
) -> None:
    from dask.distributed import as_completed

    owned = client is None
    if owned:
        client = connect_scheduler(address)
    with client if owned else contextlib.nullcontext(client):
        futures = {}
        for spec in specs:
            fut = client.submit(
                _dask_run, task, spec.run_id, str(spec.scenario), spec.overrides, str(run_dir(spec)),
                key=f"stplan-run-{spec.run_id}", pure=False,
            )
            futures[fut] = spec
        for fut in as_completed(list(futures), loop=client.loop):
            spec = futures[fut]
            try:
                rec = fut.result()
            except Exception as exc:  # KilledWorker, lost connection, ...
                finished = is_finished(run_dir(spec))
                rec = {
                    "run_id": spec.run_id,
                    "simulation": _summary_simulation(run_dir(spec)) if finished else "not_finished",
                    "error": f"{type(exc).__name__}: {' '.join(str(exc).split())}",
                    "summary": None,
                    "metrics": {},
                    "duration_s": None,
                    "worker_pid": None,
                }
            rec["attempts"] = 1
            on_result(rec)
            fut.release()


# ---------------------------------------------------------------- the batch


def inspect_run(run_dir: Path) -> tuple[str, str | None]:
    """State of a run folder: ``("missing" | "ran" | "failed" | "damaged", problem)`` (ran / failed: its simulation's).

    A folder is damaged when its ``summary.json`` does not parse as a JSON object, or a
    parquet file in it has no readable footer (a truncated write, a full disk, a copy that
    went wrong); ``problem`` names the file and the cause.
    """
    p = Path(run_dir) / "summary.json"
    if not p.is_file():
        return "missing", None
    try:
        summary = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        return "damaged", f"{p}: not valid JSON ({' '.join(str(exc).split())})"
    if not isinstance(summary, dict):
        return "damaged", f"{p}: not a JSON object"
    for f in sorted(Path(run_dir).glob("*.parquet")):
        try:
            import pyarrow.parquet as pq

            pq.read_metadata(f)
        except Exception as exc:  # noqa: BLE001 - pyarrow raises several types for a broken file
            return "damaged", f"{f}: unreadable parquet ({' '.join(str(exc).split())[:120]})"
    return ("ran" if simulation_ran(summary, default=True) else "failed"), None


def _summary_simulation(run_dir: Path) -> str:
    """"ran" or "failed" of a finished run folder (a damaged folder counts as failed)."""
    state, _ = inspect_run(run_dir)
    return "ran" if state == "ran" else "failed"


def _base_hashes(sweep: Sweep) -> dict[str, str]:
    """SHA-256 of each base scenario, keyed by its name relative to the sweep (not its absolute path)."""
    return {scenario_label(sweep, p): _sha256(p) for p in sweep.base}


def _check_resume(old: dict, sweep: Sweep, specs: list[RunSpec], base_hashes: dict, out: Path) -> None:
    """A resumed batch must be the same sweep on the same base scenarios (compared by content)."""
    recorded = old.get("base_sha256") or {}
    if recorded != base_hashes:
        # manifests before format 2 keyed the hashes by absolute path: a moved copy has other keys
        same_content = sorted(recorded.values()) == sorted(base_hashes.values())
        if not (same_content and any(os.path.isabs(k) for k in recorded)):
            changed = sorted(k for k in base_hashes if k in recorded and recorded[k] != base_hashes[k])
            if changed:
                raise InputError(f"the base scenario {changed[0]} differs in content from the one the batch in {out} was "
                                 "started with; use a new --out")
            # not a base scenario that changed: the sweep names other ones (was: the first base named as changed)
            added, removed = sorted(set(base_hashes) - set(recorded)), sorted(set(recorded) - set(base_hashes))
            what = "; ".join(p for p in (f"base scenarios added: {', '.join(added)}" if added else "",
                                          f"removed: {', '.join(removed)}" if removed else "") if p)
            raise InputError(f"the sweep {_sweep_name(sweep)} differs from the one the batch in {out} was started with "
                             f"({what}); use a new --out")
    old_ids = {r["run_id"] for r in old.get("runs", [])}
    new_ids = {s.run_id for s in specs}
    if old_ids != new_ids:
        keys = _changed_sweep_keys(old.get("sweep") or {}, sweep.to_dict())
        raise InputError(
            f"the sweep {_sweep_name(sweep)} differs from the one the batch in {out} was started with "
            f"({'changed: ' + ', '.join(keys) + '; ' if keys else ''}{len(new_ids - old_ids)} runs added, "
            f"{len(old_ids - new_ids)} removed); use a new --out"
        )


def _sweep_name(sweep: Sweep) -> str:
    return str(sweep.path) if sweep.path is not None else repr(sweep.name)


def _changed_sweep_keys(old: dict, new: dict) -> list[str]:
    """The sweep's keys (``axes.planner.name``, ``fixed.traffic.warmup_s``, ``replicates``) that differ."""
    out = []
    for k in ("axes", "fixed"):
        a, b = old.get(k) or {}, new.get(k) or {}
        out += [f"{k}.{name}" for name in sorted(set(a) | set(b)) if json.dumps(a.get(name), default=str) != json.dumps(b.get(name), default=str)]
    out += [k for k in ("replicates", "base_seed", "task", "seed_from_scenario") if old.get(k) != new.get(k)]
    return out


def _validate_specs(sweep: Sweep, specs: list[RunSpec]) -> None:
    """Check every distinct run before any starts (the seed alone cannot make a scenario invalid)."""
    from analysis import tasks

    seen: set[str] = set()
    for spec in specs:
        key = json.dumps([str(spec.scenario), {k: v for k, v in spec.overrides.items() if k != "simulation.seed"}],
                         sort_keys=True, default=str)
        if key in seen:
            continue
        seen.add(key)
        try:
            tasks.validate(sweep.task, spec.scenario, spec.overrides)
        except InputError as exc:
            where = sweep.path if sweep.path is not None and sweep.path.is_file() else sweep.name
            raise InputError(f"{where}: {exc}") from None


def _read_old_manifest(work: Path, resume: bool) -> dict | None:
    """The manifest to continue; a damaged one is set aside and rebuilt from the run folders on ``--resume``."""
    try:
        return read_manifest(work)
    except InputError as exc:
        if not resume:
            raise InputError(f"{exc}; pass --resume to rebuild it from the run folders and continue") from None
    aside = work / f"{MANIFEST}.damaged-{int(time.time())}"
    os.replace(work / MANIFEST, aside)
    warnings.warn(f"{work / MANIFEST} was damaged (kept as {aside.name}); it is rebuilt from the sweep and the run "
                  "folders", BatchWarning, stacklevel=3)
    return None


class BatchWarning(UserWarning):
    """Something in a batch folder was repaired or set aside (a damaged manifest, damaged run folders)."""


def _initial_records(specs: list[RunSpec], old: dict | None) -> dict[str, dict]:
    old_records = {r["run_id"]: r for r in (old or {}).get("runs", [])}
    records: dict[str, dict] = {}
    for spec in specs:
        base = {"run_id": spec.run_id, "scenario": str(spec.scenario), "axes": spec.axes, "overrides": spec.overrides}
        prev = old_records.get(spec.run_id, {})
        kept = {k: v for k, v in prev.items() if k not in base and k != "status"}  # an earlier version's status ...
        if prev:
            kept["simulation"] = simulation_of(prev, "pending")  # ... under its current name
        records[spec.run_id] = {**base, "simulation": "pending", "error": None, **kept}
    return records


def _scan_runs(specs: list[RunSpec], records: dict, runs_dir: Path, retry_failed: bool) -> tuple[list[RunSpec], int, list]:
    """Which runs to start; finished ones are counted, damaged ones named (and set aside with ``retry_failed``)."""
    todo: list[RunSpec] = []
    n_skipped = 0
    damaged: list[tuple[str, str]] = []
    for spec in specs:
        d = runs_dir / spec.run_id
        state, problem = inspect_run(d)
        if state == "damaged":
            damaged.append((spec.run_id, problem))
        if retry_failed and state in ("failed", "damaged"):
            # kept, not deleted: a failed run is a result too (it says why it failed)
            stale = runs_dir / ".stale"
            stale.mkdir(exist_ok=True)
            os.replace(d, stale / f"{d.name}-{state}-{int(time.time())}")
            state = "missing"
        rec = records[spec.run_id]
        if state == "missing":
            todo.append(spec)
            rec["simulation"] = "pending"
            continue
        n_skipped += 1
        if state == "damaged":
            rec.update(simulation="failed", error=f"damaged run folder: {problem}; --resume --retry-failed reruns it")
        elif rec.get("simulation") not in ("ran", "failed"):
            rec["simulation"] = state
    return todo, n_skipped, damaged


class _Recorder:
    """Bookkeeping of a running batch: manifest, log, progress bar, warnings and first errors."""

    def __init__(self, out: Path, manifest: dict, records: dict, prev_attempts: dict, bar, progress: bool):
        self.out, self.manifest, self.records, self.prev_attempts = out, manifest, records, prev_attempts
        self.bar, self.progress = bar, progress
        self.metrics: dict[str, dict] = {}
        self.counts: dict[str, int] = {}  # outcomes of the runs of this call (the progress bar)
        self.warnings: dict[str, int] = {}
        self.last_write = time.monotonic()

    def write_manifest(self, force: bool = False) -> None:
        if force or time.monotonic() - self.last_write > _MANIFEST_EVERY_S:
            self.manifest["updated"] = _now()
            self.manifest["runs"] = list(self.records.values())
            atomic_write_json(self.out / MANIFEST, self.manifest)
            self.last_write = time.monotonic()

    def on_result(self, rec: dict) -> None:
        from tqdm import tqdm

        rid = rec["run_id"]
        r = self.records[rid]
        r.update(simulation=rec["simulation"], error=rec.get("error"), duration_s=rec.get("duration_s"), cpu_s=rec.get("cpu_s"),
                 worker_pid=rec.get("worker_pid"), attempts=self.prev_attempts.get(rid, 0) + rec.get("attempts", 1),
                 finished_at=_now())
        r["outcome"] = _record_outcome(rec, self.out / RUNS_DIR / rid)
        if rec.get("traceback"):
            r["traceback"] = rec["traceback"]
        else:
            r.pop("traceback", None)
        run_warnings = list((rec.get("summary") or {}).get("warnings") or ())
        r["warnings"] = run_warnings
        for w in run_warnings:
            self.warnings[w] = self.warnings.get(w, 0) + 1
        self.metrics[rid] = rec.get("metrics") or {}
        log = {k: v for k, v in r.items() if k not in ("overrides", "traceback")}
        with named_errors(self.out / "batch_log.jsonl"), open(self.out / "batch_log.jsonl", "a", encoding="utf-8") as fh:
            fh.write(json.dumps(log, default=str) + "\n")
        outcome = run_outcome(r)
        self.counts[outcome] = self.counts.get(outcome, 0) + 1
        self.bar.update(1)
        self.bar.set_postfix(dict(ordered_counts(self.counts)), refresh=False)
        if rec["simulation"] != "ran" and self.progress:
            tqdm.write(f"run {rid} {rec['simulation'].replace('_', ' ')}: {rec.get('error')}", file=sys.stderr)
        self.write_manifest()

    def on_running(self, running: dict) -> None:
        atomic_write_json(self.out / "running.json", {"updated": _now(), "runs": running})


def _record_outcome(rec: dict, run_dir: Path) -> str | None:
    """The outcome of a finished run: from its worker's record, else from its run folder's summary.json."""
    if rec.get("outcome"):
        return str(rec["outcome"])
    if simulation_of(rec) not in ("ran", "failed"):
        return None
    try:
        return str(json.loads((run_dir / "summary.json").read_text(encoding="utf-8")).get("outcome") or "") or None
    except (OSError, ValueError, AttributeError):
        return None


def _outcome(out: Path, records: dict, n_skipped: int, t0: float, warn: dict, damaged: list) -> BatchOutcome:
    for rid, r in records.items():  # runs finished before this call (a resume, an older manifest)
        if r.get("simulation") in ("ran", "failed") and not r.get("outcome"):
            r["outcome"] = _record_outcome(r, out / RUNS_DIR / rid)
    sims = [r["simulation"] for r in records.values()]
    bad = [(rid, r["simulation"], str(r.get("error") or "")) for rid, r in records.items() if r["simulation"] != "ran"]
    return BatchOutcome(out=out, n_runs=len(records), n_skipped=n_skipped, n_ok=sims.count("ran"),
                        n_failed=sims.count("failed"), n_error=sims.count("not_finished"),
                        wall_s=time.perf_counter() - t0, first_errors=tuple(bad[:FIRST_ERRORS]),
                        warnings=tuple(sorted(warn.items(), key=lambda kv: -kv[1])), damaged=tuple(damaged),
                        outcomes=count_outcomes(run_outcome(r) for r in records.values()))


def _execute_batch(work: Path, sweep: Sweep, specs: list[RunSpec], old: dict | None, opts: dict) -> BatchOutcome:
    """Run the runs that are not finished into the batch folder ``work`` and write its tables."""
    from tqdm import tqdm

    from analysis.tables import write_batch_tables

    t0 = opts["t0"]
    runs_dir = work / RUNS_DIR
    runs_dir.mkdir(parents=True, exist_ok=True)
    records = _initial_records(specs, old)
    todo, n_skipped, damaged = _scan_runs(specs, records, runs_dir, opts["retry_failed"])
    for rid, problem in damaged:
        warnings.warn(f"run {rid}: damaged run folder ({problem}); it counts as failed"
                      + ("" if opts["retry_failed"] else ": --resume --retry-failed reruns it"), BatchWarning, stacklevel=3)
    manifest = {
        "kind": MANIFEST_KIND, "format": MANIFEST_FORMAT, "batch_kind": opts["kind"],
        "created": (old or {}).get("created", _now()), "updated": _now(), "sweep": sweep.to_dict(),
        "base_sha256": opts["base_hashes"], "versions": versions(),
        "executor": {"scheduler": opts["scheduler"]} if opts["scheduler"] else {"workers": opts["workers"]},
        "runs": list(records.values()),
    }
    if sweep.path is not None and sweep.path.is_file() and not (work / "sweep.toml").exists():
        atomic_write_text(work / "sweep.toml", sweep.path.read_text(encoding="utf-8"))
    atomic_write_json(work / MANIFEST, manifest)
    prev_attempts = {r["run_id"]: int(r.get("attempts") or 0) for r in (old or {}).get("runs", [])}
    bar = tqdm(total=len(todo), desc=sweep.name, unit="run", file=sys.stderr, disable=not opts["progress"], dynamic_ncols=True)
    rec = _Recorder(work, manifest, records, prev_attempts, bar, opts["progress"])
    interrupted = False
    try:
        if todo and opts["scheduler"]:
            _run_dask(todo, sweep.task, lambda spec: runs_dir / spec.run_id, opts["scheduler"], rec.on_result,
                      client=opts.get("client"))
        elif todo:
            _run_local(todo, sweep.task, lambda spec: runs_dir / spec.run_id, opts["workers"], opts["retries"],
                       sweep.run_timeout_s, rec.on_result, rec.on_running)
    except KeyboardInterrupt:
        interrupted = True
        raise
    finally:
        bar.close()
        for r in records.values():
            if r["simulation"] == "pending":
                r["simulation"] = "not_finished"
                r["error"] = "interrupted before the run finished" if interrupted else "not run"
        rec.write_manifest(force=True)
        # the tables always reflect what is on disk, also after an interruption
        write_batch_tables(work, manifest, rec.metrics)
    return _outcome(work, records, n_skipped, t0, rec.warnings, damaged)


def _replacement(out: Path, sweep: Sweep, specs: list[RunSpec], opts: dict) -> tuple[Path, dict | None]:
    """The folder where ``--overwrite`` builds the new batch (``<out>.partial``) and what it already holds.

    An interrupted ``--overwrite`` of the same sweep is continued there (its finished runs are
    kept, with a warning); anything else left there is cleared.
    """
    work = partial_path(out)
    old = None
    if (work / MANIFEST).is_file():
        try:
            old = read_manifest(work)
            _check_resume(old, sweep, specs, opts["base_hashes"], work)
        except InputError:
            old = None
    if old is None:
        clear_partial(work)
        work.mkdir()
        write_marker(work, opts["kind"])
    else:
        n = sum(is_finished(work / RUNS_DIR / s.run_id) for s in specs)
        warnings.warn(f"continuing the replacement batch in {work} ({n} runs finished before it was interrupted); "
                      f"{out} stays as it is until it has run to its end", BatchWarning, stacklevel=3)
    return work, old


def run_batch(
    sweep: Sweep,
    out: str | Path,
    workers: int | None = None,
    scheduler: str | None = None,
    resume: bool = False,
    progress: bool = True,
    retries: int | None = None,
    validate: bool = True,
    kind: str = "batch",
    retry_failed: bool = False,
    overwrite: bool = False,
) -> BatchOutcome:
    """Run every run of ``sweep`` into the batch folder ``out`` and write the tables.

    Parameters
    ----------
    sweep : Sweep
    out : path
        Batch folder (see the module docstring): new or empty, or this command's own
        batch with ``resume`` (continue it) or ``overwrite`` (replace it).
    workers : int, optional
        Local worker processes (default: the sweep's ``batch.workers``, else the CPU count).
    scheduler : str, optional
        Address of a Dask scheduler (``tcp://host:8786``); runs go to that cluster.
    resume : bool
        Continue a batch in ``out``: runs already finished are kept as they are. A damaged
        ``manifest.json`` is set aside and rebuilt; damaged run folders are named (and
        count as failed).
    progress : bool
        tqdm progress bar on stderr.
    retries : int, optional
        Restarts of a run whose worker died (default: the sweep's ``batch.retries``).
    validate : bool
        Check every run's overrides and artefacts with the task before starting (InputError
        naming the key, ArtefactError naming the file).
    kind : str
        "batch" or "case-studies" (the output kind, and the manifest's ``batch_kind``).
    retry_failed : bool
        With ``resume``: run again the runs whose simulation failed and the damaged ones
        (their folders are moved to ``runs/.stale/``, not deleted).
    overwrite : bool
        Replace the batch in ``out``: the new batch is built in ``<out>.partial`` and swapped
        in when it has run to its end; until then ``out`` is unchanged.

    Returns
    -------
    BatchOutcome

    Raises
    ------
    InputError
        Bad sweep, folder that is not this command's output, batch without ``resume`` /
        ``overwrite``, changed sweep or base scenario on ``resume``.
    EnvironmentFault
        The folder cannot be written, or another batch runs in it (:mod:`analysis.lock`).
    """

    t0 = time.perf_counter()
    out = Path(out).absolute()  # Dask workers may run in another working directory
    specs = expand(sweep)
    workers = workers or sweep.workers or os.cpu_count() or 1
    if workers < 1:
        raise InputError("--workers must be at least 1")
    if retry_failed and not resume:
        raise InputError("--retry-failed goes with --resume")
    if resume and overwrite:
        raise InputError("--resume continues the batch, --overwrite replaces it: give one of them")
    own = check_out_dir(out, kind, overwrite=overwrite, resume=resume, inputs=[sweep.path, *sweep.base])
    if validate:
        _validate_specs(sweep, specs)
    opts = {"t0": t0, "kind": kind, "retry_failed": retry_failed, "scheduler": scheduler, "workers": workers,
            "retries": sweep.retries if retries is None else retries, "progress": progress,
            "base_hashes": _base_hashes(sweep)}
    with contextlib.ExitStack() as stack:
        if scheduler:  # reached before anything is created: an unreachable scheduler leaves nothing behind
            opts["client"] = stack.enter_context(connect_scheduler(scheduler))
        return _run_batch_in(out, sweep, specs, own, overwrite, resume, kind, opts)


def _run_batch_in(out: Path, sweep: Sweep, specs: list[RunSpec], own: bool, overwrite: bool, resume: bool, kind: str,
                  opts: dict) -> BatchOutcome:
    """:func:`run_batch` once its inputs, its folder and its scheduler are checked."""
    from analysis.lock import BatchLock

    out.mkdir(parents=True, exist_ok=True)
    if output_kind(out) is None:  # before the lock: a second batch sees whose folder this is
        write_marker(out, kind)
    with BatchLock(out, command=f"stplan {kind}"):
        if own and overwrite:
            work, old = _replacement(out, sweep, specs, opts)
        else:
            work = out
            old = _read_old_manifest(work, resume)
            if old is not None and not resume:
                raise InputError(f"{out} already holds a batch; pass --resume to continue it, or --overwrite to replace it")
            if old is not None:
                _check_resume(old, sweep, specs, opts["base_hashes"], out)
        outcome = _execute_batch(work, sweep, specs, old, opts)
        if work != out:
            replace_dir(work, out)
            outcome = dataclasses.replace(outcome, out=out)
    return outcome
