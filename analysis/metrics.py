"""Per-run metrics: the run's summary plus what can be derived from its time series and events.

:func:`run_metrics` returns a flat dict of floats for one run folder. It takes every
numeric scalar of ``summary.json`` (booleans as 0/1) and adds the traffic-side measures
the density experiment reports when the run folder holds what they need
(``timeseries.parquet``, ``events.jsonl``); a measure that cannot be computed is left out
rather than reported as zero.

Derived measures (names as in the tables):

``decision_to_completion_s``
    From the first lane-change decision (``decision``/``lane_change_decision`` event or the
    first step whose decision flag is set) to the end of the lane change [s].
``n_postponed``, ``n_aborted``
    Lane-change events of those kinds.
``min_ttc_s``
    Smallest time-to-collision to the leader and follower in the ego's lanes,
    gap / closing speed over the steps where they close in [s].
``time_loss_s``
    Time lost against driving the whole run at the ego's desired speed [s].
``traffic_mean_speed_mps``
    Mean speed of the surrounding vehicles, when the time series records it [m/s].
``hard_brakes_caused``
    Hard-braking events (deceleration beyond 4 m/s^2, SUMO's ``decel`` of a car) of
    vehicles behind the ego, when the events record them.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

__all__ = ["run_metrics", "summary_scalars", "HARD_BRAKE_MPS2"]

HARD_BRAKE_MPS2 = 4.0  # deceleration that counts as hard braking [m/s^2]


def summary_scalars(summary: dict) -> dict[str, float]:
    """Numeric scalars at the top level of a summary (booleans as 0/1, NaN for None)."""
    out: dict[str, float] = {}
    for key, value in summary.items():
        if isinstance(value, bool):
            out[key] = float(value)
        elif isinstance(value, (int, float)):
            out[key] = float(value)
        elif value is None and key not in ("error", "reason"):
            out[key] = math.nan
    return out


def _read_events(path: Path) -> list[dict]:
    events = []
    if not path.is_file():
        return events
    for line in path.read_text(encoding="utf-8").splitlines():
        line = line.strip()
        if line:
            try:
                events.append(json.loads(line))
            except json.JSONDecodeError:
                continue
    return events


def _event_kind(ev: dict) -> str:
    return str(ev.get("event") or ev.get("type") or ev.get("kind") or "")


def _event_time(ev: dict) -> float | None:
    for k in ("t", "time", "time_s"):
        if k in ev and ev[k] is not None:
            return float(ev[k])
    return None


def event_metrics(events: list[dict]) -> dict[str, float]:
    """Counts and times from a run's event list (see the module docstring)."""
    out: dict[str, float] = {}
    if not events:
        return out
    kinds = [_event_kind(e) for e in events]
    out["n_postponed"] = float(sum("postpone" in k for k in kinds))
    out["n_aborted"] = float(sum("abort" in k for k in kinds))
    t_dec = next((_event_time(e) for e, k in zip(events, kinds) if "decision" in k and e.get("change", True)), None)
    t_end = next((_event_time(e) for e, k in zip(events, kinds) if k in ("lane_change_end", "lane_change_complete", "lc_end")), None)
    if t_dec is not None and t_end is not None and t_end >= t_dec:
        out["decision_to_completion_s"] = t_end - t_dec
    hb = [e for e, k in zip(events, kinds) if "hard_brak" in k]
    if hb or any(k == "run_end" for k in kinds):
        out["hard_brakes_caused"] = float(len(hb))
    return out


def ttc(gap: np.ndarray, closing_speed: np.ndarray) -> np.ndarray:
    """Time to collision gap / closing speed [s]; inf where the vehicles do not close in."""
    gap = np.asarray(gap, dtype=float)
    closing = np.asarray(closing_speed, dtype=float)
    out = np.full(np.broadcast(gap, closing).shape, np.inf)
    m = (closing > 1e-6) & np.isfinite(gap) & (gap >= 0)
    np.divide(gap, closing, out=out, where=m)
    return out


def timeseries_metrics(ts) -> dict[str, float]:
    """Measures from a run's time series (a pandas DataFrame); columns that are absent are skipped."""
    out: dict[str, float] = {}
    cols = set(ts.columns)
    ttcs = []
    speed = ts["speed"].to_numpy(float) if "speed" in cols else None
    for side in ("leader", "follower"):
        for lane in ("", "cur_", "tgt_", "origin_", "target_"):
            g, v = f"{lane}{side}_gap_m", f"{lane}{side}_speed_mps"
            if g in cols and v in cols and speed is not None:
                vs = ts[v].to_numpy(float)
                closing = (speed - vs) if side == "leader" else (vs - speed)
                ttcs.append(ttc(ts[g].to_numpy(float), closing))
    if ttcs:
        m = float(np.min([np.min(a) if a.size else np.inf for a in ttcs]))
        out["min_ttc_s"] = m if math.isfinite(m) else math.nan
    for c in ("traffic_mean_speed_mps", "surrounding_mean_speed_mps"):
        if c in cols:
            out["traffic_mean_speed_mps"] = float(np.nanmean(ts[c].to_numpy(float)))
            break
    return out


def run_metrics(run_dir: Path, summary: dict | None = None) -> dict[str, float]:
    """All metrics of one finished run folder as a flat dict of floats.

    Parameters
    ----------
    run_dir : Path
        Run folder (``summary.json``, optionally ``timeseries.parquet`` and ``events.jsonl``).
    summary : dict, optional
        The summary if already in memory.

    Returns
    -------
    dict of str -> float
    """
    run_dir = Path(run_dir)
    if summary is None:
        summary = json.loads((run_dir / "summary.json").read_text(encoding="utf-8"))
    out = summary_scalars(summary)
    derived = event_metrics(_read_events(run_dir / "events.jsonl"))
    ts_path = run_dir / "timeseries.parquet"
    if ts_path.is_file():
        import pandas as pd

        derived.update(timeseries_metrics(pd.read_parquet(ts_path)))
    for k, v in derived.items():
        out.setdefault(k, v)  # what the bridge itself reports wins
    return out
