"""Regression metrics of the paper (eq 25-28) and the boundary's safety metrics.

MAPE is returned in per cent (the paper's table 3 prints it as a fraction, 0.02848,
i.e. 2.85 %). LTR_max is never 0 for a lane change, but a guard keeps a zero target
from producing an infinite MAPE: such rows are left out of the MAPE only.
"""
from __future__ import annotations

import numpy as np

__all__ = ["regression_metrics", "conformal_metrics", "coverage_by_bin", "classification_metrics", "verdict_metrics",
           "PAPER_TABLE3", "COVERAGE_EDGES"]

#: bins of the estimate f in which the coverage is reported (issue 21: >= 98 % in every bin from 0.7 up)
COVERAGE_EDGES: tuple[float, ...] = (0.7, 0.8, 0.85, 0.9)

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


def classification_metrics(failure, p, threshold: float) -> dict[str, float]:
    """The failure head at threshold t (a row is called a failure when p >= t).

    Returns
    -------
    dict
        ``recall`` (failures called failures), ``precision``, ``missed`` (failures called
        safe, a count), ``false_alarm_rate`` (share of the runs that did not fail called
        failures), ``accuracy``, ``n``, ``n_failed``, ``threshold``.
    """
    y = np.asarray(failure, dtype=bool).ravel()
    called = np.asarray(p, dtype=np.float64).ravel() >= threshold
    tp, fn, fp = int(np.sum(called & y)), int(np.sum(~called & y)), int(np.sum(called & ~y))
    n, n_f = int(y.size), int(y.sum())
    return {"recall": tp / n_f if n_f else float("nan"), "precision": tp / (tp + fp) if tp + fp else float("nan"),
            "missed": fn, "false_alarm_rate": fp / (n - n_f) if n > n_f else float("nan"),
            "accuracy": float(np.mean(called == y)) if n else float("nan"), "n": n, "n_failed": n_f,
            "threshold": float(threshold)}


def verdict_metrics(truly_unsafe, called_safe) -> dict[str, float]:
    """The boundary's verdicts against the physics verdicts (the roll model's run).

    ``agreement``: share of candidates with the same verdict; ``false_safe_rate``: share of
    all candidates called safe that are not (the dangerous error); ``false_unsafe_rate``:
    share rejected although safe (the price of the margins); counts beside them.
    """
    u = np.asarray(truly_unsafe, dtype=bool).ravel()
    s = np.asarray(called_safe, dtype=bool).ravel()
    n = int(u.size)
    fs, fu = int(np.sum(s & u)), int(np.sum(~s & ~u))
    return {"agreement": 1.0 - (fs + fu) / n if n else float("nan"), "false_safe_rate": fs / n if n else float("nan"),
            "false_unsafe_rate": fu / n if n else float("nan"), "false_safe": fs, "false_unsafe": fu, "n": n,
            "n_unsafe": int(u.sum())}


def coverage_by_bin(y_true, f, offset, edges=COVERAGE_EDGES) -> list[dict]:
    """Coverage of the bound f + offset per bin of the estimate f (the bins of ``edges``).

    Returns
    -------
    list of dict
        One per bin, lowest first: ``lo``, ``hi`` (``None`` for an open end), ``n`` and
        ``coverage`` (NaN for an empty bin).
    """
    y = np.asarray(y_true, dtype=np.float64).ravel()
    f = np.asarray(f, dtype=np.float64).ravel()
    u = f + np.broadcast_to(np.asarray(offset, dtype=np.float64), f.shape)
    b = np.searchsorted(np.asarray(edges, dtype=np.float64), f, side="right")
    ends = [None, *edges, None]
    out = []
    for i in range(len(edges) + 1):
        m = b == i
        out.append({"lo": ends[i], "hi": ends[i + 1], "n": int(m.sum()),
                    "coverage": float(np.mean(y[m] <= u[m])) if m.any() else float("nan")})
    return out
