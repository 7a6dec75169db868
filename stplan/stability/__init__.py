"""Roll-stability boundary: LTR dataset, Transformer surrogate, conformal upper bound (paper section 4).

Modules
-------
features    the six features (seven with the payload CG) and their min-max scaling (eq 18)
dataset     closed-loop LTR_max dataset from the embedded roll model (grid + off-grid set)
model       the encoder-decoder Transformer regression (eq 19-24), torch.nn layers
train       splits, the paper's schedule, early stopping
pipeline    dataset table -> trained, calibrated, scored model
conformal   split-conformal one-sided upper bound U = f + q, and per bin of f (Mondrian)
recalibrate new margins for a trained model from a larger calibration set
plan_level  the plan-level evaluation: chosen plans driven in the roll model
metrics     MSE / RMSE / MAE / MAPE (eq 25-28), coverage (overall and per bin of f), false-safe rate
artefact    the pickle-free model directory (save / load, hash check)
evaluate    table-3-style evaluation, baselines (gradient boosting, physics), figure 10
boundary    SurrogateBoundary for the planner, load_surrogate()

Attributes are imported lazily so that ``import stplan.stability`` does not load torch.
"""
from __future__ import annotations

__all__ = ["SurrogateBoundary", "load_surrogate", "SurrogateModel", "load_model", "save_model",
           "shipped_model_available", "generate_dataset", "train_surrogate", "evaluate_model"]

_BOUNDARY = ("SurrogateBoundary", "load_surrogate", "OutOfDomainWarning")
_ARTEFACT = ("SurrogateModel", "load_model", "save_model", "RollModelMismatchWarning", "shipped_model_available")


def __getattr__(name: str):
    # each submodule imported on first use of one of its names (PEP 562): torch stays unloaded until needed
    if name in _BOUNDARY:
        from stplan.stability import boundary as module
    elif name in _ARTEFACT:
        from stplan.stability import artefact as module
    elif name == "generate_dataset":
        from stplan.stability import dataset as module
    elif name == "train_surrogate":
        from stplan.stability import pipeline as module
    elif name == "evaluate_model":
        from stplan.stability import evaluate as module
    else:
        raise AttributeError(f"module 'stplan.stability' has no attribute {name!r}")
    return getattr(module, name)
