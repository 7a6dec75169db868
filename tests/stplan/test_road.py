"""Tests of road reference lines and highway alignments (stplan.road): geometry against closed forms."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.special import fresnel

from stplan.errors import InputError
from stplan.road import Alignment, RoadReference, Segment


def s_curve(radius: float = 800.0, arc: float = 300.0, transition: float = 100.0) -> Alignment:
    """Straight, left arc, right arc of the same radius and length, straight; clothoids between."""
    return Alignment((
        Segment("straight", 100.0), Segment("clothoid", transition), Segment("arc", arc, radius, "left"),
        Segment("clothoid", 2 * transition), Segment("arc", arc, radius, "right"), Segment("clothoid", transition),
        Segment("straight", 100.0),
    ), name="s-curve")


S_CURVE = s_curve().reference()
TIGHT_S = s_curve(radius=120.0, arc=100.0, transition=40.0).reference()


# ----------------------------------------------------------------------------- construction
@pytest.mark.parametrize("kwargs, words", [
    ({"x": [0.0], "y": [0.0], "heading": [0.0], "curvature": [0.0]}, "at least two samples"),
    ({"x": [0.0, 1.0], "y": [0.0], "heading": [0.0, 0.0], "curvature": [0.0, 0.0]}, "one length"),
    ({"x": [0.0, 1.0], "y": [0.0, np.nan], "heading": [0.0, 0.0], "curvature": [0.0, 0.0]}, "RoadReference.y must be finite"),
    ({"x": [0.0, 1.0], "y": [0.0, 0.0], "heading": [0.0, 0.0], "curvature": [0.0, 0.0], "ds": 0.0}, "ds must be a positive"),
])
def test_bad_tables_are_one_line_input_errors(kwargs, words):
    args = {"s0": 0.0, "ds": 1.0, **kwargs}
    with pytest.raises(InputError, match=words) as err:
        RoadReference(**args)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("make", [lambda: RoadReference.straight(0.0), lambda: RoadReference.straight(math.nan),
                                  lambda: RoadReference.arc(1 / 800, -5.0)])
def test_bad_lengths_are_input_errors(make):
    with pytest.raises(InputError, match="road length must be a positive number"):
        make()


def test_arrays_are_read_only():
    with pytest.raises(ValueError):
        S_CURVE.x[0] = 1.0


# ----------------------------------------------------------------------------- closed forms
@pytest.mark.parametrize("radius, sign", [(800.0, 1.0), (600.0, -1.0), (50.0, 1.0)])
def test_arc_end_point_and_heading_are_analytic(radius, sign):
    length = 400.0
    r = RoadReference.arc(sign / radius, length, origin=(10.0, -5.0), heading=0.3)
    phi = length / radius
    # the arc in its own frame, then rotated by the start heading and moved to the origin
    ex, ey = radius * math.sin(phi), sign * radius * (1.0 - math.cos(phi))
    c, s = math.cos(0.3), math.sin(0.3)
    assert r.x[-1] == pytest.approx(10.0 + c * ex - s * ey, abs=1e-6)
    assert r.y[-1] == pytest.approx(-5.0 + s * ex + c * ey, abs=1e-6)
    assert r.heading[-1] == pytest.approx(0.3 + sign * phi, abs=1e-12)
    assert r.s_end == pytest.approx(length)


def test_clothoid_from_a_straight_follows_the_fresnel_integrals():
    radius, length = 600.0, 150.0
    road = Alignment((Segment("clothoid", length), Segment("arc", 100.0, radius, "left"))).reference()
    s = road.s[road.s <= length]
    # kappa = s / (R L), theta = s^2 / (2 R L): x + i y = integral exp(i theta) = a sqrt(pi/2) (C + i S)(s / a sqrt(2/pi))
    a = math.sqrt(2.0 * radius * length)
    fs, fc = fresnel(s / a * math.sqrt(2.0 / math.pi))
    scale = a * math.sqrt(math.pi / 2.0)
    np.testing.assert_allclose(road.x[: s.size], scale * fc, atol=1e-6)
    np.testing.assert_allclose(road.y[: s.size], scale * fs, atol=1e-6)
    np.testing.assert_allclose(road.heading[: s.size], s**2 / (2.0 * radius * length), atol=1e-12)


def test_heading_is_the_integral_of_curvature():
    al = s_curve()
    r = al.reference()
    # per segment: arcs turn L / R, clothoids L * (k0 + k1) / 2
    s_k, k_k = al.knots()
    total = float(np.sum(0.5 * (k_k[0::2] + k_k[1::2]) * (s_k[1::2] - s_k[0::2])))
    assert r.heading[-1] - r.heading[0] == pytest.approx(total, abs=1e-12)
    # sample by sample: the trapezoid of the piecewise-linear curvature (exact: knots are samples)
    np.testing.assert_allclose(np.diff(r.heading), 0.5 * (r.curvature[1:] + r.curvature[:-1]) * r.ds, atol=1e-15)


def test_symmetric_s_curve_returns_to_its_initial_heading_and_offset_direction():
    r = S_CURVE
    assert abs(r.heading[-1] - r.heading[0]) < 1e-12
    assert r.heading.max() == pytest.approx((300.0 + 100.0) / 800.0, abs=1e-12)  # arc plus half of each clothoid
    assert r.y[-1] > 0.0  # a left-then-right curve ends displaced to the left


def test_clothoids_make_curvature_continuous():
    al = s_curve()
    r = al.reference()
    slope = 1.0 / 800.0 / 100.0  # the steepest clothoid: 0 -> 1/R over 100 m (and +-1/R over 200 m)
    assert np.max(np.abs(np.diff(r.curvature))) <= slope * r.ds * (1 + 1e-9)
    # the transitions meet their neighbours' curvature and the ends are straight
    s_k, k_k = al.knots()
    np.testing.assert_allclose(k_k[1:-1:2], k_k[2::2], atol=1e-15)
    assert r.curvature[0] == 0.0 and r.curvature[-1] == 0.0
    assert al.curvature_at(np.array([-1.0, al.length + 1.0])).tolist() == [0.0, 0.0]


def test_clothoid_between_two_arcs_joins_their_curvatures():
    al = Alignment((Segment("arc", 100.0, 500.0, "left"), Segment("clothoid", 50.0), Segment("arc", 100.0, 1000.0, "right")))
    k = al.curvature_at(np.array([100.0, 125.0, 150.0]))
    np.testing.assert_allclose(k, [1 / 500, 0.5 * (1 / 500 - 1 / 1000), -1 / 1000], atol=1e-15)


@pytest.mark.parametrize("seg, words", [
    (dict(kind="spiral", length_m=10.0), "kind must be one of straight, clothoid, arc"),
    (dict(kind="straight", length_m=0.0), "length_m must be a positive number"),
    (dict(kind="clothoid", length_m=math.inf), "length_m must be a positive number"),
    (dict(kind="arc", length_m=100.0, radius_m=20.0), "radius_m must be a number of at least 50 m"),
    (dict(kind="arc", length_m=100.0), "radius_m must be a number of at least 50 m"),
    (dict(kind="arc", length_m=100.0, radius_m=800.0, direction="up"), "direction must be 'left' or 'right'"),
])
def test_bad_segments_are_one_line_input_errors(seg, words):
    with pytest.raises(InputError, match=words) as err:
        Segment(**seg)
    assert "\n" not in str(err.value)


def test_an_empty_alignment_is_an_input_error():
    with pytest.raises(InputError, match="at least one segment"):
        Alignment(())


# ----------------------------------------------------------------------------- evaluation
def test_at_between_samples_stays_on_the_circle():
    radius = 50.0  # the tightest arc a segment allows: the largest interpolation error
    r = RoadReference.arc(1.0 / radius, 150.0)
    s = np.linspace(0.0, 150.0, 30001)
    p = r.at(s)
    np.testing.assert_allclose(np.hypot(p.x, p.y - radius), radius, atol=1e-8)
    np.testing.assert_allclose(p.heading, s / radius, atol=1e-12)
    np.testing.assert_allclose(p.curvature, 1.0 / radius, atol=1e-15)


def test_at_matches_the_samples_and_extends_along_the_end_tangents():
    r = TIGHT_S
    p = r.at(r.s)
    for got, want in zip(p, (r.x, r.y, r.heading, r.curvature)):
        np.testing.assert_allclose(got, want, atol=1e-12)
    before, after = r.at(np.array([r.s0 - 30.0])), r.at(np.array([r.s_end + 30.0]))
    assert before.x[0] == pytest.approx(r.x[0] - 30.0 * math.cos(r.heading[0]), abs=1e-12)
    assert after.x[0] == pytest.approx(r.x[-1] + 30.0 * math.cos(r.heading[-1]), abs=1e-12)
    assert after.y[0] == pytest.approx(r.y[-1] + 30.0 * math.sin(r.heading[-1]), abs=1e-12)
    assert before.curvature[0] == after.curvature[0] == 0.0
    assert after.heading[0] == r.heading[-1]


def test_scalars_give_floats_and_arrays_keep_their_shape():
    p = S_CURVE.at(250.0)
    assert all(isinstance(v, float) for v in p)
    assert S_CURVE.at(np.zeros((3, 4))).x.shape == (3, 4)
    f = S_CURVE.to_frenet(np.zeros((2, 5)), np.ones((2, 5)))
    assert f.s.shape == f.d.shape == (2, 5)


def test_curvature_rate_is_the_clothoid_slope():
    r = s_curve().reference()
    rate = r.curvature_rate(np.array([50.0, 150.0, 350.0, 600.0, 2000.0]))
    np.testing.assert_allclose(rate, [0.0, 1 / 800 / 100, 0.0, -2 / 800 / 200, 0.0], atol=1e-15)


def test_mirrored_road_turns_the_other_way():
    m = S_CURVE.mirrored()
    np.testing.assert_array_equal(m.y, -S_CURVE.y)
    np.testing.assert_array_equal(m.curvature, -S_CURVE.curvature)
    assert m.params["mirrored"] and not m.mirrored().params["mirrored"]


def test_nan_stations_are_input_errors():
    with pytest.raises(InputError, match="finite"):
        S_CURVE.at(np.array([1.0, np.nan]))
    with pytest.raises(InputError, match="finite"):
        S_CURVE.to_frenet(np.inf, 0.0)


# ----------------------------------------------------------------------------- the road frame
def test_on_the_x_axis_road_frame_and_world_are_one():
    r = RoadReference.straight(300.0)
    s = np.linspace(-20.0, 320.0, 1001)
    d = np.linspace(-10.0, 10.0, s.size)
    w = r.to_world(s, d)
    np.testing.assert_allclose(w.x, s, atol=1e-12)
    np.testing.assert_allclose(w.y, d, atol=1e-12)
    assert np.all(w.heading == 0.0)
    f = r.to_frenet(s, d)
    np.testing.assert_allclose(f.s, s, atol=1e-12)
    np.testing.assert_allclose(f.d, d, atol=1e-12)


def test_to_world_puts_the_point_on_the_left_normal_at_distance_d():
    r = S_CURVE
    s = np.linspace(0.0, r.s_end, 500)
    ref = r.at(s)
    for d in (3.75, -3.75):
        w = r.to_world(s, d)
        np.testing.assert_allclose(np.hypot(w.x - ref.x, w.y - ref.y), abs(d), rtol=1e-12)
        # + d is to the left: the cross product of the tangent and the offset has the sign of d
        cross = np.cos(ref.heading) * (w.y - ref.y) - np.sin(ref.heading) * (w.x - ref.x)
        assert np.all(np.sign(cross) == np.sign(d))


def test_to_frenet_inverts_to_world_for_a_batch_on_an_s_curve():
    rng = np.random.default_rng(14)
    for road in (S_CURVE, TIGHT_S):
        s = rng.uniform(road.s0 - 50.0, road.s_end + 50.0, 20000)
        d = rng.uniform(-20.0, 20.0, s.size)
        w = road.to_world(s, d)
        f = road.to_frenet(w.x, w.y)
        assert np.max(np.abs(f.s - s)) < 1e-6
        assert np.max(np.abs(f.d - d)) < 1e-6


@settings(max_examples=200, deadline=None)
@given(s=st.floats(-50.0, S_CURVE.s_end + 50.0), d=st.floats(-20.0, 20.0))
def test_to_frenet_of_to_world_is_the_identity(s, d):
    w = S_CURVE.to_world(s, d)
    f = S_CURVE.to_frenet(w.x, w.y)
    assert f.s == pytest.approx(s, abs=1e-6)
    assert f.d == pytest.approx(d, abs=1e-6)


@settings(max_examples=100, deadline=None)
@given(x=st.floats(-100.0, 1300.0), y=st.floats(-100.0, 300.0))
def test_to_world_of_to_frenet_is_the_identity_near_the_road(x, y):
    f = S_CURVE.to_frenet(x, y)
    if abs(f.d) <= 20.0:
        w = S_CURVE.to_world(f.s, f.d)
        assert math.hypot(w.x - x, w.y - y) < 1e-6


def test_offset_curvature_of_an_arc():
    r = RoadReference.arc(1.0 / 800.0, 600.0)
    np.testing.assert_allclose(r.offset_curvature(np.array([100.0, 200.0]), np.array([3.75, -3.75])),
                               [1.0 / (800.0 - 3.75), 1.0 / (800.0 + 3.75)], rtol=1e-12)
    assert r.offset_curvature(-10.0, 3.75) == 0.0  # before the arc: the straight extension
    with pytest.raises(InputError, match="centre of curvature"):
        r.offset_curvature(100.0, 800.0)
