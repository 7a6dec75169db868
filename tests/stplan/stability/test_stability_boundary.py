"""SurrogateBoundary: verdicts from p < t and f + q < 0.9, one forward pass, domain handling; the shipped model."""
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
    for mu in (0.25, 0.6):  # on the slippery road the sharp paths are (synthetic) failures
        v = b.evaluate(paths, RATIOS, mu, 25.0, 20_000.0)
        assert isinstance(v, BoundaryVerdict)
        f, p = tiny_model.outputs(feature_matrix(mu, 25.0, 20_000.0, 1.0, RATIOS))
        fail = p >= tiny_model.failure_threshold
        np.testing.assert_allclose(v.failure_probability, p, atol=1e-6)
        np.testing.assert_allclose(v.ltr_max, np.where(fail, 1.0, f), atol=1e-6)
        np.testing.assert_allclose(v.upper, np.where(fail, np.maximum(f + tiny_model.q, 1.0), f + tiny_model.q), atol=1e-6)
        np.testing.assert_array_equal(v.feasible, ~fail & (f + tiny_model.q < 0.9))
        np.testing.assert_array_equal(v.feasible, tiny_model.safe(f, p))


def test_a_predicted_failure_is_infeasible_whatever_its_ltr(tiny_model):
    """Two answers: a low LTR_max estimate does not rescue a candidate the failure head rejects."""
    from dataclasses import replace

    paths = [None] * RATIOS.size
    never = SurrogateBoundary(replace(tiny_model, failure_threshold=1.0, _sessions={}))
    always = SurrogateBoundary(replace(tiny_model, failure_threshold=0.0, _sessions={}))
    v_never = never.evaluate(paths, RATIOS, 0.6, 20.0, 5_000.0)
    v_always = always.evaluate(paths, RATIOS, 0.6, 20.0, 5_000.0)
    assert v_never.feasible.any()
    assert not v_always.feasible.any() and np.all(v_always.ltr_max == 1.0)


def test_threshold_is_honoured(tiny_model):
    from dataclasses import replace

    paths = [None] * RATIOS.size
    no_failure_head = replace(tiny_model, failure_threshold=1.0, _sessions={})  # the LTR bound alone
    strict = SurrogateBoundary(no_failure_head, threshold=0.0).evaluate(paths, RATIOS, 0.6, 25.0, 20_000.0)
    loose = SurrogateBoundary(no_failure_head, threshold=10.0).evaluate(paths, RATIOS, 0.6, 25.0, 20_000.0)
    assert not strict.feasible.any() and loose.feasible.all()


def test_out_of_domain_is_infeasible_or_delegated(tiny_model):
    paths = [None] * RATIOS.size
    b = SurrogateBoundary(tiny_model)
    with pytest.warns(OutOfDomainWarning, match="outside"):
        v = b.evaluate(paths, RATIOS, 0.1, 25.0, 20_000.0)  # mu below the training range
    assert not v.feasible.any() and np.isnan(v.ltr_max).all() and np.isinf(v.upper).all()
    delegated = SurrogateBoundary(tiny_model, fallback=UnconstrainedBoundary())
    # a fallback is never silent: one warning in command-line units, and the boundary knows who judged
    with pytest.warns(OutOfDomainWarning, match=r"mu 0.1, 90 km/h, 20 t .* judged by the unconstrained boundary"):
        v = delegated.evaluate(paths, RATIOS, 0.1, 25.0, 20_000.0)
    assert v.feasible.all()
    assert delegated.used() == "unconstrained" and delegated.judged["fallback"] == RATIOS.size
    delegated.evaluate(paths, RATIOS, 0.6, 25.0, 20_000.0)  # inside: the surrogate itself
    assert delegated.used() == "surrogate+unconstrained"
    with pytest.raises(ValueError):
        b.evaluate(paths[:3], RATIOS, 0.6, 25.0, 0.0)


def test_packed_candidates_follow_a_new_candidate_set(tiny_model):
    """The packed feature template is per candidate set: another set gets its own verdicts."""
    b = SurrogateBoundary(tiny_model)
    other = RATIOS[::2]
    v1 = b.evaluate([None] * RATIOS.size, RATIOS, 0.6, 25.0, 20_000.0)
    v2 = b.evaluate([None] * other.size, other, 0.6, 25.0, 20_000.0)
    np.testing.assert_allclose(v2.ltr_max, v1.ltr_max[::2], atol=1e-6)


shipped = pytest.mark.skipif(
    not __import__("stplan.stability", fromlist=["shipped_model_available"]).shipped_model_available(),
    reason="no trained surrogate ships in stplan/data/surrogate",
)


@shipped
def test_shipped_model_reproduces_its_recorded_metrics():
    from stplan.stability import load_surrogate
    from stplan.stability.dataset import read_dataset
    from stplan.stability.pipeline import score_model

    m = load_surrogate(check_hash=False)
    df, meta = read_dataset(m.path / "ltr_dataset.parquet")
    assert meta["roll_model_hash"] == m.roll_model_hash
    got = score_model(m, df, m.splits)["sets"]
    rec = m.meta["metrics"]["sets"]
    for split in ("train", "test", "heldout"):
        for k in ("mse", "rmse", "mae", "mape"):
            assert got[split]["regression"][k] == pytest.approx(rec[split]["regression"][k], rel=1e-4, abs=1e-9), (split, k)
    # verdict counts may move by a row where a score sits within float rounding of a threshold
    for split in ("heldout", "verdict"):
        assert abs(got[split]["boundary"]["false_safe"] - rec[split]["boundary"]["false_safe"]) <= 1
        assert abs(got[split]["boundary"]["false_unsafe"] - rec[split]["boundary"]["false_unsafe"]) <= 2
    assert m.q == pytest.approx(m.meta["conformal"]["q"])


@shipped
def test_planner_with_the_shipped_surrogate():
    from stplan.planner import plan

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a roll-model hash mismatch is reported elsewhere
        p = plan(0.9, 70 / 3.6, 40_000.0, boundary="surrogate")
    assert p.boundary == "surrogate"
    ltr = np.array([c.ltr_max for c in p.candidates])
    up = np.array([c.ltr_upper for c in p.candidates])
    feas = np.array([c.feasible for c in p.candidates])
    assert np.all(np.isfinite(ltr)) and np.all(up >= ltr)
    assert not np.any(feas & (up >= 0.9))
    if p.chosen is not None:
        assert feas[p.chosen]


@shipped
def test_shipped_surrogate_agrees_with_physics_on_a_small_grid():
    """Verdicts of the conformal surrogate vs the roll model at 8 off-grid conditions (the full grid is the benchmark)."""
    from stplan.cluster import load_cluster
    from stplan.stability import load_surrogate
    from stplan.vehicle import MODEL_HASH
    from stplan.vehicle.boundary import PhysicsBoundary

    m = load_surrogate(check_hash=False)
    if m.roll_model_hash != MODEL_HASH:
        pytest.skip("the shipped surrogate was trained on another roll model (retrain it)")
    c = load_cluster()
    paths, ratios = c.paths(), np.asarray(c.ratios)
    b, phys = SurrogateBoundary(m), PhysicsBoundary()
    agree = false_safe = n = 0
    for mu in (0.35, 0.85):
        for v_kmh in (60.0, 100.0):
            for load in (5_000.0, 35_000.0):
                s = b.evaluate(paths, ratios, mu, v_kmh / 3.6, load).feasible
                p = phys.evaluate(paths, ratios, mu, v_kmh / 3.6, load).feasible
                agree += int(np.sum(s == p))
                false_safe += int(np.sum(s & ~p))
                n += s.size
    # a sanity check on 184 verdicts; the measured rates come from `stplan stability evaluate`
    # (1000 off-grid runs and 2300 off-grid verdicts)
    assert false_safe <= 0.03 * n
    assert agree >= 0.9 * n
