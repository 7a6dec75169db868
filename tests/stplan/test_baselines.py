"""Tests of the baseline lane-change paths (Sigmoid, quintic) and of the generator registry."""
from __future__ import annotations

import math

import numpy as np
import pytest

from stplan.baselines import (
    PATH_GENERATORS,
    QUINTIC_DURATION_S,
    SIGMOID_DURATION_S,
    make_path,
    quintic_path,
    sigmoid_path,
)
from stplan.cluster import load_cluster
from stplan.errors import InputError
from stplan.path import ReferencePath
from stplan.units import G, kmh_to_mps

SPEEDS = [kmh_to_mps(v) for v in (50.0, 70.0, 100.0, 110.0)]


@pytest.mark.parametrize("gen", [sigmoid_path, quintic_path])
@pytest.mark.parametrize("speed", SPEEDS)
def test_starts_and_ends_exactly_on_the_lane_centres(gen, speed):
    p = gen(speed)
    assert p.start == (0.0, 0.0)
    assert p.y[-1] == 3.75 and p.lateral_offset == 3.75
    assert np.all(np.diff(p.y) > 0)  # monotone, no overshoot
    assert np.all((p.y >= 0) & (p.y <= 3.75))


@pytest.mark.parametrize("speed", SPEEDS)
def test_quintic_has_zero_heading_and_curvature_at_both_ends(speed):
    p = quintic_path(speed)
    assert p.x_length == pytest.approx(speed * QUINTIC_DURATION_S)
    for i in (0, -1):
        assert abs(p.heading[i]) < 1e-15 and abs(p.curvature[i]) < 1e-15


def test_quintic_lateral_motion_is_the_werling_polynomial():
    v, t_end = 25.0, 4.0
    p = quintic_path(v, 3.75, duration_s=t_end, spacing=0.05)
    t = p.x / v
    tau = t / t_end
    np.testing.assert_allclose(p.y, 3.75 * (10 * tau**3 - 15 * tau**4 + 6 * tau**5), atol=1e-12)
    # lateral velocity and acceleration in time vanish at both ends
    vy = np.gradient(p.y, t)
    ay = np.gradient(vy, t)
    assert abs(vy[1]) < 1e-3 and abs(vy[-2]) < 1e-3
    assert abs(ay[2]) < 0.02 and abs(ay[-3]) < 0.02
    # peak lateral acceleration 10 sqrt(3)/3 W / T^2 (the path is nearly straight, a_y ~ v^2 kappa)
    peak = 10 * math.sqrt(3) / 3 * 3.75 / t_end**2
    assert p.params["peak_lateral_acc"] == pytest.approx(peak)
    assert v * v * p.max_abs_curvature == pytest.approx(peak, rel=0.01)


def test_default_quintic_is_a_normal_truck_lane_change():
    p = quintic_path(kmh_to_mps(100.0))
    assert 0.05 < p.params["peak_lateral_acc"] / G < 0.1


@pytest.mark.parametrize("speed", SPEEDS)
def test_sigmoid_truncation_and_renormalisation(speed):
    p = sigmoid_path(speed)
    assert p.x_length == pytest.approx(speed * SIGMOID_DURATION_S)
    a, tol = p.params["steepness"], p.params["tolerance"]
    # the rule: 1 cm to 1 cm over the lane-change length
    assert a == pytest.approx(2 * math.log((3.75 - tol) / tol) / p.x_length)
    # truncation leaves a small step in heading and curvature at the joints, as documented
    assert p.heading[0] == pytest.approx(p.heading[-1]) and 0 < p.heading[0] < math.radians(0.3)
    assert p.params["end_heading"] == p.heading[-1]
    assert 0 < p.curvature[0] == pytest.approx(-p.curvature[-1])
    assert abs(p.curvature[0]) < 0.05 * p.max_abs_curvature
    assert abs(p.curvature[0]) == pytest.approx(a * a * tol, rel=0.02)


def test_sigmoid_is_the_logistic_function_between_the_marks():
    p = sigmoid_path(20.0, spacing=0.1)
    a, xm, tol = p.params["steepness"], p.params["x_m"], p.params["tolerance"]
    raw = 3.75 / (1 + np.exp(-a * (p.x - xm)))
    np.testing.assert_allclose(raw[[0, -1]], [tol, 3.75 - tol], atol=1e-12)
    np.testing.assert_allclose(p.y, 3.75 * (raw - tol) / (3.75 - 2 * tol), atol=1e-12)


def test_sigmoid_reproduces_the_papers_average_curvature_in_case_studies_2_to_4():
    # paper tables 6-8, Sigmoid column: 0.00402 (100 km/h), 0.00801 (70 km/h), 0.00395 (100 km/h)
    assert sigmoid_path(kmh_to_mps(100)).mean_abs_curvature == pytest.approx(0.00398, rel=0.02)
    assert sigmoid_path(kmh_to_mps(70)).mean_abs_curvature == pytest.approx(0.00801, rel=0.02)


def test_curvature_magnitudes_are_sane():
    v = kmh_to_mps(100)
    sig, quin = sigmoid_path(v), quintic_path(v)
    gentlest = load_cluster().path(-1)
    # the paper's Sigmoid is sharper than its B-spline; a 5 s quintic is gentler than both
    assert quin.mean_abs_curvature < gentlest.mean_abs_curvature < sig.mean_abs_curvature
    for p in (sig, quin, gentlest):
        assert 1e-4 < p.mean_abs_curvature < 0.05 and p.max_abs_curvature < 0.05
        # radius of the sharpest point well above the truck's own turning radius (~12 m)
        assert 1.0 / p.max_abs_curvature > 50.0
    # the tuned sigmoid's lateral acceleration exceeds any truck's rollover threshold
    assert sig.params["peak_lateral_acc"] / G > 0.5


@pytest.mark.parametrize("gen", [sigmoid_path, quintic_path])
def test_negative_offset_mirrors_the_path(gen):
    left, right = gen(25.0, 3.75), gen(25.0, -3.75)
    np.testing.assert_array_equal(left.x, right.x)
    np.testing.assert_allclose(right.y, -left.y, atol=1e-14)
    np.testing.assert_allclose(right.heading, -left.heading, atol=1e-15)
    np.testing.assert_allclose(right.curvature, -left.curvature, atol=1e-15)
    assert right.lateral_offset == -3.75


@pytest.mark.parametrize("gen", [sigmoid_path, quintic_path])
def test_point_symmetric_about_the_midpoint(gen):
    p = gen(25.0)
    np.testing.assert_allclose(p.y[::-1], 3.75 - p.y, atol=1e-12)
    np.testing.assert_allclose(p.curvature[::-1], -p.curvature, atol=1e-15)


@pytest.mark.parametrize("gen", [sigmoid_path, quintic_path])
def test_arc_length_and_curvature_are_consistent_with_the_samples(gen):
    p = gen(25.0, spacing=0.02)
    assert p.length == pytest.approx(np.sum(np.hypot(np.diff(p.x), np.diff(p.y))), rel=1e-7)
    q = ReferencePath.from_xy(p.x[::10], p.y[::10])
    np.testing.assert_allclose(q.curvature[3:-3], p.curvature[::10][3:-3], atol=1e-3 * p.max_abs_curvature)


def test_registry_builds_every_path_by_name():
    assert set(PATH_GENERATORS) == {"bspline", "sigmoid", "quintic"}
    v = kmh_to_mps(90.0)
    for name in PATH_GENERATORS:
        p = make_path(name, v, -3.75)
        assert p.name == name and p.lateral_offset == -3.75
    c = load_cluster()
    assert make_path("bspline", v, ratio=1000.0).params["ratio"] == c.ratios[c.nearest(1000.0)]
    assert make_path("bspline", v).params["ratio"] == c.ratios[-1]
    assert make_path("bspline", v, k1=10.0, k2=20.0).x_length == 40.0
    assert make_path("quintic", v, duration_s=3.0).x_length == pytest.approx(3 * v)


@pytest.mark.parametrize(
    "call",
    [
        lambda: make_path("clothoid", 20.0),
        lambda: make_path("quintic", 20.0, wiggle=1),
        lambda: make_path("bspline", 20.0, k1=10.0),
        lambda: make_path("bspline", 20.0, k1=10.0, k2=5.0, ratio=100.0),
        lambda: sigmoid_path(0.0),
        lambda: sigmoid_path(20.0, lateral_offset=0.0),
        lambda: sigmoid_path(20.0, tolerance=2.0),
        lambda: quintic_path(-5.0),
        lambda: quintic_path(20.0, duration_s=0.0),
        lambda: quintic_path(float("nan")),
    ],
)
def test_bad_arguments_raise_input_error(call):
    with pytest.raises(InputError):
        call()
