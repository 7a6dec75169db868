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
        f, p = tiny_model.outputs(feature_matrix(mu, 25.0, 20_000.0, 0.0, 1.0, RATIOS))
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


def _changes(offset: float, n: int = RATIOS.size) -> list:
    """Stand-ins for n candidate paths that change by ``offset`` [m] (+ = left): the surrogate reads only the sign."""
    from types import SimpleNamespace

    return [SimpleNamespace(lateral_offset=offset) for _ in range(n)]


@pytest.mark.parametrize("k", [1 / 600, 1 / 800, 0.0015])
def test_road_curvature_is_signed_relative_to_the_change(tiny_model, k):
    """kappa_rel = road curvature x sign(lateral offset): a left change in a left curve is a right change in a right
    curve (both to the inside), and the inside and the outside of the same curve are told apart."""
    b = SurrogateBoundary(tiny_model)
    left, right = _changes(3.75), _changes(-3.75)
    inside_l = b.evaluate(left, RATIOS, 0.8, 25.0, 20_000.0, road_curvature=k)
    inside_r = b.evaluate(right, RATIOS, 0.8, 25.0, 20_000.0, road_curvature=-k)
    outside_l = b.evaluate(left, RATIOS, 0.8, 25.0, 20_000.0, road_curvature=-k)
    outside_r = b.evaluate(right, RATIOS, 0.8, 25.0, 20_000.0, road_curvature=k)
    for a, c in ((inside_l, inside_r), (outside_l, outside_r)):
        np.testing.assert_array_equal(a.ltr_max, c.ltr_max)
        np.testing.assert_array_equal(a.failure_probability, c.failure_probability)
        np.testing.assert_array_equal(a.feasible, c.feasible)
    # the feature the network saw is +k on the inside, -k on the outside
    f_in, _ = tiny_model.outputs(feature_matrix(0.8, 25.0, 20_000.0, k, 1.0, RATIOS))
    f_out, _ = tiny_model.outputs(feature_matrix(0.8, 25.0, 20_000.0, -k, 1.0, RATIOS))
    ok = inside_l.failure_probability < tiny_model.failure_threshold
    np.testing.assert_allclose(inside_l.ltr_max[ok], f_in[ok], atol=1e-6)
    ok = outside_l.failure_probability < tiny_model.failure_threshold
    np.testing.assert_allclose(outside_l.ltr_max[ok], f_out[ok], atol=1e-6)
    assert np.max(np.abs(f_in - f_out)) > 1e-3  # inside and outside are not the same question


def test_mixed_directions_in_one_candidate_set(tiny_model):
    """Each candidate's own sign: a set with left and right changes gets the inside answer for the left ones."""
    b = SurrogateBoundary(tiny_model)
    mixed = _changes(3.75, 12) + _changes(-3.75, RATIOS.size - 12)
    k = 1 / 700
    v = b.evaluate(mixed, RATIOS, 0.8, 25.0, 20_000.0, road_curvature=k)
    v_in = b.evaluate(_changes(3.75), RATIOS, 0.8, 25.0, 20_000.0, road_curvature=k)
    v_out = b.evaluate(_changes(3.75), RATIOS, 0.8, 25.0, 20_000.0, road_curvature=-k)
    np.testing.assert_array_equal(v.failure_probability[:12], v_in.failure_probability[:12])
    np.testing.assert_array_equal(v.failure_probability[12:], v_out.failure_probability[12:])


def test_straight_road_is_the_default_and_needs_no_geometry(tiny_model):
    b = SurrogateBoundary(tiny_model)
    default = b.evaluate([None] * RATIOS.size, RATIOS, 0.6, 25.0, 20_000.0)
    explicit = b.evaluate(_changes(-3.75), RATIOS, 0.6, 25.0, 20_000.0, road_curvature=0.0)
    np.testing.assert_array_equal(default.failure_probability, explicit.failure_probability)
    from stplan.errors import InputError

    with pytest.raises(InputError, match="no lateral_offset"):  # on a curve the direction of each change matters
        b.evaluate([None] * RATIOS.size, RATIOS, 0.6, 25.0, 20_000.0, road_curvature=1 / 800)


@pytest.mark.parametrize("k", [float("nan"), float("inf"), "sharp"])
def test_a_road_curvature_that_is_no_finite_number_is_a_one_line_input_error(tiny_model, k):
    from stplan.errors import InputError

    b = SurrogateBoundary(tiny_model)
    with pytest.raises(InputError) as exc:
        b.evaluate(_changes(3.75), RATIOS, 0.6, 25.0, 20_000.0, road_curvature=k)
    assert "road_curvature" in str(exc.value) and "\n" not in str(exc.value)


@pytest.mark.parametrize("k", [1 / 499, -1 / 400, 0.01])
def test_a_road_curvature_beyond_the_domain_goes_to_the_fallback_with_one_warning(tiny_model, k):
    """An interchange ramp (R < 500 m) is not an error: its candidates go to the fallback (the planner's is the
    physics boundary; any boundary stands for it here), said once."""
    fallback = UnconstrainedBoundary()
    b = SurrogateBoundary(tiny_model, fallback=fallback)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        v = b.evaluate(_changes(3.75), RATIOS, 0.6, 25.0, 20_000.0, road_curvature=k)
        b.evaluate(_changes(3.75), RATIOS, 0.6, 25.0, 20_000.0, road_curvature=k)
    said = [w for w in caught if issubclass(w.category, OutOfDomainWarning)]
    assert len(said) == 1 and "road curvature" in str(said[0].message)  # one line per boundary
    assert v.feasible.all() and b.judged["fallback"] == 2 * RATIOS.size and b.judged["surrogate"] == 0
    bare = SurrogateBoundary(tiny_model)  # without a fallback: infeasible, said once
    with pytest.warns(OutOfDomainWarning, match="marked infeasible"):
        assert not bare.evaluate(_changes(3.75), RATIOS, 0.6, 25.0, 20_000.0, road_curvature=k).feasible.any()


def test_curvature_at_the_ends_of_the_domain_is_answered(tiny_model, synth_df):
    """R = 500 m both ways is inside the domain (the scaling takes the design's range, not the data's extremes)."""
    from stplan.stability.features import MinMaxScaling
    from stplan.stability.pipeline import design_ranges, features_of

    X = features_of(synth_df)
    ranges = design_ranges({"design": {"kappa_range": [-1 / 500, 1 / 500]}}, X)
    assert ranges == {"kappa_rel": (-1 / 500, 1 / 500)}
    s = MinMaxScaling.fit(X, ranges=ranges)
    assert (s.lo[3], s.hi[3]) == (-1 / 500, 1 / 500) and s.in_domain(feature_matrix(0.6, 25.0, 2e4, [-1 / 500, 1 / 500], 1.0, 500.0)).all()
    from stplan.errors import InputError

    with pytest.raises(InputError, match="does not contain its data"):
        MinMaxScaling.fit(X, ranges={"kappa_rel": (-1e-4, 1e-4)})
    assert design_ranges({}, X) == {} and design_ranges({"design": {"kappa_range": [-1e-4, 1e-4]}}, X) == {}
    # the tiny model (no design recorded) is scaled by its data: a curvature beyond it goes to the fallback,
    # which is asked about the same road
    seen = []

    class Fallback(UnconstrainedBoundary):
        def evaluate(self, paths, ratios, mu, speed, payload_kg, road_curvature=0.0):
            seen.append(road_curvature)
            return super().evaluate(paths, ratios, mu, speed, payload_kg)

    b = SurrogateBoundary(tiny_model, fallback=Fallback())
    with pytest.warns(OutOfDomainWarning, match="road curvature 0.002 1/m lie outside"):
        v = b.evaluate(_changes(3.75), RATIOS, 0.6, 25.0, 20_000.0, road_curvature=1 / 500)
    assert v.feasible.all() and b.judged["fallback"] == RATIOS.size and seen == [1 / 500]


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



def _shipped_on_this_roll_model():
    """(shipped surrogate, cluster paths, their ratios); skips the test for a surrogate of another roll model."""
    from stplan.cluster import load_cluster
    from stplan.stability import load_surrogate
    from stplan.vehicle import MODEL_HASH

    m = load_surrogate(check_hash=False)
    if m.roll_model_hash != MODEL_HASH:
        pytest.skip("the shipped surrogate was trained on another roll model (retrain it)")
    c = load_cluster()
    return m, c.paths(), np.asarray(c.ratios)

@shipped
def test_shipped_surrogate_agrees_with_physics_on_a_small_grid():
    """Verdicts of the conformal surrogate vs the roll model at 8 off-grid conditions (the full grid is the benchmark)."""
    from stplan.vehicle.boundary import PhysicsBoundary

    m, paths, ratios = _shipped_on_this_roll_model()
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


@shipped
def test_shipped_model_orders_curves_as_the_roll_model_does():
    """Inside, straight and outside at the same conditions: where the roll model's LTR_max differs by more than
    0.05, the surrogate's estimate differs the same way by more than 0.02.

    The roll model's order is not "outside > straight > inside": on the long paths the steady cornering adds
    to the change's load transfer both ways (curved above straight by 0.1-0.3), and loaded, the change to the
    inside transfers more than the one to the outside (its first, sharper half turns with the curve).
    """
    from stplan.vehicle import simulate_lane_changes

    m, paths, ratios = _shipped_on_this_roll_model()
    kappas = (1 / 600, 0.0, -1 / 600)  # inside, straight, outside
    cases = [(0.9, 70.0, 20_000.0, 16), (0.9, 70.0, 40_000.0, 16), (0.6, 90.0, 0.0, 16), (0.9, 90.0, 40_000.0, 20),
             (0.5, 100.0, 10_000.0, 20), (0.8, 60.0, 30_000.0, 12)]
    compared = 0
    for mu, v_kmh, load, i in cases:
        phys = simulate_lane_changes([paths[i]] * 3, v_kmh / 3.6, mu, load, keep_series=False, road_curvature=list(kappas))
        assert (phys.status == "ok").all() and not phys.wheel_lift.any(), (mu, v_kmh, load, i)
        f = m.predict(feature_matrix(mu, v_kmh / 3.6, load, list(kappas), 1.0, ratios[i]))
        for a, b in ((0, 1), (2, 1), (0, 2)):
            d_phys, d_sur = phys.ltr_max[a] - phys.ltr_max[b], f[a] - f[b]
            if abs(d_phys) > 0.05:
                compared += 1
                assert np.sign(d_sur) == np.sign(d_phys) and abs(d_sur) > 0.02, (mu, v_kmh, load, i, kappas[a], kappas[b],
                                                                              d_phys, d_sur)
    assert compared >= 10  # most pairs differ by more than the margin


@shipped
def test_shipped_surrogate_agrees_with_physics_on_curves():
    """Verdicts of the surrogate vs the roll model on curves (R = 600 and 800 m, both ways) at 8 off-grid conditions."""
    from stplan.vehicle.boundary import PhysicsBoundary

    m, paths, ratios = _shipped_on_this_roll_model()
    b, phys = SurrogateBoundary(m), PhysicsBoundary()
    agree = false_safe = n = 0
    for k, mu, v_kmh, load in ((1 / 600, 0.85, 80.0, 35_000.0), (-1 / 600, 0.85, 80.0, 35_000.0),
                               (1 / 800, 0.35, 95.0, 5_000.0), (-1 / 800, 0.35, 95.0, 5_000.0),
                               (1 / 700, 0.6, 65.0, 20_000.0), (-1 / 700, 0.6, 105.0, 10_000.0),
                               (1 / 550, 0.9, 100.0, 25_000.0), (-1 / 550, 0.45, 60.0, 40_000.0)):
        s = b.evaluate(paths, ratios, mu, v_kmh / 3.6, load, road_curvature=k).feasible
        p = phys.evaluate(paths, ratios, mu, v_kmh / 3.6, load, road_curvature=k).feasible
        agree += int(np.sum(s == p))
        false_safe += int(np.sum(s & ~p))
        n += s.size
    # a sanity check on 184 verdicts; the measured rates come from `stplan stability evaluate`
    assert false_safe <= 0.03 * n
    assert agree >= 0.9 * n
