"""Scenario files: TOML schema, validation, dotted-key overrides, resolved output.

A scenario file describes one co-simulation run: the road, the background traffic, the
ego tractor-semitrailer (road friction, payload, cruise speed), scripted surrounding
vehicles (the slower lead vehicle of the case studies, target-lane vehicles at given
offsets), the planner and the simulation settings. Units at this edge are the ones a
traffic researcher writes (km/h, t, s, m); every field that is not SI carries its unit in
its name (``speed_kmh``, ``payload_t``) and the SI values are exposed as properties.

Validation is strict, because a silently ignored typo in a batch of a thousand runs is the
worst kind of error: unknown keys, wrong types and out-of-range values raise
:class:`stplan.errors.InputError` whose one-line message names the dotted key
(``ego.mu = 1.7 is out of range [0.05, 1.2]``). The CLI turns it into exit code 2.

The schema is declared once, on the frozen dataclasses below (``field(metadata=...)``);
the loader, the override mechanism and the TOML writer all read it, so they cannot drift
apart. A TOML *writer* is not in the standard library and none is installed, so
:func:`dump_toml` is a small hand-written one that covers exactly this schema (tables of
scalars and arrays of tables).

Example
-------
>>> sc = load_scenario("scenarios/case1.toml", {"planner.name": "sigmoid", "simulation.seed": 3})
>>> sc.ego.speed_mps
27.77...
"""
from __future__ import annotations

import dataclasses
import functools
import math
import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from stplan.alignments import ALIGNMENTS, CUSTOM, STRAIGHT, road_alignment, total_turn
from stplan.errors import InputError
from stplan.limits import MU, OTHER_SPEED, PAYLOAD, PAYLOAD_CG, SCRIPTED_SPEED_SHARE, TRUCK_SPEED
from stplan.road import SEGMENT_KINDS, Alignment, Segment
from stplan.units import kmh_to_mps, t_to_kg

__all__ = [
    "PLANNERS",
    "LATERAL_MODES",
    "RoadConfig",
    "RoadSegment",
    "TrafficConfig",
    "EgoConfig",
    "ScriptedVehicle",
    "PlannerConfig",
    "PolicySection",
    "SimulationConfig",
    "OutputConfig",
    "Scenario",
    "load_scenario",
    "scenario_from_dict",
    "scenario_to_dict",
    "dump_toml",
    "apply_overrides",
]

#: Planners the loop knows. ``stplan`` = path cluster + stability boundary (surrogate when
#: a trained surrogate is available, else the physics boundary) + cost;
#: ``stplan-unconstrained`` = the same without the roll-stability boundary (ablation);
#: ``sigmoid`` / ``quintic`` = baseline paths tracked by the same driver and roll model;
#: ``sumo`` = SUMO's own lane-change model moves the truck, its motion is replayed through
#: the roll model afterwards.
PLANNERS = ("stplan", "stplan-unconstrained", "sigmoid", "quintic", "sumo")
LATERAL_MODES = ("sublane", "fast")


def _f(default, lo=None, hi=None, *, doc="", choices=None, kind=None, lo_open=False, unset=None):
    """A schema field: default, inclusive range [lo, hi] (``lo_open``: lo excluded), choices.

    ``unset``: a value outside the range that means "not given" (``ego.payload_cg_m = 0``: the
    default rule); it is accepted besides the range and the reference shows it.
    """
    return field(default=default, metadata={"lo": lo, "hi": hi, "doc": doc, "choices": choices, "kind": kind, "lo_open": lo_open,
                                            "unset": unset})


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
    `road.length_m`. Write one `[[road.segments]]` table per element.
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
    in `sumo_bridge/alignments.py`: straight, curve_r800, curve_r600, curve_r800_right,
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
                        doc="plan of the road: a shipped alignment (sumo_bridge/alignments.py; the curves have a 250 m lead "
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
        """The alignment from the road's entry to its end (:func:`sumo_bridge.alignments.road_alignment`)."""
        return road_alignment(self.alignment, self.length_m, [seg.segment() for seg in self.segments])


@dataclass(frozen=True)
class TrafficConfig:
    """Background traffic: one SUMO flow per lane with a car / truck mix."""

    flow_veh_h_lane: float = _f(0.0, 0.0, 2600.0, doc="background flow per lane, inserted at the road's entry with exponential headways [veh/h/lane]; 0 = no background traffic")
    truck_share: float = _f(0.15, 0.0, 1.0, doc="share of SUMO trucks (vClass trailer) in the flow [-]")
    warmup_s: float = _f(60.0, 0.0, 3600.0, doc="time the background traffic runs before the truck enters [s]; skipped without background traffic")
    car_speed_factor: float = _f(1.0, 0.5, 1.5, doc="mean desired speed of the background cars as a multiple of the speed limit (SUMO speedFactor) [-]")
    car_speed_dev: float = _f(0.1, 0.0, 0.5, doc="standard deviation of the background cars' speed factor (SUMO speedDev) [-]")
    truck_max_speed_kmh: float = _f(90.0, 30.0, 130.0, doc="maximum speed of the background trucks (SUMO maxSpeed) [km/h]")
    sigma: float = _f(0.5, 0.0, 1.0, doc="driver imperfection of the background cars and trucks (SUMO Krauss sigma; 0 = perfect driving) [-]")
    overtake_right: bool = _f(False, doc="let background cars overtake on the right (SUMO lcOvertakeRight)")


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


@dataclass(frozen=True)
class Scenario:
    """A validated scenario (see the module docstring for the file format)."""

    name: str = _f("scenario", doc="scenario name: the scenario column of summary.json and the tables")
    description: str = _f("", doc="free text describing the scenario")
    road: RoadConfig = field(default_factory=RoadConfig)
    traffic: TrafficConfig = field(default_factory=TrafficConfig)
    ego: EgoConfig = field(default_factory=EgoConfig)
    vehicles: tuple[ScriptedVehicle, ...] = ()
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    policy: PolicySection = field(default_factory=PolicySection)
    simulation: SimulationConfig = field(default_factory=SimulationConfig)
    outputs: OutputConfig = field(default_factory=OutputConfig)
    source: str = field(default="", compare=False, metadata={"internal": True})  # file it came from

    def replace(self, **overrides: Any) -> "Scenario":
        """Return a validated copy with dotted-key overrides (see :func:`apply_overrides`)."""
        return scenario_from_dict(apply_overrides(scenario_to_dict(self), overrides), source=self.source)

    @property
    def target_lane(self) -> int:
        """Lane index the ego changes to."""
        return self.ego.lane + (1 if self.ego.change_direction == "left" else -1)


_SECTIONS = {
    "road": RoadConfig,
    "traffic": TrafficConfig,
    "ego": EgoConfig,
    "planner": PlannerConfig,
    "policy": PolicySection,
    "simulation": SimulationConfig,
    "outputs": OutputConfig,
}
_TOP_SCALARS = ("name", "description")


def _num(x) -> str:
    """A range bound as written in stplan.limits (130, not 130.0); None as is."""
    return str(int(x)) if isinstance(x, float) and x.is_integer() else str(x)


def _check_value(key: str, f: dataclasses.Field, value: Any) -> Any:  # noqa: C901 - legacy, see tests/test_code_style.py
    """Check type, range and choices of one value; return it converted (int -> float)."""
    typ = f.type if isinstance(f.type, type) else {"float": float, "int": int, "str": str, "bool": bool}[f.type]
    md = f.metadata
    if typ is bool:
        if not isinstance(value, bool):
            raise InputError(f"{key} must be true or false, got {value!r}")
        return value
    if typ is int:
        # strict: 3.0 is a float in TOML (a typo or a computed value), never silently an integer
        if isinstance(value, bool) or not isinstance(value, int):
            hint = f" (write {int(value)}, without the decimal point)" if isinstance(value, float) and value.is_integer() else ""
            raise InputError(f"{key} must be an integer, got {value!r}{hint}")
    elif typ is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InputError(f"{key} must be a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise InputError(f"{key} must be finite, got {value!r}")
    elif typ is str:
        if not isinstance(value, str):
            raise InputError(f"{key} must be a string, got {value!r}")
    lo, hi = md.get("lo"), md.get("hi")
    if md.get("unset") is not None and value == md["unset"]:
        return value
    if lo is not None and (value < lo or (md.get("lo_open") and value == lo)) or hi is not None and value > hi:
        unset = f" (or {_num(md['unset'])}: {_unset_meaning(f)})" if md.get("unset") is not None else ""
        raise InputError(f"{key} = {value!r} is out of range {'(' if md.get('lo_open') else '['}{_num(lo)}, {_num(hi)}]{unset}")
    choices = md.get("choices")
    if choices is not None and value not in choices:
        raise InputError(f"{key} = {value!r} is not one of {', '.join(map(str, choices))}")
    return value


def _unset_meaning(f: dataclasses.Field) -> str:
    """What the ``unset`` value of a field means, from its doc (``"0 = the default rule (...)"`` -> ``the default rule``)."""
    doc = f.metadata.get("doc", "")
    mark = f"{_num(f.metadata['unset'])} = "
    return doc.split(mark, 1)[1].split(" (")[0].split(";")[0] if mark in doc else "not set"


@functools.lru_cache(maxsize=None)
def _hints(cls) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _table_array(cls, name: str):
    """The dataclass of a field that is an array of tables (``tuple[X, ...]``), else None."""
    typ = _hints(cls).get(name)
    args = typing.get_args(typ)
    return args[0] if typing.get_origin(typ) is tuple and args and dataclasses.is_dataclass(args[0]) else None


def _build(cls, raw: Any, prefix: str):
    if not isinstance(raw, Mapping):
        raise InputError(f"{prefix} must be a table, got {raw!r}")
    fields = {f.name: f for f in dataclasses.fields(cls) if not f.metadata.get("internal")}
    unknown = sorted(set(raw) - set(fields))
    if unknown:
        raise InputError(f"unknown key {prefix}.{unknown[0]} (known: {', '.join(fields)})")
    if cls is ScriptedVehicle:
        _check_speed_change(raw, prefix)
    kwargs = {}
    for name, value in raw.items():
        item = _table_array(cls, name)
        if item is None:
            kwargs[name] = _check_value(f"{prefix}.{name}", fields[name], value)
        elif isinstance(value, list):
            kwargs[name] = tuple(_build(item, v, f"{prefix}.{name}[{i}]") for i, v in enumerate(value))
        else:
            raise InputError(f"{prefix}.{name} must be an array of tables ([[{prefix}.{name}]]), got {value!r}")
    return cls(**kwargs)


def _check_speed_change(raw: Mapping[str, Any], prefix: str) -> None:
    """``change_at_s`` and ``change_to_kmh`` come together: one alone made the vehicle stop (a default of 0 km/h)
    or was ignored. A resolved scenario (``stplan scenario FILE``, a run folder's scenario.toml) has both."""
    has_at, has_to = "change_at_s" in raw, "change_to_kmh" in raw
    if has_at and not has_to and raw["change_at_s"] != -1:
        raise InputError(f"{prefix}.change_at_s is given without {prefix}.change_to_kmh: give the speed it changes to "
                         "(a missing one would stop the vehicle)")
    if has_to and not has_at:
        raise InputError(f"{prefix}.change_to_kmh is given without {prefix}.change_at_s: give the time of the change "
                         "(-1 = never)")
    at, to = raw.get("lane_change_at_s", -1), raw.get("lane_change_to", -1)
    if (at != -1) != (to != -1):
        raise InputError(f"{prefix}: give lane_change_at_s and lane_change_to together (got "
                         f"lane_change_at_s = {at!r}, lane_change_to = {to!r})")


def scenario_from_dict(raw: Mapping[str, Any], source: str = "") -> Scenario:
    """Validate a raw (TOML-shaped) dict and build a :class:`Scenario`.

    Raises
    ------
    stplan.errors.InputError
        Unknown key, wrong type, value out of range or inconsistent values; the message
        names the dotted key.
    """
    if not isinstance(raw, Mapping):
        raise InputError("a scenario must be a table")
    known = set(_SECTIONS) | set(_TOP_SCALARS) | {"vehicles"}
    unknown = sorted(set(raw) - known)
    if unknown:
        raise InputError(f"unknown key {unknown[0]} (known: {', '.join(sorted(known))})")
    top = {f.name: f for f in dataclasses.fields(Scenario)}
    kwargs: dict[str, Any] = {k: _check_value(k, top[k], raw[k]) for k in _TOP_SCALARS if k in raw}
    for name, cls in _SECTIONS.items():
        kwargs[name] = _build(cls, raw.get(name, {}), name)
    vehicles_raw = raw.get("vehicles", [])
    if not isinstance(vehicles_raw, list):
        raise InputError(f"vehicles must be an array of tables ([[vehicles]]), got {vehicles_raw!r}")
    kwargs["vehicles"] = tuple(_build(ScriptedVehicle, v, f"vehicles[{i}]") for i, v in enumerate(vehicles_raw))
    sc = Scenario(**kwargs, source=str(source))
    _check_consistency(sc)
    return sc


def _check_consistency(sc: Scenario) -> None:  # noqa: C901 - legacy, see tests/test_code_style.py
    """Cross-field checks (lanes exist, vehicles fit on the road, ids unique)."""
    _check_road(sc.road)
    n = sc.road.lanes
    if sc.ego.lane >= n:
        raise InputError(f"ego.lane = {sc.ego.lane} does not exist on a road with road.lanes = {n}")
    if not 0 <= sc.target_lane < n:
        raise InputError(
            f"ego.change_direction = {sc.ego.change_direction!r} leaves the road from lane {sc.ego.lane} (road.lanes = {n})"
        )
    road_end = sc.road.lane_length_m  # positions are SUMO lane positions (= road.length_m on a straight road)
    if sc.ego.depart_pos_m >= road_end - 100.0:
        raise InputError(f"ego.depart_pos_m = {sc.ego.depart_pos_m} leaves less than 100 m of road (its lanes are {road_end:g} m long)")
    if sc.ego.speed_kmh > sc.road.speed_limit_kmh:
        raise InputError(f"ego.speed_kmh = {sc.ego.speed_kmh} exceeds road.speed_limit_kmh = {sc.road.speed_limit_kmh}")
    ids = set()
    for i, v in enumerate(sc.vehicles):
        key = f"vehicles[{i}]"
        if not v.id or v.id == "ego" or not v.id.replace("_", "").replace("-", "").isalnum():
            raise InputError(f"{key}.id = {v.id!r} must be a non-empty alphanumeric id other than 'ego'")
        if v.id in ids:
            raise InputError(f"{key}.id = {v.id!r} is used twice")
        ids.add(v.id)
        if v.lane >= n:
            raise InputError(f"{key}.lane = {v.lane} does not exist on a road with road.lanes = {n}")
        pos = sc.ego.depart_pos_m + v.offset_m
        length = v.length
        if pos - length < 0.0 or pos > road_end:
            raise InputError(f"{key}.offset_m = {v.offset_m} puts the vehicle off the road (front at {pos:.1f} m)")
        top, why = scripted_max_kmh(v.type, sc.road.speed_limit_kmh)
        if v.speed_kmh > top + 1e-9:
            raise InputError(f"{key}.speed_kmh = {v.speed_kmh:g} exceeds {why} ({top:g} km/h): SUMO refuses to insert a "
                             "vehicle faster than that")
        if v.lane_change_to >= 0 and (v.lane_change_to >= n or abs(v.lane_change_to - v.lane) != 1):
            raise InputError(f"{key}.lane_change_to = {v.lane_change_to} is not a lane next to its lane {v.lane} "
                             f"on a road with road.lanes = {n}")
        if v.change_at_s >= 0.0 and v.change_to_kmh > top + 1e-9:
            raise InputError(f"{key}.change_to_kmh = {v.change_to_kmh:g} exceeds {why} ({top:g} km/h): SUMO would not let "
                             "it drive faster than that")
    _check_no_overlap(sc)
    if sc.simulation.lateral_resolution_m > sc.road.lane_width_m:
        raise InputError("simulation.lateral_resolution_m must not exceed road.lane_width_m")
    if sc.policy.keep_ttc_s > sc.policy.enter_ttc_s or sc.policy.keep_follower_decel_mps2 < sc.policy.enter_follower_decel_mps2:
        raise InputError("policy: the keep thresholds must not be stricter than the enter thresholds (hysteresis)")
    if sc.outputs.fcd_period_s and sc.outputs.fcd_period_s < sc.simulation.step_s:
        raise InputError("outputs.fcd_period_s must be 0 or at least simulation.step_s")


#: SUMO maxSpeed of the scripted truck type (sumo_bridge/demand.py: 40 m/s) [km/h]
SCRIPTED_TRUCK_MAX_KMH = 144.0


def scripted_max_kmh(typ: str, speed_limit_kmh: float) -> tuple[float, str]:
    """Largest speed a scripted vehicle of ``typ`` may be given [km/h], and what sets it.

    SUMO inserts a vehicle only up to the lane's limit times its type's speedFactor (1 for
    the scripted types, :data:`stplan.limits.SCRIPTED_SPEED_SHARE`) and its type's maxSpeed.
    """
    road = speed_limit_kmh * SCRIPTED_SPEED_SHARE
    if typ == "truck" and SCRIPTED_TRUCK_MAX_KMH < road:
        return SCRIPTED_TRUCK_MAX_KMH, "the top speed of a scripted truck"
    share = "" if SCRIPTED_SPEED_SHARE == 1.0 else f" times {SCRIPTED_SPEED_SHARE:g}"
    return road, f"road.speed_limit_kmh{share}"


def _check_road(road: RoadConfig) -> None:
    """The alignment: custom segments complete and consistent, the whole of it on the road."""
    previous = ""
    for i, seg in enumerate(road.segments):
        key = f"road.segments[{i}]"
        if seg.length_m <= 0.0:
            raise InputError(f"{key}.length_m must be given (the element's length in m)")
        tightest = max(50.0, 2.0 * road.width_m)
        if seg.kind == "arc" and seg.radius_m < tightest:
            raise InputError(f"{key}.radius_m must be given for an arc, at least 50 m and twice the road's width "
                             f"({tightest:g} m)" if seg.radius_m == 0.0 else
                             f"{key}.radius_m = {seg.radius_m:g} is too small for an arc: at least 50 m and twice the "
                             f"road's width ({2.0 * road.width_m:g} m)")
        if seg.kind != "arc" and seg.radius_m != 0.0:
            raise InputError(f"{key}.radius_m is set on a {seg.kind}: only arcs have a radius (a clothoid takes its "
                             "curvatures from its neighbours)")
        if seg.kind == previous == "clothoid":
            raise InputError(f"{key} is a second clothoid in a row: a clothoid joins the curvatures of its neighbours, "
                             "make it one clothoid")
        previous = seg.kind
    alignment = road.road_alignment()  # a known name, segments only for custom, no longer than the road
    if road.alignment == CUSTOM:
        _check_self_intersection(road, alignment)


def _check_self_intersection(road: RoadConfig, alignment: Alignment) -> None:
    """A custom alignment whose carriageway runs into itself (an arc turning back, a loop) is refused:
    netconvert would build lanes that are not where the alignment puts them."""
    import numpy as np
    from scipy.spatial import cKDTree

    from stplan.alignments import is_straight

    if is_straight(alignment):
        return
    w = road.width_m
    ref = alignment.reference(ds=1.0)
    # the carriageway's centre line: the lanes lie to the right of the reference line (its left edge)
    x = ref.x + 0.5 * w * np.sin(ref.heading)
    y = ref.y - 0.5 * w * np.cos(ref.heading)
    pairs = cKDTree(np.column_stack([x, y])).query_pairs(r=w, output_type="ndarray")
    if len(pairs) == 0:
        return
    far = np.abs(pairs[:, 0] - pairs[:, 1]) * ref.ds > 3.0 * w  # neighbours along the road are always that close
    if far.any():
        i, j = sorted(pairs[far][0])
        raise InputError(f"road.segments: the carriageway ({w:g} m wide) runs into itself: the road at {i * ref.ds:.0f} m "
                         f"and at {j * ref.ds:.0f} m along it overlap (total turn {math.degrees(total_turn(alignment)):.0f} "
                         "deg); make the arcs shorter or wider")


def _check_no_overlap(sc: Scenario) -> None:
    """Scripted vehicles and the truck must not overlap at the departure (same lane, bumpers 1 m apart)."""
    from .demand import EgoGeometry  # the truck's SUMO length is known only with its parameters; 16.5 m is the shortest

    front = sc.ego.depart_pos_m
    boxes = [("the truck", sc.ego.lane, front - EgoGeometry().length, front)]
    for i, v in enumerate(sc.vehicles):
        f = front + v.offset_m
        boxes.append((f"vehicles[{i}] ({v.id})", v.lane, f - v.length, f))
    for i, (a, lane_a, lo_a, hi_a) in enumerate(boxes):
        for b, lane_b, lo_b, hi_b in boxes[i + 1:]:
            if lane_a == lane_b and lo_a < hi_b + 1.0 and lo_b < hi_a + 1.0:
                raise InputError(f"{b} overlaps {a} on lane {lane_a} at the departure (check offset_m and length_m)")


def _parse_key(key: str) -> list[str | int]:
    """``"vehicles[0].speed_kmh"`` or ``"vehicles.0.speed_kmh"`` -> ``["vehicles", 0, "speed_kmh"]``."""
    parts: list[str | int] = []
    for token in key.replace("[", ".").replace("]", "").split("."):
        if token == "":
            raise InputError(f"bad override key {key!r}")
        parts.append(int(token) if token.isdigit() else token)
    return parts


def apply_overrides(raw: Mapping[str, Any], overrides: Mapping[str, Any] | None) -> dict[str, Any]:
    """Return a deep copy of ``raw`` with dotted-key overrides applied.

    Keys are ``section.field`` (``"traffic.flow_veh_h_lane"``), ``vehicles[i].field`` or a
    top-level ``name``/``description``. Keys are checked against the schema, so a typo is
    an :class:`InputError`, not a silently added entry.
    """
    import copy

    out = copy.deepcopy(dict(raw))
    for key, value in (overrides or {}).items():
        parts = _parse_key(str(key))
        head = parts[0]
        if len(parts) == 1 and head == "vehicles":
            out["vehicles"] = value
        elif len(parts) == 1:
            if head not in _TOP_SCALARS:
                raise InputError(f"unknown override key {key!r}")
            out[head] = value
        elif head in _SECTIONS and len(parts) == 2:
            names = {f.name for f in dataclasses.fields(_SECTIONS[head])}
            if parts[1] not in names:
                raise InputError(f"unknown override key {key!r} (known in {head}: {', '.join(sorted(names))})")
            section = out.setdefault(head, {})
            if not isinstance(section, dict):
                raise InputError(f"{head} must be a table")
            section[parts[1]] = value
        elif head in _SECTIONS and len(parts) == 4 and isinstance(parts[2], int):
            _override_table_array(out, key, parts, value)
        elif head == "vehicles" and len(parts) == 3 and isinstance(parts[1], int):
            vehicles = out.get("vehicles", [])
            if parts[1] >= len(vehicles):
                raise InputError(f"override key {key!r}: there are only {len(vehicles)} scripted vehicles")
            names = {f.name for f in dataclasses.fields(ScriptedVehicle)}
            if parts[2] not in names:
                raise InputError(f"unknown override key {key!r}")
            vehicles[parts[1]][parts[2]] = value
        else:
            raise InputError(f"unknown override key {key!r}")
    return out


def _override_table_array(out: dict[str, Any], key: str, parts: list, value: Any) -> None:
    """``section.array[i].field = value`` (e.g. ``road.segments[2].radius_m``) on an existing element."""
    head, name, index, leaf = parts
    item = _table_array(_SECTIONS[head], name) if isinstance(name, str) else None
    if item is None:
        raise InputError(f"unknown override key {key!r}")
    elements = out.get(head, {}).get(name, []) if isinstance(out.get(head, {}), dict) else []
    if not isinstance(elements, list) or index >= len(elements):
        raise InputError(f"override key {key!r}: there are only {len(elements) if isinstance(elements, list) else 0} "
                         f"{head}.{name} tables")
    if leaf not in {f.name for f in dataclasses.fields(item)}:
        raise InputError(f"unknown override key {key!r}")
    elements[index][leaf] = value


def load_scenario(path: str | Path, overrides: Mapping[str, Any] | None = None) -> Scenario:
    """Load, override and validate a scenario TOML file.

    Parameters
    ----------
    path
        Scenario file (TOML).
    overrides
        Dotted keys to set before validation, e.g. ``{"traffic.flow_veh_h_lane": 800,
        "planner.name": "sigmoid", "simulation.seed": 3}``.

    Returns
    -------
    Scenario

    Raises
    ------
    stplan.errors.InputError
        Missing or unreadable file, TOML syntax error, unknown key, wrong type, out-of-range
        value (the message names the key).
    """
    path = Path(path)
    try:
        # utf-8-sig: a byte-order mark (Windows editors write one) is read, not a TOML syntax error
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise InputError(f"scenario file {path} does not exist") from None
    except OSError as exc:
        raise InputError(f"cannot read scenario file {path}: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise InputError(f"scenario file {path} is not a UTF-8 text file (byte {exc.object[exc.start]:#04x} at "
                         f"position {exc.start}): a scenario is a TOML text file") from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"scenario file {path}: TOML syntax error: {exc}") from None
    try:
        sc = scenario_from_dict(apply_overrides(raw, overrides), source=str(path))
    except InputError as exc:
        raise InputError(f"scenario {path}: {exc}") from None
    # artefact paths are relative to the scenario file
    resolved = {}
    for key in ("cluster", "surrogate"):
        value = getattr(sc.planner, key)
        if value and not Path(value).is_absolute():
            resolved[key] = str((path.parent / value).resolve())
    if resolved:
        sc = dataclasses.replace(sc, planner=dataclasses.replace(sc.planner, **resolved))
    return sc


def scenario_to_dict(sc: Scenario) -> dict[str, Any]:
    """The scenario as a TOML-shaped dict (every field, defaults included)."""
    out: dict[str, Any] = {"name": sc.name, "description": sc.description}
    for name in _SECTIONS:
        # arrays of tables inside a section (road.segments) as lists, as TOML reads them
        out[name] = {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(getattr(sc, name)).items()}
    out["vehicles"] = [dataclasses.asdict(v) for v in sc.vehicles]
    return out


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def dump_toml(data: Mapping[str, Any]) -> str:
    """Write a dict of scalars, tables of scalars and arrays of tables as TOML text."""
    lines: list[str] = []
    scalars = {k: v for k, v in data.items() if not isinstance(v, (dict, list)) or (isinstance(v, list) and not any(isinstance(x, dict) for x in v))}
    for k, v in scalars.items():
        lines.append(f"{k} = {_toml_value(v)}")
    for k, v in data.items():
        if isinstance(v, dict):
            lines.append(f"\n[{k}]")
            lines += [f"{kk} = {_toml_value(vv)}" for kk, vv in v.items() if not (vv and isinstance(vv, list) and isinstance(vv[0], dict))]
            for kk, vv in v.items():
                if vv and isinstance(vv, list) and isinstance(vv[0], dict):  # an array of tables in a table
                    for item in vv:
                        lines.append(f"\n[[{k}.{kk}]]")
                        lines += [f"{kkk} = {_toml_value(x)}" for kkk, x in item.items()]
        elif isinstance(v, list) and any(isinstance(x, dict) for x in v):
            for item in v:
                lines.append(f"\n[[{k}]]")
                lines += [f"{kk} = {_toml_value(vv)}" for kk, vv in item.items()]
    return "\n".join(lines) + "\n"
