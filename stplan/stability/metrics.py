"""Regression metrics of the paper (eq 25-28) and the boundary's safety metrics.

MAPE is returned in per cent (the paper's table 3 prints it as a fraction, 0.02848,
i.e. 2.85 %). LTR_max is never 0 for a lane change, but a guard keeps a zero target
from producing an infinite MAPE: such rows are left out of the MAPE only.
"""
from __future__ import annotations

import numpy as np

__all__ = ["regression_metrics", "conformal_metrics", "PAPER_TABLE3"]

# paper table 3 (MAPE converted to per cent)
PAPER_TABLE3 = {
    "train": {"mse": 0.00104, "rmse": 0.03225, "mae": 0.02493, "mape": 2.827},
    "test": {"mse": 0.00105, "rmse": 0.03246, "mae": 0.02509, "mape": 2.848},
}


def regression_metrics(y_true, y_pred) -> dict[str, float]:
    """MSE, RMSE, MAE (eq 25-27) and MAPE in per cent (eq 28), plus the sample count ``n``."""
    y = np.asarray(y_true, dtype=np.float64).ravel()
    f = np.asarray(y_pred, dtype=np.float64).ravel()
    if y.shape != f.shape:
        raise ValueError(f"shape mismatch {y.shape} vs {f.shape}")
    if y.size == 0:
        return {"mse": float("nan"), "rmse": float("nan"), "mae": float("nan"), "mape": float("nan"), "n": 0}
    e = y - f
    mse = float(np.mean(e**2))
    nz = np.abs(y) > 1e-12
    mape = float(100.0 * np.mean(np.abs(e[nz] / y[nz]))) if nz.any() else float("nan")
    return {"mse": mse, "rmse": float(np.sqrt(mse)), "mae": float(np.mean(np.abs(e))), "mape": mape, "n": int(y.size)}


def conformal_metrics(y_true, upper, threshold: float = 0.9) -> dict[str, float]:
    """Coverage of an upper bound and the boundary's safety rates.

    Returns
    -------
    dict
        ``coverage``: share of rows with y <= U; ``false_safe_rate``: share of *all* rows
        called feasible (U < threshold) although y >= threshold; ``missed_unsafe_rate``:
        the same count over the truly unsafe rows only; ``false_unsafe_rate``: share of all
        rows rejected (U >= threshold) although y < threshold (the price of conservatism);
        ``n``, ``n_unsafe``.
    """
    y = np.asarray(y_true, dtype=np.float64).ravel()
    u = np.asarray(upper, dtype=np.float64).ravel()
    n = y.size
    unsafe = y >= threshold
    called_safe = u < threshold
    false_safe = int(np.sum(called_safe & unsafe))
    return {
        "coverage": float(np.mean(y <= u)) if n else float("nan"),
        "false_safe_rate": false_safe / n if n else float("nan"),
        "missed_unsafe_rate": false_safe / int(unsafe.sum()) if unsafe.any() else 0.0,
        "false_unsafe_rate": float(np.mean(~called_safe & ~unsafe)) if n else float("nan"),
        "n": int(n),
        "n_unsafe": int(unsafe.sum()),
    }
