"""The co-simulation runner: SUMO traffic, the truck's controller and the embedded roll model.

The runner is thin on purpose; the parts it connects are typed and tested on their own:

* :func:`sumo_bridge.setup.prepare_run` makes the run's fixed inputs (:class:`~sumo_bridge.setup.RunSetup`:
  the net, the saved warm-up, the routes, SUMO's command line) before SUMO starts;
* :func:`sumo_bridge.insertion.insert_vehicles` puts the truck and the scripted vehicles on
  the road (an *invalid scenario* if SUMO cannot realise it);
* every SUMO step (default 0.05 s) the loop **observes** the truck's neighbours
  (:class:`sumo_bridge.observe.Observer`), lets the truck's **controller** act
  (:mod:`sumo_bridge.controller`: the stplan policy and the roll model, or SUMO's own lane
  change for the ``sumo`` planner), **steps** SUMO, polls its collisions
  (:class:`~sumo_bridge.record.CollisionWatch`: a collision of the truck ends the run, logged
  the moment SUMO reports it) and **records** one row (:func:`sumo_bridge.rows.step_row`);
* everything the run produced is in one :class:`~sumo_bridge.record.RunRecord`, which
  :func:`sumo_bridge.summary.summarise` turns into ``summary.json``.

The run ends at the first of: the scenario's duration (a manoeuvre under way then is driven
to its end and its after_change_s, for at most :data:`MAX_OVERRUN_S` longer), the road's end,
after_change_s after the change, the truck standing for :data:`STOPPED_S`, a collision, or
the roll model's terminal state (rollover, jackknife, loss of path: results of the run).
``docs/architecture.md`` has a picture of the data flow.
"""
from __future__ import annotations

import math
import time as _time
import traceback
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from stplan.errors import EnvironmentFault, InputError, SimulationError, StplanError
from stplan.outdir import describe_os_error, is_environment_error
from stplan.services import PathSource

from .controller import PolicyTruck, SumoTruck, make_truck
from .demand import EGO_ID
from .detectors import write_traffic
from .fleetrun import Fleet, trucks_table
from .insertion import ScriptQueue, insert_vehicles, road_position
from .observe import Observer
from .outputs import write_sumo_outputs
from .record import CollisionWatch, RunRecord
from .rows import step_row
from .runfolder import RunFolder
from .scenario import Scenario, dump_toml, scenario_to_dict
from .session import GUI_VIEW, GuiOptions, SumoSession, first_error_line
from .setup import RunSetup, prepare_run
from .truckparts import ROAD_END_MARGIN, observer_of, path_source
from .truckspec import TruckSpec
from .summary import SUMMARY_FIELDS, TIMESERIES_COLUMNS, failed_summary, summarise, timeseries_frame, versions
from .traffic_state import RunInputs, warmup_steps

__all__ = ["run_scenario", "warm_up", "RunWarning", "ROAD_END_MARGIN", "MAX_OVERRUN_S", "STOPPED_S"]

STOPPED_S = 5.0  # a truck standing this long ends the run [s]
#: a lane change (or abort) under way when the scenario's duration is reached is driven to its
#: end and its after_change_s, for at most this much longer [s]
MAX_OVERRUN_S = 30.0
GUI_ZOOM = 500.0  # sumo-gui zoom that shows about 500 m of road around the truck [%]
GUI_AHEAD_M = 150.0  # sumo-gui centres the view this far ahead of the truck [m]


@dataclass
class _Watch:
    """What the loop keeps between steps: the lanes its rows record, and what it remembers to end the run
    and to log SUMO's braking."""

    row_lanes: tuple[tuple[str, int], ...]  # (("origin", lane), ("target", lane)): whose neighbours each row records
    standing_since: float = math.nan  # SUMO time the truck came to a stand (NaN: it moves)
    sumo_braking: bool = False  # SUMO brakes the truck beyond its service deceleration


def _end_reason(setup: RunSetup, t: float, obs, truck, watch: _Watch) -> str:
    """Why the run ends before the step at ``t`` ("" if it goes on)."""
    if obs.x > setup.road_end - ROAD_END_MARGIN:
        return "road_end"
    if math.isfinite(truck.t_done) and t - truck.t_done >= setup.sc.simulation.after_change_s:
        return "after_change"
    if obs.speed < 0.1 and not truck.drive.active:
        watch.standing_since = t if math.isnan(watch.standing_since) else watch.standing_since
    else:
        watch.standing_since = math.nan
    return "stopped" if t - watch.standing_since >= STOPPED_S else ""


def _watch_braking(setup: RunSetup, rec: RunRecord, t: float, obs, truck, watch: _Watch) -> None:
    """Log SUMO's own braking of the truck beyond the service deceleration (an emergency), with its cause."""
    sc = setup.sc
    hard = obs.accel < -(sc.policy.service_decel_mps2 + 0.05) and not truck.drive.active
    if hard and not watch.sumo_braking:
        ld = obs.leader(sc.ego.lane)
        cause = f"SUMO car following behind {ld.id} at {ld.gap:.1f} m, {ld.speed:.1f} m/s" if ld.present else "SUMO"
        rec.event("emergency_braking", t, decel=-obs.accel, cause=cause, by="sumo")
    watch.sumo_braking = hard


def _step(api, setup: RunSetup, rec: RunRecord, observer: Observer, truck: PolicyTruck | SumoTruck,
          collisions: CollisionWatch, watch: _Watch, t: float, fleet: Fleet | None = None) -> bool:
    """The SUMO step from time ``t`` of the co-simulation; False when the ego's run ends.

    ``fleet``: the automated trucks of the flow act after the ego, before SUMO's step, and
    count their collisions and tallies after it.
    """
    dt = setup.sc.simulation.step_s
    try:
        obs = observer.observe()
    except Exception as exc:  # the ego left the simulation
        raise SimulationError(f"the ego left the simulation at t = {t:.2f} s ({' '.join(str(exc).split())})") from None
    rec.end_reason = _end_reason(setup, t, obs, truck, watch)
    if rec.end_reason:
        return False
    _watch_braking(setup, rec, t, obs, truck, watch)
    go_on, record = truck.act(t, obs, fleet.claims(t, truck.vid) if fleet is not None else ())
    hit = 0
    if go_on:
        if fleet is not None:
            fleet.before_step(t)
        api.simulationStep()
        hit = collisions.poll(api, rec)
        if fleet is not None:
            fleet.after_step(t + dt)
    drive = truck.drive
    sumo_now = None if drive.active and drive.st is not None else (observer.ego_now() or (obs.x, obs.y, obs.speed))
    rec.rows.append(step_row(t + dt, obs, record, drive.columns(truck.path, sumo_now), observer.measured_accel,
                             watch.row_lanes))
    if not go_on:
        return False
    truck.after_step(t + dt)
    if hit:  # nothing drives on through the other vehicle, no decision is taken after it
        rec.end_reason = "collision"
    return not hit


def _drive(api, setup: RunSetup, rec: RunRecord, observer: Observer, truck, collisions: CollisionWatch,
           fleet: Fleet | None = None) -> None:
    """The loop: step until the run ends (see the module docstring), then its end time and place.

    With a ``fleet`` the ego's end rules end only the ego's control (SUMO drives it on) and the
    fleet's trucks go on to the scenario's duration, so that every share simulates the same time.
    """
    sim = setup.sc.simulation
    n_steps = int(math.ceil(sim.duration_s / sim.step_s))
    n_max = n_steps + int(math.ceil(MAX_OVERRUN_S / sim.step_s))
    scripts = ScriptQueue.of(setup)
    watch = _Watch((("origin", setup.sc.ego.lane), ("target", setup.sc.target_lane)))
    ego_on = True
    for i in range(n_max + 1):
        if i >= n_steps and (i == n_max or not ego_on or not truck.under_way()):
            rec.end_reason = rec.end_reason if not ego_on else "duration"
            break
        t = api.simulation.getTime()
        scripts.apply(api, rec, t)
        if not ego_on:
            fleet.alone_step(collisions, rec, t)
        elif not _step(api, setup, rec, observer, truck, collisions, watch, t, fleet):
            if fleet is None:
                break
            ego_on = False
            _ego_end(api, setup, rec, truck, hand_back=True)
    if ego_on:
        _ego_end(api, setup, rec, truck)
    if fleet is not None:
        fleet.finish_all(api.simulation.getTime())


def _ego_end(api, setup: RunSetup, rec: RunRecord, truck, hand_back: bool = False) -> None:
    """The ego's end time and place; ``hand_back``: SUMO drives it on (a fleet run goes on)."""
    rec.t_end = api.simulation.getTime()
    try:
        rec.x_end = road_position(api, setup, truck.vid)[0]
    except Exception:  # noqa: BLE001 - the ego may have left the simulation
        rec.x_end = math.nan
    rec.event("end", rec.t_end, reason=rec.end_reason)
    if hand_back and isinstance(truck, PolicyTruck) and math.isfinite(rec.x_end):
        truck.drive.release()
        truck.control.cruise(truck.spec.speed_mps)



def _show_in_gui(api, setup: RunSetup, gui: bool | GuiOptions, vid: str) -> None:
    """sumo-gui: follow the truck ``vid``; the screenshot asked for (written by the next step)."""
    opts = gui if isinstance(gui, GuiOptions) else GuiOptions()
    if opts.track_truck:
        s, d = road_position(api, setup, vid)
        x, y, _ = setup.frame.to_world(s + GUI_AHEAD_M, d)
        api.gui.setZoom(GUI_VIEW, GUI_ZOOM)
        api.gui.setOffset(GUI_VIEW, x, y)  # the truck and the road ahead of it
        api.gui.trackVehicle(GUI_VIEW, vid)
    if opts.screenshot is not None:
        api.gui.screenshot(GUI_VIEW, str(Path(opts.screenshot).absolute()))


def warm_up(api, setup: RunSetup, rec: RunRecord, collisions: CollisionWatch) -> None:
    """The background traffic's warm-up, unless the run starts from a saved one (then SUMO is at its end)."""
    if setup.state is not None:  # simulated once (sumo_bridge/traffic_state.py) and loaded
        return
    for _ in range(warmup_steps(setup.sc)):
        api.simulationStep()
    collisions.poll(api, rec, count_only=True)


def _simulate(setup: RunSetup, rec: RunRecord, gui: bool | GuiOptions, fleet_cap: int | None = None) -> None:
    """SUMO from the warm-up to the end of the run; the truck's controller finishes after it.

    The one controlled truck is the record's (``rec.truck_id``): its insertion, observer,
    controller and collisions all take that id.
    """
    sc = setup.sc
    vid = rec.truck_id
    spec = TruckSpec.of_ego(sc, vid)
    collisions = CollisionWatch(vid)
    truck = fleet = None
    with SumoSession(list(setup.sumo_args), gui=gui, log=setup.log) as api:
        t1 = _time.perf_counter()
        warm_up(api, setup, rec, collisions)
        rec.wall["warmup_s"] += _time.perf_counter() - t1
        if insert_vehicles(api, setup, rec, collisions, vid):
            observer = observer_of(api, setup, spec)
            truck = make_truck(api, setup, rec, rec.paths, spec)
            fleet = Fleet.of(api, setup, rec, observer, truck, fleet_cap)
            if gui:
                _show_in_gui(api, setup, gui, vid)
        t2 = _time.perf_counter()
        if truck is not None:
            _drive(api, setup, rec, observer, truck, collisions, fleet)
        rec.wall["loop_s"] = _time.perf_counter() - t2
    write_sumo_outputs(sc, setup.run_dir)
    if fleet is not None:
        fleet.after_close(setup.run_dir)
    write_traffic(sc, setup.net, setup.run_dir)
    if truck is not None:
        truck.finish()



def run_scenario(scenario: Scenario, out_dir: str | Path, progress: bool = False, *, gui: bool | GuiOptions = False,
                 raise_on_error: bool = False, overwrite: bool = False, inputs: RunInputs | None = None,
                 fleet_cap: int | None = None) -> dict[str, Any]:
    """Run one scenario in SUMO and write its run folder.

    Parameters
    ----------
    scenario : Scenario
        From :func:`sumo_bridge.load_scenario`.
    out_dir : path
        Run folder to write: new, empty, or (with ``overwrite``) an earlier run folder.
        Built in ``<out_dir>.partial`` and swapped in at the end (:mod:`sumo_bridge.runfolder`);
        a failed run never replaces a successful one (it goes to ``<out_dir>.failed``).
    progress : bool
        Show a progress bar on stderr (simulated seconds up to the expected end of the run).
    gui : bool or GuiOptions
        Run with traci + sumo-gui instead of libsumo (needs a display); True closes
        sumo-gui at the end, :class:`~sumo_bridge.session.GuiOptions` sets the delay, keeps
        the window open or takes a screenshot.
    raise_on_error : bool
        Raise :class:`stplan.errors.SimulationError` after writing the folder of a failed
        run, instead of returning its summary.
    overwrite : bool
        Replace an earlier run folder at ``out_dir`` (``--overwrite``); without it an
        existing non-empty ``out_dir`` is refused before anything runs.
    inputs : RunInputs, optional
        Where the net and the saved warm-up state live (default: in the run folder; a batch
        keeps them in its ``shared/`` folder) or which ones to use (a replay);
        :mod:`sumo_bridge.traffic_state`.
    fleet_cap : int, optional
        Adopt at most this many automated trucks (``bench_cosim.py --trucks N``; None: all drawn).

    Returns
    -------
    dict
        The summary (also in ``summary.json``): ``simulation`` (did the software run the
        simulation to its end: "ran" or "failed" with ``error``), ``outcome`` (what happened to the truck: success,
        no_change, aborted, wheel_lift, rollover, off_path, collision, invalid_scenario,
        failed), the table 5-8 metrics, safety measures, timings, ``boundary`` (the one
        actually used), ``warnings`` (every fallback, one line each) and ``run_dir`` (where
        the folder went); see ``summary_fields.json`` in the run folder.

    Raises
    ------
    InputError, ArtefactError, EnvironmentFault
        Before anything is written: the output folder may not or cannot be written, an
        artefact is broken, SUMO or the display is missing (:mod:`sumo_bridge.preflight`);
        ``EnvironmentFault`` also when the run folder cannot be written at the end (a full
        disk): its partial folder is removed and ``out_dir`` stays as it was.
    """
    from .preflight import check_run

    if not isinstance(scenario, Scenario):
        raise InputError(f"run_scenario needs a Scenario (from load_scenario), got {type(scenario).__name__}")
    check_run(scenario, out_dir, gui=gui, overwrite=overwrite)
    folder = RunFolder(out_dir, overwrite=overwrite)
    try:
        summary, error = _execute(scenario, folder, progress, gui, inputs, fleet_cap)
        dest = folder.destination(summary.get("simulation") == "ran")
        summary["run_dir"] = str(dest)
        folder.finish(summary)
    except BaseException as exc:
        folder.discard()
        if is_environment_error(exc):
            raise EnvironmentFault(f"cannot write the run folder {out_dir}: {describe_os_error(exc)}; "
                                   "nothing was kept and an earlier folder there is unchanged") from None
        raise
    for message in summary.get("warnings", ()):
        warnings.warn(message, RunWarning, stacklevel=2)
    if error is not None and raise_on_error:
        raise error if isinstance(error, StplanError) else SimulationError(str(error))
    return summary


class RunWarning(UserWarning):
    """A run fell back to something other than what its scenario asked for (the summary's ``warnings``)."""


def _execute(scenario: Scenario, folder: RunFolder, progress: bool, gui, inputs,
             fleet_cap: int | None = None) -> tuple[dict[str, Any], StplanError | None]:
    """Run the loop and write the outputs into the partial folder; the summary and the run's error."""
    from .progress import RunProgress

    rec = RunRecord(EGO_ID, sink=folder.event)  # the one controlled truck of a run, for now
    folder.write_text("scenario.toml", dump_toml(scenario_to_dict(scenario)))
    t0 = _time.perf_counter()
    error: StplanError | None = None
    setup: RunSetup | None = None
    frame = None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            with RunProgress(rec, scenario, ROAD_END_MARGIN, enabled=progress):
                setup = prepare_run(scenario, folder.dir, rec, inputs)
                t_paths = _time.perf_counter()
                rec.paths = path_source(setup, scenario.ego.lane, scenario.target_lane, scenario.ego.payload_cg_m or None)
                rec.wall["setup_s"] += _time.perf_counter() - t_paths
                _simulate(setup, rec, gui, fleet_cap)
                frame = timeseries_frame(rec.rows)
                summary = {"simulation": "ran", **summarise(setup, rec, frame)}
        except StplanError as exc:
            error = exc
            summary = failed_summary(scenario, rec, " ".join(str(exc).split()), type(exc).__name__)
        except Exception as exc:  # SUMO (TraCIException, FatalTraCIError) or a bug: recorded, not lost
            if is_environment_error(exc):
                raise  # a full or read-only disk: nothing of the run can be kept
            log = setup.log if setup is not None else None
            detail = first_error_line(log) or f"{type(exc).__name__}: {' '.join(str(exc).split())}"
            error = SimulationError(f"simulation failed: {detail}")
            summary = failed_summary(scenario, rec, str(error), type(exc).__name__)
            summary["traceback"] = traceback.format_exc(limit=8)
    summary["wall_time_s"] = _time.perf_counter() - t0
    summary["scenario"] = scenario.name
    _record_boundary(rec.paths, summary, caught)
    error = _write_outputs(rec, folder, summary, frame, scenario if scenario.traffic.automated_truck_share > 0.0 else None) or error
    return summary, error


def _record_boundary(paths: PathSource | None, summary: dict[str, Any], caught) -> None:
    """The boundary actually used, and every fallback of the run as one warning line each."""
    msgs: list[str] = list(paths.notes) if paths is not None else []
    for w in caught:
        if not issubclass(w.category, UserWarning):  # numerics, deprecations: not a fallback, shown as they were
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
            continue
        if type(w.message).__name__ == "RollModelMismatchWarning" and paths is not None and paths.notes:
            continue  # said by the note that the surrogate was not used
        msgs.append(" ".join(str(w.message).split()))
    used = paths.boundary_used() if paths is not None else None
    if used is not None and summary.get("boundary") is not None:
        summary["boundary"], summary["boundary_fallback_candidates"] = used
    summary["warnings"] = list(dict.fromkeys(msgs))


def _write_outputs(rec: RunRecord, folder: RunFolder, summary: dict[str, Any], frame, fleet: Scenario | None = None
                   ) -> StplanError | None:
    """Time series, column and summary-field descriptions, versions, ``trucks.parquet`` of a ``fleet``
    run (its scenario; the ego's row first); a failure is put in the summary.

    A full or read-only file system is not a failure of the run: it is raised (the caller
    discards the partial folder and reports the environment fault).
    """
    try:
        if rec.rows:
            folder.write_table("timeseries.parquet", frame if frame is not None else timeseries_frame(rec.rows))
        folder.write_json("columns.json", TIMESERIES_COLUMNS)
        if fleet:
            folder.write_table("trucks.parquet", trucks_table(rec, summary, fleet))
        folder.write_json("summary_fields.json", SUMMARY_FIELDS)
        paths = rec.paths
        extra = {"artefacts": paths.artefacts, "boundary": paths.boundary_name, "notes": paths.notes} if paths else {}
        folder.write_json("versions.json", versions(extra))
    except Exception as exc:  # noqa: BLE001 - writing outputs failed: say so in the summary
        if is_environment_error(exc):
            raise
        if summary.get("simulation") == "ran":
            summary.update(simulation="failed", outcome="failed", error=f"writing outputs failed: {exc}")
            return SimulationError(summary["error"])
    return None
