"""Rules of the lane-change policy on hand-made situations (no traffic simulator)."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stplan.path import bspline_path
from stplan.traffic import (ENTER, KEEP, NONE, AccelTrend, Neighbour, PathProfile, PolicyConfig, approach_decel, assess_lane,
                            braking_point_gap, clear_gap_needed, following_gap, manoeuvre_braking, time_to_collision,
                            travel)

CFG = PolicyConfig()


def car(vid="c", gap=50.0, speed=25.0, accel=0.0, width=1.8, length=4.5):
    return Neighbour(vid, gap, speed, accel, width, length)


def test_travel_keeps_acceleration_then_speed_and_never_reverses():
    s, v = travel(20.0, 1.0, np.array([0.0, 1.0, 2.0, 4.0]), accel_time=2.0)
    np.testing.assert_allclose(v, [20.0, 21.0, 22.0, 22.0])
    np.testing.assert_allclose(s, [0.0, 20.5, 42.0, 86.0])
    s, v = travel(10.0, -5.0, np.array([1.0, 2.0, 5.0]), accel_time=10.0)  # stops after 2 s
    np.testing.assert_allclose(v, [5.0, 0.0, 0.0])
    np.testing.assert_allclose(s, [7.5, 10.0, 10.0])
    for t in (0.0, 0.7, 2.0, 5.0):  # the scalar path (the per-step policy) gives the same numbers
        for a in (-5.0, 0.0, 1.5):
            s_arr, v_arr = travel(10.0, a, np.array([t]), accel_time=2.0)
            assert travel(10.0, a, t, accel_time=2.0) == pytest.approx((s_arr[0], v_arr[0]))


def test_time_to_collision_definition():
    assert time_to_collision(30.0, 10.0) == pytest.approx(3.0)
    assert time_to_collision(30.0, 0.0) == math.inf and time_to_collision(30.0, -2.0) == math.inf
    assert time_to_collision(-1.0, 5.0) == 0.0  # already overlapping
    assert time_to_collision(math.inf, 5.0) == math.inf


def test_travel_ends_an_acceleration_at_the_top_speed():
    # a truck at its 90 km/h limiter does not speed up; one below it speeds up to it, then holds
    s, v = travel(25.0, 1.0, np.array([1.0, 3.0]), accel_time=2.0, v_max=25.0)
    np.testing.assert_allclose(v, [25.0, 25.0])
    np.testing.assert_allclose(s, [25.0, 75.0])
    s, v = travel(24.0, 1.0, np.array([0.5, 1.0, 2.0]), accel_time=2.0, v_max=25.0)
    np.testing.assert_allclose(v, [24.5, 25.0, 25.0])
    np.testing.assert_allclose(s, [12.125, 24.5, 49.5])
    assert travel(24.0, 1.0, 2.0, accel_time=2.0, v_max=25.0) == pytest.approx((49.5, 25.0))
    assert travel(24.0, -1.0, 2.0, accel_time=2.0, v_max=20.0) == pytest.approx((46.0, 22.0))  # braking is not capped


def test_a_follower_at_its_top_speed_is_not_predicted_to_close_the_gap():
    # a 90 km/h truck 4 m behind the 100 km/h truck: assumed to speed up at 1 m/s^2 it would close
    # in to 2.8 m; at its limiter it falls back, and a follower falling back needs the bumper gap only
    v, t_in = 100 / 3.6, 2.0
    limited = Neighbour("t", 4.0, 25.0, 0.0, 2.55, 16.5, max_speed=25.0)
    free = replace(limited, max_speed=math.inf)
    assert not assess_lane(NONE, free, v, t_in, 8.0, ENTER, CFG).ok
    ok = assess_lane(NONE, limited, v, t_in, 8.0, ENTER, CFG)
    # the top speed plus top_speed_margin (1 m/s): 26 m/s from 1 s on
    assert ok.ok and ok.margins["follower_gap_m"] == pytest.approx(4.0 + v * t_in - (25.5 + 26.0))
    off = PolicyConfig(top_speed_margin=math.inf)  # policy.predict_top_speed = false
    assert not assess_lane(NONE, limited, v, t_in, 8.0, ENTER, off).ok


def test_following_gap_is_the_krauss_safe_gap():
    """At the following gap a Krauss driver (reaction tau, braking b) behind a leader braking at b_l is in equilibrium."""
    tau, b, b_l = CFG.follow_headway_s, CFG.service_decel, CFG.leader_decel
    for vl in (0.0, 10.0, 19.44, 25.0, 33.0):
        g = following_gap(vl, CFG) - CFG.standstill_gap_m  # SUMO's gap excludes minGap
        # the largest speed from which the truck, reacting after tau, stops behind the leader's stopping point
        v_safe = -b * tau + math.sqrt((b * tau) ** 2 + 2.0 * b * (g + vl * vl / (2.0 * b_l)))
        assert v_safe == pytest.approx(vl, abs=1e-9)
        assert following_gap(vl, CFG) >= vl * tau + CFG.standstill_gap_m  # never less than the time headway
    # 70 km/h: 19.4 m of headway, 21.0 m for the truck's weaker brakes, 2.5 m standstill
    assert following_gap(70 / 3.6, CFG) == pytest.approx(42.9, abs=0.1)
    # brakes as good as the leader's: the time headway alone
    assert following_gap(20.0, replace(CFG, service_decel=4.5)) == pytest.approx(20.0 * tau + CFG.standstill_gap_m)


def test_braking_point_grows_with_the_speed_difference():
    same = braking_point_gap(20.0, 20.0, CFG)
    assert same == pytest.approx(following_gap(20.0, CFG))
    g70 = braking_point_gap(100 / 3.6, 70 / 3.6, CFG)
    g50 = braking_point_gap(100 / 3.6, 50 / 3.6, CFG)
    assert g50 > g70 > same
    # braking at plan_decel from the braking point behind a leader at constant speed (integrated
    # step by step): the truck reaches the leader's speed exactly at the following distance
    v, vl, dt = 100 / 3.6, 70 / 3.6, 1e-4
    gap = g70
    while v > vl:
        v_next = max(v - CFG.plan_decel * dt, vl)
        gap -= (0.5 * (v + v_next) - vl) * dt
        v = v_next
    assert gap == pytest.approx(following_gap(vl, CFG), abs=1e-3)
    assert g70 == pytest.approx(60.3, abs=0.1)  # 17.4 m of closing + 42.9 m following gap


def test_approach_decel_is_the_rate_that_ends_at_the_following_gap():
    v, vl = 100 / 3.6, 70 / 3.6
    g70 = braking_point_gap(v, vl, CFG)
    lead = Neighbour("l", g70, vl, 0.0)
    assert approach_decel(v, lead, CFG) == pytest.approx(CFG.plan_decel)  # the braking point is where plan_decel is needed
    assert approach_decel(v, replace(lead, gap=2.0 * g70), CFG) < CFG.plan_decel
    assert approach_decel(vl, lead, CFG) == 0.0  # not faster: nothing to brake for
    assert approach_decel(v, replace(lead, gap=following_gap(vl, CFG) - 1.0), CFG) == math.inf
    # a braking leader counts at the speed it comes down to (2 s at -1 m/s^2: 2 m/s lower)
    braking = approach_decel(v, replace(lead, accel=-1.0), CFG)
    assert braking == pytest.approx((v - vl + 2.0) ** 2 / (2.0 * (g70 - following_gap(vl - 2.0, CFG))))
    # integrated at the rate asked for every step: the truck comes down to the leader's speed at the following gap
    dt, gap, vv = 0.05, g70, v
    while vv > vl + 1e-6:
        d = approach_decel(vv, replace(lead, gap=gap), CFG)
        assert d <= CFG.plan_decel + 0.05
        v_next = max(vv - d * dt, vl)
        gap -= (0.5 * (vv + v_next) - vl) * dt
        vv = v_next
    assert gap == pytest.approx(following_gap(vl, CFG), abs=0.5)


@pytest.fixture(scope="module")
def profile():
    # a 120 m B-spline lane change, rear axle at x = -40 m from its start (the run-in)
    return PathProfile.of(bspline_path(30.0, 60.0, 3.75), 0.0)


def test_path_profile_timing(profile):
    assert profile.x_at_offset(0.0) == profile.x[0]
    assert math.isinf(profile.x_at_offset(3.8))  # beyond the final offset
    x_half = profile.x_at_offset(1.875)
    assert 0.0 < x_half < profile.x_end and profile.offset_at(x_half) == pytest.approx(1.875, abs=1e-6)
    assert profile.time_to_offset(x_half - 25.0, 25.0, 1.875) == pytest.approx(1.0)
    assert profile.time_to_offset(x_half + 5.0, 25.0, 1.875) == 0.0  # already there


def test_clear_gap_needed_scales_with_closing_speed_and_margin(profile):
    v = 100 / 3.6
    x_front = 5.0 - 40.0
    slow, slower = car("l", 100.0, 70 / 3.6, width=2.55), car("l", 100.0, 50 / 3.6, width=2.55)
    n70, n50 = (clear_gap_needed(profile, x_front, v, ld, 2.6, CFG) for ld in (slow, slower))
    assert n50 > n70 > 20.0
    # closing at constant speeds: the front reaches the clearance offset at t_c; gap = closing*(t_c + margin) + D_0
    t_c = profile.time_to_offset(x_front, v, (2.6 + 2.55) / 2 + CFG.lateral_buffer_m)
    assert n70 == pytest.approx((v - 70 / 3.6) * (t_c + CFG.clear_margin_s) + 1.0)
    # a leader as fast as the truck needs only the minimum distance; a braking one more
    assert clear_gap_needed(profile, x_front, v, car("l", 100.0, v, width=2.55), 2.6, CFG) == pytest.approx(1.0)
    braking = car("l", 100.0, 70 / 3.6, accel=-2.0, width=2.55)
    assert clear_gap_needed(profile, x_front, v, braking, 2.6, CFG) > n70
    smaller = clear_gap_needed(profile, x_front, v, slow, 2.6, CFG, margin_s=CFG.keep_clear_margin_s)
    assert smaller < n70


def test_assess_lane_free_and_blocked():
    v = 25.0
    assert assess_lane(NONE, NONE, v, 1.0, 6.0, ENTER, CFG).ok
    far = assess_lane(car("a", 80.0, 30.0), car("b", 60.0, 26.0), v, 1.0, 6.0, ENTER, CFG)
    assert far.ok and far.margins["leader_headway_s"] > 1.0
    alongside = assess_lane(NONE, car("b", -3.0, 25.0), v, 1.0, 6.0, ENTER, CFG)
    assert not alongside.ok and alongside.conflict_with == "follower" and alongside.vehicle == "b"
    slow_leader = assess_lane(car("a", 40.0, 15.0), NONE, v, 1.0, 6.0, ENTER, CFG)  # closes 10 m/s from 40 m
    assert not slow_leader.ok and slow_leader.conflict_with == "leader"


def test_fast_follower_needs_room_to_brake():
    v = 20.0
    # a car at 33 m/s, 55 m behind: when the truck enters its lane 1 s later the gap is 42 m,
    # closing at 13 m/s: TTC 3.2 s passes, but it would have to brake at 2.3 m/s^2 (> 2.0)
    steady = replace(ENTER, follower_accel=0.0)  # constant speed
    verdict = assess_lane(NONE, car("f", 55.0, 33.0), v, 1.0, 6.0, steady, CFG)
    assert verdict.margins["follower_gap_m"] == pytest.approx(42.0)
    assert verdict.margins["follower_ttc_s"] == pytest.approx(42.0 / 13.0)
    assert verdict.margins["follower_decel"] == pytest.approx(13.0**2 / (2 * (42.0 - ENTER.standstill_gap_m)))
    assert not verdict.ok and "brake" in verdict.reason
    assert assess_lane(NONE, car("f", 55.0, 33.0), v, 1.0, 6.0, KEEP, CFG).ok  # inside the hysteresis band
    assert assess_lane(NONE, car("f", 90.0, 33.0), v, 1.0, 6.0, steady, CFG).ok
    # to start, the follower is assumed to speed up at 1 m/s^2: 0.5 m closer after 1 s, 1 m/s faster
    spd = assess_lane(NONE, car("f", 90.0, 33.0), v, 1.0, 6.0, ENTER, CFG)
    assert spd.margins["follower_gap_m"] == pytest.approx(90.0 - 13.0 - 0.5)
    assert spd.margins["follower_decel"] == pytest.approx(14.0**2 / (2 * (76.5 - ENTER.standstill_gap_m)))
    assert spd.ok
    # with the optional safe-gap check it must also be outside its own safe gap (SUMO's Krauss
    # drivers brake at their maximum inside it): 34 m/s x 1.2 s + (34^2 - 20^2) / (2 x 4.5) = 124.8 m
    strict = replace(ENTER, follower_safe_decel=4.5)
    spd = assess_lane(NONE, car("f", 90.0, 33.0), v, 1.0, 6.0, strict, CFG)
    assert not spd.ok and "safe gap 124.8 m" in spd.reason
    assert assess_lane(NONE, car("f", 140.0, 33.0), v, 1.0, 6.0, strict, CFG).ok


@settings(max_examples=200, deadline=None)
@given(gap=st.floats(-20.0, 200.0), vf=st.floats(0.0, 45.0), v=st.floats(5.0, 35.0), t_in=st.floats(0.0, 5.0))
def test_hysteresis_keep_is_never_stricter_than_enter(gap, vf, v, t_in):
    """A situation that passes the enter thresholds also passes the keep thresholds (no abort right after a start)."""
    for nb_leader in (True, False):
        nb = car("x", gap, vf)
        lead, foll = (nb, NONE) if nb_leader else (NONE, nb)
        if assess_lane(lead, foll, v, t_in, t_in + 6.0, ENTER, CFG).ok:
            assert assess_lane(lead, foll, v, t_in, t_in + 6.0, KEEP, CFG).ok


def test_braking_is_service_then_emergency_with_its_cause():
    v = 25.0
    assert manoeuvre_braking(v, [NONE, car("a", 200.0, 20.0)], CFG).decel == 0.0
    assert manoeuvre_braking(v, [car("fast", 10.0, 30.0)], CFG).decel == 0.0  # pulling away
    assert manoeuvre_braking(v, [car("a", 140.0, 20.0)], CFG).decel == 0.0  # 0.1 m/s^2 would do: not yet
    # 10 m/s faster, 32 m back: braking at 2 m/s^2 closes 25 m, leaving 2.5 m + 0.3 s x 15 m/s
    # (with brakes that act at once; the 0.4 s air-brake lag closes 4 m more first)
    instant = replace(CFG, brake_lag_s=0.0, brake_jerk=1e9)
    assert manoeuvre_braking(v, [car("a", 32.0, 15.0)], instant).decel == pytest.approx(2.0, abs=5e-3)
    soft = manoeuvre_braking(v, [car("a", 32.0, 15.0)], CFG)
    assert soft.decel == pytest.approx(100.0 / (2.0 * (32.0 - 7.0 - 4.0 - 10.0 * soft.decel / 20.0)), rel=1e-3)
    assert 0.0 < soft.decel <= CFG.service_decel and not soft.emergency and "a" in soft.cause
    hard = manoeuvre_braking(v, [car("b", 20.0, 10.0)], CFG)
    assert hard.emergency and CFG.service_decel < hard.decel <= CFG.emergency_decel and "b" in hard.cause
    both = manoeuvre_braking(v, [car("a", 32.0, 15.0), car("b", 20.0, 10.0)], CFG)
    assert both == hard  # the binding leader decides
    # a car that cut in 4 m ahead at almost the truck's speed: open the gap with service braking
    close = manoeuvre_braking(v, [car("c", 4.0, 24.5)], CFG)
    assert close.decel == CFG.service_decel and not close.emergency
    # ... but closing fast from there is an emergency, and so is a slower vehicle alongside
    assert manoeuvre_braking(v, [car("c", 4.0, 20.0)], CFG).emergency
    assert manoeuvre_braking(v, [car("s", -3.0, 20.0)], CFG).decel == CFG.emergency_decel


def test_a_faster_leader_slowing_to_the_trucks_speed_needs_no_emergency():
    # seen in a sweep: the target-lane leader 11.9 m ahead at 30.5 m/s, slowing at 2 m/s^2,
    # the truck at 26.7 m/s; the leader comes down to 26.5 m/s and the gap grows meanwhile
    br = manoeuvre_braking(26.7, [car("l", 11.9, 30.5, accel=-2.0)], CFG)
    assert br.decel < CFG.brake_onset and not br.emergency
    # the same leader braking hard, extrapolated for 2 s (down to 20.5 m/s): service braking, since the
    # leader's own braking distance counts (the first version took it at 20.5 m/s from 11.9 m: an
    # emergency); the policy extrapolates a leader's braking for 1 s only (it is measured every step)
    two = manoeuvre_braking(26.7, [car("l", 11.9, 30.5, accel=-5.0)], replace(CFG, leader_brake_horizon_s=2.0))
    one = manoeuvre_braking(26.7, [car("l", 11.9, 30.5, accel=-5.0)], CFG)
    assert CFG.brake_onset < two.decel <= CFG.service_decel and not two.emergency
    assert one.decel < two.decel and not one.emergency


def test_acceleration_trend_averages_dawdling_and_takes_hard_braking_at_once():
    tr = AccelTrend(dt=0.05, time_constant=1.0, hard_brake=3.0)
    assert tr.update({"a": 0.5}) == {"a": 0.5}  # first sight: the measured value
    est = tr.update({"a": -1.3})  # one dawdling sample
    assert est["a"] == pytest.approx(0.5 + 0.05 * (-1.3 - 0.5)) and est["a"] > 0.0
    for _ in range(100):  # a sustained mild braking shows within about 3 time constants
        est = tr.update({"a": -1.0})
    assert est["a"] == pytest.approx(-1.0, abs=0.01)
    assert tr.update({"a": -4.5})["a"] == -4.5  # beyond any dawdling: at once
    assert tr.update({"b": 1.0}) == {"b": 1.0}  # "a" left the sensing range and is forgotten
    assert tr.update({"a": 2.0})["a"] == 2.0


def test_config_rejects_bad_values():
    with pytest.raises(ValueError):
        PolicyConfig(start="early")
    with pytest.raises(ValueError):
        PolicyConfig(service_decel=-1.0)


def test_predictions_are_one_sided_against_dawdling_noise():
    v = 20.0
    # a follower closing at 10 m/s with one hard "dawdling" sample of -4.5 m/s^2: counted as not braking
    noisy = assess_lane(NONE, car("f", 40.0, 30.0, accel=-4.5), v, 2.4, 6.0, ENTER, CFG)
    steady = assess_lane(NONE, car("f", 40.0, 30.0, accel=0.0), v, 2.4, 6.0, ENTER, CFG)
    assert noisy.margins == steady.margins and not noisy.ok
    # ... but one that accelerates is predicted to close faster
    assert assess_lane(NONE, car("f", 40.0, 30.0, accel=2.0), v, 2.4, 6.0, ENTER, CFG).margins["follower_gap_m"] < \
        steady.margins["follower_gap_m"]
    # a leader ahead is predicted with its braking, never with its accelerating away
    fast = assess_lane(car("l", 12.0, 20.0, accel=3.0), NONE, v, 0.5, 6.0, ENTER, CFG)
    same = assess_lane(car("l", 12.0, 20.0, accel=0.0), NONE, v, 0.5, 6.0, ENTER, CFG)
    assert fast.margins == same.margins
    assert assess_lane(car("l", 12.0, 20.0, accel=-3.0), NONE, v, 0.5, 6.0, ENTER, CFG).margins["leader_min_gap_m"] < \
        same.margins["leader_min_gap_m"]


def _leader_margins_by_travel(ld, v, t_in, t_out, cfg):
    """The leader check's loop as it was written before its prediction was inlined: one travel() per sample."""
    a = min(ld.accel, 0.0) if math.isfinite(ld.accel) else 0.0
    g_min, ttc_min = math.inf, math.inf
    for i in range(max(int((t_out - t_in) / 0.1 + 0.5), 0) + 1):
        t = t_in + i * 0.1
        s_l, v_l = travel(ld.speed, a, t, cfg.predict_accel_s)
        g = ld.gap + s_l - v * t
        g_min = min(g_min, g)
        if v - v_l > 1e-6:
            ttc_min = min(ttc_min, max(g, 0.0) / (v - v_l))
    return g_min, ttc_min


@settings(max_examples=300, deadline=None)
@given(gap=st.floats(-5.0, 150.0), speed=st.floats(0.0, 35.0), accel=st.floats(-6.0, 2.0), v=st.floats(0.0, 35.0),
       t_in=st.floats(0.0, 3.0), dur=st.floats(0.0, 8.0))
def test_leader_check_predicts_exactly_as_travel(gap, speed, accel, v, t_in, dur):
    """The leader's margins are bit for bit those of travel() at every sample (the loop only inlines it)."""
    from stplan.traffic.rules import _leader_margins

    _, m = _leader_margins(car(gap=gap, speed=speed, accel=accel), v, t_in, t_in + dur, KEEP, CFG)
    g_min, ttc_min = _leader_margins_by_travel(car(gap=gap, speed=speed, accel=accel), v, t_in, t_in + dur, CFG)
    assert (m["leader_min_gap_m"], m["leader_ttc_s"]) == (g_min, ttc_min)
