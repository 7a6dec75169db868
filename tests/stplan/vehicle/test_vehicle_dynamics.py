"""Physics of the yaw-roll model against physical expectations (docs/roll_model.md#validation)."""
import math

import numpy as np
import pytest

from stplan.errors import InputError
from stplan.path import bspline_path
from stplan.units import G
from stplan.vehicle import _kernels as K
from stplan.vehicle.dynamics import derivatives, steady_turn
from stplan.vehicle.params import make_params
from stplan.vehicle.simulate import simulate_lane_changes, simulate_open_loop
from stplan.vehicle.tyre import lateral_force


def test_zero_steer_keeps_everything_zero():
    """T1: straight running is an exact equilibrium; static loads carry the whole weight."""
    res = simulate_open_loop(np.zeros(2), 1.0, 27.0, 0.9, 40_000.0, t_end=3.0)
    assert res.status[0] == "ok"
    for name in ("y", "heading", "articulation", "v1", "yaw_rate", "yaw_rate_trailer", "roll_tractor", "roll_trailer",
                 "ltr_total", "ltr_tractor", "ltr_trailer", "ay_tractor", "ay_trailer", "hitch_fy",
                 "roll_axle_steer", "roll_axle_trailer2", "slip_steer", "slip_trailer2"):
        assert np.all(res[name][0] == 0.0), name
    p = make_params(40_000.0)
    loads = sum(res[f"fz_left_{a}"][0, -1] + res[f"fz_right_{a}"][0, -1] for a in ("steer", "drive1", "drive2", "trailer1", "trailer2"))
    assert loads == pytest.approx((p.m1 + p.m2) * G, rel=1e-12)
    assert res["x"][0, -1] == pytest.approx(res["x"][0, 0] + 27.0 * 3.0, rel=1e-12)


def test_mirrored_manoeuvre_gives_exactly_mirrored_states():
    """T2: a lane change to the right is the exact mirror image of one to the left (closed loop)."""
    left = bspline_path(12.0, 40.0, lateral_offset=3.75)
    right = bspline_path(12.0, 40.0, lateral_offset=-3.75)
    res = simulate_lane_changes([left, right], 25.0, 0.5, 30_000.0, t_end=6.0)
    a, b = res.series[0], res.series[1]
    odd = [K.S_Y, K.S_PSI, K.S_GAM, K.S_V1, K.S_R1, K.S_R2, K.S_PHI1, K.S_DPHI1, K.S_PHI2, K.S_DPHI2, K.S_DEL,
           *range(K.S_PHIU, K.NS_LAT)]  # axle rolls, their rates and the relaxed slips too
    even = [K.S_X, *range(K.NS_LAT, K.NS)]  # the longitudinal states (speed, drive force, brakes, pitch) mirror evenly
    assert np.array_equal(a[:, even], b[:, even])
    assert np.array_equal(a[:, odd], -b[:, odd])
    assert np.abs(a[:, K.S_PHI2]).max() > 0.01  # the manoeuvre does roll the trailer
    for j in range(K.NAX):
        assert np.array_equal(a[:, K.NS + K.X_FZL + j], b[:, K.NS + K.X_FZR + j])
    assert np.array_equal(res.ltr_max[0:1], res.ltr_max[1:2])


def _analytic_steady_ltr(p, ay):
    """Steady-turn load transfer from the roll-moment balance of the two sprung masses.

    Independent of the dynamic code (no 7x7 system, passes, tyres or integrator): axle
    lateral forces from the yaw-moment balance of each unit at lateral acceleration ``ay``
    (small angles, equal shares within a tandem), then the two static roll equations of the
    sprung masses (suspension + tyre compliance per axle, fifth-wheel coupling) solved for the
    roll angles, and the load transfers from the axle roll balance.
    """
    g = p.gravity
    x = np.array(p.x_axle)
    # trailer: x_c F45 + e (m2 ay - F45) = 0 about O_2
    xc2 = 0.5 * (x[3] + x[4])
    f45 = p.e * p.m2 * ay / (p.e - xc2)
    f_on_trailer = p.m2 * ay - f45
    fhy = -f_on_trailer  # hitch force on the tractor
    # tractor: F1 + F23 = m1 ay - fhy ;  x1 F1 + x_d F23 = c fhy
    xd = 0.5 * (x[1] + x[2])
    a = np.array([[1.0, 1.0], [x[0], xd]])
    f1, f23 = np.linalg.solve(a, [p.m1 * ay - fhy, p.c * fhy])
    fy = np.array([f1, f23 / 2, f23 / 2, f45 / 2, f45 / 2])
    t, k, hr, mu, hu, kt, ws = (np.array(v) for v in (p.track, p.roll_stiffness, p.roll_centre, p.m_u, p.h_u, p.k_t, p.w_s))
    rr = hr * (fy - mu * ay) + hu * mu * ay
    gg = ws * hr + mu * g * hu
    den = t + 2 * (k - gg) / (kt * t)
    # dF_i = (k_i phi_j + rr_i) / den_i ;  M_i = t dF - rr - gg * 2 dF/(kt t) = c_i phi_j + d_i
    ci = k / den * (t - 2 * gg / (kt * t))
    di = rr / den * (t - 2 * gg / (kt * t)) - rr
    tr, tl = slice(0, 3), slice(3, 5)
    m = np.array([
        [p.m_s1 * g * p.h_s1 + p.w_k * p.h_c1 - ci[tr].sum() - p.k5, p.k5],
        [p.k5, p.m_s2 * g * p.h_s2 - ci[tl].sum() - p.k5],
    ])
    rhs = np.array([
        -(p.m_s1 * p.h_s1 * ay - di[tr].sum() - p.h_c1 * fhy),
        -(p.m_s2 * p.h_s2 * ay - di[tl].sum()),
    ])
    phi1, phi2 = np.linalg.solve(m, rhs)
    dfz = (k * np.array([phi1] * 3 + [phi2] * 2) + rr) / den
    fz0 = np.array(p.fz0)
    return {
        "tractor": 2 * dfz[tr].sum() / fz0[tr].sum(),
        "trailer": 2 * dfz[tl].sum() / fz0[tl].sum(),
        "total": 2 * dfz.sum() / fz0.sum(),
        "phi1": phi1,
        "phi2": phi2,
    }


@pytest.mark.parametrize("payload", [0.0, 20_000.0, 40_000.0])
def test_slow_steady_turn_matches_the_roll_moment_balance(payload):
    """T3 + steady LTR: hold a small steer after a slow ramp; LTR within 5 % of the analytic balance."""
    u = 60 / 3.6
    delta = math.radians(1.6)
    res = simulate_open_loop([0.0, delta, delta], 4.0, u, 0.9, payload, t_end=16.0, record_every=10)
    assert res.status[0] == "ok"
    r1, r2 = res["yaw_rate"][0, -1], res["yaw_rate_trailer"][0, -1]
    assert r2 == pytest.approx(r1, rel=1e-4)  # steady: both units turn at the same rate
    assert res["articulation"][0, -1] == pytest.approx(res["articulation"][0, -20], rel=1e-4)
    ay = u * r1  # steady-state lateral acceleration
    assert 0.08 * G < ay < 0.2 * G  # a moderate turn: no wheel lift, linear range
    ref = _analytic_steady_ltr(make_params(payload), ay)
    for unit in ("tractor", "trailer", "total"):
        assert res[f"ltr_{unit}"][0, -1] == pytest.approx(ref[unit], rel=0.05), unit
    assert res["roll_trailer"][0, -1] == pytest.approx(ref["phi2"], rel=0.05)
    # a rigid vehicle would transfer less: the suspension and tyre compliance add roll
    p = make_params(payload)
    h_cg = (p.m_s1 * 1.12 + p.m_s2 * p.h_cg2 + sum(m * h for m, h in zip(p.m_u, p.h_u))) / (p.m1 + p.m2)
    rigid = 2 * h_cg * ay / (np.mean(p.track) * G)
    assert 1.0 < res["ltr_total"][0, -1] / rigid < 1.6


def test_steady_turn_solver_agrees_with_the_time_simulation_and_hitch_force_is_small():
    """The steady turn of the RHS (driver gain) equals the settled transient; T6: F_hx ~ 0."""
    u = 60 / 3.6
    delta = math.radians(1.6)
    p = make_params(20_000.0)
    st = steady_turn(p, delta, u, 0.9)
    res = simulate_open_loop([0.0, delta, delta], 4.0, u, 0.9, 20_000.0, t_end=16.0, record_every=10)
    assert res["yaw_rate"][0, -1] == pytest.approx(st["r"], rel=1e-4)
    assert res["ltr_total"][0, -1] == pytest.approx(st["ltr_total"], rel=1e-3)
    # No tractive or resistive forces are modelled, so the steady longitudinal hitch force is
    # only the trailer's centripetal force along its own axis (side-slip beta2 ~ 1 deg):
    # F_x,trailer = -m2 v2 r2, a percent of the side force.
    gam, w = st["gamma"], st["v1"] - p.c * st["r"]
    v2 = u * math.sin(gam) + w * math.cos(gam) - p.e * st["r"]
    f_tx = -(st["hitch_fx"] * math.cos(gam) - st["hitch_fy"] * math.sin(gam))
    assert f_tx == pytest.approx(-p.m2 * v2 * st["r"], rel=1e-6)
    assert abs(st["hitch_fx"]) < 0.02 * p.m2 * st["ay"]


def test_low_speed_articulation_is_kinematic():
    """T7: at 5 m/s the articulation in a steady turn is the kinematic off-tracking angle."""
    u = 5.0
    p = make_params(20_000.0)
    st = steady_turn(p, math.radians(8.0), u, 0.9)
    radius_rear = u / st["r"]  # the tractor rear-axle centre (= hitch) radius
    gamma_kin = math.asin(p.l2 / radius_rear)
    assert st["gamma"] == pytest.approx(gamma_kin, rel=0.04)


def test_loads_are_bounded_and_lift_saturates():
    """LTR_i stays within [-1, 1] by construction; a side that unloads is flagged."""
    tt = np.arange(0.0, 30.0, 1.0)
    res = simulate_open_loop(np.radians(0.6) * tt, 1.0, 80 / 3.6, 1.0, 40_000.0, t_end=28.0)
    ltr = res["ltr_axle"][0]
    n = int(np.isfinite(ltr[:, 0]).sum())
    assert np.nanmax(np.abs(ltr)) <= 1.0
    assert res.wheel_lift[0]
    assert np.isclose(np.abs(ltr[:n, 4]).max(), 1.0)
    assert np.all(np.isfinite(res.series[0, :n]))
    assert np.all(np.isnan(res.series[0, n:]))  # nothing recorded after the terminal event
    assert res.status[0] == "rollover" and res.ltr_max[0] == 1.0


def test_non_finite_state_is_reported_not_propagated():
    p = make_params(0.0)
    from stplan.vehicle.dynamics import pack
    from stplan.vehicle.driver import DEFAULT_DRIVER, gain_table, pack_driver

    ps, pa = pack(p)
    y0 = np.zeros((2, K.NS))
    y0[:, K.S_X] = -p.x_rear
    y0[1, K.S_PHI2] = np.nan
    series = np.full((2, 11, K.NS + K.NX), np.nan)
    summ = np.zeros((2, K.NM))
    status = np.zeros(2, dtype=np.int64)
    x_axis = np.array([[0.0, 1.0], [0.0, 0.0], [1.0, 1.0], [0.0, 0.0], [0.0, 0.0]])  # the road table of the x axis
    K.run_batch(1, y0, np.tile(ps, (2, 1)), np.tile(pa, (2, 1, 1)), np.full(2, 0.9), np.full(2, 20.0),
                np.tile(pack_driver(DEFAULT_DRIVER), (2, 1)), np.tile(gain_table(0.0), (2, 1)),
                x_axis[None], np.zeros(2, dtype=np.int64), np.zeros(2), np.ones(2), np.zeros((2, 2)), np.zeros((2, 2)),
                np.full(2, 2, dtype=np.int64), 0.0, 1.0, np.zeros((2, 2)), 0.005, 100, 10, series, summ, status)
    assert list(status) == [K.ST_OK, K.ST_DIVERGED]
    assert np.all(np.isfinite(summ[1, [K.M_LTR1, K.M_LTR2, K.M_LTRT]]))
    assert np.all(np.isfinite(series[0]))


def test_fiala_tyre_peak_is_mu_fz_and_initial_stiffness_is_mu_free():
    p = make_params(0.0)
    alpha = np.radians([0.005, 1.0, 5.0, 30.0])
    f9, u9 = lateral_force(alpha, 25_000.0, 0.9, p, axle=1)
    f3, u3 = lateral_force(alpha, 25_000.0, 0.3, p, axle=1)
    assert f9[0] == pytest.approx(10.0 * 25_000.0 * math.tan(alpha[0]), rel=2e-3)
    assert f3[0] == pytest.approx(f9[0], rel=1e-2)
    assert f9[-1] == pytest.approx(0.9 * 25_000.0) and u9[-1] == 1.0
    assert f3[-1] == pytest.approx(0.3 * 25_000.0)
    assert np.all(np.diff(f9) >= 0)
    fneg, _ = lateral_force(-alpha, 25_000.0, 0.9, p, axle=1)
    assert np.array_equal(fneg, -f9)
    # load sensitivity: doubling the load less than doubles the force (why LTR feeds back into yaw)
    f_double, _ = lateral_force(alpha[1], 50_000.0, 0.9, p, axle=1)
    assert f_double < 2 * f9[1]


def test_rhs_state_derivative_consistency():
    """Kinematic rows of the RHS: X', Y', psi', gamma', phi' are what the states say."""
    p = make_params(10_000.0)
    y = np.zeros(K.NS)
    y[[2, 3, 4, 5, 6, 7, 8, 9, 10]] = [0.3, 0.02, 0.2, 0.05, 0.04, 0.01, 0.02, 0.015, -0.03]
    y[K.S_PHIU:K.S_PHIU + 5] = 0.004
    y[K.S_DPHIU + 3] = 0.01
    dy, aux = derivatives(p, y, 0.01, 20.0, 0.8)
    assert dy[0] == pytest.approx(20.0 * math.cos(0.3) - 0.2 * math.sin(0.3))
    assert dy[1] == pytest.approx(20.0 * math.sin(0.3) + 0.2 * math.cos(0.3))
    assert dy[2] == 0.05 and dy[3] == pytest.approx(0.01) and dy[7] == 0.02 and dy[9] == -0.03
    assert np.all(dy[K.S_PHIU:K.S_PHIU + 5] == y[K.S_DPHIU:K.S_DPHIU + 5])
    # the loads are the tyre springs' (k_t T phi_u / 2 per side), here all axles rolled alike
    assert aux["fz_right"] - aux["fz_left"] == pytest.approx(np.array(p.k_t) * np.array(p.track) * 0.004)
    # relaxation: the slip states move towards the kinematic slip at u / sigma
    assert np.all(np.sign(dy[K.S_ZETA:K.S_ZETA + 5]) != 0)
    assert -1 <= aux["ltr_total"] <= 1


def test_articulation_beyond_30_deg_ends_the_run_as_jackknife():
    """A tight low-speed turn folds the combination past the 30 deg limit: flagged, not integrated on."""
    res = simulate_open_loop([0.0, 0.4, 0.4], 1.0, 5.0, 0.9, 20_000.0, t_end=30.0)
    assert res.status[0] == "jackknife" and res.reason[0] == "articulation > 30 deg"
    assert res.t_stop[0] < 30.0 and res.ltr_max[0] == 1.0
    assert math.radians(30.0) < res.max_articulation[0] < math.radians(31.0)


def test_losing_the_path_on_a_slippery_road_is_reported():
    """Demand beyond the friction limit: the truck slides off the path; the run ends as diverged."""
    res = simulate_lane_changes([bspline_path(6.0, 15.0)], 100 / 3.6, 0.2, 0.0)
    assert res.status[0] == "diverged" and "off the path" in res.reason[0]
    assert res.saturated[0] and res.ltr_max[0] == 1.0
    assert res.ltr_trailer_max[0] < 0.6  # it slid, it did not roll


def test_a_payload_cg_per_run_gives_each_run_what_its_own_batch_gives():
    """One batch with a CG per run (NaN: the default rule) is the batches of each CG alone: a higher
    payload raises the LTR (the roll moment arm), and the default rule is the rule's value."""
    path = bspline_path(10.0, 30.0, 3.75)
    cgs = [1.4, 2.5, float("nan")]
    both = simulate_lane_changes([path] * 3, 25.0, 0.9, 30_000.0, keep_series=False, payload_cg_m=cgs)
    for i, cg in enumerate(cgs):
        one = simulate_lane_changes([path], 25.0, 0.9, 30_000.0, keep_series=False,
                                    payload_cg_m=None if np.isnan(cg) else cg)
        assert both.ltr_total_max[i] == one.ltr_total_max[0] and both.status[i] == one.status[0]
    assert both.ltr_total_max[0] < both.ltr_total_max[1]
    with pytest.raises(InputError, match="one per run"):
        simulate_lane_changes([path] * 3, 25.0, 0.9, 30_000.0, keep_series=False, payload_cg_m=[1.5, 2.0])
