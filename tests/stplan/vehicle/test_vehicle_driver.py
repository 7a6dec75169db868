"""The path-following driver: LQ preview (default) and single-point preview."""
import math

import numpy as np
import pytest

from stplan.errors import InputError
from stplan.path import ReferencePath
from stplan.vehicle import DEFAULT_DRIVER, DriverConfig, make_params, simulate_lane_changes
from stplan.vehicle import _kernels as K
from stplan.vehicle.driver import _lq_node, gain_table, linear_model, lq_gains
from stplan.vehicle.params import Geometry


def _cosine(length, width=3.5):
    x = np.linspace(0.0, length, int(length / 0.25) + 1)
    k = np.pi / length
    return ReferencePath.from_function(x, width * (1 - np.cos(k * x)) / 2, width * k * np.sin(k * x) / 2,
                                       width * k * k * np.cos(k * x) / 2, name="cosine")


def test_linear_model_matches_the_steady_gain():
    """The LQ driver's internal model is the vehicle's: its steady a_y/delta equals the nonlinear one."""
    p = make_params(20_000.0)
    u = 25.0
    a, b = linear_model(p, u, 0.15)
    assert a.shape == (1 + K.NKX, 1 + K.NKX)  # y_r, then the LQ states
    sub = a[2:, 2:]  # gamma .. zeta (position and heading do not feed back)
    x = np.linalg.solve(sub, -b[2:] * 1.0)  # steady state for delta_cmd = 1 rad
    ay_per_rad = u * x[2]  # u * r1
    assert ay_per_rad == pytest.approx(np.interp(u, np.arange(2.0, 46.0), gain_table(20_000.0)), rel=0.02)


def test_lq_gains_are_shift_invariant_and_interpolate():
    k = _lq_node(20_000.0, 25.0, 0.15, 3.0, 0.05, 1.0, Geometry())
    assert k.size == K.NKX + DEFAULT_DRIVER.n_preview
    kw = k[K.NKX:]
    # gains fade out well inside the window: the window is long enough
    assert np.abs(kw[-10:]).max() < 1e-2 * np.abs(kw).max()
    mid = lq_gains(22_500.0, 25.5, DEFAULT_DRIVER)
    corners = [_lq_node(m, s, 0.15, 3.0, 0.05, 1.0, Geometry()) for m in (20_000.0, 25_000.0) for s in (25.0, 26.0)]
    assert np.allclose(mid, np.mean(corners, axis=0))


@pytest.mark.parametrize("payload", [0.0, 40_000.0])
@pytest.mark.parametrize("kmh", [50.0, 110.0])
def test_lq_driver_tracks_without_residual_weave(payload, kmh):
    """3.5 m in 4 s at 50-110 km/h, 0-40 t: cross-track within a few cm, settled after the manoeuvre."""
    u = kmh / 3.6
    path = _cosine(4.0 * u)
    res = simulate_lane_changes([path], u, 0.9, payload, t_end=(path.x[-1] + u + 10) / u + 6.0)
    assert res.status[0] == "ok"
    assert res.max_cross_track[0] < 0.08
    late = res["station"][0] > path.x[-1] + 2 * u
    assert np.abs(res["cross_track"][0, late]).max() < 0.01
    assert res.max_steer[0] < math.radians(3.0)


def test_single_point_law_is_available_and_tracks():
    drv = DriverConfig(law="single_point")
    u = 100 / 3.6
    res = simulate_lane_changes([_cosine(4.0 * u)], u, 0.9, 0.0, driver=drv)
    assert res.status[0] == "ok" and res.max_cross_track[0] < 0.3
    lq = simulate_lane_changes([_cosine(4.0 * u)], u, 0.9, 0.0)
    assert lq.max_cross_track[0] < res.max_cross_track[0]


@pytest.mark.parametrize("kwargs", [{"law": "pid"}, {"steer_lag_s": 0.0}, {"preview_window_s": 0.05}, {"steer_weight": -1.0}])
def test_driver_config_rejects_bad_values(kwargs):
    with pytest.raises(InputError):
        DriverConfig(**kwargs)


def test_the_gains_at_a_payload_cg_between_the_cg_nodes_are_those_of_that_cg():
    """A dataset draws one CG per run: the gains come from the CG nodes (0.1 m apart), linear between them,
    and differ from the gains solved at that very CG by far less than the driver's own tolerances (measured
    6e-5 of the largest gain)."""
    from stplan.vehicle import driver as drv

    d = drv.DEFAULT_DRIVER
    for payload, speed, cg in ((12_500.0, 11.3, 1.37), (31_000.0, 24.6, 2.18), (40_000.0, 29.0, 2.55)):
        near = drv.lq_gains(payload, speed, payload_cg_m=cg)
        exact = drv._bilinear_at(lambda p, u, c: drv._lq_node(p, u, d.steer_lag_s, d.preview_window_s, d.preview_step_s,
                                                              d.steer_weight, drv.Geometry(), c), payload, speed, cg)
        assert np.abs(near - exact).max() < 1e-3 * np.abs(exact).max()
    # on a node it is that node's gains; outside the node range, the CG's own (solved at it)
    for cg in (2.0, 1.27):
        exact = drv._lq_node(20_000.0, 20.0, d.steer_lag_s, d.preview_window_s, d.preview_step_s, d.steer_weight,
                             drv.Geometry(), cg)
        assert np.allclose(drv.lq_gains(20_000.0, 20.0, payload_cg_m=cg), exact, rtol=1e-12, atol=1e-12)
