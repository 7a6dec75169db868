"""Sweep files: a base scenario, the axes to vary, and their expansion into runs.

A sweep file is TOML::

    name = "density-small"
    description = "..."
    base = "case1.toml"            # scenario file, relative to this sweep file
    replicates = 2                 # seeds per condition (ignored if simulation.seed is an axis)
    base_seed = 20250101           # seeds are derived from it, see derive_seeds()
    seed_from_scenario = false     # true: keep each scenario's own seed (one run per condition)
    task = "sumo"                  # what a run is: "sumo" (default) or "synthetic"

    [axes]                         # dotted scenario keys -> values; the runs are the product
    "traffic.flow_veh_h_lane" = [400, 1000, 1600]
    "planner.name" = ["stplan", "sigmoid", "sumo"]
    scenario = ["case1.toml", "case2.toml"]   # optional: the base scenario itself as an axis

    [fixed]                        # overrides applied to every run
    "simulation.duration_s" = 60

    [batch]
    workers = 2                    # default for --workers
    run_timeout_s = 900            # a run taking longer is killed and recorded as failed
    retries = 1                    # re-runs of a run whose worker process died

Unknown keys anywhere are an :class:`~stplan.errors.InputError` naming the key; the
override keys themselves are validated by the task (for SUMO runs:
``sumo_bridge.load_scenario``) before any run starts.

Run identity. A run is the dict of its overrides (``scenario`` included, as the file
name relative to the sweep file, and ``simulation.seed``); its id is the first 12 hex
digits of the SHA-256 of that dict as canonical JSON. So the id does not depend on
the order of axes or values in the file, and a resumed or extended batch recognises its
runs. Seeds are shared by all conditions of one replicate (common random numbers): the
planners of one flow and replicate see the same traffic, which makes paired comparisons
much sharper than independent seeds would. In a batch they also load one saved SUMO state
of their common warm-up, simulated once (``sumo_bridge/traffic_state.py``), so their
traffic is identical up to the moment their trucks first drive differently.
"""
from __future__ import annotations

import hashlib
import itertools
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from stplan.errors import InputError

__all__ = [
    "Sweep",
    "RunSpec",
    "load_sweep",
    "sweep_from_dict",
    "expand",
    "make_run_id",
    "derive_seeds",
    "column_name",
    "scenario_label",
    "SEED_KEY",
    "SCENARIO_AXIS",
]

SEED_KEY = "simulation.seed"
SCENARIO_AXIS = "scenario"
TOP_KEYS = {"name", "description", "base", "replicates", "base_seed", "seed_from_scenario", "task", "axes", "fixed", "batch"}
BATCH_KEYS = {"workers", "run_timeout_s", "retries"}
TASKS = {"sumo", "synthetic"}
MAX_RUNS = 200_000  # a typo in an axis (a range of a million) should fail, not fill the disk

# short column names for the usual axes; anything else gets a name by column_name()
_ALIASES = {
    "planner.name": "planner",
    "simulation.seed": "seed",
    "simulation.lateral_mode": "lateral_mode",
    SCENARIO_AXIS: "scenario",
}


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep.

    Attributes
    ----------
    run_id : str
        Stable id: hash of ``overrides`` (see the module docstring).
    scenario : Path
        The base scenario file of this run (absolute).
    overrides : dict
        Dotted scenario keys -> values, without the ``scenario`` axis; includes the seed.
    axes : dict
        The value of every sweep axis for this run (the ``scenario`` axis as the file stem),
        plus ``replicate`` (0-based) when seeds are derived.
    """

    run_id: str
    scenario: Path
    overrides: dict
    axes: dict


@dataclass(frozen=True)
class Sweep:
    """A validated sweep file.

    Attributes
    ----------
    name, description : str
    path : Path or None
        The sweep file (None for sweeps built in code).
    base : tuple of Path
        Base scenario file(s); more than one when ``scenario`` is an axis.
    axes : tuple of (str, tuple)
        Axis key -> values, in file order (``scenario`` excluded; see ``base``).
    fixed : dict
        Overrides applied to every run.
    replicates : int
        Seeds per condition when ``simulation.seed`` is not an axis.
    base_seed : int
    seed_from_scenario : bool
        Keep the seed written in each scenario file (no seed override, no replicates).
    task : str
        "sumo" (a co-simulation run per run) or "synthetic" (a closed-form stand-in that
        writes a run folder without SUMO; for checking a pipeline or a cluster).
    workers : int or None
        Default worker count.
    run_timeout_s : float
        Wall-clock limit of one run [s]; a run over it is killed and recorded as failed.
    retries : int
        How often a run whose worker process died is started again.
    """

    name: str
    description: str
    path: Path | None
    base: tuple
    axes: tuple
    fixed: dict = field(default_factory=dict)
    replicates: int = 1
    base_seed: int = 0
    task: str = "sumo"
    seed_from_scenario: bool = False
    workers: int | None = None
    run_timeout_s: float = 1800.0
    retries: int = 1

    @property
    def root(self) -> Path:
        """Folder that relative scenario paths are resolved against."""
        return self.path.parent if self.path is not None else Path.cwd()

    def to_dict(self) -> dict:
        """Plain-JSON description (for the manifest)."""
        return {
            "name": self.name,
            "description": self.description,
            "path": str(self.path) if self.path else None,
            "base": [str(p) for p in self.base],
            "axes": {k: list(v) for k, v in self.axes},
            "fixed": dict(self.fixed),
            "replicates": self.replicates,
            "base_seed": self.base_seed,
            "task": self.task,
            "seed_from_scenario": self.seed_from_scenario,
            "run_timeout_s": self.run_timeout_s,
            "retries": self.retries,
        }


def _fail(where: str, msg: str) -> InputError:
    return InputError(f"{where}: {msg}")


def _check_value(where: str, key: str, value: Any) -> Any:
    if isinstance(value, (bool, int, float, str)):
        if isinstance(value, float) and not math.isfinite(value):
            raise _fail(where, f"{key}: value {value!r} is not finite")
        return value
    raise _fail(where, f"{key}: value {value!r} must be a number, a string or a boolean")


def sweep_from_dict(data: Mapping, path: Path | None = None, where: str = "sweep") -> Sweep:  # noqa: C901 - legacy, see tests/test_code_style.py
    """Validate a parsed sweep (the TOML as a dict) and return a :class:`Sweep`.

    Raises
    ------
    InputError
        Unknown or mistyped key, empty axis, duplicate values, missing scenario file.
    """
    unknown = sorted(set(data) - TOP_KEYS)
    if unknown:
        raise _fail(where, f"unknown key {unknown[0]!r} (allowed: {', '.join(sorted(TOP_KEYS))})")
    root = path.parent if path is not None else Path.cwd()
    name = data.get("name", path.stem if path else "sweep")
    if not isinstance(name, str) or not name:
        raise _fail(where, "name must be a non-empty string")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise _fail(where, "description must be a string")
    task = data.get("task", "sumo")
    if task not in TASKS:
        raise _fail(where, f"task: {task!r} is not one of {sorted(TASKS)}")

    axes_raw = data.get("axes", {})
    if not isinstance(axes_raw, Mapping):
        raise _fail(where, "[axes] must be a table of key = [values]")
    fixed_raw = data.get("fixed", {})
    if not isinstance(fixed_raw, Mapping):
        raise _fail(where, "[fixed] must be a table of key = value")

    axes: list[tuple[str, tuple]] = []
    base_files: list[Path] = []
    for key, values in axes_raw.items():
        if not isinstance(values, list) or not values:
            raise _fail(where, f"axes.{key}: must be a non-empty list of values")
        vals = tuple(_check_value(where, f"axes.{key}", v) for v in values)
        if len(set(map(repr, vals))) != len(vals):
            raise _fail(where, f"axes.{key}: duplicate values")
        if key == SCENARIO_AXIS:
            base_files = [_scenario_file(root, v, where, f"axes.{key}") for v in vals]
            continue
        if key in fixed_raw:
            raise _fail(where, f"{key} is both an axis and fixed")
        axes.append((str(key), vals))
    if "base" in data:
        if base_files:
            raise _fail(where, "give either base or axes.scenario, not both")
        base_files = [_scenario_file(root, data["base"], where, "base")]
    if not base_files:
        raise _fail(where, "missing base (the scenario file to vary)")
    fixed = {str(k): _check_value(where, f"fixed.{k}", v) for k, v in fixed_raw.items()}
    if SEED_KEY in fixed:
        raise _fail(where, f"fixed.{SEED_KEY}: seeds come from replicates/base_seed or an axis")

    replicates = data.get("replicates", 1)
    if not isinstance(replicates, int) or isinstance(replicates, bool) or not 1 <= replicates <= 10_000:
        raise _fail(where, "replicates must be an integer in 1..10000")
    base_seed = data.get("base_seed", 0)
    if not isinstance(base_seed, int) or isinstance(base_seed, bool) or base_seed < 0:
        raise _fail(where, "base_seed must be a non-negative integer")

    seed_from_scenario = data.get("seed_from_scenario", False)
    if not isinstance(seed_from_scenario, bool):
        raise _fail(where, "seed_from_scenario must be true or false")
    if seed_from_scenario and (replicates != 1 or SEED_KEY in dict(axes)):
        raise _fail(where, "seed_from_scenario = true allows neither replicates > 1 nor a seed axis")

    batch = data.get("batch", {})
    if not isinstance(batch, Mapping):
        raise _fail(where, "[batch] must be a table")
    unknown = sorted(set(batch) - BATCH_KEYS)
    if unknown:
        raise _fail(where, f"unknown key batch.{unknown[0]} (allowed: {', '.join(sorted(BATCH_KEYS))})")
    workers = batch.get("workers")
    if workers is not None and (not isinstance(workers, int) or workers < 1):
        raise _fail(where, "batch.workers must be a positive integer")
    timeout = batch.get("run_timeout_s", 1800.0)
    if not isinstance(timeout, (int, float)) or isinstance(timeout, bool) or not timeout > 0:
        raise _fail(where, "batch.run_timeout_s must be a positive number")
    retries = batch.get("retries", 1)
    if not isinstance(retries, int) or isinstance(retries, bool) or not 0 <= retries <= 10:
        raise _fail(where, "batch.retries must be an integer in 0..10")

    sweep = Sweep(
        name=name,
        description=description,
        path=path,
        base=tuple(base_files),
        axes=tuple(axes),
        fixed=fixed,
        replicates=replicates,
        base_seed=base_seed,
        task=task,
        seed_from_scenario=seed_from_scenario,
        workers=workers,
        run_timeout_s=float(timeout),
        retries=retries,
    )
    n = n_runs(sweep)
    if n > MAX_RUNS:
        raise _fail(where, f"{n} runs is more than the limit of {MAX_RUNS}; split the sweep")
    return sweep


def _scenario_file(root: Path, value: Any, where: str, key: str) -> Path:
    if not isinstance(value, str) or not value:
        raise _fail(where, f"{key}: must be a scenario file name")
    p = Path(value)
    p = p if p.is_absolute() else (root / p)
    if not p.is_file():
        raise _fail(where, f"{key}: scenario file {value!r} not found (looked at {p})")
    return p.resolve()


def load_sweep(path: str | Path) -> Sweep:
    """Read and validate a sweep file.

    Parameters
    ----------
    path : str or Path
        TOML sweep file.

    Returns
    -------
    Sweep

    Raises
    ------
    InputError
        Missing file, bad TOML, or any invalid key (see :func:`sweep_from_dict`).
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"sweep file {path} not found")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8-sig"))  # a byte-order mark is read
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise InputError(f"sweep file {path} is not a UTF-8 text file (byte {exc.object[exc.start]:#04x} at position "
                         f"{exc.start}): a sweep is a TOML text file") from None
    except OSError as exc:
        raise InputError(f"cannot read sweep file {path}: {exc.strerror}") from None
    return sweep_from_dict(data, path=path.resolve(), where=str(path))


def derive_seeds(base_seed: int, n: int) -> list[int]:
    """``n`` SUMO seeds from one base seed, independent of everything else in the sweep.

    ``numpy.random.SeedSequence`` spreads nearby base seeds into unrelated streams;
    the values fit SUMO's ``--seed`` (a signed 32-bit integer).
    """
    state = np.random.SeedSequence(base_seed).generate_state(n, dtype=np.uint32)
    return [int(s) & 0x7FFFFFFF for s in state]


def make_run_id(identity: Mapping) -> str:
    """Stable id of a run: SHA-256 of its identity dict as canonical JSON, 12 hex digits."""
    text = json.dumps(dict(identity), sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:12]


def n_runs(sweep: Sweep) -> int:
    """Number of runs the sweep expands to."""
    n = len(sweep.base)
    for _, vals in sweep.axes:
        n *= len(vals)
    if SEED_KEY not in dict(sweep.axes) and not sweep.seed_from_scenario:
        n *= sweep.replicates
    return n


def scenario_label(sweep: Sweep, p: Path) -> str:
    """Name of a base scenario in run ids and manifests: relative to the sweep's folder, else the file name.

    It does not depend on where the project lies, so a moved copy of a batch resumes.
    """
    return _scenario_label(sweep, p)


def _scenario_label(sweep: Sweep, p: Path) -> str:
    try:
        return str(p.relative_to(sweep.root.resolve()))
    except ValueError:  # outside the sweep's folder: the name alone keeps ids independent of where the files live
        return p.name


def expand(sweep: Sweep) -> list[RunSpec]:
    """All runs of a sweep, in a deterministic order (scenario, axes in file order, replicate).

    Returns
    -------
    list of RunSpec
    """
    keys = [k for k, _ in sweep.axes]
    value_lists = [vals for _, vals in sweep.axes]
    seed_is_axis = SEED_KEY in keys or sweep.seed_from_scenario
    seeds = [None] if seed_is_axis else derive_seeds(sweep.base_seed, sweep.replicates)
    runs: list[RunSpec] = []
    seen: set[str] = set()
    for scen in sweep.base:
        label = _scenario_label(sweep, scen)
        for combo in itertools.product(*value_lists):
            for rep, seed in enumerate(seeds):
                overrides = dict(sweep.fixed)
                overrides.update(zip(keys, combo))
                axes = {k: v for k, v in zip(keys, combo)}
                if not seed_is_axis:
                    overrides[SEED_KEY] = seed
                    axes["replicate"] = rep
                    axes[SEED_KEY] = seed
                if len(sweep.base) > 1:
                    axes = {SCENARIO_AXIS: scen.stem, **axes}
                identity = {SCENARIO_AXIS: label, "task": sweep.task, **overrides}
                rid = make_run_id(identity)
                if rid in seen:  # cannot happen without a hash collision; never silently merge runs
                    raise InputError(f"two runs of sweep {sweep.name} share the id {rid}")
                seen.add(rid)
                runs.append(RunSpec(run_id=rid, scenario=scen, overrides=dict(sorted(overrides.items())), axes=axes))
    return runs


def column_name(key: str, taken: set[str] | None = None) -> str:
    """Short table column for an axis key: ``planner.name`` -> ``planner``,
    ``traffic.flow_veh_h_lane`` -> ``flow_veh_h_lane``, else the key with dots as ``_``
    when the last part alone would clash with another column."""
    if key in _ALIASES:
        return _ALIASES[key]
    last = key.rsplit(".", 1)[-1]
    if taken is not None and last in taken:
        return key.replace(".", "_")
    return last
