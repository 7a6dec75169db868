"""What a controlled truck is: the fixed inputs its controller, roll model and services are made from.

:class:`TruckSpec` is the one place the parts below the runner (the controllers of
:mod:`sumo_bridge.controller`, :class:`~sumo_bridge.drive.ModelDrive`, the observer and the
path source of :mod:`sumo_bridge.loop`) read a truck's payload, friction, set speed and lanes
from. The ego's is made from the scenario's ``[ego]`` table (:meth:`TruckSpec.of_ego`); an
automated truck of the flow gets its own (:mod:`sumo_bridge.fleetrun`, docs/fleet.md).
"""
from __future__ import annotations

from dataclasses import dataclass

__all__ = ["TruckSpec", "brake_capacity"]

BRAKE_CAP_MPS2 = 8.0  # the paper's eq 6 deceleration: no truck brakes harder, whatever the road [m/s^2]


def brake_capacity(mu: float, payload_kg: float, payload_cg_m: float | None) -> float:
    """The hardest a truck of this payload can brake on a road of friction ``mu`` [m/s^2].

    What the roll model's brakes give with ABS (``stplan.vehicle.braking.max_decel``,
    docs/roll_model.md#braking-figures), at most the paper's 8 m/s^2 (eq 6).
    """
    from stplan.vehicle.braking import max_decel

    return min(BRAKE_CAP_MPS2, float(max_decel(mu, payload_kg, payload_cg_m)))


@dataclass(frozen=True)
class TruckSpec:
    """One controlled truck's fixed inputs, SI units.

    ``target_lane`` is the lane of the change its policy is asked for first (the ego's: the
    scenario's; a fleet truck's: the next lane to its left, or to its right from the leftmost
    lane, docs/fleet.md#as-built-the-fleet-of-this-step).
    """

    vid: str  # SUMO id [-]
    payload_kg: float  # [kg]
    payload_cg_m: float | None  # payload CG height [m]; None: the default rule (stplan.vehicle.make_params)
    mu: float  # road friction [-]
    speed_mps: float  # set (cruise) speed [m/s]
    lane: int  # the lane it drives in when made [-]
    target_lane: int  # the lane of its first requested change [-]
    role: str = "ego"  # "ego" (the scenario's observed truck) or "fleet" (an automated truck of the flow)

    @classmethod
    def of_ego(cls, sc, vid: str) -> "TruckSpec":
        """The ego's spec from the scenario's ``[ego]`` table (its CG 0 = the default rule)."""
        e = sc.ego
        return cls(vid, float(e.payload_kg), e.payload_cg_m or None, float(e.mu), float(e.speed_mps), int(e.lane),
                   int(sc.target_lane))

    @property
    def brake_capacity(self) -> float:
        """Its braking capacity on the road [m/s^2] (:func:`brake_capacity`)."""
        return brake_capacity(self.mu, self.payload_kg, self.payload_cg_m)

    def truck_model(self):
        """A new roll model of this truck (:class:`stplan.vehicle.TruckModel`)."""
        from stplan.vehicle import TruckModel

        return TruckModel(payload_kg=self.payload_kg, mu=self.mu, payload_cg_m=self.payload_cg_m)
