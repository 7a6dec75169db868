"""What one run of a batch is: the functions a worker process executes.

Two tasks:

``sumo``
    ``sumo_bridge.load_scenario(scenario, overrides)`` + ``sumo_bridge.run_scenario``: one
    co-simulation, one libsumo per process (libsumo is a process-global singleton and not
    thread-safe, docs/sumo_notes.md#one-libsumo-per-process; hence the lock below for Dask workers that run
    several threads). A run folder of a batch (``BATCH/runs/ID``) keeps its net and its saved
    warm-up state in ``BATCH/shared/`` (:data:`analysis.paths.SHARED_DIR`): one copy of each net, and one
    state per traffic configuration, made by the first run of its (flow, seed) group that
    needs it and loaded by the others, whichever worker process runs them
    (:mod:`sumo_bridge.traffic_state`).
``synthetic``
    A closed-form stand-in that writes a run folder (``summary.json``) without any
    simulator. It exists to check a pipeline or a cluster set-up (``stplan batch`` against
    a new Dask scheduler) in seconds, and it knows four explicit override keys for that:
    ``synthetic.work_s`` (CPU-bound busy work of that many seconds), ``synthetic.raise``
    (the run raises), ``synthetic.fail`` (the run folder says the simulation failed, as the
    bridge's does) and ``synthetic.exit_code`` (the worker process exits hard, as a crashing
    native library would), and ``synthetic.outcome`` (the outcome its summary reports;
    default success or no_change). Its metrics are made up from the seed and mean nothing.

Both import their heavy modules inside the function, so that only worker processes load
SUMO and torch.
"""
from __future__ import annotations

import os
import threading
import time
import warnings
from pathlib import Path

import numpy as np

from stplan.errors import InputError
from stplan.io import atomic_dir, atomic_write_json

from analysis.paths import MANIFEST, RUNS_DIR, SHARED_DIR

__all__ = ["validate", "execute"]

# libsumo allows one simulation per process; a Dask worker with several threads must not
# run two at once
_SIM_LOCK = threading.Lock()
_SYNTHETIC_KEYS = {"synthetic.work_s", "synthetic.raise", "synthetic.fail", "synthetic.exit_code", "synthetic.outcome"}


def validate(task: str, scenario: Path, overrides: dict) -> None:
    """Check that a run's overrides are valid before any run starts.

    Raises
    ------
    InputError
        Naming the bad key (from ``sumo_bridge.load_scenario`` for SUMO runs).
    ArtefactError, EnvironmentFault
        SUMO runs: an artefact the scenario needs is broken, SUMO is not installed
        (:func:`sumo_bridge.preflight.check_scenario`).
    """
    if task == "sumo":
        import sumo_bridge
        from sumo_bridge.preflight import check_scenario

        # artefacts loadable, SUMO installed: a batch fails before its first run, not in every run
        check_scenario(sumo_bridge.load_scenario(scenario, overrides))
    elif task == "synthetic":
        for key, value in overrides.items():
            if key.startswith("synthetic.") and key not in _SYNTHETIC_KEYS:
                raise InputError(f"unknown key {key!r} for the synthetic task (known: {sorted(_SYNTHETIC_KEYS)})")
        if not scenario.is_file():
            raise InputError(f"scenario {scenario} not found")
    else:
        raise InputError(f"unknown task {task!r}")


def execute(task: str, scenario: str, overrides: dict, out_dir: str) -> dict:
    """Run one run in this process and write its run folder ``out_dir``.

    Returns
    -------
    dict
        The run's summary (``summary.json``).
    """
    with _SIM_LOCK:
        if task == "sumo":
            return _run_sumo(Path(scenario), overrides, Path(out_dir))
        if task == "synthetic":
            return _run_synthetic(Path(scenario), overrides, Path(out_dir))
        raise InputError(f"unknown task {task!r}")


def shared_dir(out_dir: Path) -> Path | None:
    """``BATCH/shared`` for a run folder ``BATCH/runs/ID`` of a batch, else None (the run keeps its own inputs)."""
    batch = Path(out_dir).absolute().parent.parent
    if Path(out_dir).absolute().parent.name == RUNS_DIR and (batch / MANIFEST).is_file():
        return batch / SHARED_DIR
    return None


def _run_sumo(scenario: Path, overrides: dict, out_dir: Path) -> dict:
    import sumo_bridge
    from sumo_bridge.traffic_state import RunInputs

    scen = sumo_bridge.load_scenario(scenario, overrides)
    with warnings.catch_warnings():
        # the run's warnings are in its summary ("warnings"); the batch prints them once, one line each
        warnings.simplefilter("ignore")
        return sumo_bridge.run_scenario(
            scen, out_dir, progress=False, inputs=RunInputs(shared_dir=shared_dir(out_dir))
        )


def _busy(seconds: float) -> float:
    # CPU-bound on purpose (a sleep would make any pool look perfectly parallel)
    t_end = time.perf_counter() + seconds
    acc = 0.0
    x = np.linspace(0.0, 1.0, 2000)
    while time.perf_counter() < t_end:
        acc += float(np.sin(x).sum())
    return acc


def _run_synthetic(scenario: Path, overrides: dict, out_dir: Path) -> dict:
    seed = int(overrides.get("simulation.seed", 0))
    if overrides.get("synthetic.raise"):
        raise RuntimeError("synthetic run asked to fail (synthetic.raise)")
    work = float(overrides.get("synthetic.work_s", 0.0))
    t0 = time.perf_counter()
    # like a real run, the folder is built in <out_dir>.partial while the run works
    with atomic_dir(out_dir, kind="run") as tmp:
        code = overrides.get("synthetic.exit_code")
        if code is not None:
            _busy(work / 2)
            os._exit(int(code))  # noqa: SLF001 - the point: die without cleanup, like a segfault
        _busy(work)
        rng = np.random.default_rng(seed)
        flow = float(overrides.get("traffic.flow_veh_h_lane", 1000.0))
        failed = bool(overrides.get("synthetic.fail"))
        executed = bool(rng.random() > flow / 4000.0)
        outcome = "failed" if failed else str(overrides.get("synthetic.outcome") or ("success" if executed else "no_change"))
        summary = {
            "planner": str(overrides.get("planner.name", "stplan")),
            "simulation": "failed" if failed else "ran",
            "task": "synthetic",
            "outcome": outcome,
            "lane_change_executed": executed,
            "collisions": 0,
            "ltr_max": float(0.3 + 0.1 * rng.random()),
            "min_gap_m": float(5.0 + 50.0 * rng.random() * 1000.0 / flow),
            "wall_time_s": time.perf_counter() - t0,
            "error": "synthetic run asked to fail (synthetic.fail)" if failed else None,
            "scenario": {"file": str(scenario), "overrides": overrides},
        }
        atomic_write_json(tmp / "summary.json", summary)
    return summary
