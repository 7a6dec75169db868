"""Where the shipped scenario and sweep files are.

The ``scenarios/`` folder sits at the top of the repository (beside ``stplan/``); set
``STPLAN_SCENARIOS`` to use another folder.
"""
from __future__ import annotations

import os
from pathlib import Path

__all__ = ["scenario_dir"]


def scenario_dir() -> Path:
    """The folder of the shipped scenarios (``case1..4.toml``, the density sweeps)."""
    env = os.environ.get("STPLAN_SCENARIOS")
    return Path(env) if env else Path(__file__).resolve().parents[1] / "scenarios"
