"""Dataset table -> trained, calibrated, evaluated surrogate (what ``stplan stability train`` runs).

The dataset table is the one :mod:`stplan.stability.dataset` writes: one row per
closed-loop run with the feature columns ``mu, speed, payload_kg, kappa_rel, w1, w2``, the targets
``ltr_max`` and ``failure``, and a ``design`` column:

* ``grid`` and ``train`` rows form the training pool, split 7:3 into train and test
  (the train part again into ``fit`` and ``val`` for early stopping);
* ``calib`` rows (off-grid) calibrate the two margins: the conformal offset q of LTR_max
  on the rows that did not fail, and the failure threshold t on the rows that did;
* ``heldout`` rows (off-grid, independent of ``calib``) check both;
* ``verdict`` rows (off-grid conditions x every ratio) measure the agreement of the
  boundary with the physics verdict, candidate by candidate, as the planner uses it.

Two questions, two answers (docs/stability.md#two-questions): regression metrics are
over the rows that did not fail (their LTR_max is a smooth function of the conditions);
the failure head is scored by recall and precision; ``table3`` keeps the paper's layout
over *all* rows, with the combined estimate (1 for a predicted failure, else f).

Road curvature (issue 14): every set is scored again per curvature bucket (``by_curvature``:
``straight``, ``inside``, ``outside`` and ``curved`` = inside and outside,
:func:`stplan.stability.dataset.curvature_bucket`), so a model that is good on average but
poor on curves, or in the other direction, shows it.
"""
from __future__ import annotations

import dataclasses
import os
import platform
import time

import numpy as np
import pandas as pd

from stplan.errors import InputError
from stplan.stability.artefact import SurrogateModel, current_model_hash
from stplan.stability.conformal import binned_quantiles, conformal_quantile, failure_threshold
from stplan.stability.features import FEATURE_UNITS, FEATURES, FEATURES_CG, feature_set
from stplan.stability.metrics import (COVERAGE_EDGES, classification_metrics, conformal_metrics, coverage_by_bin,
                                      regression_metrics, verdict_metrics)
from stplan.stability.config import ModelConfig
from stplan.stability.train import TrainConfig, make_splits, train_model

__all__ = ["TARGET", "POOL_DESIGNS", "CURVATURE_BUCKETS", "pool_frame", "design_frame", "calibration_rows", "calibration_meta", "features_of",
           "failure_of", "names_of", "train_surrogate", "score_model", "curvature_masks", "design_ranges"]

TARGET = "ltr_max"
POOL_DESIGNS = ("grid", "train")  # the designs the 7:3 train / test split cuts


CURVATURE_BUCKETS = ("straight", "inside", "outside", "curved")


def features_of(df: pd.DataFrame, names: tuple[str, ...] | None = None) -> np.ndarray:
    """The feature matrix (SI units) of a dataset table in the order of ``names`` (a model's
    ``scaling.names``); None: the dataset's own, seven with a ``payload_cg_m`` column
    (:data:`~stplan.stability.features.FEATURES_CG`), else six."""
    if names is None:
        names = FEATURES_CG if "payload_cg_m" in df.columns else FEATURES
    missing = [c for c in (*names, TARGET) if c not in df.columns]
    if missing:
        hint = (" (a dataset made before the road-curvature input: make a new one with `stplan stability dataset`)"
                if missing == ["kappa_rel"] else
                " (a dataset made before the payload-CG input: make a new one with `stplan stability dataset`)"
                if missing == ["payload_cg_m"] else "")
        raise InputError(f"dataset lacks the columns {missing}{hint}")
    return df.loc[:, list(names)].to_numpy(dtype=np.float64)


def names_of(model) -> tuple[str, ...] | None:
    """A model's feature names (its scaling's); None for a model without a scaling (the GBM baseline
    of the evaluation, fitted on the dataset's own features)."""
    scaling = getattr(model, "scaling", None)
    return None if scaling is None else tuple(scaling.names)


def failure_of(df: pd.DataFrame) -> np.ndarray:
    """The failure flags: the ``failure`` column, else ``failed | wheel_lift``, else ``ltr_max >= 1``."""
    if "failure" in df.columns:
        return df["failure"].to_numpy(dtype=bool)
    if "failed" in df.columns:
        lift = df["wheel_lift"].to_numpy(dtype=bool) if "wheel_lift" in df.columns else False
        return df["failed"].to_numpy(dtype=bool) | lift
    return df[TARGET].to_numpy(dtype=float) >= 1.0


def unsafe_of(df: pd.DataFrame) -> np.ndarray:
    """The physics verdict "unsafe": the run failed or its LTR_max reached 0.9."""
    return failure_of(df) | (df[TARGET].to_numpy(dtype=float) >= 0.9)


def design_frame(df: pd.DataFrame, name: str) -> pd.DataFrame:
    """The rows of one design, with a fresh 0-based index (empty without a design column)."""
    if "design" not in df.columns:
        return df.iloc[:0]
    return df[df["design"] == name].reset_index(drop=True)


def pool_frame(df: pd.DataFrame) -> pd.DataFrame:
    """The training pool (grid and train designs; every row without a design column), fresh index."""
    if "design" not in df.columns:
        return df.reset_index(drop=True)
    return df[df["design"].isin(POOL_DESIGNS)].reset_index(drop=True)


def calibration_rows(df: pd.DataFrame, splits: dict[str, np.ndarray]) -> tuple[pd.DataFrame, str]:
    """(rows, source) of the calibration: the ``calib`` design if present, else the pool's calib split."""
    cal = design_frame(df, "calib")
    if len(cal):
        return cal, "calib design (off-grid Latin hypercube)"
    return pool_frame(df).iloc[splits["calib"]].reset_index(drop=True), "calib split of the training pool"


def calibrate(model: SurrogateModel, cal: pd.DataFrame, edges=()) -> dict:
    """Set the model's conformal offsets (rows that did not fail) and failure threshold t (rows that failed).

    The marginal offset q and, with ``edges`` (e.g. :data:`~stplan.stability.conformal.DEFAULT_EDGES`;
    default none), the Mondrian offsets per bin of the estimate f
    (:func:`~stplan.stability.conformal.binned_quantiles`). Returns the bins' table (``{}``
    without edges or rows) for the model's metadata.
    """
    f, p = model.outputs(features_of(cal, names_of(model)))
    fail = failure_of(cal)
    y = cal[TARGET].to_numpy(float)
    model.q = conformal_quantile(y[~fail], f[~fail], model.alpha) if (~fail).any() else float("inf")
    model.failure_threshold = failure_threshold(p[fail], model.alpha_failure) if fail.any() else 0.5
    model.q_edges, model.q_bins, bins = (), (), {}
    if len(edges) and (~fail).any():
        bins = binned_quantiles(y[~fail], f[~fail], edges, model.alpha)
        model.q_edges, model.q_bins = tuple(bins["edges"]), tuple(bins["q"])
    return bins


def _worst_bin(bins: list[dict], from_f: float = 0.7) -> float | None:
    """The lowest coverage over the bins of the estimate from ``from_f`` up that hold rows (None: none do)."""
    cov = [b["coverage"] for b in bins if b["lo"] is not None and b["lo"] >= from_f and b["n"]]
    return min(cov) if cov else None


def _blocks(model, y: np.ndarray, fail: np.ndarray, unsafe: np.ndarray, f: np.ndarray, p: np.ndarray) -> dict:
    """The score blocks of one set of rows from the model's outputs (f, p) there."""
    bins = coverage_by_bin(y[~fail], f[~fail], model.offset(f[~fail]), COVERAGE_EDGES)
    return {
        "regression": regression_metrics(y[~fail], f[~fail]),
        "table3": regression_metrics(y, model.combined(f, p)),
        "failure": classification_metrics(fail, p, model.failure_threshold),
        "conformal": {**conformal_metrics(y[~fail], f[~fail] + model.offset(f[~fail]), model.threshold),
                      "worst_bin_coverage": _worst_bin(bins)},
        "coverage_by_bin": bins,
        "boundary": verdict_metrics(unsafe, model.safe(f, p)),
    }


def curvature_masks(d: pd.DataFrame) -> dict[str, np.ndarray]:
    """Row masks of the curvature buckets of :data:`CURVATURE_BUCKETS` (the empty ones left out)."""
    from stplan.stability.dataset import curvature_bucket

    bucket = curvature_bucket(d["kappa_rel"].to_numpy(float))
    masks = {name: bucket == name for name in CURVATURE_BUCKETS[:3]}
    masks["curved"] = bucket != "straight"
    return {k: m for k, m in masks.items() if m.any()}


def _set_scores(model: SurrogateModel, d: pd.DataFrame) -> dict:
    """Every score of ``model`` on the rows ``d``, and again per curvature bucket (``by_curvature``)."""
    f, p = model.outputs(features_of(d, names_of(model)))
    y, fail, unsafe = d[TARGET].to_numpy(float), failure_of(d), unsafe_of(d)
    out = _blocks(model, y, fail, unsafe, f, p)
    out["by_curvature"] = {k: _blocks(model, y[m], fail[m], unsafe[m], f[m], p[m]) for k, m in curvature_masks(d).items()}
    return out


def score_model(model: SurrogateModel, df: pd.DataFrame, splits: dict[str, np.ndarray]) -> dict:
    """Metrics of ``model`` per set: the pool's fit / val / test splits and the off-grid designs.

    Returns
    -------
    dict
        ``sets``: per set (``train`` = the fit rows, ``val``, ``test``, ``calib``, ``heldout``,
        ``verdict``) the blocks ``regression`` (rows that did not fail), ``table3`` (all rows,
        combined estimate), ``failure`` (the head at threshold t), ``conformal`` (coverage of
        f + q on the rows that did not fail) and ``boundary`` (verdicts vs physics), and
        ``by_curvature``: the same blocks per curvature bucket (straight, inside, outside, curved);
        ``q``, ``alpha``, ``failure_threshold``, ``alpha_failure``, ``threshold``.
    """
    pool = pool_frame(df)
    sets = {name: pool.iloc[splits[key]] for key, name in (("fit", "train"), ("val", "val"), ("test", "test"))}
    sets["calib"] = calibration_rows(df, splits)[0]
    for name in ("heldout", "verdict"):
        sets[name] = design_frame(df, name)
    return {"sets": {name: _set_scores(model, d) for name, d in sets.items() if len(d)},
            "q": model.q, "q_edges": list(model.q_edges), "q_bins": list(model.q_bins), "alpha": model.alpha,
            "failure_threshold": model.failure_threshold, "alpha_failure": model.alpha_failure, "threshold": model.threshold}


def train_surrogate(df: pd.DataFrame, dataset_meta: dict | None = None, model_config: ModelConfig = ModelConfig(),
                    config: TrainConfig = TrainConfig(), alpha: float = 0.01, threshold: float = 0.9,
                    progress: bool = True, alpha_failure: float = 0.005, bins: tuple[float, ...] = ()) -> SurrogateModel:
    """Train, calibrate and score a surrogate on a dataset table.

    Parameters
    ----------
    df : DataFrame
        The dataset (pool rows for fitting, calib rows for the margins, heldout and verdict
        rows for evaluation).
    dataset_meta : dict, optional
        The dataset's metadata JSON, recorded in the model (roll-model hash, design, ...).
    model_config, config : ModelConfig, TrainConfig
    alpha : float
        Miscoverage of the conformal upper bound of LTR_max (0.01 -> 99 %).
    threshold : float
        LTR_max boundary.
    progress : bool
        tqdm progress on stderr.
    alpha_failure : float
        Allowed share of failed runs called safe by the failure head (0.005 -> recall 99.5 %).
    bins : tuple of float
        Edges of the bins of the estimate f for Mondrian offsets (:func:`calibrate`); () = one
        marginal offset (the default, docs/stability.md#coverage-by-predicted-ltr says why).

    Returns
    -------
    SurrogateModel
        With ``meta`` (metrics, config, provenance) and ``splits`` filled in, ready for
        :func:`stplan.stability.artefact.save_model`.
    """
    from stplan.stability.runtime import export_onnx

    dataset_meta = dict(dataset_meta or {})
    pool = pool_frame(df)
    if len(pool) < 50:
        raise InputError(f"dataset has {len(pool)} training rows (grid and train designs); at least 50 are needed")
    X, y, fail = features_of(pool), pool[TARGET].to_numpy(float), failure_of(pool)
    if model_config.n_features != X.shape[1]:  # the dataset's features decide the tokens (six, or seven with the CG)
        model_config = dataclasses.replace(model_config, n_features=int(X.shape[1]))
    if not np.all(np.isfinite(y)):
        raise InputError("dataset target ltr_max contains non-finite values")
    splits = make_splits(len(pool), config, external_calib=bool(len(design_frame(df, "calib"))))
    fit, val = splits["fit"], splits["val"]
    res = train_model(X[fit], y[fit], X[val], y[val], model_config, config, progress, fail_fit=fail[fit], fail_val=fail[val],
                      ranges=design_ranges(dataset_meta, X[fit]))
    model = SurrogateModel(model_config, export_onnx(res.net), res.scaling, res.y_mean, res.y_std, alpha=alpha,
                           threshold=threshold, alpha_failure=alpha_failure, splits=splits, _net=res.net,
                           log_target=config.log_target)
    cal, cal_source = calibration_rows(df, splits)
    bins = calibrate(model, cal, bins)
    model.meta = _provenance(res, config, splits, dataset_meta)
    model.meta["onnx"] = {"opset": 17, "max_abs_diff_to_torch": _onnx_vs_torch(model, X[splits["test"]])}
    model.meta["metrics"] = score_model(model, df, splits)
    model.meta.update(calibration_meta(model, cal, cal_source, bins))
    return model


def calibration_meta(model: SurrogateModel, cal: pd.DataFrame, source: str, bins: dict) -> dict:
    """The ``conformal`` and ``failure`` blocks of model.json after :func:`calibrate` on the rows ``cal``."""
    n_fail = int(failure_of(cal).sum())
    conformal = {"q": model.q, "alpha": model.alpha, "n_calib": int(len(cal) - n_fail), "calibration": source,
                 "rows": "calibration rows that did not fail",
                 "rank": "ceil((n+1)(1-alpha))-th smallest signed residual y - f"}
    if bins:
        conformal["bins"] = {**bins, "rule": "Mondrian: one offset per bin of the estimate f (edges[b-1] <= f < "
                                             "edges[b]), from the bin's rows (and its neighbours' below while "
                                             "fewer than min_rows), raised to the marginal q"}
    failure = {"threshold": model.failure_threshold, "alpha": model.alpha_failure, "n_calib": n_fail,
               "rule": "unsafe when p >= threshold; threshold = the k-th smallest p of the failed "
                       "calibration rows, k = floor(alpha (n + 1))"}
    return {"conformal": conformal, "failure": failure}


def design_ranges(dataset_meta: dict, X_fit: np.ndarray) -> dict[str, tuple[float, float]]:
    """The scaling range of kappa_rel: the dataset design's declared range, where the fit rows curve both ways.

    The Latin hypercubes come close to the ends of the curvature range without reaching them,
    so the data's extremes would leave a query at the end (R = 500 m) a hair outside the
    training range (:mod:`stplan.stability.features`). A dataset without a recorded design,
    or whose fit rows do not curve both ways, is scaled by its data.
    """
    rng = (dataset_meta.get("design") or {}).get("kappa_range")
    k = X_fit[:, feature_set(X_fit.shape[1]).index("kappa_rel")]
    if rng is None or not (k.min() < 0.0 < k.max()):
        return {}
    lo, hi = float(rng[0]), float(rng[1])
    return {"kappa_rel": (lo, hi)} if lo <= k.min() and k.max() <= hi else {}


def _onnx_vs_torch(model: SurrogateModel, X: np.ndarray) -> float:
    """Largest difference of the two raw outputs between the exported graph and the torch module."""
    import torch

    Xn = model.scaling.transform(X)
    with torch.no_grad():
        ref = model.net(torch.as_tensor(Xn, dtype=torch.float32)).double().numpy()
    from stplan.stability.runtime import run

    return float(np.max(np.abs(run(model.session(None), Xn) - ref))) if len(X) else 0.0


def _provenance(res, config: TrainConfig, splits: dict, dataset_meta: dict) -> dict:
    import torch

    hist = res.history
    return {
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "roll_model_hash": dataset_meta.get("roll_model_hash") or current_model_hash(),
        "features": list(res.scaling.names),
        # the training ranges per feature in SI units (w2 not on its log axis): the surrogate's domain
        "feature_ranges": {name: {"lo": float(lo), "hi": float(hi), "unit": FEATURE_UNITS[name]}
                           for name, lo, hi in zip(res.scaling.names, *_si_ranges(res.scaling))},
        "road_curvature": "kappa_rel = road curvature (+ = the road turns left) x sign(lateral offset of the candidate) "
                          "(+ = the change goes to the inside of the curve) [1/m]; |road curvature| <= 1/500 1/m",
        "target": TARGET,
        "outputs": ["ltr_max (standardised; regression on the rows that did not fail)",
                    "failure logit (off path, wheel lift, rollover, jackknife)"],
        "training": {
            "config": config.to_json(),
            "optimizer_note": "Adam; paper schedule (lr halved every 80 epochs) with the initial lr in config",
            "best_epoch": res.best_epoch,
            "epochs_run": res.epochs_run,
            "stopped_by": res.stopped_by,
            "seconds": res.seconds,
            "threads": config.threads or torch.get_num_threads(),
            # torch picks its CPU kernels at start-up (AVX-512 / AVX2 / scalar, or what
            # ATEN_CPU_CAPABILITY forces); they round differently, so the weights depend on them
            "cpu_capability": torch.backends.cpu.get_cpu_capability(),
            "aten_cpu_capability_env": os.environ.get("ATEN_CPU_CAPABILITY"),
            # every 10th epoch keeps the JSON small and still shows the curve
            "history": [h for h in hist if h["epoch"] % 10 == 0 or h["epoch"] == 1 or h["epoch"] == res.best_epoch],
            "split_sizes": {k: int(v.size) for k, v in splits.items()},
        },
        "dataset": dataset_meta,
        "versions": {"torch": torch.__version__, "numpy": np.__version__, "python": platform.python_version(),
                     "onnxruntime": _ort_version()},
    }


def _si_ranges(scaling) -> tuple[list[float], list[float]]:
    """The scaling's per-feature (lo, hi) in SI units (w2 back from its log axis)."""
    lo, hi = list(scaling.lo), list(scaling.hi)
    if scaling.log_w2:
        j = scaling.w2_index
        lo[j], hi[j] = 10.0 ** lo[j], 10.0 ** hi[j]
    return lo, hi


def _ort_version() -> str:
    import onnxruntime

    return onnxruntime.__version__
