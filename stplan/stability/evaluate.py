"""Evaluation of a trained surrogate: the two-question table, paper table 3, baselines, timings, goals.

What ``stplan stability evaluate`` prints (and ``--json`` returns), per set (train = the fit
rows, test = 30 % of the training pool, off-grid held-out, off-grid verdict conditions):

* regression of LTR_max on the runs that did not fail (MSE, RMSE, MAE, MAPE);
* the failure head at its calibrated threshold (recall, precision, missed failures);
* the conformal bound's coverage on the runs that did not fail;
* the boundary's verdicts against the physics verdicts (agreement, false-safe, false-unsafe);
* the paper's table 3 layout over all rows (combined estimate: 1 for a predicted failure);
* the same figures per road-curvature bucket (straight, inside, outside, curved), for the
  Transformer and the baseline on the same rows;
* timings: one forward pass of the candidate set, one ``Planner.plan`` call;
* the goals of docs/stability.md#goals, each with its measured value over all rows, the
  straight rows and the curved rows.

Baselines, on exactly the same rows:

* ``gbm``: scikit-learn gradient boosting (a regressor on the rows that did not fail and a
  classifier for failure, fixed hyper-parameters, ``random_state=0``), calibrated by the same
  code on the same calibration rows, so the two boundaries compare like for like. Tree
  ensembles are the standard to beat on small tabular data (Grinsztajn et al. 2022).
* ``physics``: the roll model itself, the ground truth; what it costs is time: a fresh
  simulation of one plan call's candidates gives ``seconds_per_query``. The re-simulated rows
  are compared with the stored targets (``max_abs_diff_to_dataset``): a non-zero value says
  the dataset was made with another roll model or driver.
"""
from __future__ import annotations

import time

import numpy as np
import pandas as pd

from stplan.stability.artefact import SurrogateModel
from stplan.stability.metrics import PAPER_TABLE3
from stplan.stability.plan_level import plan_level_lines
from stplan.stability.pipeline import (TARGET, calibrate, calibration_rows, design_frame, failure_of, features_of,
                                       names_of, pool_frame, score_model)

__all__ = ["evaluate_model", "gbm_baseline", "physics_baseline", "format_report", "plot_predictions",
           "GOALS", "GOAL_SCOPES", "check_goals"]

# docs/stability.md#goals (issues "two questions, two answers" and 21, the roll boundary where the
# planner uses it): name -> (measure, comparison, target)
GOALS = {
    "test RMSE (no failure)": (("sets", "test", "regression", "rmse"), "<=", 0.008),
    "off-grid RMSE (no failure)": (("sets", "heldout", "regression", "rmse"), "<=", 0.008),
    "test MAPE % (no failure)": (("sets", "test", "regression", "mape"), "<=", 1.0),
    "off-grid MAPE % (no failure)": (("sets", "heldout", "regression", "mape"), "<=", 1.0),
    "off-grid failure recall": (("sets", "heldout", "failure", "recall"), ">=", 0.995),
    "off-grid false-safe rate": (("sets", "heldout", "boundary", "false_safe_rate"), "<=", 0.001),
    "verdict false-safe rate": (("sets", "verdict", "boundary", "false_safe_rate"), "<=", 0.001),
    "off-grid conformal coverage": (("sets", "heldout", "conformal", "coverage"), ">=", 0.99),
    "off-grid coverage, worst bin f >= 0.7": (("sets", "heldout", "conformal", "worst_bin_coverage"), ">=", 0.98),
    "verdict agreement with physics": (("sets", "verdict", "boundary", "agreement"), ">=", 0.995),
    "plan call [ms]": (("timing", "plan_ms"), "<=", 1.0),
}


class _GbmModel:
    """Gradient boosting with the surrogate's interface (outputs, margins, verdicts) for a like-for-like score."""

    def __init__(self, reg, clf, alpha, alpha_failure, threshold):
        self.reg, self.clf = reg, clf
        self.alpha, self.alpha_failure, self.threshold = alpha, alpha_failure, threshold
        self.q, self.failure_threshold = float("nan"), 0.5
        self.q_edges, self.q_bins = (), ()

    def outputs(self, X):
        return self.reg.predict(X), self.clf.predict_proba(X)[:, 1]

    offset = SurrogateModel.offset
    safe = SurrogateModel.safe
    combined = SurrogateModel.combined


def gbm_baseline(df: pd.DataFrame, splits: dict[str, np.ndarray], alpha: float = 0.01, alpha_failure: float = 0.005,
                 threshold: float = 0.9) -> dict:
    """Gradient boosting on the same splits, calibrated the same way: the same score blocks, fit and query time."""
    from threadpoolctl import threadpool_limits

    # one OpenMP thread: on a shared machine the default spin-waiting team is 10-50x slower
    with threadpool_limits(limits=1):
        return _gbm_baseline(df, splits, alpha, alpha_failure, threshold)


def _gbm_baseline(df, splits, alpha, alpha_failure, threshold) -> dict:
    from sklearn.ensemble import HistGradientBoostingClassifier, HistGradientBoostingRegressor

    pool = pool_frame(df)
    fit = pool.iloc[splits["fit"]]
    X, y, fail = features_of(fit), fit[TARGET].to_numpy(float), failure_of(fit)
    t0 = time.perf_counter()
    kw = {"max_iter": 800, "learning_rate": 0.05, "max_leaf_nodes": 15, "min_samples_leaf": 5, "l2_regularization": 1e-3,
          "early_stopping": False, "random_state": 0}
    reg = HistGradientBoostingRegressor(**kw).fit(X[~fail], y[~fail])
    clf = HistGradientBoostingClassifier(**kw).fit(X, fail)
    fit_s = time.perf_counter() - t0
    model = _GbmModel(reg, clf, alpha, alpha_failure, threshold)
    calibrate(model, calibration_rows(df, splits)[0])
    out = score_model(model, df, splits)
    out["fit_seconds"] = fit_s
    Xq = X[:23]
    t0 = time.perf_counter()
    for _ in range(20):
        model.outputs(Xq)
    out["seconds_per_query"] = (time.perf_counter() - t0) / 20
    out["model"] = "sklearn HistGradientBoosting{Regressor,Classifier}(max_iter=800, learning_rate=0.05, max_leaf_nodes=15)"
    return out


def physics_baseline(df: pd.DataFrame, cluster=None, driver=None, seed: int = 0) -> dict:
    """Time of one physics-bounded query (every cluster ratio at one held-out condition) and a re-check of the data.

    The timed query and the re-simulated rows keep their road curvature (``road_curvature``,
    the value the dataset's simulation was given).
    """
    from stplan.cluster import load_cluster
    from stplan.vehicle import DEFAULT_DRIVER, simulate_lane_changes

    cluster = load_cluster() if cluster is None else cluster
    driver = DEFAULT_DRIVER if driver is None else driver
    paths = cluster.paths()
    held = design_frame(df, "heldout")
    src = held if len(held) else df
    row = src.iloc[int(np.random.default_rng(seed).integers(len(src)))]
    cond = (float(row["speed"]), float(row["mu"]), float(row["payload_kg"]))
    kw = {"driver": driver, "keep_series": False, "road_curvature": float(row["road_curvature"])}
    simulate_lane_changes(paths[:1], *cond, **kw)  # warm-up (JIT, caches)
    t0 = time.perf_counter()
    simulate_lane_changes(paths, *cond, **kw)
    per_query = time.perf_counter() - t0
    # re-simulate stored rows: is the dataset what the current roll model says?
    chk = src.sample(n=min(23, len(src)), random_state=seed)
    res = simulate_lane_changes([paths[int(i)] for i in chk["ratio_index"]], chk["speed"].to_numpy(), chk["mu"].to_numpy(),
                                chk["payload_kg"].to_numpy(), driver=driver, keep_series=False,
                                road_curvature=chk["road_curvature"].to_numpy(float))
    ltr = np.where(res.status == "ok", np.minimum(res.ltr_max, 1.0), 1.0)
    return {"seconds_per_query": per_query, "candidates_per_query": len(paths), "seconds_per_run": per_query / len(paths),
            "road_curvature": kw["road_curvature"],
            "max_abs_diff_to_dataset": float(np.max(np.abs(ltr - chk[TARGET].to_numpy(float)))), "n_checked": int(len(chk))}


def timing(model: SurrogateModel, repeats: int = 300) -> dict:
    """Median times [ms] of one forward pass of the cluster's candidates and of one ``Planner.plan`` call."""
    import warnings

    from stplan.cluster import load_cluster
    from stplan.planner import Planner
    from stplan.stability.boundary import OutOfDomainWarning, SurrogateBoundary

    with warnings.catch_warnings():
        # a model trained on other ratios than the shipped cluster's is timed all the same
        warnings.simplefilter("ignore", OutOfDomainWarning)
        # the plan call as the goal counts it: the boundary's verdict and the choice; the roll-model check
        # of the choice (the plan-level guarantee) is timed apart, in the plan-level section
        return _timing(Planner(load_cluster(), boundary=SurrogateBoundary(model), check=False), model, repeats)


def _timing(planner, model: SurrogateModel, repeats: int) -> dict:
    rng = np.random.default_rng(0)
    lo, hi = np.asarray(model.scaling.lo[:3]), np.asarray(model.scaling.hi[:3])
    conds = lo + rng.uniform(size=(repeats, 3)) * (hi - lo)
    k_lo, k_hi = model.scaling.lo[3], model.scaling.hi[3]
    kappas = k_lo + rng.uniform(size=repeats) * (k_hi - k_lo)
    n = len(planner.ratios)
    boundary, paths, ratios = planner.boundary, planner.paths, np.asarray(planner.ratios, dtype=float)
    Xn = boundary.pack(ratios)[1]
    planner.plan(*conds[0])  # warm-up: the fixed-batch session is made here
    fwd, calls, curved = [], [], []
    for (mu, v, m), k in zip(conds, kappas):
        t0 = time.perf_counter()
        model.raw(Xn, batch=n)
        t1 = time.perf_counter()
        planner.plan(mu, v, m)
        t2 = time.perf_counter()
        boundary.evaluate(paths, ratios, mu, v, m, road_curvature=k)
        curved.append(time.perf_counter() - t2)
        calls.append(t2 - t1)
        fwd.append(t1 - t0)
    return {"forward_ms": 1e3 * float(np.median(fwd)), "plan_ms": 1e3 * float(np.median(calls)),
            "plan_p95_ms": 1e3 * float(np.percentile(calls, 95)), "boundary_curved_ms": 1e3 * float(np.median(curved)),
            "candidates": n, "calls": repeats, "threads": 1, "runtime": "onnxruntime, batch fixed at the candidate count"}


def _get(rep: dict, keys: tuple):
    for k in keys:
        if not isinstance(rep, dict) or k not in rep:
            return None
        rep = rep[k]
    return rep


GOAL_SCOPES = ("straight", "curved")  # the curvature buckets every set-based goal is measured on as well


def _met(value, op: str, target: float):
    return None if value is None else bool(value <= target if op == "<=" else value >= target)


def check_goals(rep: dict) -> dict:
    """Each goal of :data:`GOALS` with its measured value and whether it is met (None: not measured).

    A goal on a set (not the timing) is measured over all its rows (``value``, ``met``) and
    again over its straight and its curved rows (``by_curvature``).
    """
    out = {}
    for name, (keys, op, target) in GOALS.items():
        value = _get(rep, keys)
        out[name] = {"value": value, "target": target, "op": op, "met": _met(value, op, target)}
        if keys[0] == "sets":
            scoped = {scope: _get(rep, (*keys[:2], "by_curvature", scope, *keys[2:])) for scope in GOAL_SCOPES}
            out[name]["by_curvature"] = {scope: {"value": v, "met": _met(v, op, target)} for scope, v in scoped.items()}
    return out


def evaluate_model(model: SurrogateModel, df: pd.DataFrame, baselines: bool = True, physics: bool = True,
                   timings: bool = True, plan_conditions: int = 0, progress: bool = False) -> dict:
    """Everything ``stplan stability evaluate`` reports, as one dict.

    Returns
    -------
    dict
        ``sets`` (see :func:`stplan.stability.pipeline.score_model`), the margins (``q``,
        ``failure_threshold``, ...), ``timing`` (forward pass and plan call [ms]), ``goals``,
        ``baselines`` (``gbm``, ``physics``), ``paper`` (table 3), ``recorded`` (metrics in model.json),
        ``plan_level`` (:func:`stplan.stability.plan_level.evaluate_plans` on ``plan_conditions``
        held-out conditions; absent when 0).
    """
    from stplan.errors import InputError

    if model.splits is None:
        raise InputError(f"model {model.path} has no splits.json: cannot tell its training rows from its test rows")
    pool = pool_frame(df)
    n_split = sum(int(v.size) for v in model.splits.values())
    if n_split != len(pool) or max(int(v.max()) for v in model.splits.values() if v.size) >= len(pool):
        raise InputError(f"the model's splits cover {n_split} training rows but the dataset has {len(pool)}: "
                         "evaluate it on the dataset it was trained on")
    # timed first, in a process that has done nothing else yet (as a planner's): after scoring
    # 9000 rows the same calls measured 30-40 % slower here
    times = timing(model, repeats=1000) if timings else None
    rep = score_model(model, df, model.splits)
    rep["onnx"] = model.meta.get("onnx", {})
    if times:
        rep["timing"] = times
    rep["goals"] = check_goals(rep)
    rep["paper"] = PAPER_TABLE3
    rep["recorded"] = model.meta.get("metrics", {})
    rep["baselines"] = {}
    if baselines:
        rep["baselines"]["gbm"] = gbm_baseline(df, model.splits, model.alpha, model.alpha_failure, model.threshold)
    if physics:
        try:
            rep["baselines"]["physics"] = physics_baseline(df)
        except Exception as exc:  # no cluster / no vehicle model: report, do not fail the evaluation
            rep["baselines"]["physics"] = {"error": f"{type(exc).__name__}: {exc}"}
    if plan_conditions:
        from stplan.stability.plan_level import evaluate_plans

        rep["plan_level"] = evaluate_plans(model, plan_conditions, progress=progress)
        g = rep["plan_level"]["goal"]
        rep["goals"]["no chosen plan the roll model rejects"] = {"value": g["value"], "target": g["target"], "op": g["op"],
                                                                 "met": g["met"]}
    return rep


_SET_NAMES = {"train": "train", "test": "test", "heldout": "off-grid", "verdict": "verdict", "calib": "calib"}


def _models(rep: dict) -> list[tuple[str, dict]]:
    gbm = rep.get("baselines", {}).get("gbm")
    return [("Transformer (ours)", rep)] + ([("gradient boosting", gbm)] if gbm and "sets" in gbm else [])


def _set_rows(rep: dict, keys: tuple[str, ...]):
    """(model name, set name, the set's score blocks) for every model of the report and every set in ``keys``."""
    for name, r in _models(rep):
        for key in keys:
            if key in r["sets"]:
                yield name, _SET_NAMES[key], r["sets"][key]


def _regression_lines(rep: dict, block: str, title: str, paper: bool) -> list[str]:
    hdr = f"{'model':<22}{'set':<10}{'n':>6}{'MSE':>11}{'RMSE':>10}{'MAE':>10}{'MAPE %':>9}"
    lines = [title, hdr, "-" * len(hdr)]

    def row(name, split, m):
        lines.append(f"{name:<22}{split:<10}{m.get('n', '')!s:>6}{m['mse']:>11.6f}{m['rmse']:>10.5f}{m['mae']:>10.5f}"
                     f"{m['mape']:>9.3f}")

    if paper:
        for split in ("train", "test"):
            row("paper (TruckSim)", split, PAPER_TABLE3[split])
    for name, set_name, scores in _set_rows(rep, ("train", "test", "heldout")):
        row(name, set_name, scores[block])
    return lines


def _failure_lines(rep: dict) -> list[str]:
    lines = [f"Failure head (unsafe when p >= t; t = {rep['failure_threshold']:.3g}, calibrated for a miss rate "
             f"<= {100 * rep['alpha_failure']:g} % of failures)",
             f"{'model':<22}{'set':<10}{'n':>6}{'failed':>8}{'recall':>9}{'precision':>11}{'missed':>8}{'false alarm':>13}"]
    for name, set_name, scores in _set_rows(rep, ("test", "heldout", "verdict")):
        m = scores["failure"]
        lines.append(f"{name:<22}{set_name:<10}{m['n']:>6}{m['n_failed']:>8}{100 * m['recall']:>8.2f}%"
                     f"{100 * m['precision']:>10.2f}%{m['missed']:>8}{100 * m['false_alarm_rate']:>12.2f}%")
    return lines


def _boundary_lines(rep: dict) -> list[str]:
    offset = (f"q(f) per bin of f from {rep['q_edges']}, at least q = {rep['q']:.4f}," if rep.get("q_bins") else
              f"q = {rep['q']:.4f}")
    lines = [f"Boundary (safe iff p < t and f + q < {rep['threshold']}; {offset} at alpha "
             f"{rep['alpha']:g}) against the physics verdict",
             f"{'model':<22}{'set':<10}{'n':>6}{'coverage':>10}{'agreement':>11}{'false-safe':>12}{'false-unsafe':>14}"]
    for name, set_name, scores in _set_rows(rep, ("test", "heldout", "verdict")):
        c, b = scores["conformal"], scores["boundary"]
        lines.append(f"{name:<22}{set_name:<10}{b['n']:>6}{100 * c['coverage']:>9.2f}%"
                     f"{100 * b['agreement']:>10.2f}%{100 * b['false_safe_rate']:>8.2f}% ({b['false_safe']:>2})"
                     f"{100 * b['false_unsafe_rate']:>8.2f}% ({b['false_unsafe']:>3})")
    lines.append("coverage: share of the runs that did not fail with LTR_max <= f + q; false-safe: called safe, "
                 "unsafe in the roll model (share of all candidates, count)")
    return lines


def _bin_lines(rep: dict) -> list[str]:
    """Coverage of the bound per bin of the estimate f (the Transformer's; off-grid and verdict rows)."""
    sets = rep.get("sets", {})
    rows = [(k, sets[k]["coverage_by_bin"]) for k in ("heldout", "verdict") if "coverage_by_bin" in sets.get(k, {})]
    if not rows:
        return []
    edges = [b["lo"] for b in rows[0][1][1:]]
    offs = f"Mondrian offsets per bin {[round(q, 4) for q in rep['q_bins']]}" if rep.get("q_bins") else \
        f"one offset q = {rep['q']:.4f} for every bin"
    heads = [f"f < {edges[0]:g}"] + [f"{a:g}-{b:g}" for a, b in zip(edges, edges[1:])] + [f">= {edges[-1]:g}"]
    lines = [f"Coverage of f + q per bin of the estimate f (runs that did not fail; {offs})",
             f"{'set':<10}" + "".join(f"{h:>17}" for h in heads)]
    for key, bins in rows:
        cells = "".join(f"{'-':>17}" if not b["n"] else f"{100 * b['coverage']:>8.2f}% ({b['n']:>5})" for b in bins)
        lines.append(f"{_SET_NAMES[key]:<10}{cells}")
    return lines


def _curvature_lines(rep: dict) -> list[str]:
    """Regression, failure head, coverage and verdicts per road-curvature bucket."""
    hdr = (f"{'model':<22}{'set':<10}{'road':<10}{'n':>6}{'RMSE':>9}{'MAPE %':>8}{'recall':>9}{'(missed)':>9}"
           f"{'coverage':>10}{'agreement':>11}{'false-safe':>13}{'false-unsafe':>14}")
    lines = ["Per road curvature (kappa_rel = road curvature x sign of the change: inside > 0, outside < 0; "
             "regression and coverage on the runs that did not fail)", hdr, "-" * len(hdr)]
    for name, set_name, scores in _set_rows(rep, ("test", "heldout", "verdict")):
        for bucket, sc in scores.get("by_curvature", {}).items():
            r, f, c, b = sc["regression"], sc["failure"], sc["conformal"], sc["boundary"]
            recall = "-" if not f["n_failed"] else f"{100 * f['recall']:.2f}%"
            lines.append(f"{name:<22}{set_name:<10}{bucket:<10}{b['n']:>6}{r['rmse']:>9.5f}{r['mape']:>8.2f}{recall:>9}"
                         f"{'(' + str(f['missed']) + ')':>9}{100 * c['coverage']:>9.2f}%{100 * b['agreement']:>10.2f}%"
                         f"{100 * b['false_safe_rate']:>7.2f}% ({b['false_safe']:>3}){100 * b['false_unsafe_rate']:>7.2f}% "
                         f"({b['false_unsafe']:>3})")
    return lines if len(lines) > 3 else []


def _goal_cell(value, met) -> str:
    return f"{'-':>16}" if value is None else f"{value:>10.4g} {'met' if met else 'MISSED':<6}"


def _goal_lines(goals: dict) -> list[str]:
    lines = ["", f"Goals{'':<35}{'target':>10}{'all rows':>17}{'straight':>17}{'curved':>17}"]
    for k, g in goals.items():
        if g["value"] is None:
            continue
        scoped = g.get("by_curvature", {})
        cells = "".join(_goal_cell(scoped.get(s, {}).get("value"), scoped.get(s, {}).get("met")) for s in GOAL_SCOPES)
        lines.append(f"  {k:<38}{g['op']:>3} {g['target']:<6g}{_goal_cell(g['value'], g['met'])}{cells}")
    return lines


def _tail_lines(rep: dict) -> list[str]:
    lines = []
    t, p = rep.get("timing"), rep.get("baselines", {}).get("physics", {})
    if t:
        txt = (f"time ({t['candidates']} candidates, one thread): forward pass {t['forward_ms']:.3f} ms, "
               f"plan call {t['plan_ms']:.3f} ms (p95 {t['plan_p95_ms']:.3f}), boundary on a curve "
               f"{t.get('boundary_curved_ms', float('nan')):.3f} ms")
        if "seconds_per_query" in p:
            txt += (f"; physics boundary {1e3 * p['seconds_per_query']:.0f} ms (re-simulated rows differ from the data by "
                    f"{p['max_abs_diff_to_dataset']:.2g})")
        lines.append(txt)
    goals = rep.get("goals", {})
    if goals:
        lines += _goal_lines(goals)
    return lines


def format_report(rep: dict) -> str:
    """The evaluation as plain-text tables: regression, failure head, boundary, paper table 3, timings, goals."""
    blocks = [_regression_lines(rep, "regression", "Regression of LTR_max on the runs that did not fail "
                                                   "(MAPE in per cent)", paper=False),
              _failure_lines(rep), _boundary_lines(rep), _bin_lines(rep),
              _regression_lines(rep, "table3", "Layout of paper table 3: all runs, a predicted failure counts as "
                                               "LTR_max = 1", paper=True),
              _curvature_lines(rep), plan_level_lines(rep.get("plan_level", {})), _tail_lines(rep)]
    return "\n\n".join("\n".join(b) for b in blocks if b)



def plot_predictions(model: SurrogateModel, df: pd.DataFrame, out, threshold: float | None = None):
    """Predicted vs true LTR_max (paper figure 10) on train, test and held-out rows that did not fail; PNG at ``out``.

    Straight and curved roads in two colours; safe runs called failures are drawn at 1 (red crosses).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from stplan.io import atomic_path
    from stplan.stability.metrics import regression_metrics

    pool = pool_frame(df)
    sets = [("train", pool.iloc[model.splits["fit"]]), ("test", pool.iloc[model.splits["test"]])]
    held = design_frame(df, "heldout")
    if len(held):
        sets.append(("off-grid held-out", held))
    thr = model.threshold if threshold is None else threshold
    fig, axes = plt.subplots(1, len(sets), figsize=(4.2 * len(sets), 4.2), sharex=True, sharey=True, constrained_layout=True)
    for ax, (name, d) in zip(np.atleast_1d(axes), sets):
        f, p = model.outputs(features_of(d, names_of(model)))
        y, fail = d[TARGET].to_numpy(float), failure_of(d)
        m = regression_metrics(y[~fail], f[~fail])
        curved = d["kappa_rel"].to_numpy(float) != 0.0
        for sel, label in ((~fail & ~curved, "did not fail, straight"), (~fail & curved, "did not fail, curved")):
            ax.scatter(y[sel], f[sel], s=7, alpha=0.6, lw=0, label=label)
        alarm = ~fail & (p >= model.failure_threshold)
        ax.scatter(y[alarm], np.ones(alarm.sum()), s=14, marker="x", color="tab:red", lw=0.8, label="called a failure")
        ax.plot([0, 1.05], [0, 1.05], "k-", lw=0.8)
        ax.axhline(thr - model.q, color="tab:red", ls=":", lw=0.8, label=f"f = {thr} - q (U = {thr})")
        ax.axvline(thr, color="tab:red", ls="--", lw=0.8, label=f"LTR_max = {thr}")
        ax.set_title(f"{name} (n={m['n']} did not fail): RMSE {m['rmse']:.4f}, MAPE {m['mape']:.2f} %", fontsize=8)
        ax.set_xlabel("true LTR_max (roll model) [-]")
        ax.set_aspect("equal")
    np.atleast_1d(axes)[0].set_ylabel("predicted LTR_max (Transformer) [-]")
    np.atleast_1d(axes)[0].legend(fontsize=7, loc="upper left")
    with atomic_path(out) as tmp:
        fig.savefig(tmp, dpi=130, format="png")
    plt.close(fig)
    return out
