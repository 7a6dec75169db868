"""Traffic demand: vehicle types, background flows per lane, ego and scripted vehicles.

Background traffic is one SUMO flow per lane with a car / truck type distribution,
Poisson arrivals (``period="exp(rate)"``, so seeds change the headways, not only the type
draws) and ``departSpeed="avg"``: with the SUMO default ``departSpeed=0`` the insertion
caps near 1144 veh/h/lane whatever flow is asked (docs/sumo_notes.md#demand). SUMO's own trucks
are vClass ``trailer`` (16.5 m semitrailer combinations).

The ego and the scripted vehicles are not in the route file: the loop adds them with
TraCI after the warm-up (:func:`ego_vtype_xml` describes the ego type). The ego type has
``speedFactor=1`` and a ``maxSpeed`` above any planned speed, because SUMO clamps the speed
it reports for a TraCI-moved vehicle to ``min(maxSpeed, laneSpeed * speedFactor)``
(docs/sumo_notes.md#ego-vehicle-type). When SUMO drives it (no manoeuvre), its car
following plans with the policy's service deceleration (``policy.service_decel_mps2``,
3 m/s^2 by default, the vType's ``decel``) and brakes harder only when that is not enough,
up to the truck's friction-limited capacity on the scenario's road
(:func:`truck_brake_capacity`, the vType's ``emergencyDecel``); it has no driver
imperfection (an automated truck).
"""
from __future__ import annotations

from pathlib import Path

from stplan.io import atomic_write_text
from stplan.units import kmh_to_mps

from .network import EDGE_ID, Network
from .scenario import Scenario
from .scenario_tables import SCRIPTED_DECEL_MPS2, SCRIPTED_LENGTH_M, SCRIPTED_TRUCK_MAX_KMH, EgoGeometry
from .truckspec import BRAKE_CAP_MPS2, brake_capacity

__all__ = ["ROUTE_ID", "EGO_ID", "BG_TRUCK_TYPE", "EGO_TYPE", "EgoGeometry", "write_routes", "scripted_type_id", "truck_brake_capacity",
           "BRAKE_CAP_MPS2"]

ROUTE_ID = "r_hw"
EGO_ID = "ego"
BG_TRUCK_TYPE = "bg_truck"  # the background flow's truck type (sumo_bridge.fleet draws the automated ones among them)
EGO_TYPE = "ego_semi"


def truck_brake_capacity(sc: Scenario) -> float:
    """The hardest the ego can brake on the scenario's road [m/s^2]: the vType's ``emergencyDecel``.

    What the roll model's brakes give there with ABS (``stplan.vehicle.braking.max_decel(mu,
    payload_kg, payload_cg_m)``, docs/roll_model.md#braking-figures), at most the paper's
    8 m/s^2 (eq 6; the policy's ``emergency_decel`` caps its commands at the same value). Every
    user of the ego's braking capacity in the bridge (SUMO's car following of the truck,
    the stopping-margin metric, the insertion check, the policy's capacity) asks this one
    function, and a fleet truck its :attr:`sumo_bridge.truckspec.TruckSpec.brake_capacity`: both
    are :func:`sumo_bridge.truckspec.brake_capacity`.
    """
    e = sc.ego
    return brake_capacity(e.mu, e.payload_kg, e.payload_cg_m or None)


def scripted_type_id(kind: str) -> str:
    return f"scripted_{kind}"


def _sublane_attrs(sc: Scenario, *, ego: bool) -> str:
    if sc.simulation.lateral_mode != "sublane":
        return ""
    if ego and sc.planner.name != "sumo":
        # the bridge moves the ego laterally itself (changeSublane each step): no lag
        return ' latAlignment="arbitrary" maxSpeedLat="10" lcAccelLat="100" lcSublane="0"'
    return ' latAlignment="center"'


def ego_vtype_xml(sc: Scenario, geom: EgoGeometry) -> str:
    """``<vType>`` of the ego tractor-semitrailer."""
    sumo_driven = sc.planner.name == "sumo"
    # a SUMO-driven ego gets its cruise speed as maxSpeed; a bridge-driven one a cap above
    # any commanded speed (SUMO would otherwise clip the speed it reports, docs/sumo_notes.md#ego-vehicle-type)
    max_speed = sc.ego.speed_mps if sumo_driven else max(40.0, sc.ego.speed_mps + 5.0)
    # decel: what SUMO's car following plans with (the service braking, or less on a road whose friction
    # does not give it); emergencyDecel: the most it may brake when that is not enough
    # (docs/sumo_notes.md#ego-braking); apparentDecel: what the followers assume of the truck, the
    # service braking as before (their gaps do not change)
    cap = truck_brake_capacity(sc)
    decel = min(sc.policy.service_decel_mps2, cap)
    # the stplan bridge's policy takes the brakes itself (the roll model brakes) wherever more than
    # service braking is needed (stplan.traffic.machine._guard), so SUMO's car following of that truck
    # stays within service braking: beyond it, Krauss would brake for its own 1 s headway, not for a
    # conflict (57 such brakes at 3.1-4.2 m/s^2 in the 70 stplan runs of the density sweep, all where the
    # policy's need was below service braking). The sumo planner has no policy: SUMO brakes up to the capacity.
    emergency = cap if sumo_driven else decel
    return (
        f'    <vType id="{EGO_TYPE}" vClass="trailer" length="{geom.length:.3f}" width="{geom.width:.3f}" '
        f'minGap="2.5" maxSpeed="{max_speed:.4f}" speedFactor="1" speedDev="0" sigma="0" '
        f'accel="1.1" decel="{decel:.6f}" emergencyDecel="{emergency:.6f}" '
        f'apparentDecel="{decel:.3f}" tau="1.0" '
        'guiShape="truck/semitrailer" color="1,0.4,0"'
        f'{_sublane_attrs(sc, ego=True)}/>\n'
    )


def write_routes(path: Path, sc: Scenario, net: Network, geom: EgoGeometry | None, *, background: bool = True,
                 ego: bool = True) -> Path:
    """Write the route file (types, route, background flows) for ``sc``.

    Parameters
    ----------
    path
        Target ``.rou.xml``.
    sc
        Scenario.
    net
        The built network (its lane count).
    geom
        Ego footprint (only with ``ego``).
    background
        The background demand: car / truck types, the scripted vehicles' types, the route
        and the flows. A run that loads a saved warm-up state gets these from the state
        (:mod:`sumo_bridge.traffic_state`) and writes ``background=False``.
    ego
        The truck's vehicle type (the warm-up that makes a saved state has none: the truck
        is inserted after it).

    Returns
    -------
    Path
        ``path``.
    """
    atomic_write_text(path, routes_xml(sc, net, geom, background=background, ego=ego))
    return Path(path)


def routes_xml(sc: Scenario, net: Network, geom: EgoGeometry | None, *, background: bool = True, ego: bool = True) -> str:
    """The text of the route file of :func:`write_routes`."""
    lines = ["<routes>\n"]
    if background:
        lines += _background_lines(sc, net)
    if ego:
        lines.append(ego_vtype_xml(sc, geom))
    lines.append("</routes>\n")
    return "".join(lines)


def _background_lines(sc: Scenario, net: Network) -> list[str]:
    t = sc.traffic
    sub = _sublane_attrs(sc, ego=False)
    overtake = ' lcOvertakeRight="1"' if t.overtake_right else ""
    truck_vmax = t.truck_max_speed_kmh / 3.6
    lines = []
    lines.append(
        f'    <vType id="bg_car" vClass="passenger" length="4.5" width="1.8" maxSpeed="55.56" '
        f'speedFactor="{t.car_speed_factor}" speedDev="{t.car_speed_dev}" sigma="{t.sigma}" '
        f'probability="{1.0 - t.truck_share:.6f}"{overtake}{sub}/>\n'
    )
    lines.append(
        f'    <vType id="{BG_TRUCK_TYPE}" vClass="trailer" length="16.5" width="2.55" maxSpeed="{truck_vmax:.4f}" '
        f'accel="1.0" decel="4.0" tau="1.2" speedDev="0.05" sigma="{t.sigma}" guiShape="truck/semitrailer" '
        f'probability="{t.truck_share:.6f}"{sub}/>\n'
    )
    lines.append(f'    <vTypeDistribution id="bg_mix" vTypes="bg_car {BG_TRUCK_TYPE}"/>\n')
    # scripted vehicles: no driver noise, exact speed, their own lane (lane changes are
    # switched off by the loop once they are on the road)
    car, truck = (f'length="{SCRIPTED_LENGTH_M[k]:g}" decel="{SCRIPTED_DECEL_MPS2[k]:g}"' for k in ("car", "truck"))
    lines.append(f'    <vType id="{scripted_type_id("car")}" vClass="passenger" {car} width="1.8" '
                 f'maxSpeed="55.56" speedFactor="1" speedDev="0" sigma="0" color="0,0.6,1"{sub}/>\n')
    lines.append(f'    <vType id="{scripted_type_id("truck")}" vClass="trailer" {truck} width="2.55" '
                 f'maxSpeed="{kmh_to_mps(SCRIPTED_TRUCK_MAX_KMH):g}" speedFactor="1" speedDev="0" sigma="0" accel="1.0" '
                 f'guiShape="truck/semitrailer" color="0,0.6,1"{sub}/>\n')
    lines.append(f'    <route id="{ROUTE_ID}" edges="{EDGE_ID}"/>\n')
    if t.flow_veh_h_lane > 0:
        end = t.warmup_s + sc.simulation.duration_s + 60.0
        rate = t.flow_veh_h_lane / 3600.0
        for lane in range(net.lanes):
            lines.append(
                f'    <flow id="bg{lane}" type="bg_mix" route="{ROUTE_ID}" begin="0" end="{end:.2f}" '
                f'period="exp({rate:.8f})" departLane="{lane}" departSpeed="avg" departPos="base"/>\n'
            )
    return lines
