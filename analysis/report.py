"""``report.md`` and a self-contained ``report.html`` for any results folder.

The folder may be a run folder (``stplan simulate --out DIR``), a case-study folder, a batch
folder, or a folder that holds several of them (``stplan demo`` writes ``case_studies/`` and
``density_small/``): every ``manifest.json`` of an stplan batch and every run folder (one
with ``summary.json``) outside a batch, up to two levels down, is found and reported. A run
is reported with a figure of its time series, every scalar of its summary and its events.

Before reporting a batch, its ``results_long`` / ``results_wide`` tables are rebuilt from
the run folders (derived data; the runs themselves are only read).

The report is built once as a list of blocks (headings, text, tables, figures) and
rendered twice: Markdown (figures as PNG files in ``report_files/``) and HTML (figures
embedded as base64 PNG, inline CSS, no external asset; it opens from a mail attachment).
"""
from __future__ import annotations

import base64
import html
import json
import math
import os
import shutil
import warnings
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import pandas as pd

from stplan.io import atomic_write_text

from analysis.tables import format_number, to_markdown
from sumo_bridge.runfolder import simulation_of

__all__ = ["write_report", "find_batches", "find_runs"]

#: at most this many loose run folders get a section, and this many events a row
MAX_RUNS = 20
MAX_EVENTS = 200


@dataclass
class _Block:
    kind: str  # "h1", "h2", "h3", "p", "table", "figure", "pre"
    text: str = ""
    table: pd.DataFrame | None = None
    figure: Path | None = None


def find_batches(root: Path, depth: int = 2) -> list[Path]:
    """Batch folders (holding an stplan ``manifest.json``) in ``root`` and below."""
    from stplan.errors import InputError
    from stplan.outdir import output_kind

    found = []
    for d in _subdirs(Path(root), depth):
        m = d / "manifest.json"
        if m.is_file() and d.name != "runs":
            try:
                doc = json.loads(m.read_text(encoding="utf-8"))
            except (UnicodeDecodeError, json.JSONDecodeError) as exc:
                # a batch whose manifest broke is not "no results": say which file and how to repair it
                if output_kind(d) in ("batch", "case-studies") or (d / "runs").is_dir():
                    raise InputError(f"{m} is damaged ({' '.join(str(exc).split())}); the run folders in {d / 'runs'} are "
                                     "intact: `stplan batch SWEEP --out DIR --resume` rebuilds the manifest") from None
                continue
            if isinstance(doc, dict) and doc.get("kind") == "stplan-batch":
                found.append(d)
    return found


def _subdirs(root: Path, depth: int) -> list[Path]:
    found = [root] + [p for p in sorted(root.glob("*/")) if p.is_dir()]
    if depth > 1:
        found += [p for p in sorted(root.glob("*/*/")) if p.is_dir()]
    return found


def find_runs(root: Path, depth: int = 2, exclude: list[Path] = ()) -> list[Path]:
    """Run folders (holding ``summary.json``) in ``root`` and below, outside the folders
    ``exclude`` (the batches, whose runs their own section reports)."""
    root = Path(root)
    outside = [Path(e).resolve() for e in exclude]
    found = []
    for d in _subdirs(root, depth):
        if not (d / "summary.json").is_file() or (d / "manifest.json").is_file():
            continue
        r = d.resolve()
        if any(r == e or e in r.parents for e in outside):
            continue
        found.append(d)
    return found


def _fig(blocks, fig, stem: Path, caption: str) -> None:
    from analysis.figures import save

    if fig is None:
        return
    png = save(fig, stem, formats=("png",))[0]
    blocks.append(_Block("figure", text=caption, figure=png))


def run_outcomes(wide: pd.DataFrame) -> pd.Series:
    """Per row of a wide table, what happened: the outcome of a simulation that ran, ``failed`` (the simulation
    failed) or ``not finished`` (the names of :func:`analysis.batch.count_outcomes`)."""
    from analysis.batch import NOT_FINISHED

    from analysis.tables import current_columns

    wide, n = current_columns(wide), len(wide)
    sim = wide["simulation"].astype(object) if "simulation" in wide else pd.Series(["ran"] * n, index=wide.index, dtype=object)
    outcome = wide["outcome"].astype(object) if "outcome" in wide else pd.Series([None] * n, index=wide.index, dtype=object)
    ran = outcome.where(outcome.notna() & (outcome.astype(str) != ""), "unknown")
    return ran.where(sim == "ran", sim.map(lambda st: "failed" if st == "failed" else NOT_FINISHED))


def _simulations_block(manifest: dict, wide: pd.DataFrame) -> str:
    from analysis.batch import count_outcomes

    runs = manifest.get("runs", [])
    outcomes = count_outcomes(run_outcomes(wide)) if not wide.empty else ()
    parts = ", ".join(f"{n} {k}" for k, n in outcomes) or "none finished"
    ran = sum(1 for r in runs if simulation_of(r) == "ran")
    v = manifest.get("versions", {})
    return (f"{len(runs)} runs: {parts} (simulations: {ran} ran); sweep `{manifest['sweep'].get('name')}`; "
            f"stplan {v.get('stplan', '?')}, SUMO {v.get('eclipse-sumo', '?')}; last updated {manifest.get('updated', '?')}.")


def outcome_table(groups: list[tuple[str, pd.DataFrame]]) -> pd.DataFrame:
    """The table every report starts with: per results folder (and planner) the number of runs of each outcome.

    ``groups``: (label, wide table) pairs, a run folder being a wide table of one row. Outcome
    columns that no run had are left out; ``runs`` counts every run, finished or not.
    """
    from analysis.batch import count_outcomes

    rows = []
    for label, wide in groups:
        if wide.empty:
            rows.append({"results": label, "runs": 0})
            continue
        by = "planner" if "planner" in wide.columns and wide["planner"].notna().any() else None
        parts = wide.groupby(wide["planner"].fillna("?"), sort=False) if by else [(None, wide)]
        for planner, g in parts:
            row = {"results": label, **({"planner": planner} if by else {}), "runs": len(g)}
            row.update(dict(count_outcomes(run_outcomes(g))))
            rows.append(row)
    from analysis.batch import ordered_counts

    table = pd.DataFrame(rows)
    counts = [c for c in table.columns if c not in ("results", "planner", "runs")]
    counts = [name for name, _ in ordered_counts({c: 1 for c in counts})]  # success first, as everywhere
    table = table[[c for c in ("results", "planner", "runs") if c in table.columns] + counts]
    return table.fillna({c: 0 for c in counts}).astype({c: int for c in counts})


def _failures(blocks, wide: pd.DataFrame) -> None:
    bad = wide[wide["simulation"] != "ran"] if "simulation" in wide.columns else wide.iloc[:0]
    if bad.empty:
        return
    cols = [c for c in ("run_id", "scenario", "planner", "flow_veh_h_lane", "seed", "simulation", "error") if c in bad.columns]
    blocks.append(_Block("p", text=f"{len(bad)} runs whose simulation did not run (first 20 listed):"))
    blocks.append(_Block("table", table=bad[cols].head(20)))


def _case_section(blocks, d: Path, manifest: dict, files: Path) -> None:
    from analysis.casestudies import case_infos, case_tables, case_title, write_case_outputs
    from analysis.tables import read_wide

    wide = read_wide(d)
    blocks.append(_Block("h2", text=f"Case studies ({d.name})"))
    blocks.append(_Block("p", text=_simulations_block(manifest, wide)))
    blocks.append(_Block("p", text=(
        "Paper section 6, table 4 conditions (or the conditions of each scenario of the set). Metrics over the lane-change "
        "window (docs/paper_readings.md, R10): average |curvature| "
        "of the planned path (x-average; on a curve the world curve's, road and manoeuvre together; the B-spline's "
        "u-average, the PSO fitness term, below it), maximum LTR "
        "(largest of tractor, trailer and whole vehicle, the figure the 0.9 boundary keeps; the whole vehicle's, "
        "paper eq 17, below it), average |steering-wheel angle|, average |yaw rate|, average |lateral "
        "acceleration|. Measured here with the embedded roll model and one fixed driver for every planner; for the paper's "
        "cases the paper's own values (MATLAB + TruckSim, straight road) are in the last two columns for reference, not as "
        "targets.")))
    _, red = write_case_outputs(d, wide, figures="missing")
    infos = case_infos(wide, d)
    tables = case_tables(wide, infos)
    for info in infos:
        if info.key not in tables:
            continue
        blocks.append(_Block("h3", text=case_title(info, "table")))
        blocks.append(_Block("table", table=tables[info.key]))
        exact = d / "tables" / f"{info.stem}_empty_road.csv"
        if exact.is_file():
            blocks.append(_Block("p", text=(
                "The same planners on an empty road at exactly the case's conditions (the paper's TruckSim comparison; "
                "in traffic the truck may have slowed down behind the leader first, see the start speed above"
                + ("; on the curve, along the road itself" if info.curved else "") + "):")))
            blocks.append(_Block("table", table=pd.read_csv(exact)))
        png = d / "figures" / f"{info.stem}.png"
        if png.is_file():
            blocks.append(_Block("figure", text=f"{case_title(info, 'figure')}: all planners overlaid.", figure=png))
    choice = d / "tables" / "curve_choice.csv"
    if choice.is_file() and any(i.curved for i in infos):
        blocks.append(_Block("h3", text="What the curve changes in the plan"))
        blocks.append(_Block("p", text=(
            "Per case on a curve: the plan the planner makes for the straight road at the start speed, and the plan it makes "
            "knowing the road's curvature (its path, and its speed when nothing is feasible at the start speed), both driven "
            "on the curve by the roll model on an empty road.")))
        from analysis.curves import curve_choice_by_case

        blocks.append(_Block("table", table=curve_choice_by_case(pd.read_csv(choice))))
    if red is not None:
        blocks.append(_Block("h3", text="Steering effort: reduction of the average steering-wheel angle by stplan [%]"))
        blocks.append(_Block("p", text="100 (baseline - stplan) / baseline; positive = stplan steers less. The paper claims 15-25 % against the Sigmoid method on the straight road (its own tables give 21.2, 14.9, 18.1 and 56.7 %)."))
        blocks.append(_Block("table", table=red))
    _failures(blocks, wide)


def _batch_section(blocks, d: Path, manifest: dict, files: Path) -> None:
    from analysis.figures import ltr_distribution_figure
    from analysis.tables import read_wide

    wide = read_wide(d)
    sweep = manifest["sweep"]
    blocks.append(_Block("h2", text=f"Batch `{sweep.get('name')}` ({d.name})"))
    if sweep.get("task", "sumo") != "sumo":
        blocks.append(_Block("p", text=f"**Test task `{sweep['task']}`: these runs are no simulation and their metrics are "
                                       "made up** (a check of the batch machinery); none of the numbers below is a result."))
    if sweep.get("description"):
        blocks.append(_Block("p", text=sweep["description"]))
    blocks.append(_Block("p", text=_simulations_block(manifest, wide)))
    axes = {k: v for k, v in sweep.get("axes", {}).items()}
    if len(sweep.get("base", [])) > 1:
        axes = {"scenario": [Path(b).stem for b in sweep["base"]], **axes}
    if axes:
        blocks.append(_Block("table", table=pd.DataFrame({"axis": list(axes), "values": [", ".join(map(str, v)) for v in axes.values()]})))
    stem = files / d.name
    is_density = "traffic.flow_veh_h_lane" in axes and len(axes["traffic.flow_veh_h_lane"]) > 1
    if is_density and "flow_veh_h_lane" in wide.columns and "planner" in wide.columns:
        _density_section(blocks, d, wide, sweep, stem)
    else:
        keys = [c for c in wide.columns if c in {_short(k) for k in axes} and c not in ("seed", "replicate")]
        metrics = [m for m in ("lane_change_executed", "collisions", "ltr_max", "min_gap_m", "avg_steer_deg") if m in wide.columns]
        if keys and metrics:
            g = wide[wide["simulation"] == "ran"].groupby(keys, sort=True)[metrics].mean().reset_index()
            blocks.append(_Block("h3", text="Mean per condition"))
            blocks.append(_Block("table", table=g))
        from analysis.figures import condition_figure

        x = next((c for c in ("mu", "payload_t", "speed_kmh") if c in keys and wide[c].nunique() > 1), None)
        if x is not None:
            facets = [c for c in keys if c not in (x, "planner")]
            _fig(blocks, condition_figure(wide, x, facets), stem.with_name(stem.name + "_conditions"),
                 f"LTR_max against {x} per planner (mean over seeds); open markers: the lane change was not completed; dashed: the 0.9 boundary.")
    _fig(blocks, ltr_distribution_figure(wide), stem.with_name(stem.name + "_ltr"), "LTR_max of every run per planner; dashed: the 0.9 boundary.")
    _failures(blocks, wide)


def _density_section(blocks, d: Path, wide: pd.DataFrame, sweep: dict, stem: Path) -> None:
    from analysis.figures import density_figure
    from analysis.tables import density_summary, traffic_speed_column, traffic_summary, write_table

    summ = density_summary(wide)
    write_table(summ, d / "tables" / "density_summary", title=f"Density sweep {sweep.get('name')}: per flow and planner")
    keys = ["flow_veh_h_lane", "planner"]
    outcome = keys + ["runs", "ran", "success_rate", "decision_to_end_s", "postponed_per_run", "aborted_per_run",
                      "collisions_total", "time_loss_s", "traffic_speed_kmh", "hard_brakes_caused_per_run"]
    margins = keys + ["min_gap_m_mean", "min_gap_m_min", "min_ttc_s_mean", "min_ttc_s_min", "ltr_max_mean", "ltr_max_p95", "ltr_max_max"]
    speed_src = {"traffic_mean_speed_mps": "all vehicles on the road (SUMO FCD)",
                 "neighbour_mean_speed_mps": "the truck's neighbours"}.get(traffic_speed_column(wide) or "", "not recorded")
    blocks.append(_Block("h3", text="Per flow and planner: outcome and effect on traffic"))
    blocks.append(_Block("p", text=(
        "ok = runs whose simulation succeeded (the measures are over these); "
        "success = lane change completed without a collision of the truck and without wheel lift; decision_to_end_s from the first positive "
        "lane-change decision to the end of the change (none for `sumo`, whose own model decides); postponed / aborted "
        "= changes per run; time loss against driving at the truck's cruise speed; traffic speed = mean speed of "
        f"{speed_src} after the truck entered; hard brakes = onsets of braking beyond 4 m/s^2 of the truck's followers "
        "from the start of its lane change. The planners of one flow and seed met the same traffic.")))
    blocks.append(_Block("table", table=_drop_empty(summ[[c for c in outcome if c in summ]])))
    blocks.append(_Block("h3", text="Per flow and planner: safety margins and roll stability"))
    blocks.append(_Block("p", text=(
        "min gap and min time-to-collision to the vehicles whose footprint overlaps the truck's laterally (mean over "
        "runs, and the smallest; docs/traffic_policy.md); LTR_max over each run: mean, 95th percentile and maximum over "
        "the runs (boundary 0.9).")))
    blocks.append(_Block("table", table=_drop_empty(summ[[c for c in margins if c in summ]])))
    _fig(blocks, density_figure(wide), stem.with_name(stem.name + "_density"), "Density curves: mean and 95 % confidence band over seeds, per planner.")
    traffic = traffic_summary(wide)
    write_table(traffic, d / "tables" / "traffic_summary", title=f"Density sweep {sweep.get('name')}: outcomes and safety per flow and planner")
    blocks.append(_Block("h3", text="Per flow and planner: outcomes, time to collision, aborts, start speed"))
    blocks.append(_Block("p", text=(
        "Every run counts, whatever its outcome (n_*). TTC percentiles over the runs' minimum TTC (a run that never "
        "closed in on anyone counts as infinite); start speed = median speed at the start of the change.")))
    blocks.append(_Block("table", table=_drop_empty(traffic)))


def _read_json(path: Path, default=None):
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return default


def _read_events(path: Path) -> list[dict]:
    """The events of ``events.jsonl`` (a truncated last line, from a killed run, is skipped)."""
    out = []
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError:
        return out
    for line in lines:
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(rec, dict):
            out.append(rec)
    return out


def _scalar(v) -> bool:
    return v is None or isinstance(v, (bool, int, float, str))


def summary_rows(summary: dict, fields: dict | None = None) -> pd.DataFrame:
    """Every scalar of a run summary as rows ``key``, ``value`` (+ ``meaning``).

    Nested tables of scalars are flattened to dotted keys (``wall_s.loop_s``); lists are
    left out. ``fields`` (a run's ``summary_fields.json``, when it has one) gives the
    meaning column: per key a text, or a table whose values are joined.
    """
    rows = []
    for key, value in summary.items():
        if isinstance(value, dict):
            rows += [(f"{key}.{k}", v) for k, v in value.items() if _scalar(v)]
        elif _scalar(value):
            rows.append((key, value))
    # six significant digits: one run's values are read one by one, not compared in columns
    text = [format(v, ".6g") if isinstance(v, float) and math.isfinite(v) else format_number(v) for _, v in rows]
    df = pd.DataFrame({"key": [k for k, _ in rows], "value": pd.Series(text, dtype=object)})
    if fields:
        df["meaning"] = [_meaning(fields.get(k, fields.get(k.split(".")[0]))) for k in df["key"]]
    return df


def _meaning(entry) -> str:
    if isinstance(entry, dict):
        return "; ".join(str(v) for v in entry.values() if _scalar(v) and v not in (None, ""))
    return "" if entry is None else str(entry)


def _details(rec: dict) -> str:
    parts = []
    for k, v in rec.items():
        if k in ("event", "time") or v is None or v == "":
            continue
        if isinstance(v, dict):
            parts.append(f"{k}={{{len(v)} keys}}")
        elif isinstance(v, list):
            short = len(v) <= 5 and all(_scalar(x) for x in v)
            parts.append(f"{k}=[{', '.join(format_number(x) for x in v)}]" if short else f"{k}=[{len(v)} items]")
        else:
            parts.append(f"{k}={format_number(v)}")
    return ", ".join(parts)


def event_rows(events: list[dict], t0: float | None) -> pd.DataFrame:
    """One row per event: SUMO time, time since the truck's departure ``t0``, kind and
    its other fields as ``key=value`` text (nested values only counted)."""
    times = [e.get("time") for e in events]
    df = pd.DataFrame({
        "SUMO time [s]": pd.to_numeric(pd.Series(times, dtype=object), errors="coerce"),
        "event": [str(e.get("event", "?")) for e in events],
        "details": [_details(e) for e in events],
    })
    if t0 is not None:
        df.insert(1, "since departure [s]", (df["SUMO time [s]"] - float(t0)).round(6))
    return df


def _event_marks(events: list[dict], t_end: float):
    """Shaded windows (lane change, abort) and vertical marks (decision, collisions) of the
    run figure, in SUMO time."""
    windows, marks, start = [], [], None
    for e in events:
        kind, t = e.get("event"), e.get("time")
        if not isinstance(t, (int, float)):
            continue
        if kind == "lane_change_start":
            start = float(t)
        elif kind in ("lane_change_end", "lane_change_abort") and start is not None:
            windows.append((start, float(t), "lane change" if kind == "lane_change_end" else "lane change (aborted)"))
            start = None
        elif kind == "decision" and not any(label == "decision" for _, label in marks):
            marks.append((float(t), "decision"))
        elif kind == "collision":
            marks.append((float(t), "collision"))
    if start is not None:
        windows.append((start, t_end, "lane change (not completed)"))
    return windows, marks


def _run_result(run: Path, summary: dict, versions: dict) -> str:
    conds = ", ".join(f"{k} = {format_number(summary[k])}" for k in ("mu", "payload_t", "speed_kmh", "flow_veh_h_lane",
                                                                     "lateral_mode", "seed") if k in summary)
    ran = {"ran": "ran", "failed": "failed"}.get(simulation_of(summary), "?")
    text = (f"Scenario `{summary.get('scenario', '?')}`, planner `{summary.get('planner', '?')}`: "
            f"outcome **{summary.get('outcome') or 'failed'}** (the simulation {ran})")
    if summary.get("end_reason"):
        text += f", ended by {summary['end_reason']}"
    text += f". {conds}." if conds else "."
    if summary.get("error"):
        text += f" Error: {summary['error']}"
    if versions:
        text += f" stplan {versions.get('stplan', '?')}, {versions.get('sumo', 'SUMO ?')}."
    return text


def _run_figure(blocks, run: Path, summary: dict, events: list[dict], stem: Path) -> None:
    from analysis.figures import run_figure

    ts_path = run / "timeseries.parquet"
    try:
        ts = pd.read_parquet(ts_path) if ts_path.is_file() else None
    except (OSError, ValueError) as exc:
        blocks.append(_Block("p", text=f"The time series could not be read ({' '.join(str(exc).split())[:200]})."))
        return
    if ts is None:
        # the run writes it whenever it has rows: a folder without it lost the file afterwards
        recorded = isinstance(summary.get("steps"), int) and summary["steps"] > 0  # rows the run wrote
        blocks.append(_Block("p", text=f"`{ts_path.name}` is missing from the run folder"
                             + (" (the run recorded one: the file was deleted or moved since)" if recorded else "")
                             + "; no figure."))
        return
    if ts.empty or "time" not in ts.columns:
        blocks.append(_Block("p", text="The run recorded no time series (no figure)."))
        return
    t0 = summary.get("t_depart_s")
    t0 = float(t0) if isinstance(t0, (int, float)) else 0.0
    windows, marks = _event_marks(events, float(ts["time"].iloc[-1]))
    title = f"{summary.get('scenario', run.name)}: planner {summary.get('planner', '?')}, outcome {summary.get('outcome') or '?'}"
    _fig(blocks, run_figure(ts, title, t0=t0, windows=windows, marks=marks), stem,
         "The truck over time: lateral position (dashed: planned path), max |LTR| of tractor, semitrailer and whole "
         "vehicle (dashed: the 0.9 boundary), steering-wheel angle, yaw rate and lateral acceleration (dashed: "
         "semitrailer), speed; shaded: the lane change; dotted: the decision and any collision.")


def _run_section(blocks, run: Path, files: Path, root: Path) -> None:
    """Blocks of one run folder: outcome, figure, summary table, events, scenario."""
    summary = _read_json(run / "summary.json", {})
    versions = _read_json(run / "versions.json", {})
    events = _read_events(run / "events.jsonl")
    rel = run.resolve().relative_to(root.resolve()).as_posix() if run.resolve() != root.resolve() else ""
    blocks.append(_Block("h2", text=f"Run `{rel or run.resolve().name}`"))
    blocks.append(_Block("p", text=_run_result(run, summary if isinstance(summary, dict) else {}, versions)))
    if not isinstance(summary, dict):
        return
    stem = files / ((rel.replace("/", "_") or "run") + "_timeseries")
    _run_figure(blocks, run, summary, events, stem)
    t0 = summary.get("t_depart_s") if isinstance(summary.get("t_depart_s"), (int, float)) else None
    blocks.append(_Block("h3", text="Summary"))
    blocks.append(_Block("p", text=(
        "Every scalar of `summary.json` (nested values as `a.b`)" + (", with its meaning from `summary_fields.json`" if (run / "summary_fields.json").is_file() else "")
        + (f". The truck departed at SUMO time {format_number(t0)} s; `events.jsonl` and `timeseries.parquet` use SUMO time." if t0 is not None else "."))))
    blocks.append(_Block("table", table=summary_rows(summary, _read_json(run / "summary_fields.json"))))
    _fleet_block(blocks, run)
    blocks.append(_Block("h3", text="Events"))
    counts = pd.Series([str(e.get("event", "?")) for e in events], dtype=object).value_counts(sort=False)
    shown = f" (the first {MAX_EVENTS} below)" if len(events) > MAX_EVENTS else ""
    blocks.append(_Block("p", text=f"{len(events)} events in `events.jsonl`{shown}: " + ", ".join(f"{n} {k}" for k, n in counts.items())
                         + ". Nested values (the plan with its candidates, the path) are in the file."))
    if events:
        blocks.append(_Block("table", table=event_rows(events[:MAX_EVENTS], t0)))
    scen = run / "scenario.toml"
    if scen.is_file():
        blocks.append(_Block("h3", text="Scenario as run (`scenario.toml`)"))
        blocks.append(_Block("pre", text=scen.read_text(encoding="utf-8").strip()))


#: the columns of trucks.parquet the report shows, and how many trucks at most
FLEET_SHOWN = ("truck_id", "role", "payload_t", "set_speed_kmh", "outcome", "changes_wanted", "changes_made",
               "changes_abandoned", "evasions", "ltr_max", "min_ttc_s", "conflicts", "collisions", "time_loss_s")
MAX_TRUCKS = 60


def _fleet_block(blocks, run: Path) -> None:
    """A run with automated trucks (``trucks.parquet``): their counts, the worst of them, one row each."""
    path = run / "trucks.parquet"
    if not path.is_file():
        return
    t = pd.read_parquet(path)
    fleet = t[t["role"] == "fleet"]
    worst = fleet["ltr_max"].max() if len(fleet) else float("nan")
    blocks.append(_Block("h3", text="Automated trucks (`trucks.parquet`)"))
    blocks.append(_Block("p", text=(
        f"{len(fleet)} automated trucks of the flow beside the ego: {int(fleet['changes_made'].sum())} of "
        f"{int(fleet['changes_wanted'].sum())} wanted lane changes made, {int(fleet['collisions'].sum())} collisions, "
        f"{int(fleet['wheel_lift'].sum())} wheel lifts, largest LTR_max {format_number(worst)}"
        + (f"; the first {MAX_TRUCKS} rows below" if len(t) > MAX_TRUCKS else "") + " (docs/fleet.md).")))
    blocks.append(_Block("table", table=t[[c for c in FLEET_SHOWN if c in t]].head(MAX_TRUCKS)))


def _drop_empty(df: pd.DataFrame) -> pd.DataFrame:
    """Without the columns no run could fill (all NaN)."""
    return df.loc[:, [c for c in df.columns if not (pd.api.types.is_numeric_dtype(df[c]) and df[c].isna().all())]]


def _short(key: str) -> str:
    from analysis.sweep import column_name

    return column_name(key)


def _render_md(blocks: list[_Block], out_dir: Path) -> str:
    lines = []
    for b in blocks:
        if b.kind in ("h1", "h2", "h3"):
            lines.append("#" * int(b.kind[1]) + " " + b.text + "\n")
        elif b.kind == "p":
            lines.append(b.text + "\n")
        elif b.kind == "pre":
            lines.append("```\n" + b.text + "\n```\n")
        elif b.kind == "table":
            lines.append(to_markdown(b.table))
        elif b.kind == "figure":
            rel = Path(b.figure).resolve().relative_to(out_dir.resolve()) if Path(b.figure).resolve().is_relative_to(out_dir.resolve()) else b.figure
            lines.append(f"![{b.text}]({rel})\n\n*{b.text}*\n")
    return "\n".join(lines)


# Wide tables scroll inside their own box (div.scroll), never the page; long words in text
# (paths, ids) break instead of widening it; figures shrink to the column.
_CSS = """body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222;line-height:1.45}
h1{font-size:1.6em;border-bottom:2px solid #1f77b4}h2{font-size:1.3em;margin-top:2em;border-bottom:1px solid #ccc}h3{font-size:1.08em}
h1,h2,h3,p,figcaption{overflow-wrap:anywhere}
div.scroll{max-width:100%;overflow-x:auto;margin:.6em 0 1.2em}
table{border-collapse:collapse;font-size:.86em}th,td{border:1px solid #ccc;padding:.25em .55em;vertical-align:top}
th{background:#f0f4f8}td.num{text-align:right;font-variant-numeric:tabular-nums;white-space:nowrap}
figure{margin:1em 0}img{max-width:100%;height:auto}
figcaption{font-size:.85em;color:#555}code{background:#f3f3f3;padding:0 .2em}pre{background:#f6f6f6;padding:.6em;overflow-x:auto}"""


def _html_table(df: pd.DataFrame) -> str:
    num = [pd.api.types.is_numeric_dtype(df[c]) for c in df.columns]
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in df.columns)
    rows = []
    for row in df.itertuples(index=False, name=None):
        cells = "".join(
            f"<td class='num'>{html.escape(format_number(v))}</td>" if n else f"<td>{html.escape(format_number(v))}</td>"
            for v, n in zip(row, num)
        )
        rows.append(f"<tr>{cells}</tr>")
    return f"<div class='scroll'><table><thead><tr>{head}</tr></thead><tbody>{''.join(rows)}</tbody></table></div>"


def _inline_md(text: str) -> str:
    # only the inline code spans the report's own text uses
    parts = html.escape(text).split("`")
    return "".join(f"<code>{p}</code>" if i % 2 else p for i, p in enumerate(parts))


def _render_html(blocks: list[_Block], title: str) -> str:
    body = []
    for b in blocks:
        if b.kind in ("h1", "h2", "h3"):
            body.append(f"<{b.kind}>{_inline_md(b.text)}</{b.kind}>")
        elif b.kind == "p":
            body.append(f"<p>{_inline_md(b.text)}</p>")
        elif b.kind == "pre":
            body.append(f"<pre>{html.escape(b.text)}</pre>")
        elif b.kind == "table":
            body.append(_html_table(b.table))
        elif b.kind == "figure":
            data = base64.b64encode(Path(b.figure).read_bytes()).decode("ascii")
            body.append(f"<figure><img alt='{html.escape(b.text)}' src='data:image/png;base64,{data}'/>"
                        f"<figcaption>{html.escape(b.text)}</figcaption></figure>")
    return (f"<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
            f"<style>{_CSS}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n")


def _swap_in(new: Path, final: Path) -> None:
    """Put the folder ``new`` in place of ``final`` (derived figures only), the old one removed after."""
    old = final.with_name(f".{final.name}.old-{os.getpid()}")
    if final.exists():
        os.replace(final, old)
    try:
        os.replace(new, final)
    except BaseException:
        if old.exists() and not final.exists():
            os.replace(old, final)
        raise
    shutil.rmtree(old, ignore_errors=True)


def _sections(results: Path, batches: list[Path], runs: list[Path], files: Path) -> tuple[list, list]:
    """The blocks of every batch and run folder, and the (label, wide table) groups of the outcome table."""
    from analysis.batch import read_manifest
    from analysis.lock import running_batch
    from analysis.tables import read_wide, write_batch_tables

    blocks: list[_Block] = []
    groups: list[tuple[str, pd.DataFrame]] = []
    for d in batches:
        m = read_manifest(d)
        # the tables are derived data: rebuild them from the run folders, so that the report
        # and the tables beside it use the metric definitions of this version (not while the
        # batch still runs: it writes them itself)
        holder = running_batch(d)
        if holder is None:
            write_batch_tables(d, m)
        else:
            warnings.warn(f"batch {d} is running (process {holder.get('pid', '?')}): its section shows the runs "
                          "finished so far", UserWarning, stacklevel=3)
        if m.get("batch_kind") == "case-studies":
            _case_section(blocks, d, m, files)
        else:
            _batch_section(blocks, d, m, files)
        test = "" if (m.get("sweep") or {}).get("task", "sumo") == "sumo" else " (test task: made-up runs)"
        groups.append((_label(d, results) + test, read_wide(d)))
    if len(runs) > MAX_RUNS:
        blocks.append(_Block("p", text=f"{len(runs)} run folders outside a batch; the first {MAX_RUNS} are reported."))
    for run in runs[:MAX_RUNS]:
        _run_section(blocks, run, files, results)
    for run in runs:
        summary = _read_json(run / "summary.json", {})
        summary = summary if isinstance(summary, dict) else {"simulation": "failed"}
        groups.append((_label(run, results), pd.DataFrame([{"planner": summary.get("planner"),
                                                            "simulation": simulation_of(summary, "failed"),
                                                            "outcome": summary.get("outcome")}])))
    return blocks, groups


def _label(folder: Path, root: Path) -> str:
    rel = folder.resolve().relative_to(root.resolve()).as_posix() if folder.resolve() != root.resolve() else ""
    return f"`{rel or folder.resolve().name}`"


def write_report(results: str | Path, title: str | None = None) -> tuple[Path, Path]:
    """Write ``report.md`` and ``report.html`` into ``results``.

    Parameters
    ----------
    results : path
        A results folder: a run folder, a batch or case-study folder, or a folder holding
        some of them (see the module docstring).
    title : str, optional

    Returns
    -------
    (Path, Path)
        The Markdown and the HTML file.

    Raises
    ------
    InputError
        When the folder holds no run folder and no stplan batch.
    """
    from stplan.errors import InputError

    results = Path(results)
    batches = find_batches(results)
    runs = find_runs(results, exclude=batches)
    if not batches and not runs:
        raise InputError(f"{results} holds no stplan results (no run folder with summary.json, "
                         "no manifest.json of a batch or case studies, up to two levels down)")
    final = results / "report_files"
    # the figures are built aside and swapped in at the end: an interrupted or failed report keeps the
    # earlier report's figures (its report.md still points at them)
    files = results / f".report_files.new-{os.getpid()}"
    shutil.rmtree(files, ignore_errors=True)
    files.mkdir(parents=True)
    try:
        title = title or f"stplan report: {results.resolve().name}"
        blocks = [_Block("h1", text=title),
                  _Block("p", text=f"Generated {datetime.now(timezone.utc).isoformat(timespec='seconds')} from `{results}` by `stplan report`.")]
        body, groups = _sections(results, batches, runs, files)
        blocks += [_Block("h2", text="Outcomes"),
                   _Block("p", text="What happened to the truck in every run (`outcome` in each run's `summary.json`; "
                                    "failed = the simulation failed, not finished = no complete run folder)."),
                   _Block("table", table=outcome_table(groups)), *body]
        html_text = _render_html(blocks, title)  # reads the figures where they were built
        for b in blocks:
            if b.kind == "figure":
                b.figure = final / Path(b.figure).name
        md_text = _render_md(blocks, results)
        _swap_in(files, final)
    finally:
        shutil.rmtree(files, ignore_errors=True)
    md_path, html_path = results / "report.md", results / "report.html"
    atomic_write_text(md_path, md_text)
    atomic_write_text(html_path, html_text)
    return md_path, html_path
