"""The tables of a scenario file: one frozen dataclass per TOML table, each field with its schema.

Every field is made by :func:`schema_field` (default, range, choices, doc string with its
unit); the loader and the overrides (:mod:`sumo_bridge.scenario`), the TOML writer and the
reference (:mod:`sumo_bridge.schema`, ``docs/scenario.md``) all read these declarations, so
they cannot drift apart. The whole file, :class:`sumo_bridge.scenario.Scenario`, is made of
them; its validation lives in :mod:`sumo_bridge.scenario`. The SUMO sizes of the vehicles
(:data:`SCRIPTED_LENGTH_M`, :class:`EgoGeometry`) are here too: the checks of a scenario and
the route writer (:mod:`sumo_bridge.demand`) both need them.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from stplan.limits import MU, OTHER_SPEED, PAYLOAD, PAYLOAD_CG, TRUCK_SPEED
from stplan.road import SEGMENT_KINDS, Alignment, Segment
from stplan.units import kmh_to_mps, t_to_kg

from stplan.alignments import ALIGNMENTS, CUSTOM, STRAIGHT, road_alignment, total_turn

__all__ = [
    "PLANNERS",
    "LATERAL_MODES",
    "schema_field",
    "RoadSegment",
    "RoadConfig",
    "TrafficConfig",
    "EgoConfig",
    "SCRIPTED_LENGTH_M",
    "SCRIPTED_DECEL_MPS2",
    "SCRIPTED_TRUCK_MAX_KMH",
    "EgoGeometry",
    "ScriptedVehicle",
    "PlannerConfig",
    "PolicySection",
    "SimulationConfig",
    "OutputConfig",
]

#: Planners the loop knows. ``stplan`` = path cluster + stability boundary (surrogate when
#: a trained surrogate is available, else the physics boundary) + cost;
#: ``stplan-unconstrained`` = the same without the roll-stability boundary (ablation);
#: ``sigmoid`` / ``quintic`` = baseline paths tracked by the same driver and roll model;
#: ``sumo`` = SUMO's own lane-change model moves the truck, its motion is replayed through
#: the roll model afterwards.
PLANNERS = ("stplan", "stplan-unconstrained", "sigmoid", "quintic", "sumo")
LATERAL_MODES = ("sublane", "fast")


def schema_field(default, lo=None, hi=None, *, doc="", choices=None, kind=None, lo_open=False, unset=None):
    """A schema field: default, inclusive range [lo, hi] (``lo_open``: lo excluded), choices.

    ``unset``: a value outside the range that means "not given" (``ego.payload_cg_m = 0``: the
    default rule); it is accepted besides the range and the reference shows it.
    """
    return field(default=default, metadata={"lo": lo, "hi": hi, "doc": doc, "choices": choices, "kind": kind, "lo_open": lo_open,
                                            "unset": unset})


_f = schema_field  # the short name keeps the one-line declarations of the tables below readable


@dataclass(frozen=True)
class RoadSegment:
    """One element of a custom road alignment (`road.alignment = "custom"`), in order of travel.

    A `straight` has no curvature; an `arc` has the constant curvature 1 / `radius_m` to the
    `direction` side; a `clothoid` is a transition whose curvature changes linearly from that
    of the element before it to that of the element after it (zero at either end of the
    alignment), so that a clothoid between a straight and an arc, or between a left and a
    right arc, makes the curvature continuous. An arc right after a straight, without a
    clothoid, is allowed (a curvature jump). Lengths are measured along the road's reference
    line, its left edge; the alignment starts at the road's entry and a straight extends it to
    `road.length_m`. The road must not begin or end inside an arc: netconvert cuts the lanes at
    a node where the road curves, which the scenario's check refuses at load (a first element
    that is an arc, or elements that fill `road.length_m` and end in one; a clothoid starts and
    ends straight). Write one `[[road.segments]]` table per element.
    """

    kind: str = _f("straight", choices=SEGMENT_KINDS, doc="kind of the element: straight, clothoid (a transition between its neighbours' curvatures) or arc")
    length_m: float = _f(0.0, 0.0, 50000.0, lo_open=True, doc="length of the element along the road's reference line [m]; must be given")
    radius_m: float = _f(0.0, 0.0, 100000.0, doc="radius of an arc [m]: at least 50 m and twice the road's width (road.lanes times road.lane_width_m); "
                         "leave it unset (0) on straights and clothoids")
    direction: str = _f("left", choices=("left", "right"), doc="side an arc turns to, seen in the direction of travel; arcs only")

    def segment(self) -> Segment:
        """The element as a :class:`stplan.road.Segment`."""
        if self.kind == "arc":
            return Segment("arc", self.length_m, self.radius_m, self.direction)
        return Segment(self.kind, self.length_m)


@dataclass(frozen=True)
class RoadConfig:
    """A one-way highway built by netconvert: straight, or curved along an alignment.

    The road's reference line is its left edge (the lanes lie to its right, lane 0
    rightmost); it starts at the road's entry at (0, 0) heading along +x, and `road.length_m`
    is its length. `road.alignment` lays it out: a shipped alignment by name (they are listed
    in `stplan/alignments.py`: straight, curve_r800, curve_r600, curve_r800_right,
    curve_r600_right, s_curve_r800, each with a 250 m lead straight and its 600 m arcs from
    400 m on), or `custom` for the `[[road.segments]]` below. The alignment starts at the
    road's entry and a straight extends it to `road.length_m`; an alignment longer than the
    road is an error. Positions along the road (`ego.depart_pos_m`, offsets) are SUMO lane
    positions; on a curve SUMO gives every lane one length, the mean of the lanes' own
    (docs/sumo_notes.md#curved-roads).
    """

    length_m: float = _f(3000.0, 300.0, 50000.0, doc="length of the one-way road along its reference line (its left edge), from its entry to its end [m]")
    lanes: int = _f(3, 2, 6, doc="number of lanes (lane 0 is the rightmost)")
    lane_width_m: float = _f(3.75, 2.5, 5.0, doc="width of every lane [m]")
    speed_limit_kmh: float = _f(120.0, 30.0, 250.0, doc="speed limit of every lane [km/h]; background cars drive car_speed_factor times it")
    alignment: str = _f(STRAIGHT, choices=(*ALIGNMENTS, CUSTOM),
                        doc="plan of the road: a shipped alignment (stplan/alignments.py; the curves have a 250 m lead "
                            "straight, a 150 m clothoid and their 600 m arcs from 400 m to 1000 m) or custom = road.segments; "
                            "a straight extends it to road.length_m")
    segments: tuple[RoadSegment, ...] = _f((), doc="the elements of a custom alignment in order of travel, one road.segments "
                                                  "table each (an array of tables; road.alignment = custom only)")

    @property
    def speed_limit_mps(self) -> float:  # [m/s]
        return kmh_to_mps(self.speed_limit_kmh)

    @property
    def width_m(self) -> float:  # width of the carriageway [m]
        return self.lanes * self.lane_width_m

    @property
    def lane_length_m(self) -> float:
        """SUMO's length of every lane [m]: the mean of the lanes' own, ``length_m + width_m / 2 * turn``
        for a total turn to the left [rad] (docs/sumo_notes.md#curved-roads); ``length_m`` on a straight road."""
        return self.length_m + 0.5 * self.width_m * total_turn(self.road_alignment())

    def road_alignment(self) -> Alignment:
        """The alignment from the road's entry to its end (:func:`stplan.alignments.road_alignment`)."""
        return road_alignment(self.alignment, self.length_m, [seg.segment() for seg in self.segments])


@dataclass(frozen=True)
class TrafficConfig:
    """Background traffic: one SUMO flow per lane with a car / truck mix."""

    flow_veh_h_lane: float = _f(0.0, 0.0, 2600.0, doc="background flow per lane, inserted at the road's entry with exponential headways [veh/h/lane]; 0 = no background traffic")
    truck_share: float = _f(0.15, 0.0, 1.0, doc="share of SUMO trucks (vClass trailer) in the flow [-]")
    automated_truck_share: float = _f(0.0, 0.0, 1.0, doc="share of the flow's trucks driven by the scenario's planner, each "
                                      "with its own roll model, policy, planning services and set speed (docs/fleet.md) "
                                      "[-]; 0 = only the ego is controlled. Chosen per vehicle id and seed, nested "
                                      "across shares; needs trucks in the flow (traffic.truck_share > 0); not yet with "
                                      "the sumo planner. A run with a share goes on to simulation.duration_s after "
                                      "the ego's end and writes trucks.parquet")
    automated_payload_t: tuple[float, ...] = _f((), PAYLOAD.lo, PAYLOAD.hi, unset=(),
                                                doc="range [low, high] from which each automated truck's payload is "
                                                    "drawn, uniformly and per truck [t]; its CG by the default rule; "
                                                    "[] = the ego's payload (ego.payload_t) for every one")
    warmup_s: float = _f(60.0, 0.0, 3600.0, doc="time the background traffic runs before the truck enters [s]; skipped without background traffic")
    car_speed_factor: float = _f(1.0, 0.5, 1.5, doc="mean desired speed of the background cars as a multiple of the speed limit (SUMO speedFactor) [-]")
    car_speed_dev: float = _f(0.1, 0.0, 0.5, doc="standard deviation of the background cars' speed factor (SUMO speedDev) [-]")
    truck_max_speed_kmh: float = _f(90.0, 30.0, 130.0, doc="maximum speed of the background trucks (SUMO maxSpeed) [km/h]")
    sigma: float = _f(0.5, 0.0, 1.0, doc="driver imperfection of the background cars and trucks (SUMO Krauss sigma; 0 = perfect driving) [-]")
    overtake_right: bool = _f(False, doc="let background cars overtake on the right (SUMO lcOvertakeRight)")

    def automated_payload_range_t(self, ego_payload_t: float) -> tuple[float, float]:
        """The (low, high) payload of the automated trucks [t]: the key's, else the ego's payload for both."""
        if not self.automated_payload_t:
            return ego_payload_t, ego_payload_t
        low, high = self.automated_payload_t
        return low, high


@dataclass(frozen=True)
class EgoConfig:
    """The automated tractor-semitrailer (paper table 4: mu, payload, speed)."""

    mu: float = _f(0.6, MU.lo, MU.hi, doc="tyre-road friction coefficient of the truck in the roll model [-]")
    payload_t: float = _f(40.0, PAYLOAD.lo, PAYLOAD.hi, doc="payload of the semitrailer [t]; 0 = empty, 40 = fully loaded")
    payload_cg_m: float = _f(0.0, PAYLOAD_CG.lo, PAYLOAD_CG.hi, lo_open=PAYLOAD_CG.lo_open, unset=0.0,
                             doc="height of the payload's centre of gravity above the ground [m]: above the cargo floor, at most "
                             "the middle of the cargo box (what the roll model accepts); "
                             "0 = the default rule (300 kg/m^3 filled from the cargo floor, capped at the roof: 2.60 m at 40 t, "
                             "2.10 m at 20 t; docs/roll_model_fidelity.md)")
    speed_kmh: float = _f(100.0, TRUCK_SPEED.lo, TRUCK_SPEED.hi, doc="cruise speed of the truck [km/h]; at most road.speed_limit_kmh")
    lane: int = _f(0, 0, 5, doc="lane the truck departs in (0 = rightmost)")
    depart_pos_m: float = _f(200.0, 20.0, 50000.0, doc="position of the truck's front bumper along the road at its departure [m]")
    change_direction: str = _f("left", choices=("left", "right"), doc="side the truck changes to: left = lane + 1, right = lane - 1")

    @property
    def speed_mps(self) -> float:  # [m/s]
        return kmh_to_mps(self.speed_kmh)

    @property
    def payload_kg(self) -> float:  # [kg]
        return t_to_kg(self.payload_t)


#: SUMO length [m] and braking deceleration [m/s^2] of the scripted vehicle types (their vTypes in
#: sumo_bridge/demand.py are written from these)
SCRIPTED_LENGTH_M = {"car": 4.5, "truck": 16.5}
SCRIPTED_DECEL_MPS2 = {"car": 4.5, "truck": 4.0}
#: SUMO maxSpeed of the scripted truck type [km/h] (its vType is written from it: 40 m/s)
SCRIPTED_TRUCK_MAX_KMH = 144.0


@dataclass(frozen=True)
class EgoGeometry:
    """SUMO footprint of the ego (one rectangle behind the front bumper, docs/sumo_notes.md#ego-vehicle-type).

    The defaults are the shortest truck the roll model makes; the loop makes the real one from
    the truck's parameters (``sumo_bridge.setup.ego_geometry``). Here, beside the scripted
    vehicles' sizes, because the scenario's checks (no overlap at the departure) need it as
    much as the route writer (:mod:`sumo_bridge.demand`) does.
    """

    length: float = 16.5  # overall length, tractor front bumper to trailer rear [m]
    width: float = 2.55  # [m]
    front_to_rear_axle: float = 5.0  # front bumper to tractor rear-axle (drive tandem) centre [m]


@dataclass(frozen=True)
class ScriptedVehicle:
    """A surrounding vehicle inserted with the ego at a fixed offset, driving at a fixed speed.

    ``offset_m`` is the position of its front bumper relative to the ego's front bumper at
    the ego's departure (positive = ahead). It keeps its lane (no lane changes) and drives
    at ``speed_kmh`` as long as its own car following allows. With ``change_at_s`` /
    ``change_to_kmh`` it changes speed once, within its type's acceleration and
    deceleration (SUMO's limits: car 2.6 / 4.5 m/s^2, truck 1.0 / 4.0 m/s^2, or
    ``decel_mps2``), e.g. a braking lead vehicle; with ``lane_change_at_s`` / ``lane_change_to``
    it changes lanes once (a cut-in ahead of the truck, or a vehicle cutting back).
    """

    id: str = _f("", doc="vehicle id: unique, letters, digits, - and _, not 'ego'")
    type: str = _f("car", choices=("car", "truck"), doc="car (SUMO vClass passenger, 4.5 m) or truck (vClass trailer, 16.5 m)")
    lane: int = _f(0, 0, 5, doc="lane it drives in; it never changes lanes (0 = rightmost)")
    offset_m: float = _f(0.0, -2000.0, 2000.0, doc="its front bumper relative to the truck's at the truck's departure [m]; positive = ahead")
    speed_kmh: float = _f(80.0, OTHER_SPEED.lo, OTHER_SPEED.hi, doc="speed it drives at from the truck's departure [km/h]; "
                          "at most road.speed_limit_kmh (SUMO refuses to insert a vehicle faster than the lane's limit) and, "
                          "for a truck, 144 km/h (its type's maxSpeed)")
    length_m: float = _f(0.0, 0.0, 30.0, doc="its length [m]; 0 = the type's (4.5 car, 16.5 truck)")
    change_at_s: float = _f(-1.0, -1.0, 3600.0, doc="time after the truck's departure at which its speed changes to change_to_kmh [s]; "
                            "-1 = never; give change_at_s and change_to_kmh together")
    change_to_kmh: float = _f(0.0, OTHER_SPEED.lo, OTHER_SPEED.hi, doc="speed it changes to at change_at_s, within its type's "
                              "acceleration and deceleration [km/h]; at most road.speed_limit_kmh (and 144 for a truck); "
                              "given only with change_at_s")
    decel_mps2: float = _f(0.0, 0.0, 10.0, doc="its braking deceleration, e.g. for change_to_kmh (SUMO decel; emergencyDecel at least this) [m/s^2]; 0 = the type's (4.5 car, 4.0 truck)")
    lane_change_at_s: float = _f(-1.0, -1.0, 3600.0, doc="time after the truck's departure at which it changes to lane_change_to [s] "
                                 "(a cut-in or a cut-back; SUMO's lane-change model moves it over about 2 s); -1 = never; "
                                 "give lane_change_at_s and lane_change_to together")
    lane_change_to: int = _f(-1, -1, 5, doc="lane it changes to at lane_change_at_s; -1 = none; an adjacent lane of the road")
    hazard: bool = _f(False, doc="placed inside the truck's stopping distance at service braking on purpose (an emergency test); false: such a placement ahead of the truck in its lane is an invalid scenario")

    @property
    def speed_mps(self) -> float:
        return kmh_to_mps(self.speed_kmh)

    @property
    def length(self) -> float:
        """Its length [m]: its own, else its type's."""
        return self.length_m or SCRIPTED_LENGTH_M[self.type]

    @property
    def decel(self) -> float:
        """Its braking deceleration [m/s^2]: its own, else its type's."""
        return self.decel_mps2 or SCRIPTED_DECEL_MPS2[self.type]


@dataclass(frozen=True)
class PlannerConfig:
    """Which lane-change planner drives the truck."""

    name: str = _f("stplan", choices=PLANNERS, doc="lane-change planner that drives the truck: stplan = path cluster + roll boundary + cost; stplan-unconstrained = the same without the boundary; sigmoid, quintic = baseline paths; sumo = SUMO's own lane change")
    boundary: str = _f("auto", choices=("auto", "surrogate", "physics"), doc="roll-stability boundary of the stplan planner; auto = the trained surrogate when it is usable, else the physics boundary")
    cluster: str = _f("", doc="path-cluster folder (cluster.json + cluster.npz, relative to the scenario file); empty = the shipped one")
    surrogate: str = _f("", doc="trained surrogate artefact folder (relative to the scenario file); empty = the shipped one")
    start: str = _f("path", choices=("path", "paper"),
                    doc="start of the change: path = at speed, once the gap is inside the braking point and before it falls "
                        "below the larger of D_sp (eq 7) and what the path needs to clear the leader; paper = the paper's "
                        "literal rule, E_steer > 0.5 at the current gap and the gap down to D_sp (docs/traffic_policy.md)")


@dataclass(frozen=True)
class PolicySection:
    """Settings of the truck's lane-change policy in traffic (docs/traffic_policy.md)."""

    clear_margin_s: float = _f(2.5, 0.5, 10.0, doc="time margin between the body clearing the slower leader laterally and reaching it [s]")
    service_decel_mps2: float = _f(3.0, 1.0, 6.0, doc="largest service braking of the truck; harder braking is logged as an emergency [m/s^2]")
    enter_ttc_s: float = _f(3.0, 0.5, 20.0, doc="smallest predicted time to collision with the target-lane vehicles to start a change [s]")
    keep_ttc_s: float = _f(1.8, 0.5, 20.0, doc="smallest predicted time to collision during a change; below it the change may abort [s]")
    enter_follower_decel_mps2: float = _f(2.0, 0.5, 8.0, doc="largest braking the change may ask of the target-lane follower to start [m/s^2]")
    keep_follower_decel_mps2: float = _f(3.5, 0.5, 8.0, doc="largest braking of the target-lane follower during a change before it counts as a conflict [m/s^2]")
    enter_follower_safe_decel_mps2: float = _f(0.0, 0.0, 10.0, doc="if > 0, to start, the target-lane follower must also be outside its own safe gap v_f tau + (v_f^2 - v^2) / (2 b) with this b, as SUMO's Krauss drivers keep it (4.5 = a SUMO car: fewer hard brakes behind the truck, far fewer changes in dense traffic); 0 = not checked [m/s^2]")
    max_attempts: int = _f(3, 1, 20, doc="lane-change attempts per run (an aborted attempt may be followed by another)")
    predict_top_speed: bool = _f(True, doc="predict a target-lane follower to speed up only to its type's top speed plus 1 m/s (a truck at its 90 km/h limiter cannot close a gap); false = predicted to accelerate at 1 m/s^2 for 2 s regardless")


@dataclass(frozen=True)
class SimulationConfig:
    """SUMO and loop settings."""

    step_s: float = _f(0.05, 0.005, 0.5, lo_open=False, doc="SUMO step length [s]; the truck is observed, planned for and steered once per step")
    duration_s: float = _f(90.0, 1.0, 36000.0, doc="simulated time after the truck's departure [s]; a run ends earlier after_change_s after the change or at the road's end, and later only to finish a lane change or abort under way (at most 30 s more)")
    after_change_s: float = _f(10.0, 0.0, 3600.0, doc="simulated time kept after the lane change ends, to see the truck settle [s]")
    lateral_mode: str = _f("sublane", choices=LATERAL_MODES, doc="sublane: SUMO's sublane model sees the truck straddling both lanes; fast: moveToXY, about 10x cheaper, the truck is in the target lane for SUMO once its centre crosses")
    lateral_resolution_m: float = _f(1.875, 0.1, 5.0, doc="sublane width of SUMO's sublane model, lateral_mode = sublane only (SUMO --lateral-resolution) [m]")
    seed: int = _f(1, 0, 2**31 - 1, doc="SUMO random seed: insertion times, vehicle types and driving noise of the background traffic")
    sensing_range_m: float = _f(200.0, 20.0, 1000.0, doc="radius in which the truck observes its neighbours, leaders and followers in its lane and the target lane [m]")
    sumo_lc_duration_s: float = _f(4.0, 0.5, 20.0, doc="duration of a lane change of the sumo planner in fast mode (SUMO --lanechange.duration) [s]")


@dataclass(frozen=True)
class OutputConfig:
    """Optional outputs of a run folder."""

    fcd: bool = _f(False, doc="also write SUMO floating-car data of every vehicle as fcd.parquet (traffic-side metrics)")
    fcd_period_s: float = _f(0.0, 0.0, 60.0, doc="period of the floating-car data [s]; 0 = every step")
    ssm: bool = _f(True, doc="equip the truck with SUMO's SSM device (TTC, DRAC, PET) and keep its conflicts as ssm.parquet")
    tripinfo: bool = _f(True, doc="write SUMO's tripinfo of every vehicle as tripinfo.parquet")
    traffic: bool = _f(True, doc="write traffic.parquet: flow, mean speed and density per interval, road segment and lane, "
                                 "from SUMO lane-area detectors (E2) loaded by the run (docs/fleet.md#road-level-traffic)")
    traffic_period_s: float = _f(60.0, 1.0, 3600.0, doc="interval of traffic.parquet [s]")
    segment_m: float = _f(500.0, 50.0, 50000.0, doc="length of a road segment of traffic.parquet [m]; the last one takes "
                                                    "the rest of the road")
