"""Split-conformal one-sided upper bound for LTR_max.

With a model f fitted on the training split and signed scores s_i = y_i - f(x_i) on a
separate calibration split of size n, the bound U(x) = f(x) + q with q the k-th
smallest score, k = ceil((n + 1)(1 - alpha)), satisfies P(Y <= U(X)) >= 1 - alpha
for a new (X, Y) exchangeable with the calibration rows (Vovk et al.; Lei et al. 2018,
one-sided form). The guarantee is marginal over the data distribution, not per
condition; the evaluation measures coverage on the off-grid held-out set, which is
drawn from a different design (Latin hypercube instead of the grid), so that figure is
an honest check rather than a consequence of the theorem.

Written by hand: it is five lines of numpy, and MAPIE/puncc would need a scikit-learn
wrapper around the torch model for the same quantile.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["conformal_quantile", "failure_threshold"]


def conformal_quantile(y_true, y_pred, alpha: float = 0.01) -> float:
    """The finite-sample split-conformal quantile q of the signed residuals y - f.

    Parameters
    ----------
    y_true, y_pred : array_like
        Targets and predictions on the calibration split.
    alpha : float
        Miscoverage level; the bound covers with probability >= 1 - alpha.

    Returns
    -------
    float
        q such that U = f + q. ``inf`` when the calibration split is too small for the
        level (n < 1/alpha - 1), i.e. no finite bound is valid.
    """
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha must be in (0, 1), got {alpha}")
    s = np.sort(np.asarray(y_true, dtype=np.float64).ravel() - np.asarray(y_pred, dtype=np.float64).ravel())
    n = s.size
    if n == 0:
        raise ValueError("empty calibration split")
    k = math.ceil((n + 1) * (1.0 - alpha) - 1e-12)  # 1-based rank; the tolerance absorbs float error
    if k > n:
        return float("inf")
    return float(s[k - 1])


def failure_threshold(p_failed, alpha: float = 0.005) -> float:
    """The failure-probability threshold t that misses at most a share ``alpha`` of failures.

    Class-conditional split conformal (Vovk 2012, "Mondrian" form) on the calibration rows
    that failed: with their scores p_1 <= ... <= p_m (sorted) and k = floor(alpha (m + 1)),
    t = p_k, and a new failed run (exchangeable with them) has P(p < t) <= k / (m + 1) <= alpha.
    A candidate is unsafe when p >= t. Returns 0.0 (every candidate unsafe) when m is too
    small for ``alpha`` (k = 0): no threshold above zero is then valid.
    """
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha must be in (0, 1), got {alpha}")
    p = np.sort(np.asarray(p_failed, dtype=np.float64).ravel())
    k = math.floor(alpha * (p.size + 1) + 1e-12)
    return 0.0 if k < 1 else float(p[k - 1])
