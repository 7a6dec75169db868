"""Case studies with every planner: the paper's four (tables 5-8, figures 12-15) and any other
scenario set, such as the curve set ``scenarios/curves/``.

``run_case_studies`` runs a set of scenarios x planners as one batch (so it has the batch
runner's workers, resume and failure handling): by default the paper's
``scenarios/case1..4.toml``, or every scenario of another folder (``--scenarios``). Then it
writes per case (file stem = the scenario's: ``case1``, ``curve1``, ...)

- ``tables/<case>.csv`` / ``.md``: the five metrics of tables 5-8 for every planner; for a
  paper case the paper's own values ("paper: ours", "paper: Sigmoid") in extra columns,
  labelled as the paper's straight-road TruckSim values when the road curves
  (``--set road.alignment=curve_r800``);
- ``figures/<case>.png`` / ``.svg``: path tracking, LTR, steering-wheel angle, yaw rate and
  lateral acceleration against distance, all planners overlaid (figures 12-15);
- ``tables/<case>_empty_road.csv`` / ``.md``: the same metrics at exactly the case's
  conditions on an empty road (:mod:`analysis.exact`), the comparison the paper made in
  TruckSim; on a curved road driven along the road itself;

and ``tables/steering_reduction.csv`` / ``.md``: the reduction of the average steering-wheel
angle of ``stplan`` against each baseline [%] (beside the paper's, ours vs Sigmoid, for the
paper's cases). When a case's road curves, ``tables/curve_choice.csv`` / ``.md`` shows what
the curve changes in the plan (:func:`analysis.curves.curve_choice_table`).

Titles come from each scenario's own conditions (friction, payload, speed, road, the side of
the change); a paper case (``caseN`` at its table-4 conditions) keeps the paper's table and
figure numbers. In traffic the truck may have to slow down behind the leader before a
roll-feasible path clears it, so each SUMO table also gives the speed at the start of the
change (and on a curve where it started and the radius of its lane there).

Each scenario keeps its own seed (``seed_from_scenario``), so a case-study run is the same
run as ``stplan simulate <scenario> --planner P``.
"""
from __future__ import annotations

import json
import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from stplan.errors import InputError

from analysis import paper
from analysis.batch import BatchOutcome, run_batch
from analysis.paths import scenario_dir as default_scenario_dir
from analysis.sweep import sweep_from_dict

__all__ = ["DEFAULT_PLANNERS", "BASELINES", "CaseInfo", "CaseStudyResult", "run_case_studies", "case_infos", "case_tables",
           "case_title", "scenario_files", "steering_reduction", "write_case_outputs"]

DEFAULT_PLANNERS = ("stplan", "sigmoid", "quintic", "sumo", "stplan-unconstrained")
BASELINES = ("sigmoid", "quintic", "sumo", "stplan-unconstrained")
# rows after the paper's five: what a reader needs to judge them (no paper values)
EXTRA_ROWS = {
    "lane_change_start_speed_kmh": "Speed at the start of the lane change [km/h]",
    "completed_upright": "Lane change completed, upright and on its path (1 = yes; outcome success)",
    "lane_change_distance_m": "Lane-change distance [m]",
    "wheel_lift": "Wheel lift (1 = yes)",
    "collisions": "Collisions of the truck",
}
# and on a curved road: where the change happened and what the truck did for it (the radius
# signed: + = the change goes to the inside of the curve)
CURVE_ROWS = {
    "speed_reduction_to_kmh": "Speed the truck slowed to for a roll-feasible change [km/h] (blank: none)",
    "lane_change_start_rear_x_m": "Rear axle at the start of the change, station along the road [m]",
    "change_start_lane_radius_m": "Start lane's radius there [m] (+ = the change goes to the inside, - = to the outside)",
}
PAPER_SET = tuple(f"case{c}" for c in sorted(paper.CASES))


@dataclass(frozen=True)
class CaseInfo:
    """One case of a case-study batch: its label in the tables, conditions and paper case."""

    key: int | str  # the paper case number for a paper case, else the label
    label: str  # the scenario's label in the batch table (its file stem, or its name)
    conditions: object | None  # analysis.curves.CaseConditions; None when no scenario could be read
    paper: int | None  # the paper case whose values are the reference columns

    @property
    def curved(self) -> bool:
        return self.conditions is not None and self.conditions.curved

    @property
    def stem(self) -> str:
        """File stem of the case's tables and figures."""
        return f"case{self.paper}" if self.paper else re.sub(r"[^A-Za-z0-9_.-]", "_", self.label)


@dataclass(frozen=True)
class CaseStudyResult:
    """Outcome of :func:`run_case_studies`: the batch, the written tables, the reduction table."""

    out: Path
    outcome: BatchOutcome
    tables: list
    reduction: pd.DataFrame | None
    reduction_markdown: str


def _paper_case(label: str, cond) -> int | None:
    """The paper case a scenario is: named ``caseN`` (N in table 4) and, when its conditions are
    known, at exactly that case's friction, payload and speed."""
    m = re.fullmatch(r"case(\d+)", str(label))
    n = int(m.group(1)) if m else None
    if n not in paper.CASES:
        return None
    if cond is not None:
        c = paper.CASES[n]
        if (cond.mu, cond.payload_t, cond.speed_kmh) != (c["mu"], c["payload_t"], c["speed_kmh"]):
            return None
    return n


def _natural(label: str):
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", label)]


def _run_conditions(out: Path | None, rids: list[str], label: str, manifest: dict):
    """The conditions of a case from one of its runs: the run folder's scenario, else the manifest's."""
    from sumo_bridge.scenario import load_scenario

    from analysis.curves import conditions_from_scenario

    records = {r.get("run_id"): r for r in manifest.get("runs", [])}
    for rid in rids:
        tries = [(Path(out) / "runs" / rid / "scenario.toml", None)] if out is not None else []
        if rid in records:
            tries.append((Path(records[rid]["scenario"]), records[rid].get("overrides") or {}))
        for path, overrides in tries:
            if path.is_file():
                try:
                    return conditions_from_scenario(load_scenario(path, overrides), label=label)
                except InputError:
                    continue
    return None


def case_infos(wide: pd.DataFrame, out: str | Path | None = None) -> list[CaseInfo]:
    """The cases of a case-study batch table, paper cases first (by number), then by label.

    With ``out`` (the batch folder) each case's conditions come from its runs' scenarios; without,
    a case is a paper case by its label alone and has no conditions.
    """
    if wide.empty:
        return []
    if "scenario" not in wide.columns:
        raise InputError("the case-study table has no scenario column")
    manifest = {}
    if out is not None and (Path(out) / "manifest.json").is_file():
        manifest = json.loads((Path(out) / "manifest.json").read_text(encoding="utf-8"))
    infos = []
    for label in dict.fromkeys(str(s) for s in wide["scenario"]):
        cond = None
        if out is not None and "run_id" in wide.columns:
            rows = wide[wide["scenario"].astype(str) == label]
            ordered = list(rows.sort_values("finished", ascending=False)["run_id"] if "finished" in rows else rows["run_id"])
            cond = _run_conditions(Path(out), ordered, label, manifest)
        n = _paper_case(label, cond)
        infos.append(CaseInfo(key=n if n else label, label=label, conditions=cond, paper=n))
    return sorted(infos, key=lambda i: (i.paper is None, i.paper or 0, _natural(i.label)))


def _value(sel: pd.DataFrame, key: str) -> float:
    """One planner's value of a table row (``completed_upright``: its outcome is success, a
    change that was driven to its end but lost the path or lifted a wheel is not)."""
    if not len(sel):
        return float("nan")
    if key == "completed_upright":
        return float(sel["outcome"].iloc[0] == "success") if "outcome" in sel.columns else float("nan")
    return float(sel[key].iloc[0]) if key in sel.columns else float("nan")


def _with_curve_columns(g: pd.DataFrame, info: CaseInfo) -> pd.DataFrame:
    """The rows of a curved case with the start lane's signed radius at each change's start."""
    from analysis.curves import lane_curvature

    def radius(station: float) -> float:
        if pd.isna(station):
            return math.nan
        k = lane_curvature(info.conditions, station)
        return 1.0 / k if k else math.inf

    g = g.copy()
    s = g["lane_change_start_rear_x_m"] if "lane_change_start_rear_x_m" in g.columns else pd.Series(math.nan, index=g.index)
    g["change_start_lane_radius_m"] = [radius(v) for v in s]
    return g


def case_tables(wide: pd.DataFrame, infos: list[CaseInfo] | None = None) -> dict[int | str, pd.DataFrame]:
    """Per case: rows = the metrics of tables 5-8, columns = planners (+ the paper's values).

    Keyed by :attr:`CaseInfo.key` (the paper case number, or the scenario's label); ``infos``
    default: :func:`case_infos` of ``wide`` alone. The paper's five metrics come from the run
    summary (with the companion rows of :func:`analysis.paper.metric_rows`: the u-average
    curvature and the whole-vehicle LTR beside the boundary's largest-of-three): averages over
    the lane-change window, ``ltr_max`` over the whole run (on the straight road the approach
    is straight, so this is the manoeuvre and its settling, and it still counts a run that
    rolled over before the change completed; on a curve it includes cornering before and
    after). For a change that ends in wheel lift or loss of control the bridge averages up to
    the end of the run (the paper reports its Sigmoid runs that way); a blank cell means the
    run gave no value (e.g. no lane change started).
    """
    out: dict[int | str, pd.DataFrame] = {}
    infos = case_infos(wide) if infos is None else infos
    for info in infos:
        g = wide[wide["scenario"].astype(str) == info.label]
        if g.empty:
            continue
        if info.curved:
            g = _with_curve_columns(g, info)
        planners = [p for p in DEFAULT_PLANNERS if p in set(g["planner"])] + sorted(set(g["planner"]) - set(DEFAULT_PLANNERS))
        ours_col, sig_col = paper.reference_columns(info.curved)
        rows = []
        for key, label, pkey in paper.metric_rows({**EXTRA_ROWS, **(CURVE_ROWS if info.curved else {})}, curved=info.curved):
            row = {"metric": label}
            for p in planners:
                row[p] = _value(g[(g["planner"] == p) & (g["finished"] > 0)], key)
            if info.paper:
                row[ours_col], row[sig_col] = paper.PAPER_TABLES[info.paper].get(pkey, (float("nan"), float("nan")))
            rows.append(row)
        out[info.key] = pd.DataFrame(rows)
    return out


def _conditions_text(cond, with_payload_word: bool = True) -> str:
    payload = f"payload {cond.payload_t:g} t" if with_payload_word else f"{cond.payload_t:g} t"
    return f"mu = {cond.mu:g}, {payload}, {cond.speed_kmh:g} km/h"


def case_title(info: CaseInfo, kind: str = "table") -> str:
    """Title of a case's ``table``, ``figure`` or ``empty`` (empty-road table), from its own conditions.

    The paper's cases on the straight road keep their titles; on a curve they say the road
    and the side of the change; any other case is named by its label.
    """
    from analysis.curves import change_side, change_station, road_text

    cond = info.conditions
    if info.paper and not info.curved:
        c = paper.CASES[info.paper]
        return {
            "table": f"Case study {info.paper} (paper table {c['table']}): mu = {c['mu']}, payload {c['payload_t']:g} t, "
                     f"{c['speed_kmh']:g} km/h",
            "figure": f"Case study {info.paper} (cf. paper figure {c['figure']}): mu = {c['mu']}, {c['payload_t']:g} t, "
                      f"{c['speed_kmh']:g} km/h",
            "empty": f"Case study {info.paper} on an empty road at exactly mu = {c['mu']}, {c['payload_t']:g} t, {c['speed_kmh']:g} km/h",
        }[kind]
    if info.paper:
        c = paper.CASES[info.paper]
        name = f"Case study {info.paper} ({'cf. paper figure ' + str(c['figure']) if kind == 'figure' else 'paper table ' + str(c['table'])})"
    else:
        name = info.label
    if cond is None:
        return name
    s0 = change_station(cond)
    where = f"{road_text(cond)}, change {cond.change_direction}" + (f" to the {change_side(cond, s0)}" if cond.curved else "")
    if kind == "empty":
        along = f", path from station {s0:.0f} m of the road" if cond.curved else ""
        return f"{name} on an empty road: {where}, at exactly {_conditions_text(cond, False)}{along}"
    note = "; paper columns: the paper's straight-road TruckSim values" if info.paper and kind == "table" else ""
    return f"{name}: {where}; {_conditions_text(cond, kind == 'table')}{note}"


def steering_reduction(tables: dict, infos: list[CaseInfo] | None = None) -> pd.DataFrame:
    """Reduction of the average steering-wheel angle of stplan against each baseline [%].

    100 * (baseline - stplan) / baseline, per case; positive = stplan steers less. For a paper
    case the paper's own figure (ours vs Sigmoid) is the last column (its straight-road value
    when the road curves); a set without paper cases has no such column.
    """
    by_key = {i.key: i for i in infos or ()}
    curved = any(i.curved for i in by_key.values())
    label = paper.METRICS["avg_steer_deg"]
    ref_col = "paper, straight road (TruckSim): ours vs Sigmoid [%]" if curved else "paper: ours vs Sigmoid [%]"
    rows = []
    for case, t in tables.items():
        r = t[t["metric"] == label]
        if r.empty or "stplan" not in t.columns:
            continue
        ours = float(r["stplan"].iloc[0])
        row = {"case": case}
        for b in BASELINES:
            if b in t.columns:
                base = float(r[b].iloc[0])
                row[f"vs {b} [%]"] = 100.0 * (base - ours) / base if base else float("nan")
        if len(row) == 1:  # no baseline in the table
            continue
        n = by_key[case].paper if case in by_key else (case if isinstance(case, int) else None)
        if n:
            row[ref_col] = paper.paper_steering_reduction_pct(n)
        rows.append(row)
    return pd.DataFrame(rows)


def _case_runs(out: Path, wide: pd.DataFrame, info: CaseInfo) -> dict:
    runs = {}
    for _, row in wide[wide["scenario"].astype(str) == info.label].iterrows():
        ts = out / "runs" / row["run_id"] / "timeseries.parquet"
        if row.get("finished", 0) > 0 and ts.is_file():
            runs[str(row["planner"])] = pd.read_parquet(ts)
    return runs


def write_case_outputs(out: Path, wide: pd.DataFrame | None = None, figures: str = "all") -> tuple[list[Path], pd.DataFrame | None]:
    """Tables and figures of a finished case-study batch folder ``out``.

    ``figures``: "all" (draw every case figure), "missing" (only those not on disk yet) or
    "none".
    """
    from analysis.figures import case_figure, save
    from analysis.tables import read_wide, write_table

    out = Path(out)
    wide = read_wide(out) if wide is None else wide
    infos = case_infos(wide, out)
    tables = case_tables(wide, infos)
    written = []
    for info in infos:
        if info.key not in tables:
            continue
        write_table(tables[info.key], out / "tables" / info.stem, title=case_title(info, "table"))
        written.append(out / "tables" / f"{info.stem}.md")
        fig = out / "figures" / info.stem
        if figures == "all" or (figures == "missing" and not fig.with_suffix(".png").is_file()):
            runs = _case_runs(out, wide, info)
            if runs:
                save(case_figure(runs, case_title(info, "figure")), fig)
    written += _write_exact(out, [i for i in infos if i.key in tables])
    red = steering_reduction(tables, infos) if tables else None
    if red is not None and not red.empty:
        claim = "" if not any(i.paper for i in infos) else (
            " (paper claims 15-25 % on the straight road)" if any(i.curved for i in infos) else " (paper claims 15-25 %)")
        write_table(red, out / "tables" / "steering_reduction", title=f"Reduction of the average steering-wheel angle by stplan [%]{claim}")
        written.append(out / "tables" / "steering_reduction.md")
    else:
        red = None
    return written, red


def _write_exact(out: Path, infos: list[CaseInfo]) -> list[Path]:
    """The empty-road tables of the cases, and the curve-choice table when a road curves."""
    from analysis.curves import curve_choice_table, write_curve_choice
    from analysis.exact import exact_table, paper_conditions
    from analysis.tables import write_table

    written = []
    for info in infos:
        cond = info.conditions or (paper_conditions(info.paper) if info.paper else None)
        if cond is None:
            continue
        write_table(exact_table(cond, paper_case=info.paper), out / "tables" / f"{info.stem}_empty_road", title=case_title(info, "empty"))
        written.append(out / "tables" / f"{info.stem}_empty_road.md")
    curved = [i.conditions for i in infos if i.curved]
    if curved:
        write_curve_choice(curve_choice_table(curved), out / "tables" / "curve_choice",
                           title="What the curve changes in the plan: the straight-road plan and the curve-aware plan, "
                                 "both driven on the curve by the roll model (empty road)")
        written.append(out / "tables" / "curve_choice.md")
    return written


def _is_scenario_file(p: Path) -> bool:
    """A scenario file, not a sweep (a sweep has ``axes`` or ``base`` at its top)."""
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return True  # let the batch report what is wrong with it
    return not ({"axes", "base"} & set(data))


def scenario_files(folder: str | Path, cases=None) -> list[Path]:
    """The scenario files of a case-study run.

    Parameters
    ----------
    folder : path
        The scenario folder.
    cases : sequence of int or str, optional
        Which: a number ``N`` is ``caseN.toml`` (or the one file whose name ends in ``N``), a
        name is ``name.toml``. Default: the paper's ``case1..4.toml`` when the folder has
        them, else every scenario file of the folder (sweep files left out).

    Raises
    ------
    InputError
        A case that is not there, or a folder without scenarios.
    """
    folder = Path(folder)
    if cases is None:
        if all((folder / f"{c}.toml").is_file() for c in PAPER_SET):
            return [folder / f"{c}.toml" for c in PAPER_SET]
        found = sorted((p for p in folder.glob("*.toml") if _is_scenario_file(p)), key=lambda p: _natural(p.stem))
        if not found:
            raise InputError(f"no scenario files (*.toml) in {folder}")
        return found
    return [_one_file(folder, str(c)) for c in cases]


def _one_file(folder: Path, case: str) -> Path:
    name = case[:-5] if case.endswith(".toml") else case
    if name.isdigit():
        if (folder / f"case{name}.toml").is_file():
            return folder / f"case{name}.toml"
        ends = [p for p in folder.glob("*.toml") if re.fullmatch(rf"\D*0*{int(name)}", p.stem) and _is_scenario_file(p)]
        if len(ends) == 1:
            return ends[0]
        if int(name) not in paper.CASES and (folder / "case1.toml").is_file():
            raise InputError(f"case {name} does not exist (the paper has cases 1-4)")
        raise InputError(f"case {name}: no case{name}.toml (nor one other scenario named ...{name}) in {folder}")
    if not (folder / f"{name}.toml").is_file():
        raise InputError(f"case {case!r}: no scenario file {folder / (name + '.toml')}")
    return folder / f"{name}.toml"


def run_case_studies(
    out: str | Path,
    planners=DEFAULT_PLANNERS,
    cases=None,
    workers: int | None = None,
    scenario_dir: str | Path | None = None,
    resume: bool = False,
    extra: dict | None = None,
    progress: bool = True,
    scheduler: str | None = None,
    overwrite: bool = False,
    retry_failed: bool = False,
) -> CaseStudyResult:
    """Run the case studies and write their tables and figures into ``out``.

    Parameters
    ----------
    out : path
        Results folder (a batch folder plus ``tables/`` and ``figures/``).
    planners : sequence of str
    cases : sequence of int or str, optional
        Which scenarios of the folder (:func:`scenario_files`): default the paper's cases 1-4
        (table 4) in the shipped folder, every scenario in another.
    workers : int, optional
    scenario_dir : path, optional
        Folder of the scenarios (default: the shipped ``scenarios/``; ``scenarios/curves`` is
        the curve set).
    resume : bool
    extra : dict, optional
        Overrides applied to every run (e.g. ``{"road.alignment": "curve_r800"}``).
    progress : bool
    scheduler : str, optional
        Dask scheduler address.
    overwrite : bool
        Replace the case studies in ``out`` (see :func:`analysis.batch.run_batch`).
    retry_failed : bool
        With ``resume``: rerun the runs that failed.

    Returns
    -------
    CaseStudyResult
    """
    from analysis.tables import to_markdown

    sdir = Path(scenario_dir) if scenario_dir else default_scenario_dir()
    files = scenario_files(sdir, cases if cases is None else list(cases))
    stems = [f.stem for f in files]
    what = ("paper section 6: case studies 1-4 (table 4) with every planner" if set(stems) <= set(PAPER_SET)
            else f"case studies {', '.join(stems)} with every planner")
    sweep = sweep_from_dict(
        {
            "name": "case-studies",
            "description": what,
            "axes": {"scenario": [str(f.resolve()) for f in files], "planner.name": list(planners)},
            "fixed": dict(extra or {}),
            "seed_from_scenario": True,
        },
        # a virtual sweep file in the scenario folder: scenario labels (and so run ids) are "case1.toml", ...
        path=sdir.resolve() / "case_studies.sweep.toml",
        where="case studies",
    )
    outcome = run_batch(sweep, out, workers=workers, resume=resume, progress=progress, kind="case-studies", scheduler=scheduler,
                        overwrite=overwrite, retry_failed=retry_failed)
    tables, red = write_case_outputs(Path(out))
    md = to_markdown(red) if red is not None else ""
    return CaseStudyResult(out=Path(out), outcome=outcome, tables=tables, reduction=red, reduction_markdown=md)
