"""Figures: paper-style case-study panels (figures 12-15), one run over time, density curves,
LTR distributions.

matplotlib with the Agg backend only (no display needed); every figure is written as PNG
and SVG, atomically. Colours and line styles are fixed per planner so that all figures of
a report read the same way.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from stplan.io import atomic_path  # noqa: E402

__all__ = [
    "PLANNER_STYLE",
    "save",
    "case_figure",
    "run_figure",
    "density_figure",
    "ltr_distribution_figure",
    "series",
    "DENSITY_PANELS",
]

PLANNER_STYLE: dict[str, dict] = {
    "stplan": {"color": "#1f77b4", "ls": "-", "label": "stplan (ours)"},
    "sigmoid": {"color": "#d62728", "ls": "--", "label": "Sigmoid [10]"},
    "quintic": {"color": "#2ca02c", "ls": "-.", "label": "quintic (Werling)"},
    "sumo": {"color": "#9467bd", "ls": ":", "label": "SUMO LC model"},
    "stplan-unconstrained": {"color": "#ff7f0e", "ls": (0, (5, 1, 1, 1)), "label": "stplan w/o roll boundary"},
}


def _style(planner: str) -> dict:
    return PLANNER_STYLE.get(planner, {"color": "0.4", "ls": "-", "label": planner})


def save(fig, stem: Path, formats: Sequence[str] = ("png", "svg"), dpi: int = 130) -> list[Path]:
    """Write ``fig`` as ``stem.png`` / ``stem.svg`` atomically and close it."""
    stem = Path(stem)
    out = []
    for fmt in formats:
        p = stem.with_suffix("." + fmt)
        with atomic_path(p) as tmp:
            fig.savefig(tmp, format=fmt, dpi=dpi, bbox_inches="tight")
        out.append(p)
    plt.close(fig)
    return out


# Column names the bridge's time series may use for each quantity (first match wins), and
# the factor to the plotted unit. Kept in one place so a renamed column is one edit.
_SERIES = {
    "x": (("x_m", 1.0), ("x", 1.0), ("ego_x", 1.0)),
    "y": (("y_m", 1.0), ("y", 1.0), ("ego_y", 1.0)),
    "y_ref": (("ref_y", 1.0), ("y_ref_m", 1.0), ("y_ref", 1.0)),
    "ltr": (("ltr_max_abs", 1.0), ("ltr", 1.0)),
    "steer_deg": (("steer_wheel_deg", 1.0), ("steering_wheel_deg", 1.0), ("steer_deg", 1.0)),
    "yaw_rate_deg_s": (("yaw_rate_deg_s", 1.0), ("yaw_rate", 180.0 / math.pi), ("yaw_rate_rad_s", 180.0 / math.pi)),
    "lat_acc_g": (("lat_acc_g", 1.0), ("lat_acc", 1.0 / 9.80665), ("a_y", 1.0 / 9.80665)),
    "yaw_rate_trailer_deg_s": (("yaw_rate_trailer", 180.0 / math.pi),),
    "lat_acc_trailer_g": (("lat_acc_trailer", 1.0 / 9.80665),),
    "speed_kmh": (("speed", 3.6), ("speed_mps", 3.6)),
}


def series(ts: pd.DataFrame, name: str) -> np.ndarray | None:
    """One quantity of a run's time series in the plotted unit, or None if not recorded.

    "ltr" is the largest of |LTR| of tractor, trailer and whole vehicle per step, the value
    the 0.9 boundary applies to (docs/paper_readings.md#r9-ltr).
    """
    if name == "ltr" and {"ltr_tractor", "ltr_trailer", "ltr_total"} <= set(ts.columns):
        return np.abs(ts[["ltr_tractor", "ltr_trailer", "ltr_total"]].to_numpy(float)).max(axis=1)
    for col, factor in _SERIES[name]:
        if col in ts.columns:
            return ts[col].to_numpy(float) * factor
    return None


_CASE_PANELS = (
    ("y", "(a) path tracking: lateral position [m]"),
    ("ltr", "(b) max |LTR| tractor/trailer/whole [-]"),
    ("steer_deg", "(c) steering-wheel angle [deg]"),
    ("yaw_rate_deg_s", "(d) yaw rate [deg/s]"),
    ("lat_acc_g", "(e) lateral acceleration [g]"),
)


def case_figure(
    runs: Mapping[str, pd.DataFrame],
    title: str,
    window: tuple[float, float] | None = None,
    ltr_threshold: float = 0.9,
):
    """Figure 12-15 style panels of one case: every planner overlaid against distance.

    Parameters
    ----------
    runs : mapping planner -> time series (DataFrame)
    title : str
    window : (x0, x1), optional
        Distance range shown [m] (default: where any planner's lateral position moves).
    ltr_threshold : float
        The roll-stability boundary, drawn in the LTR panel.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, axes = plt.subplots(len(_CASE_PANELS), 1, figsize=(8.0, 12.5), sharex=True)
    if window is None:
        window = _active_window(runs)
    for planner, ts in runs.items():
        x = series(ts, "x")
        if x is None:
            continue
        st = _style(planner)
        m = (x >= window[0]) & (x <= window[1]) if window else np.ones_like(x, bool)
        for ax, (name, _) in zip(axes, _CASE_PANELS):
            v = series(ts, name)
            if v is None:
                continue
            ax.plot(x[m], v[m], color=st["color"], ls=st["ls"], lw=1.4, label=st["label"])
            if name == "y":
                ref = series(ts, "y_ref")
                if ref is not None:
                    ax.plot(x[m], ref[m], color=st["color"], ls="-", lw=0.7, alpha=0.45)
    for ax, (name, label) in zip(axes, _CASE_PANELS):
        ax.set_ylabel(label, fontsize=8.5)
        ax.grid(alpha=0.3)
        if name == "ltr":
            ax.axhline(ltr_threshold, color="k", lw=0.8, ls="--")
            ax.text(ax.get_xlim()[0], ltr_threshold, f" boundary {ltr_threshold:g}", va="bottom", fontsize=7)
    # one legend above the panels, so that it hides no curve
    handles, labels = axes[0].get_legend_handles_labels()
    keep = [(h, l) for h, l in zip(handles, labels) if not l.startswith("_")]
    fig.suptitle(title, fontsize=10)
    if keep:
        fig.legend(*zip(*keep), loc="upper center", ncol=min(5, len(keep)), fontsize=7.5, bbox_to_anchor=(0.5, 0.975), frameon=False)
    axes[-1].set_xlabel("distance along the road [m]")
    if axes[0].lines:
        axes[0].text(0.01, 0.02, "thin lines: planned path", transform=axes[0].transAxes, fontsize=7, alpha=0.7)
    fig.tight_layout(rect=(0, 0, 1, 0.955))
    return fig


# panel of the run figure -> (semitrailer companion series, its label)
_TRAILER = {"yaw_rate_deg_s": ("yaw_rate_trailer_deg_s", "semitrailer"), "lat_acc_g": ("lat_acc_trailer_g", "semitrailer")}
_RUN_PANELS = (
    ("y", "(a) lateral position [m]"),
    ("ltr", "(b) max |LTR| [-]"),
    ("steer_deg", "(c) steering-wheel angle [deg]"),
    ("yaw_rate_deg_s", "(d) yaw rate [deg/s]"),
    ("lat_acc_g", "(e) lateral acceleration [g]"),
    ("speed_kmh", "(f) speed [km/h]"),
)


def run_figure(ts: pd.DataFrame, title: str, t0: float = 0.0, windows: Sequence[tuple[float, float, str]] = (),
               marks: Sequence[tuple[float, str]] = (), ltr_threshold: float = 0.9):
    """One run's time series against time: path, LTR, steering, yaw rate, lateral
    acceleration and speed of the truck, one panel each.

    Parameters
    ----------
    ts : DataFrame
        The run's ``timeseries.parquet`` (SUMO time in column ``time``).
    title : str
    t0 : float
        SUMO time shown as 0 [s] (the truck's departure), so that the axis counts like the
        times of ``summary.json``.
    windows : sequence of (start, end, label)
        SUMO-time intervals shaded in every panel (the lane change; an abort).
    marks : sequence of (time, label)
        SUMO times drawn as vertical lines (the decision, collisions).
    ltr_threshold : float
        The roll-stability boundary, drawn in the LTR panel.

    Returns
    -------
    matplotlib.figure.Figure or None
        None when the time series has no rows or no time column.
    """
    if ts is None or ts.empty or "time" not in ts.columns:
        return None
    t = ts["time"].to_numpy(float) - t0
    fig, axes = plt.subplots(len(_RUN_PANELS), 1, figsize=(8.0, 13.0), sharex=True)
    for ax, (name, label) in zip(axes, _RUN_PANELS):
        v = series(ts, name)
        if v is not None:
            ax.plot(t, v, color="#1f77b4", lw=1.3, label="tractor" if name in _TRAILER else "truck")
        if name == "y" and series(ts, "y_ref") is not None:
            ax.plot(t, series(ts, "y_ref"), color="k", lw=0.8, ls="--", alpha=0.6, label="planned path")
        if name in _TRAILER and series(ts, _TRAILER[name][0]) is not None:
            ax.plot(t, series(ts, _TRAILER[name][0]), color="#d62728", lw=1.0, ls="--", label=_TRAILER[name][1])
        if name == "ltr":
            ax.axhline(ltr_threshold, color="k", lw=0.8, ls="--")
            ax.text(t[0], ltr_threshold, f" boundary {ltr_threshold:g}", va="bottom", fontsize=7)
        for a, b, text in windows:
            ax.axvspan(a - t0, b - t0, color="0.85", alpha=0.6, lw=0, label=text)
        for tm, text in marks:
            ax.axvline(tm - t0, color="#9467bd", lw=0.9, ls=":", label=text)
        ax.set_ylabel(label, fontsize=8.5)
        ax.grid(alpha=0.3)
        if v is None:
            ax.text(0.5, 0.5, "not recorded", transform=ax.transAxes, ha="center", va="center", fontsize=8, color="0.4")
        if name in ("y", "yaw_rate_deg_s"):  # one legend for the shared marks, one for tractor / semitrailer
            handles, labels = ax.get_legend_handles_labels()
            keep = {lab: h for lab, h in zip(labels, handles) if name == "y" or lab in ("tractor", "semitrailer")}
            if keep:
                ax.legend(keep.values(), keep.keys(), fontsize=7, loc="best")
    axes[-1].set_xlabel("time since the truck's departure [s]" if t0 else "SUMO time [s]")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.975))
    return fig


def _active_window(runs: Mapping[str, pd.DataFrame], margin: float = 60.0):
    lo, hi = math.inf, -math.inf
    for ts in runs.values():
        x, y = series(ts, "x"), series(ts, "y")
        if x is None or y is None or not len(y):
            continue
        moving = np.abs(y - y[0]) > 0.02
        if moving.any():
            idx = np.flatnonzero(moving)
            lo, hi = min(lo, x[idx[0]]), max(hi, x[idx[-1]])
    if not math.isfinite(lo):
        return None
    return lo - margin, hi + margin


# metric column of the wide table -> (panel title, scale to shown unit)
DENSITY_PANELS: dict[str, tuple[str, float]] = {
    "lane_change_success": ("lane-change success rate [-]", 1.0),
    "decision_to_end_s": ("decision to completion [s]", 1.0),
    "ltr_max": ("LTR_max [-]", 1.0),
    "min_gap_m": ("min gap to neighbours [m]", 1.0),
    "min_ttc_s": ("min time-to-collision [s]", 1.0),
    "time_loss_s": ("truck time loss [s]", 1.0),
    "traffic_speed": ("surrounding traffic mean speed [km/h]", 3.6),
    "hard_brakes_caused": ("hard-braking onsets of followers per run [-]", 1.0),
    "postponed": ("postponed changes per run [-]", 1.0),
    "aborted": ("aborted changes per run [-]", 1.0),
}


_BOUNDED_01 = ("lane_change_success", "ltr_max")


def density_figure(wide: pd.DataFrame, flow_col: str = "flow_veh_h_lane", planner_col: str = "planner", level: float = 0.95):  # noqa: C901 - legacy, see tests/test_code_style.py
    """Density curves: each measure's mean against traffic flow per planner, with a
    ``level`` confidence band of the mean (Student t over the replicates; Wilson for the
    success rate, a proportion).

    Returns
    -------
    matplotlib.figure.Figure or None
        None when the table has no finished runs with a flow axis.
    """
    from analysis.tables import mean_ci, success_flags, traffic_speed_column, wilson_ci

    df = wide[wide["simulation"] == "ran"].copy() if "simulation" in wide else wide.copy()
    if df.empty or flow_col not in df or planner_col not in df:
        return None
    df["lane_change_success"] = success_flags(df)
    speed_col = traffic_speed_column(df)
    if speed_col:
        df["traffic_speed"] = df[speed_col]
    panels = [(k, v) for k, v in DENSITY_PANELS.items() if k in df.columns and np.isfinite(df[k].to_numpy(float)).any()]
    if not panels:
        return None
    ncol = 2
    nrow = math.ceil(len(panels) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(10, 2.9 * nrow), squeeze=False)
    n_per_point = int(df.groupby([planner_col, flow_col]).size().median())
    flows_all = sorted(float(f) for f in df[flow_col].unique())
    for ax, (metric, (label, scale)) in zip(axes.flat, panels):
        # every measure here is >= 0; shares and LTR are <= 1: the band is cut there
        upper = 1.0 if metric in _BOUNDED_01 else math.inf
        for planner, g in df.groupby(planner_col, sort=True):
            st = _style(str(planner))
            flows, mean, lo, hi = [], [], [], []
            for flow, h in g.groupby(flow_col, sort=True):
                vals = h[metric].to_numpy(float)
                vals = vals[np.isfinite(vals)]
                if metric == "lane_change_success":
                    m, a, b, n = wilson_ci(vals, level)
                else:
                    m, a, b, n = mean_ci(vals, level)
                if n == 0:
                    continue
                flows.append(float(flow))
                mean.append(m * scale)
                lo.append(max(a, 0.0) * scale if math.isfinite(a) else m * scale)
                hi.append(min(b, upper) * scale if math.isfinite(b) else m * scale)
            if not flows:
                continue
            ax.plot(flows, mean, color=st["color"], ls=st["ls"], marker="o", ms=3.5, lw=1.4, label=st["label"])
            ax.fill_between(flows, lo, hi, color=st["color"], alpha=0.15, lw=0)
        # y range from the runs themselves, so that the wide bands of few seeds do not hide the means
        obs = df[metric].to_numpy(float) * scale
        obs = obs[np.isfinite(obs)]
        if obs.size:
            y0, y1 = float(obs.min()), float(obs.max())
            if metric == "ltr_max":
                y1 = max(y1, 0.95)
            pad = 0.15 * (y1 - y0) if y1 > y0 else max(0.1 * abs(y1), 0.05)
            ax.set_ylim(y0 - pad, y1 + pad)
        ax.set_xticks(flows_all)
        ax.set_title(label, fontsize=9)
        ax.grid(alpha=0.3)
        ax.set_xlabel("flow [veh/h/lane]", fontsize=8)
        if metric == "ltr_max":
            ax.axhline(0.9, color="k", lw=0.8, ls="--")
    for ax in list(axes.flat)[len(panels):]:
        ax.set_visible(False)
    axes.flat[0].legend(fontsize=7.5)
    fig.suptitle(f"traffic-density sweep: mean and {int(level * 100)} % confidence band of the mean "
                 f"(about {n_per_point} seeds per point; Wilson interval for the success rate)", fontsize=10)
    fig.tight_layout()
    return fig


def ltr_distribution_figure(wide: pd.DataFrame, planner_col: str = "planner", threshold: float = 0.9):
    """LTR_max of every finished run per planner: box plot with the runs as points.

    Returns
    -------
    matplotlib.figure.Figure or None
    """
    df = wide[wide["simulation"] == "ran"] if "simulation" in wide else wide
    if df.empty or "ltr_max" not in df or planner_col not in df:
        return None
    order = [p for p in PLANNER_STYLE if p in set(df[planner_col])] + sorted(set(df[planner_col]) - set(PLANNER_STYLE))
    data = [df.loc[df[planner_col] == p, "ltr_max"].dropna().to_numpy(float) for p in order]
    keep = [i for i, d in enumerate(data) if d.size]
    if not keep:
        return None
    order, data = [order[i] for i in keep], [data[i] for i in keep]
    fig, ax = plt.subplots(figsize=(1.6 + 1.4 * len(order), 4.0))
    ax.boxplot(data, whis=(5, 95), showfliers=False, widths=0.55)
    ax.set_xticks(range(1, len(order) + 1), [_style(p)["label"] for p in order], rotation=15, fontsize=8)
    rng = np.random.default_rng(0)  # jitter only; fixed so the figure is reproducible
    for i, (p, d) in enumerate(zip(order, data), start=1):
        ax.scatter(i + rng.uniform(-0.18, 0.18, d.size), d, s=9, color=_style(p)["color"], alpha=0.6, zorder=3)
    ax.axhline(threshold, color="k", lw=0.8, ls="--")
    ax.set_ylabel("LTR_max [-]")
    ax.set_title("LTR_max per run (box: quartiles, whiskers: 5-95 %)", fontsize=9)
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    return fig


def condition_figure(wide: pd.DataFrame, x_col: str, facet_cols: Sequence[str] = (), metric: str = "ltr_max",
                     planner_col: str = "planner", max_panels: int = 12):
    """A measure against one condition axis (e.g. LTR_max against mu), one line per planner,
    one panel per combination of the ``facet_cols`` (e.g. payload x scenario); means over
    replicates.

    Returns
    -------
    matplotlib.figure.Figure or None
        None when there is nothing to draw or more than ``max_panels`` panels.
    """
    df = wide[wide["simulation"] == "ran"] if "simulation" in wide else wide
    if df.empty or metric not in df or x_col not in df or planner_col not in df:
        return None
    facet_cols = [c for c in facet_cols if c in df.columns and df[c].nunique() > 1]
    groups = list(df.groupby(facet_cols, sort=True)) if facet_cols else [((), df)]
    if not groups or len(groups) > max_panels:
        return None
    ncol = min(3, len(groups))
    nrow = math.ceil(len(groups) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 3.2 * nrow), squeeze=False, sharey=True)
    for ax, (key, g) in zip(axes.flat, groups):
        key = key if isinstance(key, tuple) else (key,)
        for planner, h in g.groupby(planner_col, sort=True):
            st = _style(str(planner))
            m = h.groupby(x_col, sort=True)[metric].mean()
            xs, ys = m.index.to_numpy(float), m.to_numpy(float)
            ax.plot(xs, ys, color=st["color"], ls=st["ls"], marker="o", ms=3.5, label=st["label"])
            if "lane_change_executed" in h:
                done = h.groupby(x_col, sort=True)["lane_change_executed"].mean().reindex(m.index).to_numpy(float)
                miss = ~(done >= 1.0)
                # open marker: (some) runs of this condition did not complete the lane change
                ax.scatter(xs[miss], ys[miss], s=42, facecolors="white", edgecolors=st["color"], zorder=4)
        if metric == "ltr_max":
            ax.axhline(0.9, color="k", lw=0.8, ls="--")
        ax.set_title(", ".join(f"{c} = {v}" for c, v in zip(facet_cols, key)) or metric, fontsize=9)
        ax.set_xlabel(x_col, fontsize=8)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(groups):]:
        ax.set_visible(False)
    axes.flat[0].set_ylabel(metric)
    axes.flat[0].legend(fontsize=7)
    fig.tight_layout()
    return fig
