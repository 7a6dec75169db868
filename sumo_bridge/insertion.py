"""Putting the truck and the scenario's scripted vehicles on the road, and their scripts.

:func:`insert_vehicles` inserts them exactly where and as fast as the scenario says
(``moveTo`` forces the insertion; docs/sumo_notes.md#step-ordering), after clearing the
background traffic where they go, and checks one step later that the road looks as the
scenario says. A scenario SUMO cannot realise is an *invalid scenario* (a result of the run,
with its reason), not a failure of the software. :class:`ScriptQueue` carries out the scripted
vehicles' speed and lane changes at their times.
"""
from __future__ import annotations

from dataclasses import dataclass

from .demand import EGO_TYPE, ROUTE_ID, scripted_type_id
from .record import CollisionWatch, RunRecord
from .setup import RunSetup

__all__ = ["insert_vehicles", "insertion_gap_needed", "road_position", "ScriptQueue"]

POSITION_TOL = 1.0  # inserted vehicles within this of where the scenario puts them [m]
SPEED_TOL = 1.0  # ... and of their speed [m/s]
INSERT_MIN_GAP_M = 2.5  # the gap left at the stop behind the leader: the truck's minGap [m]


def insertion_gap_needed(speed: float, decel: float, leader_speed: float, leader_decel: float) -> float:
    """Bumper gap a vehicle inserted at ``speed`` needs behind a leader to stop at ``decel`` [m].

    Braking at ``decel`` from the moment of its insertion (an automated truck: no reaction
    time) behind a leader that brakes to a stop at ``leader_decel``, and the minGap left at
    the stop: ``v^2 / (2 b) - v_l^2 / (2 b_l) + 2.5 m`` (at least the 2.5 m). The truck at
    100 km/h and 3 m/s^2 needs 131 m behind a stopped car, 124 m behind a queue at 8 m/s.
    """
    need = speed * speed / (2.0 * decel) - leader_speed * leader_speed / (2.0 * leader_decel)
    return max(need, 0.0) + INSERT_MIN_GAP_M


def road_position(api, setup: RunSetup, vid: str) -> tuple[float, float]:
    """Station and offset of a vehicle's front-bumper centre (world x, y on the straight road)."""
    v = api.vehicle
    if setup.frame.straight:
        return v.getPosition(vid)
    return setup.frame.of_lane(v.getLaneIndex(vid), v.getLanePosition(vid), v.getLateralLanePosition(vid))


def _clear_zone(api, setup: RunSetup, lane: int, front: float, length: float, speed: float,
                decel: float) -> list[str]:
    """Remove background vehicles where a scripted vehicle or the ego is inserted.

    Around the inserted vehicle (a safe following distance behind it, a little ahead), and
    further ahead every vehicle it could not stop behind at ``decel`` when inserted at
    ``speed`` (:func:`insertion_gap_needed` with that vehicle's speed and deceleration).
    """
    lo_y, hi_y = setup.net.lane_bounds(lane)
    removed = []
    for vid in api.vehicle.getIDList():
        if not vid.startswith("bg"):
            continue
        x, y = road_position(api, setup, vid)
        vlen = api.vehicle.getLength(vid)
        w = api.vehicle.getWidth(vid)
        if y + w / 2 <= lo_y or y - w / 2 >= hi_y:
            continue
        # keep a margin of a safe following distance behind and a little ahead
        near = x > front - length - 60.0 and x - vlen < front + 40.0
        ahead = x - vlen >= front and x - vlen - front < insertion_gap_needed(
            speed, decel, api.vehicle.getSpeed(vid), api.vehicle.getDecel(vid))
        if near or ahead:
            api.vehicle.remove(vid)
            removed.append(vid)
    return removed


def _too_close(setup: RunSetup) -> str:
    """Why the truck cannot be inserted where the scenario puts it ("" if it can): a scripted
    vehicle ahead in its lane that it cannot stop behind at service braking (not a hazard).

    The placement is judged at the service braking, whatever the road gives: a truck on ice
    that cannot brake at it is an emergency of the run, not a mistake of the scenario.
    """
    sc = setup.sc
    v, b = sc.ego.speed_mps, sc.policy.service_decel_mps2
    for veh in sc.vehicles:
        gap = veh.offset_m - veh.length
        if veh.lane != sc.ego.lane or veh.offset_m <= 0.0 or veh.hazard:
            continue
        need = insertion_gap_needed(v, b, veh.speed_mps, veh.decel)
        if gap < need:
            return (f"the truck at {v:.1f} m/s cannot stop at {b:.1f} m/s^2 behind {veh.id} {gap:.0f} m ahead "
                    f"(needs {need:.0f} m; mark it hazard = true to test an emergency)")
    return ""


def _add(api, setup: RunSetup, vid: str, typ: str, lane: int, front: float, speed: float) -> str:
    """Insert a vehicle exactly there, now; why SUMO refused it ("" if it did not)."""
    try:
        api.vehicle.add(vid, ROUTE_ID, typeID=typ, depart="now", departLane=str(lane), departPos=f"{front:.3f}",
                        departSpeed=f"{speed:.4f}")
        api.vehicle.moveTo(vid, f"{setup.net.edge_id}_{lane}", float(front))
        api.vehicle.setSpeed(vid, float(speed))
    except Exception as exc:  # noqa: BLE001 - libsumo.TraCIException: SUMO's own one-line reason
        return f"SUMO refused {vid}: {' '.join(str(exc).split())}"
    return ""


def _own_type(api, v) -> str:
    """The SUMO type of a scripted vehicle: its class's, or a copy with its own length and braking."""
    typ = scripted_type_id(v.type)
    if not (v.length_m or v.decel_mps2):
        return typ
    own = f"{typ}_{v.id}"
    api.vehicletype.copy(typ, own)
    if v.length_m:
        api.vehicletype.setLength(own, float(v.length_m))
    if v.decel_mps2:
        api.vehicletype.setDecel(own, float(v.decel_mps2))
        api.vehicletype.setEmergencyDecel(own, max(float(v.decel_mps2), api.vehicletype.getEmergencyDecel(own)))
    return own


def insert_vehicles(api, setup: RunSetup, rec: RunRecord, collisions: CollisionWatch, truck_id: str) -> bool:
    """Insert the truck (SUMO id ``truck_id``, where ``sc.ego`` puts it) and the scripted vehicles;
    False (and ``rec.invalid`` set) if the scenario cannot be realised. Sets ``rec.t_depart``;
    positions are stations along the road, so that vehicles the scenario puts side by side are
    side by side on a curve too."""
    sc = setup.sc
    t = api.simulation.getTime()
    close = _too_close(setup)
    if close:
        rec.set_invalid(close, t)
        return False
    removed = _clear_zone(api, setup, sc.ego.lane, sc.ego.depart_pos_m, setup.geom.length, sc.ego.speed_mps,
                          sc.policy.service_decel_mps2)
    refused = [_add(api, setup, truck_id, EGO_TYPE, sc.ego.lane, setup.frame.lane_position(sc.ego.lane, sc.ego.depart_pos_m),
                    sc.ego.speed_mps)]
    for v in sc.vehicles:
        front = sc.ego.depart_pos_m + v.offset_m
        removed += _clear_zone(api, setup, v.lane, front, v.length, v.speed_mps, v.decel)
        refused.append(_add(api, setup, v.id, _own_type(api, v), v.lane, setup.frame.lane_position(v.lane, front),
                            v.speed_mps))
    if removed:
        rec.event("insertion_zone_cleared", t, removed=removed)
    api.simulationStep()
    wanted = {truck_id, *(v.id for v in sc.vehicles)}
    overlap = [f"{c.collider} and {c.victim}" for c in api.simulation.getCollisions() if {c.collider, c.victim} & wanted]
    collisions.poll(api, rec, count_only=True)  # contacts made by the insertion itself are the scenario's
    refused = [r for r in refused if r]
    rec.t_depart = api.simulation.getTime()
    invalid = (refused[0] if refused else f"{overlap[0]} overlap at the insertion" if overlap
               else _check_insertion(api, setup, truck_id))
    if invalid:
        rec.set_invalid(invalid, rec.t_depart)
        return False
    for v in sc.vehicles:  # the scripted vehicles take up their roles
        api.vehicle.setLaneChangeMode(v.id, 0)
        api.vehicle.setSpeed(v.id, v.speed_mps)
    x, y = road_position(api, setup, truck_id)
    rec.x_depart = x
    rec.event("ego_inserted", rec.t_depart, x=x, y=y, lane=sc.ego.lane, speed=api.vehicle.getSpeed(truck_id),
              sumo_length=setup.geom.length, sumo_width=setup.geom.width)
    return True


def _check_insertion(api, setup: RunSetup, truck_id: str) -> str:
    """Why the road does not look as the scenario says after the insertion of the truck ``truck_id``
    and the scripted vehicles ("" if it does)."""
    sc = setup.sc
    step = sc.simulation.step_s
    wanted = [(truck_id, sc.ego.lane, sc.ego.depart_pos_m, sc.ego.speed_mps)]
    wanted += [(v.id, v.lane, sc.ego.depart_pos_m + v.offset_m, v.speed_mps) for v in sc.vehicles]
    present = set(api.vehicle.getIDList())
    for vid, lane, front, speed in wanted:
        if vid not in present:
            return f"SUMO did not insert {vid}"
        got_lane, pos, v = api.vehicle.getLaneIndex(vid), api.vehicle.getLanePosition(vid), api.vehicle.getSpeed(vid)
        expect = setup.frame.lane_position(lane, front) + speed * step  # one step has passed
        if got_lane != lane or abs(pos - expect) > POSITION_TOL + abs(v - speed) * step:
            return f"{vid} is on lane {got_lane} at {pos:.1f} m, the scenario puts it on lane {lane} at {expect:.1f} m"
        if abs(v - speed) > SPEED_TOL:
            return f"{vid} drives {v:.1f} m/s, the scenario says {speed:.1f} m/s (it cannot keep that speed there)"
    return ""


@dataclass
class ScriptQueue:
    """The scripted vehicles' speed and lane changes, in time order: ``(after departure [s], id, what, value)``."""

    pending: list[tuple[float, str, str, float]]

    @classmethod
    def of(cls, setup: RunSetup) -> "ScriptQueue":
        vs = setup.sc.vehicles
        return cls(sorted([(v.change_at_s, v.id, "speed", v.change_to_kmh / 3.6) for v in vs if v.change_at_s >= 0]
                          + [(v.lane_change_at_s, v.id, "lane", v.lane_change_to) for v in vs if v.lane_change_at_s >= 0]))

    def apply(self, api, rec: RunRecord, t: float) -> None:
        """Carry out what is due at SUMO time ``t`` (a vehicle that has left is skipped)."""
        while self.pending and t - rec.t_depart >= self.pending[0][0]:
            _, vid, what, value = self.pending.pop(0)
            if vid not in api.vehicle.getIDList():
                continue
            if what == "speed":
                api.vehicle.setSpeed(vid, value)
                rec.event("scripted_speed_change", t, vehicle=vid, speed=value)
            else:  # a TraCI lane-change request executes with the lane-change mode 0 the vehicle has
                api.vehicle.changeLane(vid, int(value), 30.0)
                rec.event("scripted_lane_change", t, vehicle=vid, lane=int(value))
