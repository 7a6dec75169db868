"""Ego control: putting the roll model's pose back into SUMO, in two lateral modes.

``sublane`` (default; SUMO started with ``--lateral-resolution``): SUMO moves the ego
itself, so the lane-change model gives it a shadow lane, target-lane followers brake for
the straddling truck and side contact is detected (docs/sumo_notes.md#hybrid-sublane-control, the "hybrid"
control). Each step, before ``simulationStep``, with the pose the roll model reaches at
t + dt:

* longitudinal: speed mode 32 (all checks off) and ``setSpeed((x_ref - x) / dt)``,
* lateral: ``changeSublane(y_ref - y)`` with lane-change mode 0, a large ``maxSpeedLat``
  and ``lcAccelLat`` and ``latAlignment="arbitrary"`` (set in the vType and again here).

Measured during development (docs/sumo_notes.md#hybrid-sublane-control): 0.000 m longitudinal and <= 0.010 m lateral tracking error. SUMO
computes the ego's heading from its lateral speed; the roll model's yaw cannot be forced.

``fast``: ``moveToXY(keepRoute=2)`` of the front bumper without sublanes, ~11x cheaper,
but other vehicles see the truck only in the lane of its front-bumper centre (the
straddle is invisible until the centre crosses the line).

When the truck is not manoeuvring SUMO drives it (``cruise``): ``setSpeed(v)`` with speed
mode 31, so SUMO's safe-speed, acceleration and deceleration checks stay on and its car
following keeps the truck safe behind any leader, braking with the truck's service
deceleration (the vType's ``decel``).
"""
from __future__ import annotations

import math

__all__ = ["EgoControl", "navigation_angle_deg"]

SPEED_MODE_DEFAULT = 31  # all checks on (safe speed, max accel/decel, right of way, red light)
SPEED_MODE_OFF = 32  # all checks off; bit 5 = disregard right of way inside junctions


def navigation_angle_deg(heading_rad: float) -> float:
    """SUMO angle (0 = north, clockwise, degrees) of a mathematical heading (0 = +x, ccw)."""
    return (90.0 - math.degrees(heading_rad)) % 360.0


class EgoControl:
    """Commands to the ego vehicle.

    Parameters
    ----------
    api
        ``libsumo`` or ``traci``.
    ego_id
        Vehicle id.
    lateral_mode
        ``"sublane"`` or ``"fast"``.
    step
        SUMO step length [s].
    sumo_driven
        The ``sumo`` planner: SUMO's own lane-change model drives the truck; only the
        cruise speed is set.
    """

    def __init__(self, api, ego_id: str, lateral_mode: str, step: float, sumo_driven: bool = False, frame=None):
        self.api = api
        self.frame = None if frame is None or frame.straight else frame
        self.ego = ego_id
        self.mode = lateral_mode
        self.step = float(step)
        self.sumo_driven = sumo_driven
        self._speed_mode: int | None = None

    def setup(self) -> None:
        """One-off settings once the ego is on the road."""
        v = self.api.vehicle
        if self.sumo_driven:
            return
        v.setLaneChangeMode(self.ego, 0)  # no autonomous lane changes; TraCI requests still execute
        if self.mode == "sublane":
            v.setMaxSpeedLat(self.ego, 10.0)
            v.setParameter(self.ego, "laneChangeModel.lcAccelLat", "100")
            v.setLateralAlignment(self.ego, "arbitrary")
        self._set_speed_mode(SPEED_MODE_DEFAULT)

    def _set_speed_mode(self, mode: int) -> None:
        if mode != self._speed_mode:
            self.api.vehicle.setSpeedMode(self.ego, mode)
            self._speed_mode = mode

    def cruise(self, speed: float) -> None:
        """SUMO drives: desired ``speed`` [m/s], limited by SUMO's car following."""
        if self.sumo_driven:
            return
        self._set_speed_mode(SPEED_MODE_DEFAULT)
        self.api.vehicle.setSpeed(self.ego, float(speed))

    def hold(self, speed: float) -> None:
        """Keep ``speed`` [m/s] exactly for the next step, SUMO's checks off (the paper's
        constant-speed approach; the policy bounds it by eq 6's safety distance)."""
        self._set_speed_mode(SPEED_MODE_OFF)
        self.api.vehicle.setSpeed(self.ego, float(speed))

    def put_pose(self, x_now: float, y_now: float, x_front: float, y_front: float, heading: float,
                 lane: int = 0, world: tuple[float, float] | None = None) -> None:
        """Bring SUMO's ego front bumper to ``(x_front, y_front)`` [m] at the end of the next step.

        ``x_now, y_now`` are SUMO's current front-bumper position, ``heading`` the tractor's
        heading [rad] (used by ``fast`` mode only; sublane SUMO derives its own angle). On a
        curved road the positions are road-frame (station, offset), ``lane`` is the ego's
        current lane and ``world`` the target's world position: sublane mode commands the
        speed in the lane's own positions (SUMO scales each lane's positions to one length,
        docs/sumo_notes.md#curved-roads) and the lateral move along the lane normal; fast mode
        moves to the world position.
        """
        if self.frame is not None:
            wx, wy = world
            x_now, x_front = self.frame.lane_position(lane, x_now), self.frame.lane_position(lane, x_front)
            if self.mode == "fast":
                y_front = wy
                self._pose(x_now, y_now, x_front, y_front, heading, wx)
                return
        self._pose(x_now, y_now, x_front, y_front, heading, x_front)

    def _pose(self, x_now: float, y_now: float, x_front: float, y_front: float, heading: float, x_world: float) -> None:
        if not (math.isfinite(x_front) and math.isfinite(y_front) and math.isfinite(heading)):
            # never send invalid coordinates: moveToXY with them can crash SUMO (docs/sumo_notes.md#movetoxy)
            from stplan.errors import SimulationError

            raise SimulationError(f"non-finite truck pose ({x_front}, {y_front}, {heading}); not sent to SUMO")
        v = self.api.vehicle
        self._set_speed_mode(SPEED_MODE_OFF)
        if self.mode == "sublane":
            v.setSpeed(self.ego, max(0.0, (x_front - x_now) / self.step))
            v.changeSublane(self.ego, float(y_front - y_now))
        else:
            v.setSpeed(self.ego, max(0.0, (x_front - x_now) / self.step))
            v.moveToXY(self.ego, "", -1, float(x_world), float(y_front), navigation_angle_deg(heading), 2)
