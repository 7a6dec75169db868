"""Where the shipped scenario and sweep files are, and the names inside a batch folder.

The ``scenarios/`` folder sits at the top of the repository (beside ``stplan/``); set
``STPLAN_SCENARIOS`` to use another folder.

A batch folder holds its manifest (:data:`MANIFEST`), one run folder per run under
:data:`RUNS_DIR` and the inputs its runs share under :data:`SHARED_DIR`. The batch
(:mod:`analysis.batch`) and the runs' task (:mod:`analysis.tasks`) both need these names;
they are here, below both, so that neither imports the other for them.
"""
from __future__ import annotations

import os
from pathlib import Path

__all__ = ["scenario_dir", "MANIFEST", "RUNS_DIR", "SHARED_DIR"]

MANIFEST = "manifest.json"  # BATCH/manifest.json: the batch's runs and their outcomes
RUNS_DIR = "runs"  # BATCH/runs/ID: one run folder per run
SHARED_DIR = "shared"  # BATCH/shared: nets and saved warm-up states shared by the runs of a batch


def scenario_dir() -> Path:
    """The folder of the shipped scenarios (``case1..4.toml``, the density sweeps)."""
    env = os.environ.get("STPLAN_SCENARIOS")
    return Path(env) if env else Path(__file__).resolve().parents[1] / "scenarios"
