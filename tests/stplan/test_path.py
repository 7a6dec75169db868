"""Tests of the lane-change geometry: ReferencePath and the paper's B-spline (eq 8-9)."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad

from stplan.errors import InputError
from stplan.path import (
    KNOTS,
    LANE_WIDTH,
    ReferencePath,
    basis_matrices,
    bspline_curve,
    bspline_path,
    control_points,
)


def test_control_points_follow_the_paper_layout():
    p = control_points(12.0, 30.0, 3.75)
    expected = [(0, 0), (6, 0), (12, 0), (42, 3.75), (48, 3.75), (54, 3.75)]
    np.testing.assert_allclose(p, expected)
    np.testing.assert_allclose(KNOTS, [0, 0, 0, 0, 1 / 3, 2 / 3, 1, 1, 1, 1])


def test_curve_is_clamped_cubic_through_scipy():
    c = bspline_curve(12.0, 30.0)
    assert c.k == 3
    np.testing.assert_allclose(c(0.0), [0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(c(1.0), [54.0, 3.75], atol=1e-12)


@pytest.mark.parametrize("k1,k2", [(0.5, 0.0), (10.0, 25.0), (20.0, 50.0), (3.0, 48.0)])
def test_ends_lie_on_lane_centres_with_zero_heading_and_curvature(k1, k2):
    p = bspline_path(k1, k2, spacing=(2 * k1 + k2) / 400)
    assert p.x[0] == 0.0 and p.y[0] == 0.0
    assert p.x[-1] == pytest.approx(2 * k1 + k2, abs=1e-12)
    assert p.y[-1] == LANE_WIDTH
    assert abs(p.heading[0]) < 1e-14 and abs(p.heading[-1]) < 1e-14
    assert abs(p.curvature[0]) < 1e-12 and abs(p.curvature[-1]) < 1e-12
    # the end zeros are not isolated points before a jump: curvature ramps up from them
    dk = np.abs(np.diff(p.curvature))
    assert dk[0] <= dk.max() and dk[-1] <= dk.max()
    assert 0 < p.curvature[1] < p.curvature[2] < p.curvature[3]


def test_samples_are_uniform_in_x_and_within_requested_spacing():
    p = bspline_path(13.0, 27.3, spacing=0.25)
    dx = np.diff(p.x)
    assert np.all(dx <= 0.25 + 1e-12)
    np.testing.assert_allclose(dx, dx[0], rtol=1e-9)


def test_arc_length_matches_quadrature_of_the_curve():
    k1, k2 = 9.0, 33.0
    d = bspline_curve(k1, k2).derivative()
    exact = sum(quad(lambda u: float(np.hypot(*d(u))), a, b, epsabs=1e-13)[0] for a, b in [(0, 1 / 3), (1 / 3, 2 / 3), (2 / 3, 1)])
    p = bspline_path(k1, k2)
    assert p.length == pytest.approx(exact, rel=1e-10)
    assert np.all(np.diff(p.s) > 0) and p.s[0] == 0.0


def test_heading_and_curvature_agree_with_finite_differences_of_y():
    p = bspline_path(8.0, 20.0, spacing=0.01)
    h = p.x[1] - p.x[0]
    dy = np.gradient(p.y, h)
    ddy = np.gradient(dy, h)
    inner = slice(5, -5)
    np.testing.assert_allclose(np.tan(p.heading[inner]), dy[inner], atol=1e-5)
    kappa_fd = ddy / (1 + dy**2) ** 1.5
    np.testing.assert_allclose(p.curvature[inner], kappa_fd[inner], atol=2e-4 * p.max_abs_curvature + 1e-6)


def test_lane_change_to_the_left_turns_left_first():
    p = bspline_path(10.0, 30.0)
    mid = p.x.size // 2
    assert np.all(p.curvature[1:mid - 2] > 0) and np.all(p.curvature[mid + 2:-1] < 0)
    assert np.all(np.diff(p.y) >= 0)


def test_path_is_point_symmetric_about_its_midpoint():
    p = bspline_path(11.0, 23.0)
    np.testing.assert_allclose(p.y[::-1], LANE_WIDTH - p.y, atol=1e-12)
    np.testing.assert_allclose(p.curvature[::-1], -p.curvature, atol=1e-12)


def test_negative_offset_mirrors_the_path():
    left = bspline_path(11.0, 23.0, lateral_offset=3.75)
    right = bspline_path(11.0, 23.0, lateral_offset=-3.75)
    np.testing.assert_array_equal(left.x, right.x)
    np.testing.assert_allclose(right.y, -left.y, atol=1e-14)
    np.testing.assert_allclose(right.heading, -left.heading, atol=1e-15)
    np.testing.assert_allclose(right.curvature, -left.curvature, atol=1e-15)
    assert right.lateral_offset == -3.75 and right.length == pytest.approx(left.length, rel=1e-14)


def test_mirrored_equals_the_negative_offset_spline():
    left = bspline_path(11.0, 23.0).translated(4.0, 1.0)
    m = left.mirrored()
    right = bspline_path(11.0, 23.0, lateral_offset=-3.75).translated(4.0, 1.0)
    np.testing.assert_allclose(m.y, right.y, atol=1e-14)
    np.testing.assert_allclose(m.curvature, right.curvature, atol=1e-15)
    assert m.params["mirrored"] is True and m.mirrored().params["mirrored"] is False
    np.testing.assert_allclose(m.y_at([0.0, 100.0]), [1.0, -2.75])


def test_longer_spline_is_gentler():
    short, long_ = bspline_path(5.0, 10.0), bspline_path(20.0, 50.0)
    assert long_.mean_abs_curvature < short.mean_abs_curvature
    assert long_.max_abs_curvature < short.max_abs_curvature
    assert long_.length > short.length


def test_mean_abs_curvature_is_x_average():
    p = bspline_path(10.0, 30.0, spacing=0.05)
    # integral of |kappa| dx over a single-inflection lane change; compare with fine quadrature
    xs = np.linspace(0, p.x_length, 200001)
    ref = np.trapezoid(np.abs(p.curvature_at(xs)), xs) / p.x_length
    assert p.mean_abs_curvature == pytest.approx(ref, rel=1e-4)


def test_evaluation_extends_with_straight_lines():
    p = bspline_path(10.0, 30.0).translated(100.0, -2.0)
    assert p.start == (100.0, -2.0)
    assert p.end == pytest.approx((150.0, 1.75))
    xs = np.array([-1e3, 99.0, 151.0, 1e4])
    np.testing.assert_array_equal(p.y_at(xs), [-2.0, -2.0, 1.75, 1.75])
    np.testing.assert_array_equal(p.heading_at(xs), 0.0)
    np.testing.assert_array_equal(p.curvature_at(xs), 0.0)
    assert p.y_at(50.0) == -2.0 and isinstance(p.y_at(50.0), float)
    np.testing.assert_allclose(p.s_at([90.0, 155.0]), [-10.0, p.length + 5.0])


def test_y_at_interpolates_accurately_and_scalar_equals_vector():
    coarse = bspline_path(6.0, 12.0, spacing=0.25)
    fine = bspline_path(6.0, 12.0, spacing=0.002)
    xs = np.linspace(-2.0, coarse.x_length + 2.0, 997)
    np.testing.assert_allclose(coarse.y_at(xs), fine.y_at(xs), atol=2e-6)
    np.testing.assert_array_equal([coarse.y_at(float(v)) for v in xs], coarse.y_at(xs))
    np.testing.assert_allclose(coarse.heading_at(xs), fine.heading_at(xs), atol=1e-6)
    np.testing.assert_array_equal([coarse.heading_at(float(v)) for v in xs], coarse.heading_at(xs))
    np.testing.assert_allclose([coarse.curvature_at(float(v)) for v in xs], coarse.curvature_at(xs), atol=1e-15)


def test_translated_keeps_shape():
    p = bspline_path(10.0, 30.0)
    q = p.translated(5.0, 1.0)
    np.testing.assert_allclose(q.x - 5.0, p.x)
    np.testing.assert_allclose(q.y - 1.0, p.y)
    assert q.length == p.length and q.mean_abs_curvature == pytest.approx(p.mean_abs_curvature)
    assert q.params == p.params and q.name == "bspline"


def test_reference_path_is_immutable():
    p = bspline_path(10.0, 30.0)
    with pytest.raises(ValueError):
        p.y[3] = 1.0
    with pytest.raises(AttributeError):
        p.name = "x"


def test_from_xy_recovers_circle_curvature():
    r = 200.0
    x = np.linspace(0.0, 50.0, 201)
    y = r - np.sqrt(r * r - x * x)
    p = ReferencePath.from_xy(x, y, name="arc")
    np.testing.assert_allclose(p.curvature[3:-3], 1.0 / r, rtol=1e-6)
    np.testing.assert_allclose(p.heading, np.arcsin(x / r), atol=1e-8)
    assert p.length == pytest.approx(r * np.arcsin(50.0 / r), rel=1e-9)


def test_from_xy_reproduces_bspline_geometry():
    b = bspline_path(10.0, 30.0)
    p = ReferencePath.from_xy(b.x, b.y, name="copy", params={"src": "bspline"}, spacing=0.5)
    assert p.x.size == 101
    np.testing.assert_allclose(p.curvature, b.curvature_at(p.x), atol=1e-5)
    assert p.length == pytest.approx(b.length, rel=1e-8)
    assert p.params == {"src": "bspline"}


@pytest.mark.parametrize(
    "k1,k2,w", [(0.0, 10.0, 3.75), (-1.0, 10.0, 3.75), (5.0, -1.0, 3.75), (np.nan, 1.0, 3.75), (5.0, 5.0, np.inf)]
)
def test_bad_parameters_raise_input_error(k1, k2, w):
    with pytest.raises(InputError):
        bspline_path(k1, k2, w)


def test_bad_samples_raise_input_error():
    with pytest.raises(InputError):
        ReferencePath(x=np.array([0.0, 1.0, 1.0]), y=np.zeros(3), heading=np.zeros(3), curvature=np.zeros(3), s=np.zeros(3))
    with pytest.raises(InputError):
        ReferencePath(x=np.array([0.0, 1.0]), y=np.zeros(3), heading=np.zeros(2), curvature=np.zeros(2), s=np.zeros(2))
    with pytest.raises(InputError):
        ReferencePath(x=np.arange(3.0), y=np.zeros(3), heading=np.zeros(3), curvature=np.zeros(3), s=np.array([0.0, 2.0, 1.0]))
    with pytest.raises(InputError):
        ReferencePath(x=np.arange(3.0), y=np.array([0, np.nan, 0]), heading=np.zeros(3), curvature=np.zeros(3), s=np.arange(3.0))
    with pytest.raises(InputError):
        ReferencePath.from_xy(np.arange(4.0), np.zeros(4))


def test_basis_matrices_reproduce_the_curve():
    u, b0, b1, b2 = basis_matrices(301)
    c = bspline_curve(7.0, 19.0)
    pts = control_points(7.0, 19.0)
    np.testing.assert_allclose(b0 @ pts, c(u), atol=1e-12)
    np.testing.assert_allclose(b1 @ pts, c.derivative(1)(u), atol=1e-10)
    np.testing.assert_allclose(b2 @ pts, c.derivative(2)(u), atol=1e-8)
    np.testing.assert_allclose(b0.sum(axis=1), 1.0, atol=1e-14)  # partition of unity


@settings(max_examples=40, deadline=None)
@given(k1=st.floats(0.05, 20.0), k2=st.floats(0.0, 50.0), w=st.sampled_from([3.75, -3.75, 7.5, 1.0]))
def test_any_admissible_spline_is_a_monotone_lane_change(k1, k2, w):
    p = bspline_path(k1, k2, w, spacing=0.5)
    assert p.lateral_offset == pytest.approx(w, abs=1e-12)
    dy = np.diff(p.y) * np.sign(w)
    assert np.all(dy >= -1e-12)
    assert np.all(np.abs(p.heading) < np.pi / 2)
    assert abs(p.curvature[0]) < 1e-9 and abs(p.curvature[-1]) < 1e-9
    assert p.length >= np.hypot(p.x_length, w) - 1e-9
