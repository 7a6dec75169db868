"""``stplan replay RUN_DIR``: rerun a finished run from its own folder and check the result.

A run folder holds everything its run needs (``sumo_bridge/runfolder.py``): the resolved
scenario (seed included), the net (``net_file``, a copy inside the results tree) and the
saved warm-up state it started from (``state_file``), both named in ``summary.json``
relative to the folder. :func:`replay_run` reruns the scenario from exactly these files,
with libsumo or, with ``gui``, in sumo-gui over traci, and compares the rerun's
``summary.json`` with the recorded one: the same keys with the same values, except the
keys in :data:`NOT_COMPARED` (wall-clock timings and paths, which differ by nature; the
contents behind the paths are compared through ``net_sha256`` and ``state_sha256``).

The rerun is deterministic because every run starts from a saved state (SUMO's RNG state
included) and the truck's planner and roll model have no randomness; libsumo, sumo and
sumo-gui gave identical runs from the same state (``docs/sumo_notes.md#saved-states``).
"""
from __future__ import annotations

import json
import math
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from stplan.errors import InputError, SimulationError

from .runfolder import simulation_of, simulation_ran
from .session import GuiOptions

__all__ = ["NOT_COMPARED", "ReplayResult", "compare_summaries", "replay_run"]

#: keys of summary.json the replay does not compare, and why
NOT_COMPARED: dict[str, str] = {
    "wall_time_s": "wall-clock time of the run",
    "wall_s": "wall-clock times of its phases (set-up, warm-up, loop)",
    "plan_compute_s": "wall-clock time of the planner calls",
    "plan_check_s": "wall-clock time of the plan-level checks",
    "run_dir": "path of the run folder",
    "net_file": "path of the net (its content is compared: net_sha256)",
    "state_file": "path of the saved state (its content is compared: state_sha256)",
    "traceback": "a failed run's Python traceback (source paths and line numbers)",
}


@dataclass(frozen=True)
class ReplayResult:
    """What :func:`replay_run` found.

    Attributes
    ----------
    run_dir : Path
        The finished run that was replayed.
    out_dir : Path or None
        The rerun's run folder (None when it was a temporary folder, removed afterwards).
    differences : list of str
        One entry per key that differs (empty: the rerun matched).
    compared : int
        Keys compared.
    """

    run_dir: Path
    out_dir: Path | None
    differences: list
    compared: int

    @property
    def ok(self) -> bool:
        return not self.differences


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return type(a) is type(b) and a == b


def compare_summaries(recorded: dict, rerun: dict) -> tuple[list[str], int]:
    """Differences between two summaries (as read from ``summary.json``), and the number of keys compared.

    Keys in :data:`NOT_COMPARED` are skipped; a key present in only one of them is a difference.
    An earlier version's ``status`` is compared as the ``simulation`` it means ("ok" = "ran").
    """
    recorded, rerun = _current_keys(recorded), _current_keys(rerun)
    keys = sorted((set(recorded) | set(rerun)) - set(NOT_COMPARED))
    diffs = []
    for k in keys:
        if k not in recorded or k not in rerun:
            diffs.append(f"{k} ({'only in the rerun' if k not in recorded else 'missing in the rerun'})")
        elif not _same(recorded[k], rerun[k]):
            diffs.append(f"{k} (recorded {recorded[k]!r}, rerun {rerun[k]!r})")
    return diffs, len(keys)


def _current_keys(summary: dict) -> dict:
    """``summary`` with an earlier version's ``status`` under its current name, ``simulation``."""
    if not isinstance(summary, dict) or "status" not in summary or "simulation" in summary:
        return summary
    out = {k: v for k, v in summary.items() if k != "status"}
    out["simulation"] = simulation_of(summary)
    return out


def _read_summary(run_dir: Path) -> dict:
    try:
        return json.loads((run_dir / "summary.json").read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"{run_dir} is not a finished run folder (no summary.json)") from None
    except json.JSONDecodeError as exc:
        raise InputError(f"{run_dir / 'summary.json'} is not valid JSON ({exc})") from None


def _inputs(run_dir: Path, recorded: dict):
    """The run's net and state files, checked."""
    from .traffic_state import RunInputs

    if "net_file" not in recorded:
        raise InputError(f"{run_dir}/summary.json names no net_file: the run was made before run folders kept their net "
                         "and saved traffic state; run it again with stplan simulate")
    net = run_dir / recorded["net_file"]
    if not net.is_file():
        raise InputError(f"the run's net {net} is missing (summary.json: net_file = {recorded['net_file']!r})")
    _check_content(net, recorded.get("net_sha256"), "net")
    state = None
    if recorded.get("warmup_source") == "state":
        state = run_dir / recorded.get("state_file", "")
        if not state.is_file():
            raise InputError(f"the run's saved traffic state {state} is missing "
                             f"(summary.json: state_file = {recorded.get('state_file')!r})")
        _check_content(state, recorded.get("state_sha256"), "saved traffic state")
    return RunInputs(net_file=net, state_file=state)


def _check_content(path: Path, sha256: str | None, what: str) -> None:
    """The run's input file is the one it ran with (its sha256) and readable XML; else one line naming the fault.

    A damaged net or state made the rerun fail and the replay report "differs in 96 of 102 keys"."""
    import hashlib

    data = path.read_bytes()
    broken = _xml_problem(path, data)
    if sha256 and hashlib.sha256(data).hexdigest() != sha256:
        raise InputError(f"the run's {what} {path} is not the file the run used (its sha256 differs from the one in "
                         f"summary.json){': ' + broken if broken else ''}; the run cannot be replayed from it")
    if broken:
        raise InputError(f"the run's {what} {path} is damaged: {broken}; the run cannot be replayed from it")


def _xml_problem(path: Path, data: bytes) -> str:
    """Why ``data`` (XML, gzipped for a ``.gz`` name) cannot be parsed; "" if it can."""
    import gzip
    import xml.etree.ElementTree as ET
    import zlib

    if path.name.endswith(".gz"):
        try:
            data = gzip.decompress(data)
        except (OSError, EOFError, zlib.error) as exc:
            return f"not a readable gzip file ({' '.join(str(exc).split())})"
    try:
        ET.fromstring(data)
    except ET.ParseError as exc:
        return f"not valid XML ({exc})"
    return ""


def _check_out(run_dir: Path, out_dir: Path) -> None:
    a, b = run_dir.resolve(), out_dir.resolve()
    if a == b or a in b.parents:
        raise InputError(f"--out {out_dir} must not be the replayed run folder or lie inside it")


def replay_run(run_dir: str | Path, out_dir: str | Path | None = None, gui: GuiOptions | None = None,
               progress: bool = False, overwrite: bool = False) -> ReplayResult:
    """Rerun a finished run from its folder and compare the summaries.

    Parameters
    ----------
    run_dir : path
        A finished run folder (``stplan simulate`` or a batch's ``runs/ID``).
    out_dir : path, optional
        Run folder for the rerun (an earlier run folder there is replaced only with
        ``overwrite``); default a temporary folder that is
        removed after the comparison.
    gui : GuiOptions, optional
        Show the rerun in sumo-gui (traci) with these options; default libsumo, no window.
    progress : bool
        Progress bar on stderr.
    overwrite : bool
        Replace an earlier run folder at ``out_dir`` (the rule of ``stplan simulate --overwrite``).

    Returns
    -------
    ReplayResult

    Raises
    ------
    InputError
        ``run_dir`` is not a finished, replayable run folder, or ``out_dir`` lies inside it.
    """
    from .loop import run_scenario
    from .scenario import load_scenario

    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise InputError(f"run folder {run_dir} does not exist")
    recorded = _read_summary(run_dir)
    if not (run_dir / "scenario.toml").is_file():
        raise InputError(f"{run_dir} has no scenario.toml: not a run folder")
    sc = load_scenario(run_dir / "scenario.toml")
    inputs = _inputs(run_dir, recorded)
    tmp = None
    if out_dir is None:
        tmp = Path(tempfile.mkdtemp(prefix="stplan-replay-"))
        target = tmp / run_dir.name
    else:
        target = Path(out_dir)
        _check_out(run_dir, target)
    try:
        rerun = run_scenario(sc, target, progress=progress, gui=gui or False, inputs=inputs, overwrite=overwrite)
        if not simulation_ran(rerun) and simulation_ran(recorded):
            # the cause, not the 96 keys a failed summary lacks
            raise SimulationError(f"the replay of {run_dir} failed: {rerun.get('error')}")
        diffs, n = compare_summaries(recorded, _read_summary(target))
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    return ReplayResult(run_dir, None if tmp is not None else target, diffs, n)


def check(result: ReplayResult) -> str:
    """The one-line verdict of a replay; raises :class:`SimulationError` when the summaries differ."""
    if not result.ok:
        shown = "; ".join(result.differences[:4]) + ("; ..." if len(result.differences) > 4 else "")
        raise SimulationError(f"the replay of {result.run_dir} differs from its summary.json in "
                              f"{len(result.differences)} of {result.compared} keys: {shown}")
    where = f"; the rerun is in {result.out_dir}" if result.out_dir is not None else ""
    return (f"replay of {result.run_dir}: the same summary ({result.compared} keys equal; not compared: "
            f"{', '.join(NOT_COMPARED)}){where}")
