"""Run folders, written atomically.

Layout of ``OUT``::

    OUT/summary.json        written last; "simulation": "ran" | "failed" (+ "error"); "outcome"
    OUT/summary_fields.json meaning and unit of every summary key
    OUT/timeseries.parquet  one row per SUMO step
    OUT/events.jsonl        decision, plan (with candidates), lane-change start/end/abort, collisions
    OUT/scenario.toml       the resolved scenario (every field, overrides applied, the seed)
    OUT/versions.json       stplan, SUMO, python, numpy, artefact ids
    OUT/columns.json        meaning and unit of every time-series column
    OUT/routes.rou.xml      the run's SUMO route file (the truck's type; with no saved state the
                            whole demand); sumo.log SUMO's messages
    OUT/run.sumocfg         SUMO configuration of the run: `sumo-gui -c OUT/run.sumocfg` opens its
                            road and traffic (relative paths; sumo_bridge/sumocfg.py)
    OUT/tripinfo.parquet    SUMO's tripinfo of every vehicle (outputs.tripinfo, default on)
    OUT/ssm.xml, ssm.parquet  the truck's SSM device log and its conflicts (outputs.ssm, default on)
    OUT/fcd.parquet         SUMO floating-car data (outputs.fcd = true)
    OUT/nets/*.net.xml      the net (a single run; a batch keeps one copy in BATCH/shared/nets)
    OUT/states/<key>/       the saved warm-up state the run loaded (a single run; a batch keeps
                            one per (flow, seed) in BATCH/shared/states; sumo_bridge/traffic_state.py)

``summary.json`` names the net and the state relative to the folder (``net_file``,
``state_file``), so a results tree can be moved and every run in it replayed by itself
(``stplan replay OUT``, :mod:`sumo_bridge.replay`); nothing points into the user's net cache.

Everything is built in ``OUT.partial`` (with the marker file ``.stplan-output.json`` that
says it is a run folder, :mod:`stplan.outdir`) and moved to ``OUT`` at the end, for a failed
run too (its summary then says ``"simulation": "failed"`` and why), so a folder called ``OUT`` is
never half-written. When ``OUT`` already holds a successful run (a rerun with
``--overwrite``), a failed rerun does not replace it: the failed run folder goes to
``OUT.failed`` beside it. A crash that kills the process leaves only ``OUT.partial``; batch
runners treat a folder without ``summary.json`` as not done. :meth:`RunFolder.discard`
removes the partial folder when the run cannot be written at all (a full disk).
"""
from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path
from typing import Any

from stplan.errors import EnvironmentFault
from stplan.io import atomic_path, atomic_write_json, atomic_write_text, to_jsonable
from stplan.outdir import clear_partial, partial_path, replace_dir, write_marker

__all__ = ["RunFolder", "is_good_run", "SIMULATION_STATES", "simulation_of", "simulation_ran"]

#: Values of ``simulation``: in ``summary.json`` "ran" or "failed"; a batch's manifest and tables add
#: "not_finished" (no run folder was completed: the worker died, a timeout, an interruption) and "pending"
SIMULATION_STATES = ("ran", "failed", "not_finished", "pending")
#: ``status`` of earlier versions (summary.json, manifest.json, results_*.parquet) -> ``simulation``
_LEGACY_STATUS = {"ok": "ran", "failed": "failed", "error": "not_finished", "pending": "pending"}


def simulation_of(record: Any, default: str | None = None) -> str | None:
    """Whether a run's simulation ran: its ``simulation`` value, or that of the ``status`` an earlier version wrote.

    Parameters
    ----------
    record : mapping
        A ``summary.json``, a run record of a batch's ``manifest.json`` or a table row.
    default : str, optional
        When the record has neither key.

    Returns
    -------
    str or None
        One of :data:`SIMULATION_STATES` (an unknown old value is passed on as it is).
    """
    if not hasattr(record, "get"):
        return default
    new, old = record.get("simulation"), record.get("status")
    if isinstance(new, str):
        return new
    if isinstance(old, str):  # a folder written by an earlier version
        return _LEGACY_STATUS.get(old, old)
    return default


def simulation_ran(record: Any, default: bool = False) -> bool:
    """The run's simulation ran to its end (``simulation == "ran"``, or an earlier version's ``status == "ok"``)."""
    return simulation_of(record, "ran" if default else None) == "ran"


def is_good_run(folder: str | os.PathLike) -> bool:
    """True when ``folder`` holds a complete run folder whose simulation ran (:func:`simulation_ran`; a summary
    with neither ``simulation`` nor an earlier version's ``status`` counts as ran)."""
    try:
        summary = json.loads((Path(folder) / "summary.json").read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return False
    return isinstance(summary, dict) and simulation_ran(summary, default=True)


def _is_empty_dir(path: Path) -> bool:
    try:
        return path.is_dir() and not path.is_symlink() and next(path.iterdir(), None) is None
    except OSError:
        return False


class RunFolder:
    """Writer of one run folder (see the module docstring).

    Parameters
    ----------
    out_dir
        Final folder.
    overwrite
        An existing folder of that name may be replaced when the run finishes (by a
        successful run, or by a failed one when it holds no successful run itself).
        Without it an existing folder is never touched.
    """

    def __init__(self, out_dir: str | os.PathLike, overwrite: bool = False):
        self.final = Path(out_dir)
        self.overwrite = overwrite
        self.dir = partial_path(self.final)
        clear_partial(self.dir)
        self.dir.mkdir(parents=True)
        write_marker(self.dir, "run")
        self._events = open(self.dir / "events.jsonl", "w", encoding="utf-8")
        self.n_events = 0

    def event(self, kind: str, time: float | None, **data: Any) -> None:
        """Append one event line ``{"event": kind, "time": t, ...}``."""
        rec = {"event": kind, "time": None if time is None else round(float(time), 6), **data}
        self._events.write(json.dumps(to_jsonable(rec), separators=(",", ":")) + "\n")
        self._events.flush()
        self.n_events += 1

    def write_json(self, name: str, obj: Any) -> None:
        atomic_write_json(self.dir / name, obj)

    def write_text(self, name: str, text: str) -> None:
        atomic_write_text(self.dir / name, text)

    def write_table(self, name: str, df) -> None:
        """Write a pandas DataFrame as parquet."""
        with atomic_path(self.dir / name) as tmp:
            df.to_parquet(tmp, index=False)

    def destination(self, ok: bool) -> Path:
        """Where the finished folder goes: ``OUT``, or ``OUT.failed`` for a failed run when ``OUT``
        holds a successful run that must not be replaced."""
        if not ok and self.final.exists() and is_good_run(self.final):
            return self.final.with_name(self.final.name + ".failed")
        return self.final

    def finish(self, summary: dict[str, Any]) -> Path:
        """Write ``summary.json`` and move the folder into place (:meth:`destination`). Returns where it went."""
        self.close()
        dest = self.destination(simulation_ran(summary, default=True))
        atomic_write_json(self.dir / "summary.json", summary)
        if dest.exists() and not self.overwrite and dest == self.final and not _is_empty_dir(dest):
            # an empty folder (the one the user named, checked empty before the run) is simply replaced;
            # anything else that appeared there is not, and the new run is set aside under a name of its own
            # (the caller removes the .partial folder, so the run would be lost there)
            kept = self.final.with_name(f"{self.final.name}.run-{os.getpid()}-{int(time.time())}")
            os.replace(self.dir, kept)
            raise EnvironmentFault(f"{dest} appeared while the run was running (another process writes there?); "
                                   f"the new run is kept in {kept}")
        if dest != self.final:
            clear_partial(dest)  # an earlier failed rerun kept aside (a run folder) goes
        replace_dir(self.dir, dest)
        return dest

    def discard(self) -> None:
        """Remove the partial folder (the run could not be written; nothing of it is kept)."""
        self.close()
        shutil.rmtree(self.dir, ignore_errors=True)

    def close(self) -> None:
        if not self._events.closed:
            try:
                self._events.close()
            except OSError:  # a full disk fails the last flush: the caller decides what to keep
                pass
