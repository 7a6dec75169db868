"""The road frame of the co-simulation: SUMO positions as (station, offset) along the road.

The policy (:mod:`stplan.traffic`) and the paths live in the road frame: a station ``s``
along the net's reference line (its left edge, the node line) and a lateral offset ``d``
from it (+ = left); on the straight road along +x that is world ``(x, y)`` itself
(docs/road.md). This module converts SUMO's positions into that frame and back, every step,
so it is written for speed (plain floats, tables on uniform grids; no numpy per call).

Why not SUMO's lane positions directly: on a curved edge SUMO gives every lane the same
length, so a lane position ``p`` on lane ``i`` is the point ``p * f_i`` along that lane's
centre, with one factor ``f_i`` per lane; vehicles at the same lane position in different
lanes are up to 4-7 m apart along the road on the shipped curves (docs/sumo_notes.md#curved-roads).
Each lane therefore gets a table from its lane position to the reference station (built
once per run from the centre lines read back from the net), and back.

On the straight road every conversion is the identity and the bridge keeps reading world
positions, so straight-road runs are exactly those of before.
"""
from __future__ import annotations

import math

import numpy as np

from stplan.road import curvature_range

from .network import Network

__all__ = ["RoadFrame"]

LANE_TABLE_STEP = 1.0  # lane-position grid of the per-lane tables [m]
_NEWTON = 3  # Newton steps of a world -> road projection from a nearby hint


class _Uniform:
    """Linear interpolation on a uniform grid, with plain floats (held at the ends)."""

    __slots__ = ("x0", "dx", "v", "last")

    def __init__(self, x0: float, dx: float, values):
        self.x0, self.dx, self.v = float(x0), float(dx), [float(a) for a in values]
        self.last = len(self.v) - 1

    def __call__(self, x: float) -> float:
        u = (x - self.x0) / self.dx
        if u <= 0.0:
            return self.v[0]
        if u >= self.last:
            return self.v[self.last]
        k = int(u)
        return self.v[k] + (u - k) * (self.v[k + 1] - self.v[k])


class RoadFrame:
    """(s, d) of SUMO positions on a net's one edge, and the inverse for the ego's control.

    Parameters
    ----------
    net
        The built net with its read-back reference line and lane centre lines.
    """

    def __init__(self, net: Network):
        self.net = net
        self.straight = net.is_straight
        self.reference = net.reference
        self.offsets = tuple(float(d) for d in net.lane_centres_y)
        self._ranges: dict[tuple[int, int], tuple[float, float]] = {}
        if self.straight:
            return
        ref = net.reference
        self._x = _Uniform(ref.s0, ref.ds, ref.x)
        self._y = _Uniform(ref.s0, ref.ds, ref.y)
        self._c = _Uniform(ref.s0, ref.ds, np.cos(ref.heading))
        self._s = _Uniform(ref.s0, ref.ds, np.sin(ref.heading))
        self._k = _Uniform(ref.s0, ref.ds, ref.curvature)
        self._station, self._lane_pos = [], []
        for lane in net.centrelines:
            p, s = self._lane_table(lane)
            self._station.append(_Uniform(0.0, LANE_TABLE_STEP, s))
            # the inverse: lane position of a station (the map is strictly increasing)
            grid = np.arange(s[0], s[-1], LANE_TABLE_STEP)
            self._lane_pos.append(_Uniform(grid[0], LANE_TABLE_STEP, np.interp(grid, s, p)))

    def _lane_table(self, lane) -> tuple[np.ndarray, np.ndarray]:
        """(lane positions, reference stations) of one lane on a uniform lane-position grid."""
        factor = (lane.s_end - lane.s0) / self.net.length  # geometric length / SUMO's lane length
        p = np.arange(0.0, self.net.length + LANE_TABLE_STEP, LANE_TABLE_STEP)
        at = lane.at(lane.s0 + np.minimum(p, self.net.length) * factor)
        return p, np.asarray(self.reference.to_frenet(at.x, at.y).s, dtype=float)

    # ------------------------------------------------------------------ SUMO -> road
    def of_lane(self, lane: int, pos: float, lat: float) -> tuple[float, float]:
        """(s, d) of a point at lane position ``pos`` [m] and lateral lane position ``lat`` [m] of ``lane``."""
        if self.straight:
            return pos, self.offsets[lane] + lat
        return self._station[lane](pos), self.offsets[lane] + lat

    def lane_position(self, lane: int, s: float) -> float:
        """SUMO lane position on ``lane`` of the cross-section at station ``s`` [m]."""
        return s if self.straight else self._lane_pos[lane](s)

    # ------------------------------------------------------------------ world <-> road
    def of_world(self, x: float, y: float, hint: float) -> tuple[float, float]:
        """(s, d) of a world point near the road, by Newton steps from station ``hint`` [m]."""
        if self.straight:
            return x, y
        s = hint
        d = 0.0
        for _ in range(_NEWTON):
            c, sn = self._c(s), self._s(s)
            rx, ry = x - self._x(s), y - self._y(s)
            d = -rx * sn + ry * c
            s += (rx * c + ry * sn) / (1.0 - self._k(s) * d)
        return s, d

    def to_world(self, s: float, d: float) -> tuple[float, float, float]:
        """World (x, y) and the road heading [rad] at the Frenet point (s, d)."""
        if self.straight:
            return s, d, 0.0
        c, sn = self._c(s), self._s(s)
        return self._x(s) - d * sn, self._y(s) + d * c, math.atan2(sn, c)

    def curvature(self, s: float) -> float:
        """Road curvature at station ``s`` [1/m] (+ = the road turns left)."""
        return 0.0 if self.straight else self._k(s)

    def curvature_range(self, s0: float, s1: float) -> tuple[float, float]:
        """(smallest, largest) road curvature over stations ``[s0, s1]`` [1/m]."""
        if self.straight:
            return 0.0, 0.0
        key = (round(s0), round(s1))  # metres: the range changes slowly as the truck moves
        hit = self._ranges.get(key)
        if hit is None:
            hit = self._ranges[key] = self._range(float(key[0]), float(key[1]))
        return hit

    def _range(self, s0: float, s1: float) -> tuple[float, float]:
        return curvature_range(self.reference, s0, s1)

