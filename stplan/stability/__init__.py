"""Roll-stability boundary: LTR dataset, Transformer surrogate, conformal upper bound (paper section 4).

Modules
-------
features    the five features and their min-max scaling (eq 18)
dataset     closed-loop LTR_max dataset from the embedded roll model (grid + off-grid set)
model       the encoder-decoder Transformer regression (eq 19-24), torch.nn layers
train       splits, the paper's schedule, early stopping
conformal   split-conformal one-sided upper bound U = f + q
metrics     MSE / RMSE / MAE / MAPE (eq 25-28), coverage, false-safe rate
artefact    the pickle-free model directory (save / load, hash check)
evaluate    table-3-style evaluation, baselines (gradient boosting, physics), figure 10
boundary    SurrogateBoundary for the planner, load_surrogate()

Attributes are imported lazily so that ``import stplan.stability`` does not load torch.
"""
from __future__ import annotations

import importlib

__all__ = ["SurrogateBoundary", "load_surrogate", "SurrogateModel", "load_model", "save_model",
           "shipped_model_available", "generate_dataset", "train_surrogate", "evaluate_model"]

_LAZY = {
    "SurrogateBoundary": "stplan.stability.boundary",
    "load_surrogate": "stplan.stability.boundary",
    "OutOfDomainWarning": "stplan.stability.boundary",
    "SurrogateModel": "stplan.stability.artefact",
    "load_model": "stplan.stability.artefact",
    "save_model": "stplan.stability.artefact",
    "RollModelMismatchWarning": "stplan.stability.artefact",
    "generate_dataset": "stplan.stability.dataset",
    "train_surrogate": "stplan.stability.pipeline",
    "evaluate_model": "stplan.stability.evaluate",
}


def shipped_model_available() -> bool:
    """True when a trained surrogate ships in ``stplan/data/surrogate`` (checked without torch)."""
    from pathlib import Path

    d = Path(__file__).resolve().parent.parent / "data" / "surrogate"
    return (d / "model.json").is_file() and (d / "model.pt").is_file()


def __getattr__(name: str):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'stplan.stability' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)
