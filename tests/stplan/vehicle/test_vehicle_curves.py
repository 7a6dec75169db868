"""The driver on curved roads: paths as (station, offset) along a road reference, the curvature
feed-forward, runs that start in steady cornering, and the physics boundary on curves."""
import dataclasses
import math

import numpy as np
import pytest

from stplan.boundary import UnconstrainedBoundary
from stplan.errors import InputError
from stplan.path import ReferencePath, bspline_path
from stplan.road import Alignment, RoadReference, Segment
from stplan.units import G
from stplan.vehicle import TruckModel, make_params, simulate_lane_changes
from stplan.vehicle import simulate as S
from stplan.vehicle.boundary import PhysicsBoundary
from stplan.vehicle.dynamics import steady_cornering, steady_turn
from stplan.vehicle.simulate import lead_in
from stplan.vehicle.srt import static_rollover_threshold

U100 = 100 / 3.6


def _cosine(length, width=3.75, x0=0.0):
    x = np.linspace(0.0, length, int(length / 0.25) + 1)
    k = np.pi / length
    return ReferencePath.from_function(x + x0, width * (1 - np.cos(k * x)) / 2, width * k * np.sin(k * x) / 2,
                                       width * k * k * np.cos(k * x) / 2, name="cosine")


def _lane(x0, x1):
    """Keep the lane: zero offset from the road reference line."""
    x = np.arange(x0, x1 + 0.125, 0.25)
    z = np.zeros_like(x)
    return ReferencePath.from_function(x, z, z, z, name="lane")


def _same(a, b, what, tol=1e-9):
    np.testing.assert_allclose(a, b, rtol=tol, atol=tol, err_msg=what)


# ----------------------------------------------------------------------------- straight roads
def test_straight_roads_give_exactly_the_x_axis_runs(monkeypatch):
    """On a straight road the local frame is the road's own: the same runs to <= 1e-9, whichever way the road is given."""
    paths = [bspline_path(20.0, 50.0), _cosine(100.0)]
    args = (paths, U100, 0.8, 30_000.0)
    ref = simulate_lane_changes(*args)
    assert (ref.status == "ok").all()
    # the straight road as a RoadReference along x, and the shortcut with zero curvature
    along_x = RoadReference.straight(400.0, origin=(-100.0, 0.0), s0=-100.0)
    runs = {"road_curvature=0": simulate_lane_changes(*args, road_curvature=0.0),
            "RoadReference.straight": simulate_lane_changes(*args, road=along_x)}
    # the curved-road code (projection, local frames, mapped preview points) on a straight line
    original = S._reference_road
    monkeypatch.setattr(S, "_reference_road", lambda r: dataclasses.replace(original(r), flat=False))
    runs["curved-road code"] = simulate_lane_changes(*args, road=along_x)
    monkeypatch.undo()
    for name, res in runs.items():
        _same(res.ltr_max, ref.ltr_max, name)
        for ch in ("ltr_total", "ltr_trailer", "x_rear", "y_rear", "station", "offset", "cross_track", "steer"):
            _same(res[ch], ref[ch], f"{name}: {ch}")
    # a rotated, shifted straight road: the same manoeuvre, stations and offsets
    h = math.radians(-130.0)
    rot = RoadReference.straight(400.0, origin=(500.0 - 100.0 * math.cos(h), -200.0 - 100.0 * math.sin(h)),
                                 heading=h, s0=-100.0)
    res = simulate_lane_changes(*args, road=rot)
    _same(res.ltr_max, ref.ltr_max, "rotated road", 1e-8)
    for ch in ("station", "offset", "ltr_total"):
        _same(res[ch], ref[ch], f"rotated road: {ch}", 1e-8)
    dx, dy = res["x_rear"] - 500.0, res["y_rear"] + 200.0
    _same(math.cos(h) * dx + math.sin(h) * dy, ref["x_rear"], "rotated road: along", 1e-8)



# ----------------------------------------------------------------------------- steady arcs
@pytest.mark.parametrize("radius", [600.0, 800.0])
@pytest.mark.parametrize("payload", [0.0, 40_000.0])
def test_steady_arc_is_tracked_at_the_steady_turn_load_transfer(radius, payload):
    """Keeping the lane on an arc: on the path from the start, and LTR that of the steady turn at a_y = u^2 kappa."""
    kappa = 1.0 / radius
    res = simulate_lane_changes([_lane(0.0, 150.0)], U100, 0.9, payload, road_curvature=kappa)
    assert res.status[0] == "ok"
    assert res.max_cross_track[0] < 1e-3
    # it starts in steady cornering: nothing moves
    for ch in ("ltr_total", "ltr_trailer", "steer", "roll_trailer"):
        s = res[ch][0][np.isfinite(res[ch][0])]
        assert np.ptp(s) < 1e-4 * max(abs(s[0]), 1e-3), ch
    # the open-loop steady turn at the steer the driver holds: the same curve and load transfer
    p = make_params(payload)
    st = steady_turn(p, float(res["steer"][0, -1]), U100, 0.9)
    assert st["ay"] == pytest.approx(U100**2 * kappa, rel=0.01)
    assert res["ltr_trailer"][0, -1] == pytest.approx(st["ltr_trailer"], abs=1e-3)
    assert res["ltr_total"][0, -1] == pytest.approx(st["ltr_total"], abs=1e-3)
    # and the load transfer per g of the slow-ramp rollover test (linear range, 0.1 g), within 5 %
    srt = static_rollover_threshold(payload, speed=U100)
    assert res["ltr_total"][0, -1] == pytest.approx(srt["ltr_per_g"] * U100**2 * kappa / G, rel=0.05)
    # station along the road, offset zero
    assert np.nanmax(np.abs(res["offset"][0])) < 1e-3
    assert res["station"][0, 100] - res["station"][0, 0] == pytest.approx(U100 * res.t[100], rel=0.01)


def test_curvature_feedforward_removes_the_steady_offset(monkeypatch):
    """Without the feed-forward the LQ law (which penalises delta_cmd^2) settles off the path on a curve."""
    path = _lane(0.0, 150.0)
    args = ([path], U100, 0.9, 40_000.0)
    with_ff = simulate_lane_changes(*args, road_curvature=1 / 600, t_end=12.0)
    monkeypatch.setattr("stplan.vehicle.driver.curvature_feedforward", lambda *a, **k: 0.0)
    monkeypatch.setattr(S, "_feedforward_c2", lambda *a, **k: 0.0)
    without = simulate_lane_changes(*args, road_curvature=1 / 600, t_end=12.0)
    late = with_ff.t > 8.0
    assert abs(np.mean(without["cross_track"][0, late])) > 0.02  # 3 cm measured
    assert abs(np.mean(with_ff["cross_track"][0, late])) < 1e-3
    # a straight road has no feed-forward: the same run either way
    straight = [simulate_lane_changes([_cosine(100.0)], U100, 0.9, 40_000.0)]
    monkeypatch.undo()
    straight.append(simulate_lane_changes([_cosine(100.0)], U100, 0.9, 40_000.0))
    _same(straight[0]["ltr_total"], straight[1]["ltr_total"], "straight")


def test_an_s_curve_alignment_is_followed_within_millimetres():
    """Clothoid transitions into and out of R = 800 m arcs both ways (the feed-forward reads the curvature 0.5 s ahead)."""
    al = Alignment((Segment("straight", 150.0), Segment("clothoid", 120.0), Segment("arc", 300.0, 800.0, "left"),
                    Segment("clothoid", 150.0), Segment("arc", 300.0, 800.0, "right"), Segment("clothoid", 120.0),
                    Segment("straight", 300.0)), name="s-curve")
    res = simulate_lane_changes([_lane(100.0, 1200.0)] * 2, U100, 0.9, [0.0, 40_000.0], road=al.reference())
    assert (res.status == "ok").all()
    assert res.max_cross_track.max() < 0.01  # 3.5 mm measured at 40 t


# ----------------------------------------------------------------------------- lane changes in curves
def test_left_change_in_a_left_curve_mirrors_a_right_change_in_a_right_curve():
    path = _cosine(100.0)
    res = simulate_lane_changes([path, path.mirrored()], U100, 0.9, 20_000.0, road_curvature=[1 / 700, -1 / 700])
    assert (res.status == "ok").all()
    assert res.ltr_max[0] == pytest.approx(res.ltr_max[1], rel=1e-9, abs=1e-12)
    _same(res["ltr_total"][0], -res["ltr_total"][1], "ltr_total")
    _same(res["y_rear"][0], -res["y_rear"][1], "y_rear")
    _same(res["offset"][0], -res["offset"][1], "offset")


def test_a_change_in_a_curve_adds_the_curve_to_the_straight_road_response():
    """Superposition in the linear range (empty truck): LTR_max on the arc = steady LTR of the arc + the straight-road
    response of the change; a change to the inside adds its first lobe (the turn into the change), one to the outside
    its second (the turn back), so which side is worse follows the straight-road response."""
    path, radius = _cosine(100.0), 800.0
    straight = simulate_lane_changes([path], U100, 0.9, 0.0)
    curve = simulate_lane_changes([path, path], U100, 0.9, 0.0, road_curvature=[1 / radius, -1 / radius])
    ss = steady_cornering(make_params(0.0), 1 / radius, U100, 0.9)["ltr_trailer"]
    lt = straight["ltr_trailer"][0]
    first, second = np.nanmax(lt), -np.nanmin(lt)
    inside, outside = curve.ltr_trailer_max
    assert inside == pytest.approx(ss + first, abs=0.02)
    assert outside == pytest.approx(ss + second, abs=0.02)


def test_the_loaded_trailer_is_worse_off_changing_to_the_inside_of_the_curve():
    """At 40 t the trailer's load transfer peaks in the turn into a 4.3-s change and lags into the turn back
    (first lobe 0.45, second 0.36 on the straight road): here the change to the inside of the curve is the
    harder one, the change to the outside is eased by the first lobe's tail."""
    path = _cosine(120.0)
    straight = simulate_lane_changes([path], U100, 0.9, 40_000.0)
    lt = straight["ltr_trailer"][0]
    assert np.nanmax(lt) > -np.nanmin(lt) + 0.05
    curve = simulate_lane_changes([path, path], U100, 0.9, 40_000.0, road_curvature=[1 / 800, -1 / 800])
    inside, outside = curve.ltr_max
    assert inside > outside + 0.03  # 0.82 against 0.74 measured
    assert outside > straight.ltr_max[0] + 0.2  # either way the curve adds its 0.3 of steady load transfer


def test_physics_boundary_rejects_on_a_curve_what_it_accepts_on_the_straight_road():
    """40 t, mu 0.9, 100 km/h: the gentlest cluster-like change (LTR 0.63 straight) is infeasible on R = 600 m."""
    from stplan.cluster import load_cluster

    c = load_cluster()
    path, ratio = c.paths()[-1], np.asarray(c.ratios)[-1:]
    b = PhysicsBoundary()
    straight = b.evaluate([path], ratio, 0.9, U100, 40_000.0)
    assert straight.feasible[0] and straight.ltr_max[0] < 0.8
    assert np.array_equal(b.evaluate([path], ratio, 0.9, U100, 40_000.0, road_curvature=0.0).ltr_max, straight.ltr_max)
    for kappa in (-1 / 600, 1 / 600):  # to the outside, to the inside
        v = b.evaluate([path], ratio, 0.9, U100, 40_000.0, road_curvature=kappa)
        assert not v.feasible[0] and v.ltr_max[0] > 0.95
    # a milder curve the same change survives to the outside
    assert b.evaluate([path], ratio, 0.9, 80 / 3.6, 40_000.0, road_curvature=-1 / 800).feasible[0]


def test_every_boundary_takes_the_road_curvature():
    from stplan.cluster import load_cluster
    from stplan.stability.boundary import SurrogateBoundary

    c = load_cluster()
    paths, ratios = c.paths()[-1:], np.asarray(c.ratios)[-1:]
    assert UnconstrainedBoundary().evaluate(paths, ratios, 0.9, U100, 0.0, road_curvature=1e-3).feasible.all()
    sb = SurrogateBoundary()
    straight = sb.evaluate(paths, ratios, 0.9, U100, 0.0, road_curvature=0.0)
    curved = sb.evaluate(paths, ratios, 0.9, U100, 0.0, road_curvature=1e-3)  # the surrogate knows the curve
    assert straight.ltr_max.shape == curved.ltr_max.shape == (1,) and np.isfinite(curved.ltr_max).all()
    assert curved.ltr_max[0] > straight.ltr_max[0]  # an R = 1000 m curve adds load to the gentlest path


def test_a_curve_the_truck_cannot_hold_fails_the_run():
    res = simulate_lane_changes([_cosine(100.0)], U100, 0.9, 40_000.0, road_curvature=1 / 100)  # 0.79 g
    assert res.status[0] == "diverged" and "steady turn" in res.reason[0] and res.ltr_max[0] == 1.0


def test_bad_road_inputs_are_rejected():
    path = _cosine(100.0)
    with pytest.raises(InputError, match="not both"):
        simulate_lane_changes([path], U100, 0.9, 0.0, road=RoadReference.arc(1e-3, 500.0, s0=-60.0), road_curvature=1e-3)
    with pytest.raises(InputError, match="road_curvature"):
        simulate_lane_changes([path], U100, 0.9, 0.0, road_curvature=0.05)
    with pytest.raises(InputError, match="cover"):
        simulate_lane_changes([path], U100, 0.9, 0.0, road=RoadReference.arc(1e-3, 500.0))  # no run-in before s = 0
    with pytest.raises(InputError, match="one per run"):
        simulate_lane_changes([path], U100, 0.9, 0.0, road=[RoadReference.arc(1e-3, 500.0, s0=-60.0)] * 2)
    m = TruckModel()
    with pytest.raises(InputError, match="stations"):
        m.set_path(path, origin=(5.0, 0.0), road=RoadReference.arc(1e-3, 500.0, s0=-60.0))
    with pytest.raises(InputError, match="no steady turn"):
        m.reset(0.0, 0.0, 0.0, U100, curvature=1 / 60)  # 1.3 g


# ----------------------------------------------------------------------------- the SUMO-loop model
def _s_curve():
    return Alignment((Segment("straight", 100.0), Segment("clothoid", 100.0), Segment("arc", 250.0, 800.0, "left"),
                      Segment("clothoid", 150.0), Segment("arc", 250.0, 800.0, "right"), Segment("clothoid", 100.0),
                      Segment("straight", 200.0)), name="s-curve").reference()


def test_truck_model_follows_a_lane_change_along_an_s_curve():
    """A lane change laid along an S-curve alignment (Frenet path): the same run as the batch, within a few cm."""
    road, u = _s_curve(), 90 / 3.6
    path = _cosine(110.0, x0=300.0)  # in the left-hand arc
    lane = _lane(0.0, 1100.0)
    # the path is the change, then the target lane to the end of the road
    x = np.concatenate([path.x, lane.x[lane.x > path.x[-1]]])
    full = ReferencePath.from_function(x, np.where(x <= path.x[-1], path.y_at(x), 3.75),
                                       np.where(x <= path.x[-1], np.tan(path.heading_at(x)), 0.0),
                                       np.where(x <= path.x[-1], path.curvature_at(x), 0.0))
    m = TruckModel(payload_kg=30_000.0, mu=0.9)
    s0 = 300.0 - lead_in(u)
    x0, y0, th, kap = S._reference_road(road).pose(s0, 0.0)
    m.reset(x0, y0, th, u, curvature=kap)  # on the straight before the curve: kap = 0
    m.set_path(full, road=road)
    states = [m.advance(0.05, u) for _ in range(int(30.0 / 0.05))]  # 750 m: both arcs and the transitions
    assert all(s.status == "ok" for s in states)
    assert max(abs(s.cross_track) for s in states) < 0.05
    assert states[-1].station > 1000.0 and states[-1].offset == pytest.approx(3.75, abs=0.01)
    # the batch run of the same change on the same road
    res = simulate_lane_changes([full], u, 0.9, 30_000.0, road=road, t_end=10.0, record_every=10)
    _same([s.ltr_total for s in states[:200]], res["ltr_total"][0, 1:201], "ltr_total", 1e-6)
    _same([s.offset for s in states[:200]], res["offset"][0, 1:201], "offset", 1e-6)


def test_truck_model_reset_in_steady_cornering_holds_the_circle():
    m = TruckModel(payload_kg=40_000.0, mu=0.9)
    s = m.reset(10.0, -5.0, 0.3, U100, curvature=-1 / 600)
    st = steady_cornering(make_params(40_000.0), -1 / 600, U100, 0.9)
    assert s.heading == pytest.approx(0.3 - st["beta_rear"], abs=1e-12)
    assert s.ltr_trailer == pytest.approx(st["ltr_trailer"], abs=1e-9) and s.steer == pytest.approx(st["delta"], abs=1e-9)
    for _ in range(100):  # 5 s, 139 m around the circle
        s = m.advance(0.05)
    assert s.status == "ok" and abs(s.cross_track) < 1e-4 and abs(s.offset) < 1e-4
    assert s.ltr_trailer == pytest.approx(st["ltr_trailer"], abs=1e-4)
    # ``heading`` is the circle's tangent at the reset pose; the tractor heads beta_rear off it
    assert s.heading == pytest.approx(0.3 - st["beta_rear"] - U100 * 5.0 / 600, abs=1e-3)
    assert s.station == pytest.approx(U100 * 5.0, rel=1e-3)


def test_previewed_points_are_the_mapped_paths_local_ordinates():
    """The kernel's preview on a curve against a direct solution: the mapped path P(s) = C(s) + d(s) n(s) on an
    R = 300 m arc, the rear axle 0.2 m off it and 0.03 rad off its heading; every preview point to 1e-8 m."""
    from scipy.optimize import brentq

    from stplan.vehicle import _kernels as K
    from stplan.vehicle.driver import pack_driver

    kappa, u = 1 / 300, 25.0
    path = _cosine(100.0, x0=10.0)
    road = S._arc_road(kappa, -50.0, 250.0)

    def mapped(s):
        d = float(path.y_at(s))
        return np.array([math.sin(kappa * s) / kappa - d * math.sin(kappa * s),
                         (1 - math.cos(kappa * s)) / kappa + d * math.cos(kappa * s)])

    p = make_params(0.0)
    ps = S.pack(p)[0]
    s_r = 30.0
    th = kappa * s_r
    rear = mapped(s_r) + 0.2 * np.array([-math.sin(th), math.cos(th)])
    psi = th + math.atan(float(np.tan(path.heading_at(s_r)))) + 0.03
    y = S._initial_state(p, rear[0], rear[1], psi)
    drv = pack_driver(S.DEFAULT_DRIVER)
    road.into(drv, s_r - 0.3)  # a stale station hint, as after one step
    fr = K._rear_frame(y, ps, drv, road.table)
    x0, dx, pyv, psl = S.pack_path(path)
    c, sn, origin = fr[5], fr[6], np.array([fr[3], fr[4]])
    step = u * drv[K.D_DTC]
    nw = int(drv[K.D_NW])
    gt = np.zeros(K.NKX + nw + K.NFF)
    for i in (0, 1, 10, 30, 60):
        gt[:] = 0.0
        gt[K.NKX + i] = 1.0
        w = K._curved_preview(fr, u, drv, gt, K.NKX, road.table, x0, dx, pyv, psl, pyv.size)
        xi = fr[1] + i * step
        s = brentq(lambda q: float(np.dot(mapped(q) - origin, [c, sn])) - xi, s_r - 5, s_r + 100, xtol=1e-12)
        expected = float(np.dot(mapped(s) - origin, [-sn, c])) - fr[2]
        assert w == pytest.approx(expected, abs=1e-8), i
    assert drv[K.D_SR] == pytest.approx(s_r, abs=1e-6)  # the projection found the rear axle's station


def test_truck_model_reset_at_a_round_off_curvature_is_straight_running():
    """The straight after a curve has a road curvature of zero up to round-off (2.2e-10 1/m seen): the
    reset there is straight running, not an error; a real, if gentle, curvature is still a steady turn."""
    m = TruckModel(payload_kg=40_000.0, mu=0.9)
    for speed in (27.0, U100):  # the steady-turn solve failed at 27 m/s, not at 27.8
        straight = m.reset(10.0, -5.0, 0.0, speed)
        assert m.reset(10.0, -5.0, 0.0, speed, curvature=2.2e-10) == straight
        assert m.reset(10.0, -5.0, 0.0, speed, curvature=-2.2e-10) == straight
    gentle = m.reset(10.0, -5.0, 0.0, U100, curvature=1e-4)  # R 10 km
    assert gentle.ltr_total > 0.0 and gentle.yaw_rate == pytest.approx(U100 * 1e-4, rel=0.02)
