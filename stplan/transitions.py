"""Transition paths built outside the cluster, and the stretch of road a lane change covers.

Plain geometry, no simulator:

* :func:`quintic_transition`: a quintic ``y(x)`` that starts where the truck's reference is
  (position, slope and curvature continuous, so the driver sees no step) and ends on a lane
  centre with zero slope and curvature -- the Werling-style lateral polynomial, here with
  non-zero start conditions, which no library call gives directly. Abort and evasive paths
  are made of it (:mod:`stplan.services`, :mod:`stplan.evasion`).
* :func:`replay_path` turns a recorded trajectory (SUMO's lane-change model) into a smooth
  reference the driver model can track; :func:`with_straight_tail` ends a path on a straight.
* :func:`change_stretch` and :func:`change_curvatures`: the stations a change covers and the
  curvatures the planner judges it at; :func:`lane_stretch` and :func:`stretched` lay a path
  planned along the origin lane's centre over the stations of the road's reference line
  (docs/road.md).
"""
from __future__ import annotations

import numpy as np

from stplan.path import ReferencePath
from stplan.road import lane_curvature

__all__ = ["CHANGE_REACH_M", "change_curvatures", "change_stretch", "lane_stretch", "quintic_transition", "replay_path",
           "stretched", "with_straight_tail"]

CHANGE_REACH_M = 130.0  # longest lane-change path of the shipped cluster (120 m) and a margin [m]


def with_straight_tail(path: ReferencePath, tail: float = 1500.0) -> ReferencePath:
    """Append a flat straight line ``y = y_end`` of ``tail`` metres to ``path``.

    The contract of :class:`ReferencePath` is that a path continues straight (zero heading)
    after its end; a path that ends with a small residual slope (a truncated sigmoid) would
    otherwise be extended along that slope by a tracker that extrapolates linearly, and the
    truck would drift off its lane after the manoeuvre. Samples keep the path's spacing.
    """
    x = np.asarray(path.x)
    dx = float(np.median(np.diff(x)))
    n = max(int(tail / dx), 1)
    xt = x[-1] + dx * np.arange(1, n + 1)
    return ReferencePath(
        x=np.concatenate([x, xt]),
        y=np.concatenate([path.y, np.full(n, path.y[-1])]),
        heading=np.concatenate([path.heading, np.zeros(n)]),
        curvature=np.concatenate([path.curvature, np.zeros(n)]),
        s=np.concatenate([path.s, path.s[-1] + (xt - x[-1])]),
        name=path.name,
        params={**path.params, "straight_tail_m": float(n * dx)},
    )


def quintic_transition(x0: float, y0: float, slope0: float, curv0: float, y1: float, length: float,
                       spacing: float = 0.25, name: str = "abort") -> ReferencePath:
    """Quintic ``y(x)`` from ``(x0, y0)`` with slope ``slope0`` and ``y'' = curv0`` to ``(x0 + length, y1)``, flat.

    Parameters
    ----------
    x0, y0
        Start point [m].
    slope0
        dy/dx at the start [-].
    curv0
        d2y/dx2 at the start [1/m] (the curvature for small slopes).
    y1
        End lateral position [m] (reached with zero slope and curvature).
    length
        Longitudinal length [m], > 0.
    spacing
        Sample spacing [m].

    Returns
    -------
    ReferencePath
    """
    L = float(length)
    # y(s) = c0 + c1 s + c2 s^2 + c3 s^3 + c4 s^4 + c5 s^5 on s in [0, L]
    c0, c1, c2 = y0, slope0, curv0 / 2.0
    a = np.array([[L**3, L**4, L**5], [3 * L**2, 4 * L**3, 5 * L**4], [6 * L, 12 * L**2, 20 * L**3]])
    b = np.array([y1 - (c0 + c1 * L + c2 * L**2), -(c1 + 2 * c2 * L), -2 * c2])
    c3, c4, c5 = np.linalg.solve(a, b)
    n = max(int(np.ceil(L / spacing)), 6) + 1
    s = np.linspace(0.0, L, n)
    y = c0 + c1 * s + c2 * s**2 + c3 * s**3 + c4 * s**4 + c5 * s**5
    dy = c1 + 2 * c2 * s + 3 * c3 * s**2 + 4 * c4 * s**3 + 5 * c5 * s**4
    ddy = 2 * c2 + 6 * c3 * s + 12 * c4 * s**2 + 20 * c5 * s**3
    return ReferencePath.from_function(x0 + s, y, dy, ddy, name=name,
                                       params={"x0": x0, "y0": y0, "slope0": slope0, "curv0": curv0, "y1": y1, "length": L})


def replay_path(x: np.ndarray, y: np.ndarray, smooth_m: float = 10.0, spacing: float = 0.5) -> ReferencePath:
    """Smooth reference ``y(x)`` through a recorded trajectory (rear-axle points).

    SUMO's lateral motion is piecewise-constant lateral acceleration (sublane model,
    ``lcAccelLat``) or piecewise-constant lateral speed (``--lanechange.duration``); no
    steered vehicle follows its kinks exactly. The trajectory is resampled uniformly in x
    and smoothed with a centred moving average of ``smooth_m`` metres (edge values held),
    then interpolated by a quintic spline (:meth:`ReferencePath.from_xy`).

    Parameters
    ----------
    x, y
        Recorded positions [m]; x must be non-decreasing overall (a standing vehicle's
        repeated x values are dropped).
    smooth_m
        Moving-average window along x [m]; 0 = none.
    spacing
        Resampling step [m].

    Returns
    -------
    ReferencePath
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    keep = np.concatenate([[True], np.diff(x) > 1e-6])
    x, y = x[keep], y[keep]
    order = np.argsort(x, kind="stable")
    x, y = x[order], y[order]
    grid = np.arange(x[0], x[-1] + 1e-9, spacing)
    if grid.size < 8:
        grid = np.linspace(x[0], x[0] + max(x[-1] - x[0], 4.0), 8)
    yg = np.interp(grid, x, y)
    w = int(round(smooth_m / spacing))
    if w >= 3:
        pad = w // 2
        padded = np.concatenate([np.full(pad, yg[0]), yg, np.full(w - 1 - pad, yg[-1])])
        yg = np.convolve(padded, np.ones(w) / w, mode="valid")
    return ReferencePath.from_xy(grid, yg, name="sumo", params={"smooth_m": smooth_m, "spacing": spacing})


def change_stretch(s_path: float, speed: float, after_change_s: float) -> tuple[float, float]:
    """Stations a change whose path starts at ``s_path`` covers at ``speed``: the longest candidate and the settling."""
    return s_path, s_path + CHANGE_REACH_M + speed * after_change_s


def change_curvatures(reference_range: tuple[float, float], origin_offset: float) -> tuple[float, ...]:
    """The curvatures the planner judges a change at: the origin lane centre's over the stretch.

    ``reference_range``: (smallest, largest) curvature of the road's reference line there. The
    boundary lays each candidate on an arc from the origin lane's centre, so it is that line's
    curvature (the reference line is the road's left edge: a lane's centre is tighter than it in a
    right-hand curve); both ends of a range that changes (a clothoid).
    """
    k_lo, k_hi = (lane_curvature(k, origin_offset) for k in reference_range)
    return (k_lo,) if k_lo == k_hi else (k_lo, k_hi)


def lane_stretch(road_curvature, origin_offset: float) -> float:
    """Stations of the road's reference line per metre along the origin lane's centre.

    ``road_curvature``: the origin lane centre's curvature(s) over the change [1/m];
    ``origin_offset``: that centre's offset from the reference line [m] (docs/road.md).
    """
    k = [float(v) for v in np.atleast_1d(road_curvature)]
    return 1.0 + (sum(k) / len(k)) * float(origin_offset) if k else 1.0


def stretched(path: ReferencePath, factor: float) -> ReferencePath:
    """``path`` stretched along x by ``factor`` about x = 0 (exact derivatives; itself when factor is 1)."""
    if factor == 1.0:
        return path
    slope = np.tan(np.asarray(path.heading, dtype=float))
    d2 = np.asarray(path.curvature, dtype=float) * (1.0 + slope * slope) ** 1.5
    return ReferencePath.from_function(np.asarray(path.x) * factor, np.asarray(path.y), slope / factor, d2 / factor ** 2,
                                       name=path.name, params={**path.params, "station_stretch": factor})
