"""Click commands of the analysis package: ``case-studies``, ``batch``, ``report``, ``demo``.

Loaded lazily by ``stplan.cli`` (``stplan batch ...`` imports this module only then);
heavy imports (pandas, matplotlib, dask) happen inside the commands.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import click

from stplan.commands._options import no_progress_option, overwrite_option, parse_sets, through_link
from stplan.errors import InputError, SimulationError

__all__ = ["case_studies", "batch", "report", "demo"]


MAX_WARNINGS = 5  # distinct run warnings printed at the end of a batch (all are in manifest.json)


def _csv_list(value: str | None, option: str) -> list[str] | None:
    """``a,b`` -> ``["a", "b"]``; None when the option was not given; an empty list is an error."""
    if value is None:
        return None
    items = [v.strip() for v in value.split(",") if v.strip()]
    if not items:
        raise click.BadParameter(f"needs at least one value, got {value!r}", param_hint=option)
    return items


def _outcome_line(o) -> str:
    from analysis.batch import outcome_line

    return outcome_line(o)


def _one_line(text) -> str:
    return " ".join(str(text).split())


def _report_outcome(o, out: Path, command: str) -> None:
    """Warnings of the runs (one line each), then, if any run did not end ok, its first errors and exit 1."""
    for message, n in o.warnings[:MAX_WARNINGS]:
        click.echo(f"warning: {_one_line(message)} ({n} run{'' if n == 1 else 's'})", err=True)
    if len(o.warnings) > MAX_WARNINGS:
        click.echo(f"warning: {len(o.warnings) - MAX_WARNINGS} more distinct warnings of the runs in {out / 'manifest.json'}", err=True)
    if not o.n_bad:
        return
    for rid, sim, error in o.first_errors:
        click.echo(f"  run {rid} {'failed' if sim == 'failed' else 'not finished'}: {_one_line(error)[:300]}", err=True)
    how = []
    if o.n_error:
        how.append(f"`{command} --resume` runs the {o.n_error} not finished")
    if o.n_failed:
        how.append(f"`{command} --resume --retry-failed` reruns the {o.n_failed} failed")
    raise SimulationError(f"{o.n_bad} of {o.n_runs} runs did not end ok ({o.n_failed} failed, {o.n_error} not finished; "
                          f"first errors above, all in {out / 'manifest.json'}); " + ", ".join(how))


@click.command("batch")
@click.argument("sweep_file", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--out", "out", required=True, callback=through_link, type=click.Path(file_okay=False, path_type=Path), help="Batch folder.")
@click.option("--workers", type=click.IntRange(min=1), default=None, help="Local worker processes [default: sweep's batch.workers, else CPU count].")
@click.option("--scheduler", default=None, metavar="ADDRESS", help="Dask scheduler address (tcp://host:8786): run on that cluster.")
@click.option("--resume", is_flag=True, help="Continue the batch in --out; finished runs are kept.")
@click.option("--retry-failed", is_flag=True, help="With --resume: rerun the runs whose simulation failed (their folders move to runs/.stale/).")
@click.option("--retries", type=click.IntRange(0, 10), default=None, help="Restarts of a run whose worker died [default: sweep's batch.retries].")
@overwrite_option
@no_progress_option
@click.option("--json", "as_json", is_flag=True, help="Print the outcome as JSON on stdout.")
def batch(sweep_file, out, workers, scheduler, resume, retry_failed, retries, overwrite, no_progress, as_json):
    """Run a scenario sweep (local process pool, or Dask with --scheduler) into one tidy table.

    Writes OUT/runs/<run_id>/ per run, OUT/manifest.json, and OUT/results_long.parquet /
    results_wide.parquet (+ CSV). One batch at a time runs in OUT (a lock). Exit code 0 when
    every run ended ok, 1 when any run failed or did not finish (the first errors are
    printed; rerun with --resume, failed runs with --resume --retry-failed), 2 for bad input
    or an environment fault (nothing run). With --scheduler the Dask workers must see OUT
    (a shared filesystem).
    """
    from analysis.batch import run_batch
    from analysis.sweep import load_sweep

    if workers is not None and scheduler is not None:
        raise click.UsageError("--workers and --scheduler exclude each other")
    sweep = load_sweep(sweep_file)
    o = run_batch(sweep, out, workers=workers, scheduler=scheduler, resume=resume, retries=retries,
                  progress=not no_progress, retry_failed=retry_failed, overwrite=overwrite)
    if as_json:
        click.echo(json.dumps({k: (str(v) if isinstance(v, Path) else v) for k, v in o.__dict__.items()}))
    else:
        click.echo(_outcome_line(o), err=True)
        click.echo(f"tables: {out / 'results_long.parquet'} (+ results_wide, .csv)", err=True)
    if sweep.task != "sumo":
        click.echo(f"warning: task {sweep.task!r} is a test task: its runs are no simulation and their metrics are made up "
                   "(the tables say so in their task column)", err=True)
    _report_outcome(o, out, f"stplan batch {sweep_file} --out {out}")


@click.command("case-studies")
@click.option("--out", "out", required=True, callback=through_link, type=click.Path(file_okay=False, path_type=Path), help="Results folder.")
@click.option("--planners", default=None, help="Comma-separated planners [default: stplan,sigmoid,quintic,sumo,stplan-unconstrained].")
@click.option("--cases", default=None, help="Comma-separated cases: numbers (N = caseN.toml) or scenario names [default: the paper's 1,2,3,4, or every scenario of --scenarios].")
@click.option("--workers", type=click.IntRange(min=1), default=None, help="Worker processes [default: CPU count].")
@click.option("--scheduler", default=None, metavar="ADDRESS", help="Dask scheduler address: run on that cluster.")
@click.option("--scenarios", "scenario_dir", type=click.Path(file_okay=False, path_type=Path), default=None, help="Folder of the case scenarios, e.g. scenarios/curves [default: the shipped scenarios/ with case1..4.toml].")
@click.option("--resume", is_flag=True, help="Continue the case studies in --out.")
@click.option("--retry-failed", is_flag=True, help="With --resume: rerun the runs whose simulation failed (their folders move to runs/.stale/).")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE", help="Extra scenario override for every run (repeatable), e.g. road.alignment=curve_r800 or simulation.lateral_mode=fast.")
@overwrite_option
@no_progress_option
def case_studies(out, planners, cases, workers, scheduler, scenario_dir, resume, retry_failed, sets, overwrite, no_progress):
    """Run the paper's four case studies (or another scenario set) with every planner; tables 5-8 and figures 12-15.

    Writes per case OUT/tables/<case>.csv|md (our measured metrics per planner; for the
    paper's cases the paper's values in extra columns), OUT/tables/<case>_empty_road.csv|md
    (the same on an empty road at exactly the case's conditions), OUT/figures/<case>.png|svg,
    and OUT/tables/steering_reduction.csv|md; when the road curves (--set
    road.alignment=curve_r800, or --scenarios scenarios/curves) also OUT/tables/curve_choice.csv|md.
    Exit codes as for `stplan batch`.
    """
    if workers is not None and scheduler is not None:
        raise click.UsageError("--workers and --scheduler exclude each other")
    from analysis.casestudies import DEFAULT_PLANNERS, run_case_studies

    planners = _csv_list(planners, "--planners") or list(DEFAULT_PLANNERS)
    case_list = _csv_list(cases, "--cases")
    res = run_case_studies(
        out, planners=planners, cases=case_list, workers=workers, scenario_dir=scenario_dir, resume=resume,
        extra=parse_sets(sets), progress=not no_progress, scheduler=scheduler, overwrite=overwrite,
        retry_failed=retry_failed,
    )
    click.echo(_outcome_line(res.outcome), err=True)
    for p in res.tables:
        click.echo(f"table: {p}", err=True)
    if res.reduction is not None:
        click.echo(res.reduction_markdown, err=True)
    _report_outcome(res.outcome, out, f"stplan case-studies --out {out}")


@click.command("report")
@click.argument("results", type=click.Path(file_okay=False, exists=True, path_type=Path))
@click.option("--title", default=None, help="Report title.")
def report(results, title):
    """Write RESULTS/report.md and a self-contained RESULTS/report.html (tables, figures)."""
    from analysis.report import write_report

    md, html = write_report(results, title=title)
    click.echo(f"report: {html}", err=True)
    click.echo(f"        {md}", err=True)


@click.command("demo")
@click.option("--out", "out", callback=through_link, type=click.Path(file_okay=False, path_type=Path), default=Path("results/demo"), show_default=True)
@click.option("--workers", type=click.IntRange(min=1), default=None, help="Worker processes [default: CPU count].")
@overwrite_option
@no_progress_option
def demo(out, workers, overwrite, no_progress):
    """The main job: the four case studies + the small density sweep + the report.

    Uses the shipped path cluster and surrogate. Rerunning with the same --out resumes:
    finished runs are kept; --overwrite starts both batches afresh (each replaces the
    earlier one when it has run to its end).
    """
    from stplan.outdir import check_out_dir, output_kind, write_marker

    from analysis.batch import read_manifest, run_batch
    from analysis.casestudies import DEFAULT_PLANNERS, run_case_studies
    from analysis.report import write_report
    from analysis.sweep import load_sweep
    from analysis.paths import scenario_dir

    t0 = time.perf_counter()
    sweep_path = scenario_dir() / "density_sweep_small.toml"
    if not sweep_path.is_file():
        raise InputError(f"the small density sweep {sweep_path} is missing")
    cs_out, ds_out = out / "case_studies", out / "density_small"
    check_out_dir(out, "demo", resume=True)  # a demo folder is continued; anything else is refused
    out.mkdir(parents=True, exist_ok=True)
    if output_kind(out) is None:
        write_marker(out, "demo")

    def again(folder: Path) -> dict:  # continue an earlier batch there, or (--overwrite) replace it
        there = read_manifest(folder) is not None
        return {"resume": there and not overwrite, "overwrite": there and overwrite}

    click.echo(f"[1/3] case studies -> {cs_out}", err=True)
    cs = run_case_studies(cs_out, planners=list(DEFAULT_PLANNERS), workers=workers, progress=not no_progress, **again(cs_out))
    click.echo("      " + _outcome_line(cs.outcome), err=True)
    click.echo(f"[2/3] density sweep -> {ds_out}", err=True)
    ds = run_batch(load_sweep(sweep_path), ds_out, workers=workers, progress=not no_progress, **again(ds_out))
    click.echo("      " + _outcome_line(ds), err=True)
    click.echo("[3/3] report", err=True)
    md, html = write_report(out, title="stplan demo: case studies and traffic-density sweep")
    click.echo(f"done in {time.perf_counter() - t0:.0f} s", err=True)
    click.echo(f"report: {html}")
    click.echo(f"        {md}")
    for o, folder in ((cs.outcome, cs_out), (ds, ds_out)):
        _report_outcome(o, folder, f"stplan demo --out {out}")
