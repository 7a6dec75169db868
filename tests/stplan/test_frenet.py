"""Tests of lane changes in the road frame (stplan.frenet): straight-road equivalence, closed forms on arcs,
the exact curvature against finite differences of the world curve, symmetry."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stplan.baselines import quintic_path, sigmoid_path
from stplan.cluster import load_cluster
from stplan.cost import path_integrals
from stplan.errors import InputError
from stplan.frenet import FrenetPath, frenet_path, frenet_to_world
from stplan.path import ReferencePath, bspline_curve, bspline_path
from stplan.road import Alignment, RoadReference, Segment

X_AXIS = RoadReference.straight(400.0)
# a clothoid long enough to hold a whole lane change, then the arc it leads into
CLOTHOID = Alignment((Segment("straight", 50.0), Segment("clothoid", 150.0), Segment("arc", 300.0, 400.0, "left"))).reference()


def _fd_curvature(fp: FrenetPath) -> np.ndarray:
    """Signed curvature of the world samples by second-order finite differences in world arc length."""
    dx, dy = np.gradient(fp.x, fp.sigma), np.gradient(fp.y, fp.sigma)
    ddx, ddy = np.gradient(dx, fp.sigma), np.gradient(dy, fp.sigma)
    return (dx * ddy - dy * ddx) / (dx * dx + dy * dy) ** 1.5


def _away_from(stations: np.ndarray, knots, spacing: float) -> np.ndarray:
    """Samples whose three-point stencils (twice over) touch none of the knots, and not the two end samples."""
    gaps = np.abs(stations[:, None] - np.asarray(knots, dtype=float).reshape(1, -1))
    keep = np.all(gaps > 2.5 * spacing, axis=1)
    keep[:2] = keep[-2:] = False
    return keep


# ----------------------------------------------------------------------------- straight road
def _canonical_paths() -> list[ReferencePath]:
    cluster = load_cluster()
    return [*cluster.paths(), cluster.path(0, lateral_offset=-3.75), sigmoid_path(25.0), quintic_path(25.0, -3.75),
            bspline_path(0.5, 0.0)]


@pytest.mark.parametrize("road", [X_AXIS, RoadReference.straight(10.0)], ids=["covering", "shorter-than-the-path"])
def test_on_the_x_axis_road_every_quantity_is_the_reference_paths(road):
    for p in _canonical_paths():
        fp = frenet_path(p, road)
        for name in ("x", "y", "heading", "curvature"):
            np.testing.assert_allclose(getattr(fp, name), getattr(p, name), rtol=0, atol=1e-12, err_msg=name)
        np.testing.assert_allclose(fp.sigma, p.s, rtol=0, atol=1e-12)
        assert fp.length == pytest.approx(p.length, abs=1e-12)
        assert fp.mean_abs_curvature == pytest.approx(p.mean_abs_curvature, abs=1e-12)
        assert fp.max_abs_curvature == pytest.approx(p.max_abs_curvature, abs=1e-12)
        assert fp.s_length == p.x_length and fp.lateral_offset == p.lateral_offset


def test_on_the_x_axis_road_a_placed_path_is_the_translated_one():
    p = bspline_path(12.0, 25.0)
    fp = frenet_path(p, X_AXIS, s_start=130.0, d_start=-3.75)
    q = p.translated(130.0, -3.75)
    np.testing.assert_allclose(fp.x, q.x, atol=1e-12)
    np.testing.assert_allclose(fp.y, q.y, atol=1e-12)
    np.testing.assert_allclose(fp.curvature, q.curvature, atol=1e-12)


def test_the_cost_is_the_offset_profiles_on_any_road():
    # eq 29-33 read in the road frame: the integrals of d(s), whatever the road does
    p = bspline_path(15.0, 30.0)
    on_curve = frenet_path(p, CLOTHOID, s_start=70.0, d_start=3.75)
    a, b = path_integrals([p]), path_integrals([on_curve.path])
    for name in ("jerk_sq", "speed_dev", "offset_sq", "x_length"):
        assert getattr(b, name)[0] == pytest.approx(getattr(a, name)[0], rel=1e-12)


# ----------------------------------------------------------------------------- closed forms on arcs
@pytest.mark.parametrize("kappa", [1 / 800.0, -1 / 600.0, 1 / 50.0])
@pytest.mark.parametrize("d", [3.75, -3.75, 0.0])
def test_a_constant_offset_on_an_arc_is_a_circle_of_radius_r_minus_d(kappa, d):
    radius = 1.0 / kappa
    road = RoadReference.arc(kappa, 300.0)
    x = np.linspace(0.0, 250.0, 1001)
    line = ReferencePath.from_function(x, 0 * x, 0 * x, 0 * x, name="keep lane")
    fp = frenet_path(line, road, s_start=20.0, d_start=d)
    np.testing.assert_allclose(fp.curvature, kappa / (1.0 - kappa * d), rtol=1e-12)
    np.testing.assert_allclose(np.hypot(fp.x, fp.y - radius), abs(radius - d), atol=1e-8)
    assert fp.length == pytest.approx(250.0 * (1.0 - kappa * d), rel=1e-12)
    np.testing.assert_allclose(fp.heading, fp.s * kappa, atol=1e-12)


def test_a_lane_change_on_an_arc_starts_on_the_lane_and_ends_on_the_next():
    kappa, w = 1.0 / 600.0, 3.75
    fp = frenet_path(bspline_path(15.0, 30.0, w), RoadReference.arc(kappa, 400.0), s_start=100.0)
    assert fp.curvature[0] == pytest.approx(kappa, rel=1e-12)
    assert fp.curvature[-1] == pytest.approx(kappa / (1.0 - kappa * w), rel=1e-12)
    assert fp.heading[0] == pytest.approx(100.0 * kappa, abs=1e-12)
    assert fp.heading[-1] == pytest.approx(160.0 * kappa, abs=1e-12)
    assert fp.length < fp.path.length  # a change to the inside of the curve is shorter than on a straight


# ----------------------------------------------------------------------------- exact curvature
@pytest.mark.parametrize("make", [lambda: bspline_path(15.0, 30.0, 3.75, spacing=0.01),
                                  lambda: bspline_path(15.0, 30.0, -3.75, spacing=0.01),
                                  lambda: quintic_path(80 / 3.6, 3.75, spacing=0.01)], ids=["left", "right", "quintic"])
def test_exact_curvature_agrees_with_finite_differences_on_a_clothoid(make):
    p = make()
    fp = frenet_path(p, CLOTHOID, s_start=70.0)  # the whole change inside the clothoid (50 .. 200 m)
    assert fp.s[-1] < 200.0
    knots = []
    if p.name == "bspline":  # the curvature rate of the B-spline jumps at u = 1/3, 2/3: one-sided there
        knots = 70.0 + bspline_curve(15.0, 30.0, p.lateral_offset)(np.array([1 / 3, 2 / 3]))[:, 0]
    keep = _away_from(fp.s, knots, 0.01)
    err = np.abs(_fd_curvature(fp) - fp.curvature)[keep]
    assert err.max() < 1e-6
    heading = np.unwrap(np.arctan2(np.gradient(fp.y, fp.sigma), np.gradient(fp.x, fp.sigma)))
    assert np.abs(heading - fp.heading)[keep].max() < 1e-6


def test_exact_curvature_across_a_clothoid_end():
    # a change over the straight -> clothoid joint (s = 50 m): the road's curvature rate jumps there, and
    # the world curvature with it (by d d' dkappa_r' / |P'|^3); elsewhere finite differences agree
    p = quintic_path(80 / 3.6, 3.75, spacing=0.01)
    fp = frenet_path(p, CLOTHOID, s_start=0.0)
    keep = _away_from(fp.s, [50.0], 0.01)
    assert np.abs(_fd_curvature(fp) - fp.curvature)[keep].max() < 1e-6
    left, right = fp.at(np.array([50.0 - 1e-7, 50.0 + 1e-7]))[3]
    d, d1 = float(p.y_at(50.0)), math.tan(p.heading_at(50.0))
    jump = d * d1 * (1 / 400.0 / 150.0) / (1.0 + d1 * d1) ** 1.5
    assert right - left == pytest.approx(jump, rel=1e-3)


def test_world_arc_length_is_the_length_of_the_world_polyline():
    fp = frenet_path(bspline_path(10.0, 20.0, spacing=0.25), CLOTHOID, s_start=60.0, d_start=-3.75)
    fine = fp.at(np.linspace(fp.s[0], fp.s[-1], 200001))
    polyline = float(np.sum(np.hypot(np.diff(fine.x), np.diff(fine.y))))
    assert fp.length == pytest.approx(polyline, abs=1e-6)


def test_frenet_to_world_on_a_straight_road_is_the_graph_curvature():
    d1 = np.linspace(-0.5, 0.5, 11)
    d2 = np.linspace(0.02, -0.03, 11)
    w = frenet_to_world(X_AXIS, np.linspace(10.0, 20.0, 11), 1.0, d1, d2)
    np.testing.assert_allclose(w.curvature, d2 / (1 + d1 * d1) ** 1.5, rtol=1e-14)
    np.testing.assert_allclose(w.heading, np.arctan(d1), atol=1e-15)
    np.testing.assert_allclose(w.speed_ratio, np.sqrt(1 + d1 * d1), rtol=1e-15)


# ----------------------------------------------------------------------------- evaluation off the samples
def test_at_is_the_samples_at_the_samples_and_keeps_the_lane_outside():
    p = bspline_path(15.0, 30.0)
    fp = frenet_path(p, CLOTHOID, s_start=70.0)
    here = fp.at(fp.s)
    for name in ("x", "y", "heading", "curvature"):
        np.testing.assert_allclose(getattr(here, name), getattr(fp, name), atol=1e-12, err_msg=name)
    out = fp.at(np.array([40.0, 300.0]))
    np.testing.assert_allclose(out.curvature, [CLOTHOID.offset_curvature(40.0, 0.0), CLOTHOID.offset_curvature(300.0, 3.75)],
                               rtol=1e-12)
    start = CLOTHOID.to_world(40.0, 0.0)
    assert (out.x[0], out.y[0]) == pytest.approx((start.x, start.y), abs=1e-12)


# ----------------------------------------------------------------------------- symmetry, metrics
@settings(max_examples=30, deadline=None)
@given(k1=st.floats(3.0, 20.0), k2=st.floats(0.0, 50.0), radius=st.floats(200.0, 2000.0), s_start=st.floats(0.0, 100.0))
def test_mirroring_road_and_change_mirrors_the_world_path(k1, k2, radius, s_start):
    road = RoadReference.arc(1.0 / radius, 250.0)
    a = frenet_path(bspline_path(k1, k2, spacing=0.5), road, s_start=s_start)
    b = frenet_path(bspline_path(k1, k2, spacing=0.5).mirrored(), road.mirrored(), s_start=s_start)
    np.testing.assert_allclose(b.x, a.x, atol=1e-9)
    np.testing.assert_allclose(b.y, -a.y, atol=1e-9)
    np.testing.assert_allclose(b.curvature, -a.curvature, atol=1e-12)
    assert b.mean_abs_curvature == pytest.approx(a.mean_abs_curvature, rel=1e-12)


def test_a_change_to_the_inside_of_a_curve_ends_sharper_than_one_to_the_outside():
    road = RoadReference.arc(1.0 / 800.0, 400.0)
    inside = frenet_path(bspline_path(15.0, 30.0, 3.75), road, s_start=50.0)
    outside = frenet_path(bspline_path(15.0, 30.0, -3.75), road, s_start=50.0)
    assert inside.curvature[-1] > 1 / 800.0 > outside.curvature[-1] > 0.0
    assert inside.length < inside.path.length < outside.length
    # the road's curvature adds to the manoeuvre's: more curvature than on the straight either way
    straight = bspline_path(15.0, 30.0).mean_abs_curvature
    assert inside.mean_abs_curvature > straight and outside.mean_abs_curvature > straight


def test_summary_and_repr():
    fp = frenet_path(bspline_path(15.0, 30.0), CLOTHOID, s_start=70.0)
    summary = fp.summary()
    assert summary["road"] == CLOTHOID.name and summary["s_start"] == 70.0
    assert summary["world_length"] == fp.length and summary["x_length"] == 60.0
    assert "FrenetPath(" in repr(fp) and "\n" not in repr(fp)


# ----------------------------------------------------------------------------- bad input
def test_bad_input_is_a_one_line_input_error():
    p = bspline_path(15.0, 30.0)
    tight = RoadReference.arc(1.0 / 50.0, 100.0)
    with pytest.raises(InputError, match="centre of curvature"):
        frenet_path(p, tight, s_start=10.0, d_start=48.0)  # the change would cross the arc's centre
    with pytest.raises(InputError, match="must be finite"):
        frenet_path(p, tight, s_start=math.nan)
    with pytest.raises(InputError, match="must be a RoadReference"):
        FrenetPath(road="x axis", path=p)
    with pytest.raises(InputError, match="must be a ReferencePath"):
        FrenetPath(road=tight, path=np.zeros(3))
