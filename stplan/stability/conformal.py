"""Split-conformal one-sided upper bound for LTR_max.

With a model f fitted on the training split and signed scores s_i = y_i - f(x_i) on a
separate calibration split of size n, the bound U(x) = f(x) + q with q the k-th
smallest score, k = ceil((n + 1)(1 - alpha)), satisfies P(Y <= U(X)) >= 1 - alpha
for a new (X, Y) exchangeable with the calibration rows (Vovk et al.; Lei et al. 2018,
one-sided form). The guarantee is marginal over the data distribution, not per
condition; the evaluation measures coverage on the off-grid held-out set, which is
drawn from a different design (Latin hypercube instead of the grid), so that figure is
an honest check rather than a consequence of the theorem.

Conditional on the estimate (Mondrian conformal, Vovk et al. 2005, ch. 4; Bostroem et al.
2021 "Mondrian conformal regressors"). The marginal bound holds on average over the data,
and the planner selects where it matters least on average: near the boundary, where the
regression's error is several times its mean (docs/stability.md#coverage-by-predicted-ltr).
:func:`binned_quantiles` therefore computes one offset per bin of the *estimate* f (a
category known before y is seen, so the split-conformal argument holds inside each bin for
a new row falling in it): q_b from the calibration rows whose f lies in bin b. A bin with
fewer rows than ``min_rows`` borrows the rows of its neighbours below it (towards the
densely calibrated middle) until it has them. Each q_b is finally raised to at least the
marginal q, so the bound keeps the marginal guarantee too (a larger offset only covers more).

Written by hand: the quantile is five lines of numpy, and MAPIE/puncc would need a
scikit-learn wrapper around the torch model for the same quantile (MAPIE's Mondrian class
takes the same bins; it adds nothing these lines do not do).
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["conformal_quantile", "failure_threshold", "binned_quantiles", "bin_offsets", "DEFAULT_EDGES"]

#: edges of the bins of the estimate f for the Mondrian offsets [-]: the bins from 0.7 up
#: are where a verdict at the 0.9 boundary can turn on the offset (docs/stability.md)
DEFAULT_EDGES: tuple[float, ...] = (0.7, 0.8, 0.85, 0.9)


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


def binned_quantiles(y_true, y_pred, edges=DEFAULT_EDGES, alpha: float = 0.01,
                     min_rows: int | None = None) -> dict:
    """Mondrian split-conformal offsets: one q per bin of the estimate f, at least the marginal q.

    Parameters
    ----------
    y_true, y_pred : array_like
        Targets and estimates f on the calibration rows.
    edges : sequence of float
        Increasing bin edges of f; bin b is ``edges[b-1] <= f < edges[b]`` (bin 0 below the
        first edge, the last bin from the last edge up).
    alpha : float
        Miscoverage level per bin.
    min_rows : int, optional
        Fewest rows a bin is calibrated on; default ``ceil(1.5 / alpha) - 1`` (149 at 1 %:
        half again the smallest size for which a finite bound exists, so that q is not the
        bin's largest residual).

    Returns
    -------
    dict
        ``edges`` (list), ``q`` (one offset per bin, ``len(edges) + 1``), ``n`` (rows in each
        bin), ``n_used`` (rows each bin was calibrated on, neighbours below included),
        ``q_marginal`` (the bin-free offset) and ``min_rows``.
    """
    edges = np.asarray(edges, dtype=np.float64)
    if edges.ndim != 1 or np.any(np.diff(edges) <= 0) or not np.all(np.isfinite(edges)):
        raise ValueError(f"bin edges must be finite and increasing, got {edges.tolist()}")
    y = np.asarray(y_true, dtype=np.float64).ravel()
    f = np.asarray(y_pred, dtype=np.float64).ravel()
    need = int(min_rows) if min_rows is not None else math.ceil(1.5 / alpha) - 1
    q_marg = conformal_quantile(y, f, alpha)
    bins = np.searchsorted(edges, f, side="right")
    n = np.bincount(bins, minlength=edges.size + 1)
    q, used = [], []
    for b in range(edges.size + 1):
        lo = b  # widen downwards until the bin has its rows (bin 0 and below: all rows below the edge)
        while lo > 0 and n[lo:b + 1].sum() < need:
            lo -= 1
        rows = (bins >= lo) & (bins <= b)
        used.append(int(rows.sum()))
        q_b = conformal_quantile(y[rows], f[rows], alpha) if rows.any() else float("inf")
        q.append(max(q_b, q_marg))
    return {"edges": edges.tolist(), "q": q, "n": n.tolist(), "n_used": used, "q_marginal": q_marg,
            "min_rows": need}


def bin_offsets(f, edges, q) -> np.ndarray:
    """The offset of each estimate ``f``: ``q[b]`` for the bin b of f (:func:`binned_quantiles`)."""
    return np.asarray(q, dtype=np.float64)[np.searchsorted(np.asarray(edges, dtype=np.float64),
                                                            np.asarray(f, dtype=np.float64), side="right")]
