"""SurrogateBoundary: verdicts from f + q, one forward pass, domain handling; the shipped model."""
from __future__ import annotations

import warnings

import numpy as np
import pytest

from stplan.boundary import BoundaryVerdict, StabilityBoundary, UnconstrainedBoundary
from stplan.stability.boundary import OutOfDomainWarning, SurrogateBoundary
from stplan.stability.features import feature_matrix

RATIOS = np.geomspace(150, 8_000, 23)  # inside the synthetic training range


def test_verdict_is_upper_bound_below_threshold(tiny_model):
    b = SurrogateBoundary(tiny_model)
    assert isinstance(b, StabilityBoundary) and b.name == "surrogate"
    paths = [None] * RATIOS.size  # the surrogate reads the ratios, not the geometry
    v = b.evaluate(paths, RATIOS, 0.6, 25.0, 20_000.0)
    assert isinstance(v, BoundaryVerdict)
    expected = tiny_model.predict(feature_matrix(0.6, 25.0, 20_000.0, 1.0, RATIOS))
    np.testing.assert_allclose(v.ltr_max, expected, rtol=1e-6)
    np.testing.assert_allclose(v.upper, expected + tiny_model.q, rtol=1e-6)
    np.testing.assert_array_equal(v.feasible, v.upper < 0.9)


def test_threshold_is_honoured(tiny_model):
    paths = [None] * RATIOS.size
    strict = SurrogateBoundary(tiny_model, threshold=0.0).evaluate(paths, RATIOS, 0.6, 25.0, 20_000.0)
    loose = SurrogateBoundary(tiny_model, threshold=10.0).evaluate(paths, RATIOS, 0.6, 25.0, 20_000.0)
    assert not strict.feasible.any() and loose.feasible.all()


def test_out_of_domain_is_infeasible_or_delegated(tiny_model):
    paths = [None] * RATIOS.size
    b = SurrogateBoundary(tiny_model)
    with pytest.warns(OutOfDomainWarning, match="outside"):
        v = b.evaluate(paths, RATIOS, 0.1, 25.0, 20_000.0)  # mu below the training range
    assert not v.feasible.any() and np.isnan(v.ltr_max).all() and np.isinf(v.upper).all()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        v = SurrogateBoundary(tiny_model, fallback=UnconstrainedBoundary()).evaluate(paths, RATIOS, 0.1, 25.0, 20_000.0)
    assert v.feasible.all()
    with pytest.raises(ValueError):
        b.evaluate(paths[:3], RATIOS, 0.6, 25.0, 0.0)
