"""Recalibrate a trained surrogate on a larger off-grid set: new margins, the same network.

What ``stplan stability calibrate`` runs. The two margins of the boundary, the conformal
offsets of LTR_max and the failure threshold, are computed from calibration rows the
network never saw (:func:`stplan.stability.pipeline.calibrate`). Their precision is set by
how many calibration rows there are, and the Mondrian offsets per bin of the estimate need
well over a hundred rows in each bin from 0.7 up, which the 2000 calibration runs of the
training dataset do not give (about half of them fail, and few of the rest have f near
0.9; docs/stability.md#coverage-by-predicted-ltr). A larger calibration set costs runs of
the roll model only (minutes), where a retrain costs most of an hour.

The off-grid designs of the new dataset (``calib``, ``heldout``, ``verdict``) replace the
model's; its training pool (``grid`` + ``train``) stays as it was, so the splits of
``splits.json`` still index it and the test split's figures do not change. The result is
one dataset table in the model directory, evaluated as any other
(``stplan stability evaluate``). The new dataset must come from the same roll model and
path cluster; its rows outside the network's training ranges are left out (said in one
warning line), since the surrogate never judges such a query.
"""
from __future__ import annotations

import time
import warnings

import numpy as np
import pandas as pd

from stplan.errors import InputError
from stplan.stability.artefact import SurrogateModel
from stplan.stability.pipeline import POOL_DESIGNS, calibrate, calibration_meta, design_frame, features_of, score_model

__all__ = ["OFFGRID_DESIGNS", "merge_offgrid", "recalibrate"]

#: the designs a recalibration takes from the new dataset
OFFGRID_DESIGNS = ("calib", "heldout", "verdict")


def _short(h: str) -> str:
    """A roll-model hash as the messages show it (its first 8 hex digits)."""
    return h[:8] if len(h) > 16 else h


def _check_compatible(model: SurrogateModel, pool_meta: dict, new: pd.DataFrame, new_meta: dict) -> None:
    """An InputError unless ``new`` has calibration rows of the model's roll model and path cluster."""
    if not len(design_frame(new, "calib")):
        raise InputError("the dataset has no calibration rows (design 'calib'): make one with "
                         "`stplan stability dataset --calib N`")
    recorded, made = model.roll_model_hash, new_meta.get("roll_model_hash")
    if recorded and made and recorded != made:
        raise InputError(f"the dataset was made with roll model {_short(made)}, the surrogate was trained on "
                         f"{_short(recorded)}: recalibrating would mix two vehicles; make the dataset with the model's roll model")
    ratios_model, ratios_new = pool_meta.get("ratios"), new_meta.get("ratios")
    if ratios_model is not None and ratios_new is not None and (
            len(ratios_model) != len(ratios_new) or not np.allclose(ratios_model, ratios_new, rtol=1e-12)):
        raise InputError("the dataset's path cluster (weight ratios) differs from the one the surrogate was trained on")


def _inside(model: SurrogateModel, new: pd.DataFrame) -> pd.DataFrame:
    """The off-grid rows of ``new`` inside the network's training ranges; a warning naming the others.

    The surrogate never judges a query outside those ranges (the fallback does), so such rows
    would calibrate a bound that is never used; a dataset with none inside is refused.
    """
    off = new[new["design"].isin(OFFGRID_DESIGNS)]
    inside = model.scaling.in_domain(features_of(off, model.scaling.names))
    if not inside[off["design"].to_numpy() == "calib"].any():
        raise InputError("none of the dataset's calibration rows lies inside the surrogate's training ranges "
                         "(model.json feature_ranges): make the dataset with the ranges the model was trained on")
    if not inside.all():
        warnings.warn(f"{int((~inside).sum())} of the dataset's {len(off)} off-grid rows lie outside the surrogate's "
                      "training ranges and are left out (the surrogate never judges such a query)", stacklevel=2)
    return off[inside]


def merge_offgrid(pool_df: pd.DataFrame, pool_meta: dict, new: pd.DataFrame, new_meta: dict,
                  left_out: int = 0) -> tuple[pd.DataFrame, dict]:
    """The model's training pool with the off-grid designs of ``new``: (table, metadata).

    Pool rows first, in their order (the splits index them); the new rows' ``sample_id``
    continues after the pool's. The metadata is the pool's, with the counts of the new
    designs and the new dataset's metadata under ``offgrid`` (``left_out``: its rows left out
    before, outside the training ranges).
    """
    pool = pool_df[pool_df["design"].isin(POOL_DESIGNS)]
    off = new[new["design"].isin(OFFGRID_DESIGNS)].copy()
    if "sample_id" in off and "sample_id" in pool and len(pool):
        off["sample_id"] = off["sample_id"].to_numpy() - off["sample_id"].min() + pool["sample_id"].max() + 1
    df = pd.concat([pool, off], ignore_index=True)
    meta = {k: v for k, v in pool_meta.items() if k != "kind"}
    counts = off["design"].value_counts()
    meta.update({"n_rows": int(len(df)), **{f"n_{d}": int(counts.get(d, 0)) for d in OFFGRID_DESIGNS},
                 "offgrid": {k: v for k, v in new_meta.items() if k != "kind"},
                 "offgrid_rows_left_out": int(left_out),
                 "offgrid_note": "calib, heldout and verdict rows come from the dataset under 'offgrid' "
                                 "(stplan stability calibrate); grid and train rows from this one"})
    return df, meta


def recalibrate(model: SurrogateModel, pool_df: pd.DataFrame, pool_meta: dict, new: pd.DataFrame, new_meta: dict,
                source: str = "", bins: tuple[float, ...] = ()) -> tuple[SurrogateModel, pd.DataFrame, dict]:
    """Recalibrate ``model`` in place on the calib rows of ``new``; (model, merged table, its metadata).

    Parameters
    ----------
    model : SurrogateModel
        A trained model; its network, scalings and splits are kept.
    pool_df, pool_meta : DataFrame, dict
        The dataset the model was trained on (its training pool is kept).
    new, new_meta : DataFrame, dict
        A dataset with a ``calib`` design (and ``heldout`` / ``verdict`` designs, which
        replace the model's for evaluation).
    source : str
        How the new dataset is named in model.json.
    bins : tuple of float
        Edges of the bins of the estimate for Mondrian offsets; () = one marginal offset.

    Raises
    ------
    InputError
        No calibration rows; another roll model or cluster; no calibration row inside the
        training ranges (rows outside them are left out with a warning).
    """
    _check_compatible(model, pool_meta, new, new_meta)
    before = {"q": model.q, "q_bins": list(model.q_bins), "q_edges": list(model.q_edges),
              "failure_threshold": model.failure_threshold, "calibration": model.meta.get("conformal", {}).get("calibration")}
    inside = _inside(model, new)
    df, meta = merge_offgrid(pool_df, pool_meta, inside, new_meta, left_out=int(new["design"].isin(OFFGRID_DESIGNS).sum()) - len(inside))
    cal = design_frame(df, "calib")
    table = calibrate(model, cal, bins)
    what = f"calib design of {source}" if source else "calib design of a second dataset"
    design = new_meta.get("design", {})
    model.meta.update(calibration_meta(model, cal, f"{what} (off-grid Latin hypercube, seed {design.get('seed', '?')}, "
                                                   f"{len(cal)} runs)", table))
    model.meta["recalibration"] = {"created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                                   "command": "stplan stability calibrate", "before": before,
                                   "dataset_design": design, "note": "network, scalings and splits unchanged"}
    model.meta["metrics"] = score_model(model, df, model.splits or {"fit": [], "val": [], "test": [], "calib": []})
    return model, df, meta
