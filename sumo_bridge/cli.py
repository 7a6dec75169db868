"""``stplan simulate`` (one scenario in SUMO with the truck's planner and roll model in the loop),
``stplan replay`` (a finished run rerun from its folder and checked) and ``stplan scenario``
(the scenario reference, or one scenario file checked and resolved)."""
from __future__ import annotations

import json
from pathlib import Path

import click

from stplan.commands._options import no_progress_option, overwrite_option, parse_sets, through_link
from stplan.errors import SimulationError

from .runfolder import simulation_ran
from .scenario import LATERAL_MODES, PLANNERS
from .session import SCREENSHOT_PX, SCREENSHOT_WINDOW_PX

__all__ = ["simulate", "replay", "scenario"]


def outcome_head(summary: dict) -> str:
    """The start of a run's one-line result: what happened to the truck first, then whether the simulation ran.

    ``outcome=rollover (simulation ran)``: a rollover is a result of a simulation that ran, so the
    line must not start with an "ok" a reader takes for the outcome.
    """
    ran = "ran" if simulation_ran(summary) else "failed"
    return f"outcome={summary.get('outcome') or 'failed'} (simulation {ran})"


@click.command("simulate")
@click.argument("scenario_file", metavar="SCENARIO.toml", type=click.Path(dir_okay=False))
@click.option("--out", "out_dir", required=True, callback=through_link, type=click.Path(file_okay=False),
              help="Run folder to write: new or empty, or an earlier run folder with --overwrite.")
@click.option("--planner", type=click.Choice(PLANNERS), default=None, help="Override the scenario's planner.")
@click.option("--lateral-mode", type=click.Choice(LATERAL_MODES), default=None,
              help="sublane: SUMO sees the straddling truck (default of the scenario files); fast: moveToXY, ~10x cheaper.")
@click.option("--seed", type=click.IntRange(0, 2**31 - 1), default=None, help="Override the SUMO seed.")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE",
              help="Override any scenario key, e.g. --set traffic.flow_veh_h_lane=800 (TOML value syntax).")
@click.option("--gui", is_flag=True, help="Run with sumo-gui over traci (needs a display).")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON on stdout.")
@overwrite_option
@no_progress_option
def simulate(scenario_file, out_dir, planner, lateral_mode, seed, sets, gui, as_json, overwrite, no_progress):
    """Run SCENARIO.toml in SUMO and write the run folder OUT.

    The folder holds timeseries.parquet (one row per step), events.jsonl, summary.json,
    the resolved scenario.toml and versions.json. It is built in OUT.partial and swapped in
    when complete. The line it prints starts with the outcome (success, no_change, aborted,
    wheel_lift, rollover, off_path, collision, invalid_scenario), then says whether the
    simulation ran. Every outcome of a simulation that ran exits with code 0: a rollover or
    a collision is a result, not an error (a script tests "outcome" in OUT/summary.json or
    in --json). A run that fails in SUMO still writes its folder (summary.json says
    "simulation": "failed" and why) and exits with code 1; a failed rerun never replaces a
    successful run (it goes to OUT.failed). Faults found before the run (the output folder,
    a broken artefact, no display for --gui) write nothing and exit with code 2.
    """
    from . import load_scenario, run_scenario

    overrides = parse_sets(sets)
    if planner:
        overrides["planner.name"] = planner
    if lateral_mode:
        overrides["simulation.lateral_mode"] = lateral_mode
    if seed is not None:
        overrides["simulation.seed"] = seed
    sc = load_scenario(scenario_file, overrides)
    summary = run_scenario(sc, out_dir, progress=not no_progress and not as_json, gui=gui, overwrite=overwrite)
    dest = summary.get("run_dir") or out_dir
    if as_json:
        click.echo(json.dumps(summary, indent=2, default=str))
    else:
        keys = ("planner", "boundary", "lateral_mode", "start_mode", "lane_change_start_speed_kmh",
                "collisions", "ltr_max", "ltr_total_max", "min_ttc_s", "aborted", "avg_curvature", "avg_steer_deg",
                "avg_yaw_rate_deg_s", "avg_lat_acc_g", "min_gap_m", "time_loss_s")
        parts = []
        for k in keys:
            v = summary.get(k)
            parts.append(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}")
        if summary.get("no_change_reason"):
            parts.append(f"no_change_reason=\"{summary['no_change_reason']}\"")
        click.echo(f"{dest}: {outcome_head(summary)} " + " ".join(parts), err=True)
    if not simulation_ran(summary):
        kept = f"; {out_dir} (a successful earlier run) is unchanged" if str(dest) != str(out_dir) else ""
        raise SimulationError(f"run failed ({dest}/summary.json): {summary.get('error')}{kept}")


@click.command("scenario")
@click.argument("scenario_file", metavar="[SCENARIO.toml]", required=False, type=click.Path(dir_okay=False))
@click.option("--schema", is_flag=True, help="Print the reference of every scenario key: type, default, unit, range or choices, meaning.")
@click.option("--format", "fmt", type=click.Choice(["md", "json"]), default=None, help="Format of --schema [default: md].")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE", help="Override a key of SCENARIO.toml before it is checked (repeatable).")
def scenario(scenario_file, schema, fmt, sets):
    """Scenario files: the reference of every key, or one file checked and resolved.

    With --schema: every section and key of a scenario file, generated from the schema the
    loader validates with (docs/scenario.md is this output in Markdown). With SCENARIO.toml:
    validate it (and the --set overrides; a curved road is built with netconvert, as a run
    would) and print it resolved, every key with its value or default, as TOML.
    """
    if schema == bool(scenario_file):
        raise click.UsageError("give either --schema or SCENARIO.toml")
    if schema:
        if sets:
            raise click.UsageError("--set applies to SCENARIO.toml, not to --schema")
        from .schema import schema_json, schema_markdown

        click.echo(schema_json() if fmt == "json" else schema_markdown(), nl=False)
        return
    if fmt is not None:
        raise click.UsageError("--format applies to --schema")
    from .scenario import dump_toml, load_scenario, scenario_to_dict

    sc = load_scenario(scenario_file, parse_sets(sets))
    from stplan.errors import EnvironmentFault

    from .preflight import check_road, check_sumo

    try:
        check_sumo()
    except EnvironmentFault:
        pass  # without SUMO the file is checked as far as it can be; simulate says what is missing
    else:
        check_road(sc)  # a curved road netconvert cannot build is refused here too, as by simulate
    click.echo(dump_toml(scenario_to_dict(sc)), nl=False)


@click.command("replay")
@click.argument("run_dir", metavar="RUN_DIR", type=click.Path(file_okay=False))
@click.option("--gui", is_flag=True,
              help="Show the rerun in sumo-gui (needs a display). The window stays open at the end (close it to finish), "
                   "except with --screenshot.")
@click.option("--delay", "delay_ms", type=click.FloatRange(0, 60000), default=None, metavar="MS",
              help="With --gui: sumo-gui's delay per simulation step [ms] (e.g. 50 for about real time).")
@click.option("--out", "out_dir", callback=through_link, type=click.Path(file_okay=False), default=None,
              help="Keep the rerun's run folder here (default: a temporary folder, removed after the check).")
@click.option("--screenshot", type=click.Path(dir_okay=False), default=None, metavar="FILE.png",
              help="With --gui: save sumo-gui's view at the truck's insertion as this picture (SUMO's own screenshot) "
                   "and close the window at the end (unless --keep-open). The picture is "
                   f"{SCREENSHOT_PX[0]} x {SCREENSHOT_PX[1]} px: the middle of sumo-gui's view, without menus, "
                   f"toolbars and status bar (the window opens at {SCREENSHOT_WINDOW_PX[0]} x {SCREENSHOT_WINDOW_PX[1]} px).")
@click.option("--keep-open", is_flag=True, help="With --gui --screenshot: keep the window open at the end; close it to finish.")
@click.option("--close-gui", is_flag=True, hidden=True, help="For tests: close sumo-gui at the end of the run.")
@overwrite_option
@no_progress_option
def replay(run_dir, gui, delay_ms, out_dir, screenshot, keep_open, close_gui, overwrite, no_progress):
    """Rerun the finished run RUN_DIR from its own folder and check that it gives the same summary.

    The rerun uses the folder's scenario.toml (seed included), its net and the saved traffic
    state it started from. Its summary.json must equal the recorded one in every key except
    wall-clock times and paths (wall_time_s, wall_s, plan_compute_s, plan_check_s, run_dir,
    net_file, state_file, traceback); if it does not, the command names the keys that differ and exits
    with code 1.
    """
    from .replay import check, replay_run
    from .session import GuiOptions, fit_screenshot

    if not gui and (delay_ms is not None or screenshot or close_gui or keep_open):
        raise click.UsageError("--delay, --screenshot and --keep-open go with --gui")
    if keep_open and close_gui:
        raise click.UsageError("--keep-open and --close-gui exclude each other")
    opts = None
    if gui:
        # a screenshot is for a script (xvfb-run ... --screenshot F): it must return, so the window closes
        stays = keep_open or not (screenshot or close_gui)
        opts = GuiOptions(delay_ms=delay_ms, keep_open=stays, screenshot=screenshot,
                          window_size=SCREENSHOT_WINDOW_PX if screenshot else None)
    if overwrite and out_dir is None:
        raise click.UsageError("--overwrite goes with --out")
    result = replay_run(run_dir, out_dir, gui=opts, progress=not no_progress and not gui, overwrite=overwrite)
    if screenshot and Path(screenshot).is_file():  # sumo-gui's view, cut to the picture's size
        note = fit_screenshot(screenshot)
        if note:
            click.echo(f"warning: {note}", err=True)
    click.echo(check(result), err=True)
