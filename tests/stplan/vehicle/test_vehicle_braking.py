"""Longitudinal dynamics of the roll model (model version 4): brakes, ABS and lock, load transfer, combined slip.

Physical expectations, not the implementation's numbers: Coulomb's limit (no deceleration
above mu g, no tyre force above its friction), the stop kinematics of a first-order brake
lag, the pitch moment balance of the whole combination, and what locked wheels do.
"""
import math

import numpy as np
import pytest

from stplan.errors import InputError
from stplan.path import bspline_path
from stplan.units import G
from stplan.vehicle import TruckModel, make_params, simulate_lane_changes
from stplan.vehicle.braking import BRAKE_LAG_S, max_decel, stopping_distance, straight_stop
from stplan.vehicle.params import AXLE_NAMES, brake_config
from stplan.vehicle.simulate import lead_in, simulate_open_loop

V100 = 100 / 3.6


@pytest.mark.parametrize("payload", [0.0, 40_000.0])
@pytest.mark.parametrize("mu", [0.3, 0.5, 0.9])
def test_full_abs_stop_from_100_kmh_reaches_three_quarters_of_mu_g_and_never_more_than_mu_g(mu, payload):
    r = straight_stop(V100, mu, payload)
    assert r.status == "ok"
    assert 0.75 * mu * G <= r.mean_decel <= mu * G
    assert r.peak_decel <= mu * G  # Coulomb: no tyre gives more than its friction
    assert 0.75 * mu * G <= r.time_mean_decel <= r.mean_decel
    # kinematics of a stop: no shorter than at the fully developed deceleration from the start,
    # no longer than with the whole brake lag spent at the initial speed (small margin for the
    # build-up inside the 0.8 v0 window)
    ideal = V100 ** 2 / (2 * r.mean_decel)
    assert ideal < r.distance_m < ideal + V100 * BRAKE_LAG_S + 1.0
    assert 0.0 < r.lag_distance_m < V100 * BRAKE_LAG_S + 1.0
    assert r.time_s == pytest.approx(V100 / r.mean_decel, abs=BRAKE_LAG_S + 0.3)
    md = max_decel(mu, payload)
    assert 0.75 * mu * G <= md <= mu * G


def test_a_moderate_demand_follows_the_first_order_brake_lag():
    """3 m/s^2 on a dry road: friction does not limit, the stop is the analytic lagged stop (within 1 %)."""
    for payload in (0.0, 40_000.0):
        r = straight_stop(V100, 0.9, payload, decel_demand=3.0, reaction_s=1.0)
        assert r.mean_decel == pytest.approx(3.0, rel=0.02)
        assert r.distance_m == pytest.approx(stopping_distance(V100, 3.0, BRAKE_LAG_S, reaction_s=1.0), rel=0.01)
        assert r.peak_decel <= 3.0 * 1.02


def test_stopping_distance_helper():
    assert stopping_distance(0.0, 5.0) == 0.0
    assert stopping_distance(20.0, 5.0, 0.0) == pytest.approx(40.0)
    assert stopping_distance(20.0, 5.0, 0.4, 1.0) == pytest.approx(20 * 1.4 + 40.0 - 0.4)
    with pytest.raises(InputError):
        stopping_distance(20.0, 0.0)


def test_max_decel_is_cached_and_cheap_after_the_first_call():
    import time

    max_decel(0.61, 12_000.0)
    t0 = time.perf_counter()
    for _ in range(100):
        max_decel(0.61, 12_040.0)  # rounds to the same key
    assert (time.perf_counter() - t0) / 100 < 1e-4


def test_without_abs_locked_wheels_slide_at_less_than_the_peak():
    """A straight stop with every axle locked: the sliding friction (0.85 of the peak) limits it, below ABS."""
    locked = straight_stop(V100, 0.5, 20_000.0, abs=False)
    with_abs = straight_stop(V100, 0.5, 20_000.0)
    assert locked.status == "ok" and locked.mean_decel < with_abs.mean_decel
    assert locked.mean_decel <= 0.5 * G and locked.peak_decel <= 0.5 * G * 1.06  # light tyres: mu_t a little above mu


def test_braking_loads_the_steer_axle_unloads_the_trailer_and_keeps_the_weight():
    """Full ABS braking on mu 0.8: loads after 2 s (lags settled) against the whole-vehicle pitch balance."""
    payload = 20_000.0
    p = make_params(payload)
    res = simulate_open_loop([0.0, 0.0], 1.0, V100, 0.8, payload, t_end=2.5, record_every=10, brake_decel=9.81)
    k = int(np.searchsorted(res.t, 2.0))
    fz = np.array([res[f"fz_left_{a}"][0, k] + res[f"fz_right_{a}"][0, k] for a in AXLE_NAMES])
    assert fz.sum() == pytest.approx(p.gcw, rel=1e-12)  # the weight is carried, whatever the pitch
    assert fz[0] > 1.15 * p.fz0[0]  # the steer axle is loaded
    assert np.all(fz[3:] < 0.95 * np.array(p.fz0[3:]))  # the trailer axles are unloaded
    # whole combination, moments about the ground at O_1's station: the load moved forward times the
    # wheelbase lever equals the inertia force times the CG heights (tyre forces act at the ground)
    a = res["accel"][0, k]
    x = np.array([*p.x_axle[:3], *(xa - p.e - p.c for xa in p.x_axle[3:])])  # stations from O_1 (straight)
    moment = float(np.dot(fz - np.array(p.fz0), x))
    inertia = -a * (p.m1 * p.h_unit1 + p.m2 * p.h_unit2)
    assert moment == pytest.approx(inertia, rel=0.03)


def _braked_turn(brakes, mu=0.5, payload=20_000.0, brake=9.81, t_end=8.0):
    d = math.radians(0.8)  # ~0.07 g at 80 km/h: a slight turn
    return simulate_open_loop([0.0, d, d], 2.0, 80 / 3.6, mu, payload, t_end=t_end, record_every=2,
                              brake_decel=brake, brake_from_s=2.5, brakes=brakes)


def test_locked_trailer_axles_swing_the_trailer_while_abs_keeps_it_in_line():
    with_abs = _braked_turn(brake_config("none"))
    locked = _braked_turn(brake_config("trailer"))
    assert with_abs.status[0] == "ok" and with_abs.max_articulation[0] < math.radians(3.0)
    assert locked.max_articulation[0] > max(math.radians(5.0), 2.5 * with_abs.max_articulation[0])


def test_locked_drive_axles_jackknife_the_tractor():
    locked = _braked_turn(brake_config("drive"))
    assert locked.status[0] == "jackknife" or locked.max_articulation[0] > math.radians(20.0)


def test_braking_in_a_turn_respects_the_friction_ellipse_and_widens_the_turn():
    """Per axle, the resultant tyre force stays within the sum of its sides' friction; braking costs cornering grip."""
    p = make_params(20_000.0)
    mu = 0.5
    d = math.radians(1.6)  # ~0.2 g at 80 km/h on mu 0.5: well inside the friction limit
    kw = dict(t_end=5.0, record_every=2)
    free = simulate_open_loop([0.0, d, d], 2.0, 80 / 3.6, mu, 20_000.0, **kw)
    braked = simulate_open_loop([0.0, d, d], 2.0, 80 / 3.6, mu, 20_000.0, brake_decel=9.81, brake_from_s=3.0, **kw)
    n = int(np.isfinite(braked["y"][0]).sum())
    for i, a in enumerate(AXLE_NAMES):
        f = np.hypot(braked[f"fx_{a}"][0, :n], braked[f"fy_{a}"][0, :n])
        limit = 0.0
        for side in ("left", "right"):
            fz_tyre = braked[f"fz_{side}_{a}"][0, :n] / p.tyres_per_side[i]
            fm = np.maximum(1.0 - p.mu_degression[i] * (fz_tyre / p.fz_nominal - 1.0), p.degression_floor)
            limit = limit + mu * fm * braked[f"fz_{side}_{a}"][0, :n]
        assert np.all(f <= limit * (1 + 1e-9) + 1.0), a
    # 1.2 s into the braking: the path curvature r / u has fallen (at a lower speed the same steer
    # would turn tighter, so the wider turn is the lateral grip the brakes took)
    k = int(np.searchsorted(braked.t, 4.2))
    kappa_free = free["yaw_rate"][0, k] / free["speed"][0, k]
    kappa_braked = braked["yaw_rate"][0, k] / braked["speed"][0, k]
    assert kappa_braked < 0.9 * kappa_free
    assert abs(braked["ay_tractor"][0, k]) < 0.8 * abs(free["ay_tractor"][0, k])


def test_constant_target_speed_is_held_within_mm_per_s_in_a_lane_change():
    path = bspline_path(12.0, 40.0)
    res = simulate_lane_changes([path] * 2, 25.0, 0.7, np.array([0.0, 40_000.0]), t_end=8.0)
    assert np.all(res.status == "ok")
    assert np.nanmax(np.abs(res["speed"] - 25.0)) < 0.01  # measured 3.2 / 4.5 mm/s at 0 / 40 t
    assert np.nanmax(np.abs(res["brake_level"])) == 0.0


def test_truck_model_reproduces_a_braked_batch_run():
    """Lane change with 4 m/s^2 of braking from t = 2 s: TruckModel (decel=) and the batch agree to round-off."""
    path = bspline_path(12.0, 40.0)
    u = 25.0
    res = simulate_lane_changes([path], u, 0.7, 20_000.0, t_end=5.0, record_every=10, brake_decel=4.0, brake_from_s=2.0)
    m = TruckModel(payload_kg=20_000.0, mu=0.7)
    m.reset(-lead_in(u), 0.0, 0.0, u)
    m.set_path(path)
    ys, vs, acc = [], [], []
    for k in range(len(res.t) - 1):
        s = m.advance(0.05, u) if k < 40 else m.advance(0.05, decel=4.0)
        ys.append(s.y)
        vs.append(s.speed)
        acc.append(s.accel)
    assert np.allclose(ys, res["y_rear"][0, 1:], atol=1e-9, rtol=0)
    assert np.allclose(vs, res["speed"][0, 1:], atol=1e-9, rtol=0)
    assert np.allclose(acc, res["accel"][0, 1:], atol=1e-9, rtol=0)
    assert s.status == "ok" and s.brake_demand == 4.0 and 0.9 < s.brake_level / (4.0 / 9.81) <= 1.0
    assert s.accel == pytest.approx(-4.0, abs=0.15) and s.speed < u - 8.0
    with pytest.raises(InputError):
        m.advance(0.05, 20.0, decel=1.0)
    with pytest.raises(InputError):
        m.advance(0.05, decel=-1.0)


def test_truck_model_brakes_to_a_standstill_and_holds_it():
    m = TruckModel(payload_kg=40_000.0, mu=0.5)
    m.reset(0.0, 0.0, 0.0, 20.0)
    for _ in range(200):  # 10 s at full demand
        s = m.advance(0.05, decel=9.81)
    assert s.status == "ok" and abs(s.speed) < 0.05 and abs(s.y) < 1e-6
    assert s.x == pytest.approx(20.0 ** 2 / (2 * max_decel(0.5, 40_000.0)), abs=6.0)
    s = m.advance(2.0, 15.0)  # a target speed again: the controller drives off towards it
    assert s.speed > 1.0 and s.target_speed == 15.0


def test_a_braked_lane_change_mirrors_exactly():
    """Braking in a change to the right is the exact mirror of one to the left (brake yaw moments included)."""
    from stplan.vehicle import _kernels as K

    left = bspline_path(12.0, 40.0, lateral_offset=3.75)
    right = bspline_path(12.0, 40.0, lateral_offset=-3.75)
    res = simulate_lane_changes([left, right], 25.0, 0.5, 30_000.0, t_end=5.0, brake_decel=9.81, brake_from_s=1.5,
                                brakes=brake_config("trailer"))
    a, b = res.series[0], res.series[1]
    odd = [K.S_Y, K.S_PSI, K.S_GAM, K.S_V1, K.S_R1, K.S_R2, K.S_PHI1, K.S_DPHI1, K.S_PHI2, K.S_DPHI2, K.S_DEL,
           *range(K.S_PHIU, K.NS_LAT)]
    even = [K.S_X, *range(K.NS_LAT, K.NS)]
    assert np.array_equal(a[:, even], b[:, even], equal_nan=True)
    assert np.array_equal(a[:, odd], -b[:, odd], equal_nan=True)
    assert np.nanmax(a[:, K.S_BRK]) > 0.5 and np.nanmax(np.abs(a[:, K.S_GAM])) > 0.01


def test_a_take_over_while_braking_starts_with_the_brakes_applied():
    """A model started with ``brake_decel`` (SUMO was braking the truck at 3 m/s^2) decelerates at
    once; one started at rest of the brakes pays the air-brake lag first and stops about v * lag
    later. Physical expectation: the first-order lag (BRAKE_LAG_S) is paid once, not twice."""
    v0, d = 20.0, 3.0

    def stop(brake_decel):
        m = TruckModel(payload_kg=40_000.0, mu=0.9)
        m.reset(0.0, 0.0, 0.0, v0, brake_decel=brake_decel)
        first = m.advance(0.05, decel=d)
        s = first
        while s.speed > 0.1:
            s = m.advance(0.05, decel=d)
        return first, s

    applied, stop_applied = stop(d)
    rest, stop_rest = stop(0.0)
    assert applied.accel == pytest.approx(-d, abs=0.35)  # the brakes act at once
    assert -rest.accel < 0.5 * d  # from rest of the brakes: still building up
    ideal = v0 ** 2 / (2 * d)
    assert stop_applied.x == pytest.approx(ideal, abs=2.0)
    assert stop_rest.x - stop_applied.x == pytest.approx(v0 * BRAKE_LAG_S, rel=0.35)
    with pytest.raises(InputError, match="brake_decel"):
        TruckModel(payload_kg=0.0, mu=0.9).reset(0.0, 0.0, 0.0, v0, brake_decel=-1.0)


def test_full_braking_gives_the_capacity_and_a_demand_of_the_capacity_gives_less():
    """Why the policy asks for full braking at the capacity (stplan.traffic.brake_demand): the
    capacity is the ABS stop's; a demand equal to it leaves axles short of their friction."""
    cap = max_decel(0.35, 40_000.0)

    def mean_decel(demand):
        m = TruckModel(payload_kg=40_000.0, mu=0.35)
        m.reset(0.0, 0.0, 0.0, 20.0, brake_decel=min(demand, cap))
        acc = []
        s = m.advance(0.05, decel=demand)
        while s.speed > 3.0:
            s = m.advance(0.05, decel=demand)
            acc.append(-s.accel)
        return float(np.mean(acc))

    full = mean_decel(15.0)
    assert full == pytest.approx(cap, rel=0.02)
    assert mean_decel(cap) < full
