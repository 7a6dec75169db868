"""Neighbour observation: per-lane leader and follower of the ego from a context subscription.

SUMO's ``getLeader`` / ``getNeighbors`` are relative to the lane that holds the ego's
front-bumper centre and ignore vehicles that only partly occupy a lane (docs/sumo_notes.md#neighbours),
so "current lane" and "target lane" would swap in the middle of a lane change. Instead one
context subscription returns every vehicle within the sensing radius (position, speed,
acceleration), and this module sorts them into lanes itself: a vehicle belongs to every
lane its body overlaps laterally (a straddling vehicle counts in both), so the leader and
follower of the ORIGIN and TARGET lanes stay well defined during the whole manoeuvre.

Positions are in the road frame (docs/road.md): x the station along the road, y the offset
from its reference line; on the straight road along +x that is SUMO's world position.
Gaps are bumper to bumper along the road (x): leader gap = leader rear - ego front,
follower gap = ego rear - follower front. A vehicle alongside the ego overlaps it
longitudinally and has a negative gap (it blocks the lane).
"""
from __future__ import annotations

import math

import traci.constants as tc

from stplan.traffic.observation import NONE, Neighbour, Observation
from stplan.traffic.prediction import AccelTrend, time_to_collision

from .network import Network

__all__ = ["NONE", "Neighbour", "Observation", "Observer", "sort_into_lanes"]  # types re-exported from stplan.traffic

_POS, _SPEED, _ACC, _SIGNALS, _SPEED_LAT = (tc.VAR_POSITION, tc.VAR_SPEED, tc.VAR_ACCELERATION, tc.VAR_SIGNALS,
                                            tc.VAR_SPEED_LAT)
_VARS = [_POS, _SPEED, _ACC, _SIGNALS, _SPEED_LAT]
# on a curved road the positions are taken in the road frame from the lane and the lane positions
_LANE_VARS = [tc.VAR_LANE_INDEX, tc.VAR_LANEPOSITION, tc.VAR_LANEPOSITION_LAT]
_LANE_OVERLAP = 0.05  # lateral overlap that makes a vehicle occupy a lane [m]


_BLINKER_RIGHT, _BLINKER_LEFT = 1, 2  # SUMO signal bits (VEH_SIGNAL_BLINKER_RIGHT / _LEFT)
_INTENT_REACH = 1.0  # a vehicle heading for a line this close to it counts beyond it [m]
_INTENT_SPEED_LAT = 0.2  # lateral speed towards the line that shows the intent [m/s]


def _announced(lo: float, hi: float, signals: int, v_lat: float, occ: list[int], bounds: list[tuple[float, float]]) -> list[int]:
    """The neighbouring lane a vehicle is about to enter: its blinker points there, it already
    moves towards it (lateral speed, + = left) and its body is within :data:`_INTENT_REACH` of
    the line. (SUMO's sublane drivers also signal small moves inside their lane, away from
    any line; those do not count.)"""
    if not occ:
        return []
    if (signals & _BLINKER_LEFT and v_lat > _INTENT_SPEED_LAT and occ[-1] + 1 < len(bounds)
            and bounds[occ[-1]][1] - hi < _INTENT_REACH):
        return [occ[-1] + 1]
    if signals & _BLINKER_RIGHT and v_lat < -_INTENT_SPEED_LAT and occ[0] > 0 and lo - bounds[occ[0]][0] < _INTENT_REACH:
        return [occ[0] - 1]
    return []


def sort_into_lanes(
    net: Network,
    ego_front_x: float,
    ego_length: float,
    others: list[tuple],
    lanes: tuple[int, ...] | None = None,
    bounds: list[tuple[float, float]] | None = None,
) -> tuple[tuple[Neighbour, ...], ...]:
    """Per-lane nearest leader and follower, physically and with announced lane changes.

    Parameters
    ----------
    net
        Lane geometry.
    ego_front_x, ego_length
        Ego front-bumper x and SUMO length [m].
    others
        ``(id, front_x, centre_y, length, width, speed, accel[, signals, lateral_speed[, top_speed[, accel_now]]])``
        of the other vehicles; ``signals`` is SUMO's signal bit set (blinkers), ``lateral_speed``
        [m/s] + = to the left, ``top_speed`` the vehicle's top speed [m/s] (default: none),
        ``accel_now`` SUMO's acceleration of this step where ``accel`` is a trend [m/s^2].
    lanes
        Lanes to sort into (default all); the others get no neighbours.
    bounds
        ``net.lane_bounds`` of every lane (default: asked of ``net``), for a caller that sorts every step.

    Returns
    -------
    leaders, followers, leaders_announced, followers_announced, slowest_ahead
        One :class:`Neighbour` per lane index each. A vehicle occupies every lane its body
        overlaps; in the ``announced`` pair it also counts in the lane it is about to enter
        (blinker on, body near the line): a gap it is about to take is not free to start a
        change into. ``slowest_ahead``: per lane, the lowest speed of the vehicles ahead
        within the sensing range [m/s] (inf: none), the speed a queue ahead will come down to.
    """
    n = net.lanes
    if bounds is None:
        bounds = [net.lane_bounds(i) for i in range(n)]
    inf = math.inf
    # per lane: the smallest gap and the index of its vehicle, physically and with announced changes
    lead, foll, lead_a, foll_a = ([inf] * n for _ in range(4))
    lead_k, foll_k, lead_ak, foll_ak = ([-1] * n for _ in range(4))
    slowest = [inf] * n
    wanted = [lanes is None or i in lanes for i in range(n)]
    ego_rear = ego_front_x - ego_length
    for k, o in enumerate(others):
        fx, y, half = o[1], o[2], 0.5 * o[4]
        lo, hi = y - half, y + half
        occ = [i for i, (b_lo, b_hi) in enumerate(bounds)
               if (hi if hi < b_hi else b_hi) - (lo if lo > b_lo else b_lo) > _LANE_OVERLAP]
        if fx > ego_front_x:  # ahead: a leader of the lanes it occupies
            gap, g_p, k_p, g_a, k_a = fx - o[3] - ego_front_x, lead, lead_k, lead_a, lead_ak
            for lane in occ:
                if o[5] < slowest[lane]:
                    slowest[lane] = o[5]
        else:
            gap, g_p, k_p, g_a, k_a = ego_rear - fx, foll, foll_k, foll_a, foll_ak
        _nearer(gap, k, occ, wanted, g_p, k_p)
        _nearer(gap, k, occ, wanted, g_a, k_a)
        if len(o) > 8 and o[7]:
            _nearer(gap, k, _announced(lo, hi, o[7], o[8], occ, bounds), wanted, g_a, k_a)
    pick = _picker(others)
    return (tuple(map(pick, lead, lead_k)), tuple(map(pick, foll, foll_k)), tuple(map(pick, lead_a, lead_ak)),
            tuple(map(pick, foll_a, foll_ak)), tuple(slowest))


def _nearer(gap: float, k: int, lanes, wanted: list[bool], gaps: list[float], index: list[int]) -> None:
    """Vehicle ``k`` at ``gap`` becomes the nearest of those of ``lanes`` (wanted ones) where it is nearer."""
    for lane in lanes:
        if wanted[lane] and gap < gaps[lane]:
            gaps[lane], index[lane] = gap, k


def _picker(others: list[tuple]):
    """``(gap, k) -> Neighbour`` of vehicle ``k`` (NONE for -1), one object per vehicle (its gap is the
    same in every list it is picked for)."""
    made: dict[int, Neighbour] = {}

    def pick(gap: float, k: int) -> Neighbour:
        if k < 0:
            return NONE
        nb = made.get(k)
        if nb is None:
            o = others[k]
            nb = made[k] = Neighbour(o[0], gap, o[5], o[6], o[4], o[3], o[9] if len(o) > 9 else math.inf,
                                     o[10] if len(o) > 10 else math.nan)
        return nb

    return pick


class Observer:
    """Context subscription around the ego and the per-lane sorting.

    Parameters
    ----------
    api
        ``libsumo`` or ``traci``.
    net
        Lane geometry.
    ego_id
        Id of the ego.
    radius
        Sensing radius of the subscription [m].
    lanes
        Lanes whose leader and follower are wanted (the manoeuvre's origin and target);
        default all.
    trend
        Turns the measured accelerations into the ones the neighbours are predicted with
        (:class:`~stplan.traffic.prediction.AccelTrend`); default: SUMO's value of the step.
    frame
        The road frame (:class:`sumo_bridge.roadframe.RoadFrame`). On a curved road every
        position (the truck's and its neighbours') is its station and offset along the road,
        from SUMO's lane, lane position and lateral lane position; on the straight road (or
        without a frame) SUMO's world position, which is the same thing there.

    The neighbours' ``accel`` is the estimate to predict with; SUMO's own value of the step is
    in :attr:`measured_accel` (vehicle id -> m/s^2).
    """

    def __init__(self, api, net: Network, ego_id: str, radius: float, lanes: tuple[int, ...] | None = None,
                 trend: AccelTrend | None = None, frame=None):
        self.api = api
        self.frame = None if frame is None or frame.straight else frame
        self.trend = trend
        self.measured_accel: dict[str, float] = {}
        self.lanes = lanes
        self.net = net
        self.ego_id = ego_id
        self.radius = float(radius)
        self._dims: dict[str, tuple[float, float, float]] = {}
        self._bounds = [net.lane_bounds(i) for i in range(net.lanes)]  # the lanes' (right, left) offsets [m]
        self._lanes = lanes if lanes is not None else tuple(range(net.lanes))
        self.ego_length = 0.0
        self.ego_width = 0.0

    def subscribe(self) -> None:
        """Start the context subscription (call once the ego is on the road)."""
        v = self.api.vehicle
        extra = _LANE_VARS if self.frame is not None else []
        v.subscribeContext(self.ego_id, tc.CMD_GET_VEHICLE_VARIABLE, self.radius, _VARS + extra)
        v.subscribe(self.ego_id, [tc.VAR_POSITION, tc.VAR_SPEED, tc.VAR_ACCELERATION, tc.VAR_LANE_INDEX] + extra[1:])
        self.ego_length = float(v.getLength(self.ego_id))
        self.ego_width = float(v.getWidth(self.ego_id))

    def forget(self, vid: str) -> None:
        """Ask the vehicle ``vid``'s dimensions again (its footprint was changed: a fleet truck adopted)."""
        self._dims.pop(vid, None)

    def _dim(self, vid: str) -> tuple[float, float, float]:
        """Length, width [m] and top speed [m/s] of a vehicle (its type's; asked once per vehicle)."""
        d = self._dims.get(vid)
        if d is None:
            v = self.api.vehicle
            d = (float(v.getLength(vid)), float(v.getWidth(vid)), float(v.getMaxSpeed(vid)))
            self._dims[vid] = d
        return d

    def _position(self, res) -> tuple[float, float]:
        """(x, y) of a vehicle in the frame the policy reads: the road frame (world on the straight road)."""
        return res[tc.VAR_POSITION] if self.frame is None else _road_position(self.frame, res)

    def ego_now(self) -> tuple[float, float, float] | None:
        """The ego's (x, y, speed) from its subscription, as of the last step: in the frame of
        :meth:`observe`, without asking SUMO again. None once it has left the simulation."""
        own = self.api.vehicle.getSubscriptionResults(self.ego_id)
        if not own:
            return None
        x, y = self._position(own)
        return float(x), float(y), float(own[tc.VAR_SPEED])

    def observe(self) -> Observation:
        """Observation of the current step (values after the last ``simulationStep``)."""
        v = self.api.vehicle
        ego = self.ego_id
        own = v.getSubscriptionResults(ego)
        ctx = v.getContextSubscriptionResults(ego) or {}
        ex, ey = self._position(own)
        measured = {vid: res[_ACC] for vid, res in ctx.items() if vid != ego}
        self.measured_accel = measured
        accel = self.trend.update(measured) if self.trend is not None else measured
        dims, frame = self._dims, self.frame
        others = []
        for vid, res in ctx.items():
            if vid == ego:
                continue
            d = dims.get(vid) or self._dim(vid)
            px, py = res[_POS] if frame is None else _road_position(frame, res)
            others.append((vid, px, py, d[0], d[1], res[_SPEED], accel[vid], res.get(_SIGNALS, 0),
                           res.get(_SPEED_LAT, 0.0), d[2], measured[vid]))
        leaders, followers, leaders_a, followers_a, slowest = sort_into_lanes(self.net, ex, self.ego_length, others,
                                                                              self.lanes, self._bounds)
        speed = float(own[_SPEED])
        min_gap, ttc, ttc_id, ttc_role, drac = _conflicts(ex, ey, speed, self.ego_length, self.ego_width, others)
        return Observation(float(self.api.simulation.getTime()), float(ex), float(ey), speed, float(own[_ACC]),
                           int(own[tc.VAR_LANE_INDEX]), leaders, followers, len(others), min_gap, ttc, ttc_id, ttc_role,
                           drac, leaders_a, followers_a, slowest, self._lanes)


def _road_position(frame, res) -> tuple[float, float]:
    """Station and offset of a vehicle's front-bumper centre from its subscription results."""
    return frame.of_lane(res[tc.VAR_LANE_INDEX], res[tc.VAR_LANEPOSITION], res[tc.VAR_LANEPOSITION_LAT])


def _conflicts(ex: float, ey: float, v: float, length: float, width: float, others) -> tuple[float, float, str, str, float]:
    """Smallest gap, time to collision and its vehicle and role, and the largest DRAC, over the
    vehicles whose footprint overlaps the ego's laterally (a longitudinal conflict).

    The project's one definition of TTC (``docs/traffic_policy.md``): bumper-to-bumper gap
    along the road over the closing speed, between two SUMO footprints that overlap
    laterally; DRAC is the deceleration of the rear vehicle that avoids the contact,
    closing^2 / (2 gap). Role ``follower``: the truck is the rear vehicle.
    """
    min_gap, ttc, ttc_id, ttc_role, drac = math.inf, math.inf, "", "", 0.0
    half = width / 2.0
    for o in others:
        py, ow = o[2], o[4]
        if abs(py - ey) >= half + ow / 2.0:
            continue
        vid, px, olen, ov = o[0], o[1], o[3], o[5]
        if px > ex:  # ahead: the truck closes in on it
            gap, closing, role = px - olen - ex, v - ov, "follower"
        else:
            gap, closing, role = ex - length - px, ov - v, "leader"
        min_gap = min(min_gap, gap)
        t = time_to_collision(gap, closing)
        if t < ttc:
            ttc, ttc_id, ttc_role = t, vid, role
        if closing > 0.0:
            drac = max(drac, math.inf if gap <= 0.0 else closing * closing / (2.0 * gap))
    return min_gap, ttc, ttc_id, ttc_role, drac
