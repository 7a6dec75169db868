"""The roll model driving one truck in the road frame: :class:`ModelDrive`.

While the truck drives straight with a settled model the roll model is not integrated:
straight running is an exact equilibrium of the model (zero slip, roll, articulation), and on
a curve the state at rest is steady cornering (:mod:`sumo_bridge.cornering`). A manoeuvre
path, or braking in the lane, starts the model at rest where SUMO has the truck; from then
on it integrates (:meth:`stplan.vehicle.TruckModel.advance`, 5 ms substeps) until the policy
hands the truck back to SUMO. The rows' truck columns come from here too: the model's state
while it drives, the equilibrium values while it rests.
"""
from __future__ import annotations

import math
from typing import Any

from stplan.road import lane_curvature
from stplan.traffic import TruckNow, measured_braking
from stplan.transitions import with_straight_tail
from stplan.units import rad_to_deg

from .cornering import Cornering
from .setup import RunSetup

__all__ = ["ModelDrive", "SETTLED", "SETTLED_CURVE"]

SETTLED = dict(ltr=2e-3, yaw=math.radians(0.02), steer=math.radians(0.01), y=0.01)  # model settled
# ... on a curve, against steady cornering: the curvature of a clothoid changes faster than the model's
# roll and yaw modes follow exactly (0.01-0.02 of LTR behind quasi-steady at 100 km/h on the shipped ones)
SETTLED_CURVE = dict(ltr=0.02, yaw=math.radians(0.2), steer=math.radians(0.1), y=0.02)
CORNERING_MIN_SPEED = 3.0  # slowest speed whose steady cornering the rows take on a curve [m/s]
LANE_PATH_M = (-20.0, 1500.0, 1521)  # the lane-keeping path of in-lane braking: from, to the rear axle [m], points

_AT_REST = dict.fromkeys(("ltr_tractor", "ltr_trailer", "ltr_total", "yaw_rate", "yaw_rate_trailer", "steer",
                          "articulation"), 0.0)
_ZERO_COLUMNS = ("steer", "steer_wheel_deg", "yaw_rate", "yaw_rate_trailer", "lat_acc", "lat_acc_trailer", "articulation",
                 "roll_tractor", "roll_trailer", "ltr_tractor", "ltr_trailer", "ltr_total", "ltr_rear_axle", "ltr_max_abs",
                 "cross_track")


def sumo_braking(obs) -> float:
    """The deceleration [m/s^2] SUMO was giving the truck in the last step (0 when it was not slowing)."""
    return measured_braking(obs.accel)


def model_columns(st) -> dict[str, Any]:
    """The truck's row columns from a roll-model state (world positions; the road frame's are set apart)."""
    return dict(x=st.x, y=st.y, heading=st.heading, front_x=st.front_x, front_y=st.front_y, speed=st.speed, steer=st.steer,
                steer_wheel_deg=rad_to_deg(st.steer_wheel), yaw_rate=st.yaw_rate, yaw_rate_trailer=st.yaw_rate_trailer,
                lat_acc=st.ay_tractor, lat_acc_trailer=st.ay_trailer, articulation=st.articulation,
                roll_tractor=st.roll_tractor, roll_trailer=st.roll_trailer, ltr_tractor=st.ltr_tractor,
                ltr_trailer=st.ltr_trailer, ltr_total=st.ltr_total, ltr_rear_axle=st.ltr_rear_axle,
                ltr_max_abs=st.ltr_max_abs, wheel_lift=st.wheel_lift, cross_track=st.cross_track,
                trailer_x=st.trailer_x, trailer_y=st.trailer_y)


_STRAIGHT = dict(x=0.0, y=0.0, heading=0.0, front_x=0.0, front_y=0.0, speed=0.0, **dict.fromkeys(_ZERO_COLUMNS, 0.0),
                 wheel_lift=False, trailer_x=math.nan, trailer_y=0.0, ref_y=math.nan)


def straight_columns(x: float, y: float, front_x: float, speed: float) -> dict[str, Any]:
    """The roll model's equilibrium values of straight running (it is not integrated there)."""
    row = _STRAIGHT.copy()  # the column order of every row; a copy is cheaper than building it each step
    row["x"], row["y"], row["front_x"], row["front_y"], row["speed"], row["trailer_y"] = x, y, front_x, y, speed, y
    return row


class ModelDrive:
    """One truck's roll model and whether it drives.

    Parameters
    ----------
    setup : RunSetup
    truck : stplan.vehicle.TruckModel or None
        The truck's roll model (None: made later, the ``sumo`` planner's replay).
    spec : sumo_bridge.truckspec.TruckSpec
        The truck the model drives (its SUMO id, payload and road friction).

    Attributes
    ----------
    vid : str
        SUMO id of the truck the model drives (its pose goes to that vehicle).
    truck : stplan.vehicle.TruckModel
    active : bool
        The model is integrated (a manoeuvre or braking); False: SUMO drives and the model rests.
    settled : bool
        The model has settled at the end of its manoeuvre (or had nothing to settle).
    st : TruckState or None
        The model's state after the last step while it is active.
    """

    def __init__(self, setup: RunSetup, truck, spec):
        self.setup = setup
        self.vid = spec.vid
        self.truck = truck
        self.road = None if setup.frame.straight else setup.net.reference
        # the roll model's state at rest while SUMO drives on a curve (steady cornering)
        self.cornering = None if setup.frame.straight else Cornering(spec.payload_kg, spec.mu, spec.payload_cg_m)
        self.active = False
        self.settled = True
        self.st = None
        self._front: tuple[Any, tuple[float, float]] = (None, (math.nan, math.nan))

    # ------------------------------------------------------------------ road frame
    def station(self, st) -> float:
        """Road station of the model's rear axle (world x on the straight road)."""
        return st.x if self.road is None else st.station

    def offset(self, st) -> float:
        return st.y if self.road is None else st.offset

    def front_road(self, st) -> tuple[float, float]:
        """(station, offset) of the model's front bumper on a curved road, once per model state."""
        if self._front[0] is not st:
            sd = self.setup.frame.of_world(st.front_x, st.front_y, hint=st.station + self.setup.geom.front_to_rear_axle)
            self._front = (st, sd)
        return self._front[1]

    def lane_curvature(self, s: float, d: float) -> float:
        """Curvature of the line at offset ``d`` from the reference at station ``s`` [1/m]."""
        return lane_curvature(self.setup.frame.curvature(s), d)

    def truck_now(self, obs) -> TruckNow:
        """The truck's state for the policy: the model's while it drives, else SUMO's."""
        st = self.st
        if self.active and st is not None:
            if self.road is None:
                return TruckNow(st.x, st.y, st.front_x, st.speed, settled=self.settled)
            return TruckNow(st.station, st.offset, self.front_road(st)[0], st.speed, settled=self.settled)
        return TruckNow(obs.x - self.setup.geom.front_to_rear_axle, obs.y, obs.x, obs.speed, settled=True,
                        braking=sumo_braking(obs))

    # ------------------------------------------------------------------ starting and driving
    def reset(self, s_rear: float, d_rear: float, speed: float, model=None, brake_decel: float = 0.0) -> None:
        """Start the model (``model``: a copy of it) at rest at the rear axle's (station, offset):
        straight running on the straight road, steady cornering on the lane's curvature on a curve.
        ``brake_decel`` [m/s^2]: the braking SUMO was giving the truck; the model's brakes start
        applied at it (a take-over while braking does not pay the air-brake lag again)."""
        truck = self.truck if model is None else model
        if self.road is None:
            truck.reset(s_rear, d_rear, 0.0, speed, brake_decel=brake_decel)
            return
        # steady cornering heads the tractor a little into the curve: place the rear axle so that the
        # model's front bumper is where SUMO's is (two corrections: < 1 mm), or SUMO would be commanded a
        # speed step to close the gap on the first step
        frame = self.setup.frame
        s_front = s_rear + self.setup.geom.front_to_rear_axle
        for _ in range(3):
            x, y, heading = frame.to_world(s_rear, d_rear)
            st = truck.reset(x, y, heading, speed, curvature=self.lane_curvature(s_rear, d_rear), brake_decel=brake_decel)
            s_rear += s_front - self.front_road(st)[0]

    def begin(self, man, obs, braking: bool = False) -> float:
        """Hand a new manoeuvre path to the model (started at rest if it was not running).

        ``braking``: the manoeuvre starts under a brake demand (an evasion): a model that was not
        running starts with its brakes applied at SUMO's braking. A lane change at the planned
        speed starts with them released (SUMO's braking in the step of the start, e.g. of the
        insertion, is not the policy's).

        Returns the mean |curvature| of a lane change's world curve on a curved road (road and
        manoeuvre together, docs/road.md), NaN otherwise.
        """
        if not self.active:
            self.reset(obs.x - self.setup.geom.front_to_rear_axle, obs.y, max(man.speed, 1.0),
                       brake_decel=sumo_braking(obs) if braking else 0.0)
        curvature = math.nan
        self.truck.set_path(with_straight_tail(man.path), road=self.road)  # road: stations and offsets
        if self.road is not None and man.kind == "lane_change":
            from stplan.frenet import FrenetPath

            curvature = float(FrenetPath(self.road, man.path).mean_abs_curvature)
        self.active = True
        self.settled = False
        self.st = self.truck.state()
        return curvature

    def begin_braking(self, obs) -> None:
        """The policy takes the brakes: the model starts at rest where SUMO has the truck and keeps
        its lane (the lane's line through the rear axle) while it brakes."""
        import numpy as np

        from stplan.path import ReferencePath

        s_rear = obs.x - self.setup.geom.front_to_rear_axle
        self.reset(s_rear, obs.y, max(obs.speed, 1.0), brake_decel=sumo_braking(obs))
        x = s_rear + np.linspace(*LANE_PATH_M)
        zero = np.zeros_like(x)
        lane = ReferencePath.from_function(x, np.full_like(x, obs.y), zero, zero, name="lane")
        self.truck.set_path(lane, road=self.road)
        self.active = True
        self.settled = True  # straight running (steady cornering) in its lane: nothing to settle
        self.st = self.truck.state()

    def advance(self, dt: float, speed: float, decel: float, brake: bool = False):
        """One step of the model: at the commanded ``speed``, or (``brake``, or a demand ``decel`` > 0)
        under the brake demand ``decel``: the air brakes' lag, the tyres' friction and ABS are the
        physics' to achieve."""
        if brake or decel > 0.0:
            self.st = self.truck.advance(dt, decel=decel)
        else:
            self.st = self.truck.advance(dt, max(speed, 1.0))
        return self.st

    def release(self) -> None:
        """SUMO drives the truck again; the model rests."""
        self.active = False
        self.st = None

    def check_settled(self, man) -> bool:
        """Whether the model has just settled on its manoeuvre's goal lane (past its end, at rest there)."""
        st = self.st
        if self.settled or man is None or self.station(st) < man.x_end or not self._at_rest(st, man.y_goal):
            return False
        self.settled = True
        return True

    def _at_rest(self, st, y_goal: float) -> bool:
        """The model is at rest on the goal lane: straight running, or steady cornering on a curve."""
        s = SETTLED if self.road is None else SETTLED_CURVE
        ref = _AT_REST if self.road is None else self.cornering.at(self.lane_curvature(st.station, st.offset), st.speed)
        return (max(abs(st.ltr_tractor - ref["ltr_tractor"]), abs(st.ltr_trailer - ref["ltr_trailer"]),
                    abs(st.ltr_total - ref["ltr_total"])) < s["ltr"]
                and abs(st.yaw_rate - ref["yaw_rate"]) < s["yaw"] and abs(st.yaw_rate_trailer - ref["yaw_rate_trailer"]) < s["yaw"]
                and abs(st.steer - ref["steer"]) < s["steer"] and abs(self.offset(st) - y_goal) < s["y"]
                and abs(st.articulation - ref["articulation"]) < s["steer"])

    # ------------------------------------------------------------------ rows
    def columns(self, path, sumo_now: tuple[float, float, float]) -> dict[str, Any]:
        """The truck's columns of a row: the model's state while it drives, else its state at rest.

        ``path``: the manoeuvre path being driven (its y at the rear axle is ``ref_y``; None: NaN).
        ``sumo_now``: SUMO's (front x, y, speed) of the truck after the step, for the state at rest.
        Positions are in the road frame (station, offset; world x, y on the straight road) with
        the world position beside them; on a curve "at rest" is steady cornering.
        """
        frame = self.setup.frame
        st = self.st
        if self.active and st is not None:
            row = model_columns(st)
            s_r = self.station(st)
            row["ref_y"] = float(path.y_at(s_r)) if path is not None else math.nan
            if self.road is not None:
                s_f, d_f = self.front_road(st)
                s_t, d_t = frame.of_world(st.trailer_x, st.trailer_y, hint=st.station - 10.0)
                row.update(x=st.station, y=st.offset, front_x=s_f, front_y=d_f, trailer_x=s_t, trailer_y=d_t,
                           heading=st.heading - frame.to_world(st.station, st.offset)[2])
            row.update(world_x=st.x, world_y=st.y, road_curvature=frame.curvature(s_r))
            return row
        ex, ey, v = sumo_now
        xr = ex - self.setup.geom.front_to_rear_axle
        row = straight_columns(xr, ey, ex, v)
        wx, wy, _ = frame.to_world(xr, ey)
        row.update(world_x=wx, world_y=wy, road_curvature=frame.curvature(xr))
        if self.road is not None:
            # the steady-cornering table has no values below 2 m/s (a truck braking to a stop on a curve): the
            # values at CORNERING_MIN_SPEED, whose load transfer is < 0.01 at the shipped curves, stand for them
            at = self.cornering.at(self.lane_curvature(xr, ey), max(v, CORNERING_MIN_SPEED))
            row.update({k: val for k, val in at.items() if k in row})
        return row
