"""Mondrian conformal offsets per bin of the estimate: coverage where the marginal bound falls short."""
from __future__ import annotations

import numpy as np
import pytest

from stplan.stability.conformal import bin_offsets, binned_quantiles, conformal_quantile
from stplan.stability.metrics import coverage_by_bin


def _heteroscedastic(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Estimates f in [0.2, 1) whose error grows near the top, as the surrogate's does near 0.9."""
    f = rng.uniform(0.2, 1.0, n)
    sd = np.where(f >= 0.9, 0.04, 0.005)
    return f + rng.normal(0.0, sd), f


def test_bins_cover_where_the_marginal_bound_does_not():
    rng = np.random.default_rng(3)
    y_cal, f_cal = _heteroscedastic(rng, 20_000)
    y, f = _heteroscedastic(rng, 40_000)
    edges = (0.7, 0.8, 0.85, 0.9)
    q = conformal_quantile(y_cal, f_cal, 0.01)
    bins = binned_quantiles(y_cal, f_cal, edges, 0.01)
    marginal = coverage_by_bin(y, f, q, edges)
    mondrian = coverage_by_bin(y, f, bin_offsets(f, bins["edges"], bins["q"]), edges)
    # the marginal bound is too tight in the noisy top bin (about 92 % at 1 % nominal), the binned one is not
    assert min(b["coverage"] for b in marginal[2:]) < 0.95
    assert min(b["coverage"] for b in mondrian) > 0.985
    assert all(qb >= q for qb in bins["q"])  # never below the marginal offset
    assert bins["q"][-1] > 1.4 * q  # the noisy bin gets the larger offset
    assert bins["q"][0] == q  # a quiet bin's own offset is below the marginal one: raised to it
    assert sum(bins["n"]) == y_cal.size and bins["q_marginal"] == q


def test_a_sparse_bin_borrows_rows_from_below():
    rng = np.random.default_rng(5)
    f = np.concatenate([rng.uniform(0.2, 0.7, 3000), rng.uniform(0.86, 0.9, 40)])  # 40 rows in [0.85, 0.9)
    y = f + rng.normal(0.0, 0.01, f.size)
    bins = binned_quantiles(y, f, (0.7, 0.8, 0.85, 0.9), 0.01)
    assert bins["min_rows"] == 149 and bins["n"][3] == 40
    assert bins["n_used"][3] >= 149  # widened down to bin 0
    assert all(np.isfinite(bins["q"]))
    with pytest.raises(ValueError, match="increasing"):
        binned_quantiles(y, f, (0.8, 0.7), 0.01)


def test_bin_offsets_pick_the_bin_of_each_estimate():
    q = bin_offsets([0.1, 0.7, 0.79, 0.8, 0.95], (0.7, 0.8), (0.01, 0.02, 0.03))
    assert q.tolist() == [0.01, 0.02, 0.02, 0.03, 0.03]
