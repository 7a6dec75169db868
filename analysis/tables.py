"""Tables: the tidy batch tables, density-sweep summaries, and Markdown output.

``pandas.DataFrame.to_markdown`` needs ``tabulate``, which is not a dependency here, so
:func:`to_markdown` is a small formatter of our own (pipe tables, numbers formatted per
column, right-aligned).
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd

from stplan.io import atomic_path, atomic_write_text

from analysis.sweep import column_name
from sumo_bridge.runfolder import simulation_of

__all__ = [
    "to_markdown",
    "format_number",
    "batch_frames",
    "write_batch_tables",
    "read_wide",
    "current_columns",
    "traffic_summary",
    "density_summary",
    "mean_ci",
    "wilson_ci",
    "write_table",
    "ID_COLUMNS",
]

ID_COLUMNS = ("run_id", "simulation")


def format_number(x, digits: int = 4) -> str:
    """Compact, fixed-significance text for a table cell."""
    if x is None:
        return ""
    if isinstance(x, (bool, np.bool_)):
        return "yes" if x else "no"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    if isinstance(x, (float, np.floating)):
        if math.isnan(x):
            return ""
        if math.isinf(x):
            return "inf" if x > 0 else "-inf"
        if x == 0:
            return "0"
        if abs(x) >= 1e5 or abs(x) < 1e-4:
            return f"{x:.{digits - 1}e}"
        if float(x).is_integer() and abs(x) < 1e5:
            return str(int(x))
        return f"{x:.{digits}g}" if abs(x) >= 1 else f"{x:.{digits}f}".rstrip("0").rstrip(".")
    return str(x).replace("|", "\\|").replace("\n", " ")


def to_markdown(df: pd.DataFrame, index: bool = False, digits: int = 4) -> str:
    """A GitHub pipe table of ``df`` (numbers right-aligned)."""
    frame = df.reset_index() if index else df
    headers = [str(c) for c in frame.columns]
    rows = [[format_number(v, digits) for v in row] for row in frame.itertuples(index=False, name=None)]
    numeric = [pd.api.types.is_numeric_dtype(frame[c]) for c in frame.columns]
    widths = [max([len(h)] + [len(r[i]) for r in rows]) for i, h in enumerate(headers)]
    def line(cells):
        return "| " + " | ".join(c.rjust(w) if num else c.ljust(w) for c, w, num in zip(cells, widths, numeric)) + " |"
    sep = "|" + "|".join(("-" * (w + 1) + ":") if num else ("-" * (w + 2)) for w, num in zip(widths, numeric)) + "|"
    return "\n".join([line(headers), sep] + [line(r) for r in rows]) + "\n"


def write_table(df: pd.DataFrame, stem: Path, index: bool = False, title: str | None = None) -> None:
    """Write ``stem.csv`` and ``stem.md`` atomically."""
    stem = Path(stem)
    with atomic_path(stem.with_suffix(".csv")) as tmp:
        df.to_csv(tmp, index=index)
    md = (f"### {title}\n\n" if title else "") + to_markdown(df, index=index)
    atomic_write_text(stem.with_suffix(".md"), md)


def _axis_columns(manifest: dict) -> dict[str, str]:
    keys: list[str] = []
    for rec in manifest.get("runs", []):
        for k in rec.get("axes", {}):
            if k not in keys:
                keys.append(k)
    taken: set[str] = set()
    names = {}
    for k in keys:
        name = column_name(k, taken)
        names[k] = name
        taken.add(name)
    return names


def batch_frames(out: Path, manifest: dict, metrics_cache: dict | None = None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The wide (one row per run) and long (one row per run and metric) tables of a batch.

    Metrics come from ``metrics_cache`` (computed by the workers) or else from the run
    folder itself. Every run of the manifest appears, finished or not: its ``simulation``
    ("ran", "failed", "not_finished", "pending"; an earlier version's ``status`` read as the same)
    and ``error`` say which, and the long table has a ``finished`` metric (0/1) for each.
    """
    from analysis.metrics import CONDITION_KEYS, LABEL_KEYS, run_metrics

    metrics_cache = metrics_cache or {}
    names = _axis_columns(manifest)
    task = str((manifest.get("sweep") or {}).get("task") or "sumo")
    # a test task's rows must not pass for results: every table of it says so in its first columns
    test_task = "" if task == "sumo" else f"{task} (test task: made-up metrics, no simulation)"
    rows = []
    for rec in manifest.get("runs", []):
        rid = rec["run_id"]
        run_dir = Path(out) / "runs" / rid
        finished = (run_dir / "summary.json").is_file()
        m = metrics_cache.get(rid)
        conditions = {}
        damage = None
        if finished:
            try:
                summary = json.loads((run_dir / "summary.json").read_text(encoding="utf-8"))
                conditions = {k: summary[k] for k in (*CONDITION_KEYS, *LABEL_KEYS) if k in summary and summary[k] is not None}
                if not m:
                    m = run_metrics(run_dir, summary)
            except Exception as exc:  # noqa: BLE001 - a damaged run folder is a row that says so, not a crash
                damage = f"damaged run folder {run_dir}: {type(exc).__name__}: {' '.join(str(exc).split())[:160]}"
                finished, m, conditions = False, {}, {}
        row = {"run_id": rid}
        if test_task:
            row["task"] = test_task
        for k, name in names.items():
            row[name] = rec.get("axes", {}).get(k)
        for k, v in conditions.items():  # the axes win: they are what was asked
            row.setdefault(k, v)
        row["simulation"] = "failed" if damage else simulation_of(rec)
        row["error"] = damage or rec.get("error")
        row["finished"] = float(finished)
        row.update({k: v for k, v in (m or {}).items() if k not in row})
        rows.append(row)
    wide = pd.DataFrame(rows)
    if not wide.empty:
        from analysis.metrics import CONDITION_KEYS as conds

        first = ["run_id", "task", *names.values(), *[c for c in conds if c not in names.values()], "simulation", "outcome", "error",
                 "finished"]
        first = [c for c in dict.fromkeys(first) if c in wide.columns]
        wide = wide[first + [c for c in wide.columns if c not in first]]
    if wide.empty:
        long = pd.DataFrame(columns=["run_id", "simulation", "metric", "value"])
        return wide, long
    from analysis.metrics import CONDITION_KEYS as conds

    from analysis.metrics import LABEL_KEYS as labels

    id_cols = [c for c in wide.columns
               if c in ("run_id", "task", "simulation", "error") or c in names.values() or c in conds or c in labels]
    metric_cols = [c for c in wide.columns if c not in id_cols and pd.api.types.is_numeric_dtype(wide[c])]
    long = wide.melt(id_vars=[c for c in id_cols if c != "error"], value_vars=metric_cols, var_name="metric", value_name="value")
    long = long.dropna(subset=["value"]).sort_values(["run_id", "metric"], kind="stable").reset_index(drop=True)
    return wide, long


def _write_frame(df: pd.DataFrame, stem: Path) -> None:
    with atomic_path(stem.with_suffix(".parquet")) as tmp:
        df.to_parquet(tmp, index=False)
    with atomic_path(stem.with_suffix(".csv")) as tmp:
        df.to_csv(tmp, index=False)


def write_batch_tables(out: Path, manifest: dict, metrics_cache: dict | None = None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Write ``results_long`` and ``results_wide`` (parquet + CSV) of a batch folder atomically."""
    out = Path(out)
    wide, long = batch_frames(out, manifest, metrics_cache)
    # mixed-type object columns (an axis of numbers and strings) would not go to parquet
    for df in (wide, long):
        for c in df.columns:
            if df[c].dtype == object and c not in ("run_id", "simulation", "error", "metric"):
                types = {type(v) for v in df[c].dropna()}
                if len(types) > 1:
                    df[c] = df[c].astype(str)
    _write_frame(wide, out / "results_wide")
    _write_frame(long, out / "results_long")
    return wide, long


def read_wide(out: Path) -> pd.DataFrame:
    """The wide table of a batch folder (a table of an earlier version: its ``status`` as ``simulation``)."""
    return current_columns(pd.read_parquet(Path(out) / "results_wide.parquet"))


def current_columns(wide: pd.DataFrame) -> pd.DataFrame:
    """``wide`` with an earlier version's ``status`` column ("ok", "failed", "error") as ``simulation``."""
    if "status" not in wide.columns or "simulation" in wide.columns:
        return wide
    sim = wide["status"].map(lambda v: simulation_of({"status": v}) if isinstance(v, str) else None)
    out = wide.assign(status=sim).rename(columns={"status": "simulation"})
    return out


def mean_ci(values, level: float = 0.95) -> tuple[float, float, float, int]:
    """Mean and a Student-t confidence interval of the mean.

    Returns
    -------
    mean, low, high, n
        NaN bounds when fewer than two finite values.
    """
    from scipy import stats

    a = np.asarray(values, dtype=float)
    a = a[np.isfinite(a)]
    n = a.size
    if n == 0:
        return math.nan, math.nan, math.nan, 0
    m = float(a.mean())
    if n < 2:
        return m, math.nan, math.nan, n
    half = float(stats.t.ppf(0.5 + level / 2, n - 1) * a.std(ddof=1) / math.sqrt(n))
    return m, m - half, m + half, n


def wilson_ci(successes, level: float = 0.95) -> tuple[float, float, float, int]:
    """Share of successes (0/1 values) and its Wilson score interval.

    Better than mean +- t * se for a proportion near 0 or 1 with few runs (it never leaves
    [0, 1] and is not empty when every run succeeded).
    """
    from scipy import stats

    a = np.asarray(successes, dtype=float)
    a = a[np.isfinite(a)]
    n = a.size
    if n == 0:
        return math.nan, math.nan, math.nan, 0
    p = float((a > 0).mean())
    z = float(stats.norm.ppf(0.5 + level / 2))
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    # rounding can put a bound a hair beyond p at p = 0 or 1
    return p, max(0.0, min(p, centre - half)), min(1.0, max(p, centre + half)), n


def _q(a: np.ndarray, q: float) -> float:
    a = a[np.isfinite(a)]
    return float(np.quantile(a, q)) if a.size else math.nan


def success_flags(df: pd.DataFrame) -> np.ndarray:
    """A successful lane change (1/0 per row): completed, no collision of the truck, and no
    wheel lift (LTR reaching 1 on some unit: the truck was about to roll over)."""
    def col(name):
        return df[name].fillna(0).to_numpy(float) if name in df else np.zeros(len(df))

    return ((col("lane_change_executed") > 0) & ~(col("collisions") > 0) & ~(col("wheel_lift") > 0)).astype(float)


def traffic_speed_column(df: pd.DataFrame) -> str | None:
    """Traffic-wide mean speed (FCD) when the runs recorded it, else the neighbours' mean."""
    for c in ("traffic_mean_speed_mps", "neighbour_mean_speed_mps"):
        if c in df.columns and np.isfinite(df[c].to_numpy(float)).any():
            return c
    return None


def density_summary(wide: pd.DataFrame, flow_col: str = "flow_veh_h_lane", planner_col: str = "planner") -> pd.DataFrame:
    """Per flow and planner: the density-experiment measures (one row each).

    Columns: runs, ran (runs whose simulation ran; the measures are over these);
    lane-change success rate (completed, no collision, no wheel lift);
    mean decision-to-completion time [s]; postponed / aborted changes per run; min gap
    (mean over runs, smallest) [m]; min TTC (mean, smallest) [s]; LTR_max mean / 95th
    percentile / max; collisions (total, share of runs); truck time loss [s]; surrounding
    traffic mean speed [km/h] (traffic-wide from FCD when recorded, else the truck's
    neighbours); hard-braking onsets of the truck's followers per run. Measures the run
    folders do not provide are NaN.
    """
    if flow_col not in wide.columns or planner_col not in wide.columns:
        raise KeyError(f"the batch has no {flow_col!r} / {planner_col!r} axis")
    speed_col = traffic_speed_column(wide)
    rows = []
    for (flow, planner), g in wide.groupby([flow_col, planner_col], sort=True):
        # a run whose simulation failed has no measures: count it, do not average it
        fin = g[g["simulation"] == "ran"] if "simulation" in g else g

        def col(name):
            return fin[name].to_numpy(float) if name in fin.columns else np.full(len(fin), np.nan)

        collisions = col("collisions")
        ltr = col("ltr_max")
        ttc_ = col("min_ttc_s")
        rows.append(
            {
                flow_col: flow,
                planner_col: planner,
                "runs": len(g),
                "ran": len(fin),  # simulations that ran (the rest failed: counted in runs, not averaged)
                "success_rate": float(success_flags(fin).mean()) if len(fin) else math.nan,
                "decision_to_end_s": _nanmean(col("decision_to_end_s")),
                "postponed_per_run": _nanmean(col("postponed")),
                "aborted_per_run": _nanmean(col("aborted")),
                "min_gap_m_mean": _nanmean(col("min_gap_m")),
                "min_gap_m_min": _nanmin(col("min_gap_m")),
                "min_ttc_s_mean": _nanmean(ttc_),
                "min_ttc_s_min": _nanmin(ttc_),
                "ltr_max_mean": _nanmean(ltr),
                "ltr_max_p95": _q(ltr, 0.95),
                "ltr_max_max": _nanmax(ltr),
                "collisions_total": float(np.nansum(collisions)) if np.isfinite(collisions).any() else math.nan,
                "collision_run_share": float((collisions > 0).mean()) if len(fin) else math.nan,
                "time_loss_s": _nanmean(col("time_loss_s")),
                "traffic_speed_kmh": _nanmean(col(speed_col)) * 3.6 if speed_col else math.nan,
                "hard_brakes_caused_per_run": _nanmean(col("hard_brakes_caused")),
            }
        )
    return pd.DataFrame(rows)


def traffic_summary(wide: pd.DataFrame, flow_col: str = "flow_veh_h_lane", planner_col: str = "planner") -> pd.DataFrame:
    """Per flow and planner: how safely and how usefully the truck changed lanes (one row each).

    Every run counts, whatever its outcome (a failed run as ``failed``, or ``collision`` if
    it had collided before it failed). Columns: runs; one count per outcome
    (``sumo_bridge.summary.OUTCOMES``); ``completed`` (share of runs with a completed change,
    ``lane_change_executed``); collisions (runs with one); runs with LTR_max >= 0.9 and with a
    wheel lift; min TTC over the run (runs that never closed in on anyone count as infinite):
    smallest, 1st / 5th / 50th percentile, share of runs >= 1.5 s and >= 1.0 s; aborts per run
    (mean, largest) and share of runs with at most one; speed at the start of the change
    (median over runs that started one) [km/h]; hard-braking onsets of the truck's followers
    per run, emergency brakes of the truck per run and its largest deceleration [m/s^2].
    """
    from sumo_bridge.summary import OUTCOMES

    if flow_col not in wide.columns or planner_col not in wide.columns:
        raise KeyError(f"the batch has no {flow_col!r} / {planner_col!r} axis")
    return pd.DataFrame([_traffic_row(g, OUTCOMES, {flow_col: flow, planner_col: planner})
                         for (flow, planner), g in wide.groupby([flow_col, planner_col], sort=True)])


def _traffic_row(g: pd.DataFrame, outcomes, keys: dict) -> dict:
    def col(name):
        return g[name].to_numpy(float) if name in g.columns else np.full(len(g), math.nan)

    outcome = g["outcome"].fillna("failed").astype(str) if "outcome" in g else pd.Series(["failed"] * len(g))
    ttc = np.where(np.isfinite(col("min_ttc_s")), col("min_ttc_s"), np.inf)
    aborts = np.nan_to_num(col("aborted"), nan=0.0)
    return {
        **keys, "runs": len(g), **{f"n_{o}": int((outcome == o).sum()) for o in outcomes},
        "completed": _nanmean(col("lane_change_executed")),
        "collision_runs": int((np.nan_to_num(col("collisions")) > 0).sum()),
        "ltr_ge_0_9_runs": int((col("ltr_max") >= 0.9).sum()),
        "wheel_lift_runs": int((np.nan_to_num(col("wheel_lift")) > 0).sum()),
        "min_ttc_min_s": float(ttc.min()), "min_ttc_p1_s": float(np.percentile(ttc, 1)),
        "min_ttc_p5_s": float(np.percentile(ttc, 5)), "min_ttc_p50_s": float(np.percentile(ttc, 50)),
        "ttc_ge_1_5_share": float((ttc >= 1.5).mean()), "ttc_ge_1_0_share": float((ttc >= 1.0).mean()),
        "aborts_per_run": float(aborts.mean()), "aborts_max": float(aborts.max()),
        "cancelled_per_run": float(np.nan_to_num(col("cancelled"), nan=0.0).mean()),
        "at_most_one_abort_share": float((aborts <= 1).mean()),
        "start_speed_median_kmh": _q(col("lane_change_start_speed_kmh"), 0.5),
        "hard_brakes_caused_per_run": _nanmean(col("hard_brakes_caused")),
        "emergency_brakes_per_run": _nanmean(col("emergency_brakes")),
        "max_decel_mps2": _nanmax(col("max_decel_mps2")),
    }


def _finite(a: np.ndarray) -> np.ndarray:
    return a[np.isfinite(a)]


def _nanmean(a: np.ndarray) -> float:
    f = _finite(np.asarray(a, float))
    return float(f.mean()) if f.size else math.nan


def _nanmin(a: np.ndarray) -> float:
    f = _finite(np.asarray(a, float))
    return float(f.min()) if f.size else math.nan


def _nanmax(a: np.ndarray) -> float:
    f = _finite(np.asarray(a, float))
    return float(f.max()) if f.size else math.nan
