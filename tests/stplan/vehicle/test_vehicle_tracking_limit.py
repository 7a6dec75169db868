"""A path the truck cannot follow is outside the boundary, whatever its LTR."""
import numpy as np

from stplan.boundary import TRACKING_LIMIT_M
from stplan.cluster import load_cluster
from stplan.vehicle import simulate_lane_changes
from stplan.vehicle.boundary import PhysicsBoundary


def test_sliding_off_the_path_is_off_path_and_infeasible():
    # mu 0.2, 40 t, 100 km/h: on the 74 m candidate the tyres saturate and the rear axle
    # slides about 2.5 m off the path while the physical LTR stays below 0.9
    c = load_cluster()
    i = int(np.argmin(np.abs(c.x_length - 74.4)))
    r = simulate_lane_changes([c.path(i)], 100 / 3.6, 0.2, 40_000.0, keep_series=False)
    physical = max(r.ltr_tractor_max[0], r.ltr_trailer_max[0], r.ltr_total_max[0])
    assert r.max_cross_track[0] > TRACKING_LIMIT_M
    assert r.status[0] in ("off_path", "diverged")
    assert physical < 0.95 or r.status[0] == "diverged"
    assert r.ltr_max[0] == 1.0
    v = PhysicsBoundary().evaluate([c.path(i)], c.ratios[i : i + 1], 0.2, 100 / 3.6, 40_000.0)
    assert not v.feasible[0]


def test_tracked_runs_stay_ok():
    c = load_cluster()
    r = simulate_lane_changes([c.path(len(c) - 1)], 100 / 3.6, 0.9, 0.0, keep_series=False)
    assert r.status[0] == "ok" and r.max_cross_track[0] < TRACKING_LIMIT_M
