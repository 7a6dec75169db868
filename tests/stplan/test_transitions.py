"""Transition paths and the stretch a change covers (stplan.transitions): plain geometry, no SUMO."""
from __future__ import annotations

import math

import numpy as np
import pytest

from stplan.path import bspline_path
from stplan.road import RoadReference, curvature_range, lane_curvature
from stplan.transitions import (CHANGE_REACH_M, change_curvatures, change_stretch, lane_stretch, quintic_transition,
                                replay_path, stretched)

D_ORIGIN = -9.375  # lane 0's centre, right of the road's reference line (its left edge)


def test_quintic_transition_matches_start_state_and_ends_flat():
    p = quintic_transition(100.0, 1.2, 0.05, 0.002, 0.0, 80.0)
    assert p.y[0] == pytest.approx(1.2) and math.tan(p.heading[0]) == pytest.approx(0.05)
    assert p.curvature[0] == pytest.approx(0.002 / (1 + 0.05**2) ** 1.5, rel=1e-6)
    assert p.y[-1] == pytest.approx(0.0, abs=1e-9) and abs(p.heading[-1]) < 1e-9 and abs(p.curvature[-1]) < 1e-9
    assert p.x[-1] == pytest.approx(180.0)


def test_replay_path_smooths_a_ramp_and_keeps_its_ends():
    x = np.linspace(0.0, 300.0, 601)
    y = np.clip((x - 100.0) / 100.0, 0.0, 1.0) * 3.75  # constant lateral speed: kinks at 100 and 200 m
    p = replay_path(x, y, smooth_m=10.0)
    assert p.y_at(20.0) == pytest.approx(0.0, abs=1e-6) and p.y_at(290.0) == pytest.approx(3.75, abs=1e-6)
    # the kink becomes a finite curvature, about slope / window
    assert 0.0 < p.max_abs_curvature < 0.1


def test_paths_are_stretched_to_the_reference_line_stations():
    # lane 0 is the outer lane of a left curve (its centre is longer than the left edge): fewer stations
    k_left = (1 / 800) / (1 + 9.375 / 800)
    assert lane_stretch((k_left,), D_ORIGIN) == pytest.approx(1 - 9.375 / 809.375)
    assert lane_stretch((0.0,), D_ORIGIN) == 1.0
    p = bspline_path(30.0, 60.0, 3.75)
    q = stretched(p, 1.012)
    assert q.x[-1] == pytest.approx(1.012 * p.x[-1]) and q.y[-1] == pytest.approx(p.y[-1])
    assert q.max_abs_curvature == pytest.approx(p.max_abs_curvature / 1.012**2, rel=2e-3)
    assert stretched(p, 1.0) is p


def test_a_change_is_judged_at_the_origin_lane_centres_curvatures_over_its_stretch():
    assert change_stretch(400.0, 25.0, 8.0) == (400.0, 400.0 + CHANGE_REACH_M + 200.0)
    assert change_curvatures((0.0, 0.0), D_ORIGIN) == (0.0,)  # the straight road: one curvature, zero
    k = 1 / 800
    assert change_curvatures((k, k), D_ORIGIN) == (lane_curvature(k, D_ORIGIN),)
    assert 1.0 / lane_curvature(k, D_ORIGIN) == pytest.approx(800.0 + 9.375)  # lane 0: outside of a left curve
    assert change_curvatures((0.0, k), D_ORIGIN) == (0.0, lane_curvature(k, D_ORIGIN))  # a clothoid: both ends
    road = RoadReference.arc(k, 1000.0)
    assert curvature_range(road, 100.0, 300.0) == (pytest.approx(k), pytest.approx(k))
