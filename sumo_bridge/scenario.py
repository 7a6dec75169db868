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

The schema is declared once, on the frozen dataclasses of the tables
(:mod:`sumo_bridge.scenario_tables`, ``field(metadata=...)``; re-exported here) and on
:class:`Scenario`; the loader, the override mechanism and the TOML writer all read it, so
they cannot drift apart. A TOML *writer* is not in the standard library and none is installed, so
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

from stplan.alignments import CUSTOM, total_turn
from stplan.errors import InputError
from stplan.limits import SCRIPTED_SPEED_SHARE
from stplan.road import Alignment

from .scenario_tables import (
    LATERAL_MODES,
    PLANNERS,
    EgoConfig,
    EgoGeometry,
    OutputConfig,
    PlannerConfig,
    PolicySection,
    RoadConfig,
    SCRIPTED_TRUCK_MAX_KMH,
    RoadSegment,
    ScriptedVehicle,
    SimulationConfig,
    TrafficConfig,
)
from .scenario_tables import schema_field as _f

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
    typ = f.type if isinstance(f.type, type) else {"float": float, "int": int, "str": str, "bool": bool,
                                                   "tuple[float, ...]": tuple}[f.type]
    md = f.metadata
    if typ is tuple:
        return _check_range_pair(key, md, value)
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


def _check_range_pair(key: str, md: Mapping[str, Any], value: Any) -> tuple[float, ...]:
    """A range ``[low, high]`` of numbers, each within the field's [lo, hi], low <= high; or ``[]`` (not given)."""
    if not isinstance(value, (list, tuple)) or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in value):
        raise InputError(f"{key} must be an array of two numbers [low, high] (or [] for the default), got {value!r}")
    if len(value) == 0:
        return ()
    pair = tuple(float(x) for x in value)
    shown = "[" + ", ".join(_num(x) for x in pair) + "]"
    if len(pair) != 2:
        raise InputError(f"{key} = {shown} must be two numbers [low, high] (or [] for the default)")
    lo, hi = md.get("lo"), md.get("hi")
    if not all(math.isfinite(x) and lo <= x <= hi for x in pair):
        raise InputError(f"{key} = {shown} is out of range: low and high must each lie in [{_num(lo)}, {_num(hi)}]")
    if pair[0] > pair[1]:
        raise InputError(f"{key} = {shown} is reversed: low must not exceed high")
    return pair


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
    _check_fleet(sc)


def _check_fleet(sc: Scenario) -> None:
    """Automated trucks come from the flow's trucks (the road has the ego's two lanes at least); the
    ``sumo`` planner's fleet (the comparison) is not built yet (issue 22, docs/fleet.md)."""
    t = sc.traffic
    share = t.automated_truck_share
    if share <= 0.0:
        return
    if t.flow_veh_h_lane <= 0.0 or t.truck_share <= 0.0:
        why = "traffic.flow_veh_h_lane = 0" if t.flow_veh_h_lane <= 0.0 else "traffic.truck_share = 0"
        raise InputError(f"traffic.automated_truck_share = {_num(share)} needs trucks in the flow, but there are none "
                         f"({why})")
    if sc.planner.name == "sumo":
        raise InputError(f"traffic.automated_truck_share = {_num(share)} with planner.name = \"sumo\": SUMO-driven "
                         "automated trucks (the comparison) are not implemented yet (docs/fleet.md); use a policy planner")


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
    front = sc.ego.depart_pos_m
    # the truck's SUMO length is known only with its parameters; EgoGeometry's 16.5 m is the shortest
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
