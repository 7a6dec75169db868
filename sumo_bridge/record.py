"""What a run produced, as one typed record: rows, events, collisions, times, its end.

:class:`RunRecord` is made empty before anything runs and filled by the parts of the run
(:mod:`sumo_bridge.setup`, :mod:`sumo_bridge.insertion`, the truck controllers, the runner
loop); :func:`sumo_bridge.summary.summarise` reads it and nothing else of the run. Every field
is declared here with its meaning, so a reader (the summary, the progress bar, a test) never
probes a run object for attributes that may not exist yet.

:class:`CollisionWatch` turns SUMO's per-step collision list into the record's collisions
(one entry per new contact of the truck, the moment SUMO reports it).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

__all__ = ["RunRecord", "PlanStats", "CollisionWatch", "describe_collision"]


def _no_sink(kind: str, time: float | None, **data: Any) -> None:
    """An event sink that keeps nothing outside the record (tests, benchmarks)."""


@dataclass(frozen=True)
class PlanStats:
    """What the planning services of a controlled truck did (:meth:`sumo_bridge.controller.PolicyTruck.finish`)."""

    calls: int = 0  # plans the policy asked for
    compute_s: float = 0.0  # wall-clock seconds spent making them
    check: dict[str, Any] = field(default_factory=dict)  # the plan-level checks (stplan.plancheck.PlanCheck.stats)


@dataclass(eq=False)
class RunRecord:
    """The record of one run, in SUMO time [s] and road-frame stations [m].

    Parameters
    ----------
    truck_id
        SUMO id of the controlled truck whose rows, collisions and outcome the record holds
        (the runner's ego, ``sumo_bridge.demand.EGO_ID``); the parts below the runner take it
        from here or from their own arguments, never from a constant.
    sink
        Called with every event as it happens (the run folder's ``events.jsonl``), so that an
        event survives a failure that comes after it.
    """

    truck_id: str
    sink: Callable[..., None] = _no_sink
    rows: list[dict[str, Any]] = field(default_factory=list)  # one per SUMO step (timeseries.parquet)
    events: list[dict[str, Any]] = field(default_factory=list)  # every event, in order (events.jsonl)
    collisions: list[dict[str, Any]] = field(default_factory=list)  # the contacts of the truck truck_id
    other_collisions: int = 0  # contacts between other vehicles (and those made by the insertion)
    t_depart: float = math.nan  # SUMO time the truck was on the road [s]
    x_depart: float = math.nan  # ... and its front-bumper station then [m]
    t_end: float = math.nan  # SUMO time the run ended [s]
    x_end: float = math.nan  # ... and the front-bumper station then (NaN: the truck had left) [m]
    end_reason: str = ""  # duration, road_end, after_change, stopped, collision, vehicle_<status>, invalid_scenario
    invalid: str = ""  # why the scenario could not be realised ("" if it could)
    vehicle_status: str = "ok"  # the roll model's terminal status (rollover, jackknife, ...) or ok
    wall: dict[str, float] = field(default_factory=dict)  # wall-clock seconds per phase (setup, warm-up, loop)
    inputs: dict[str, Any] = field(default_factory=dict)  # summary keys naming the run's net and saved state
    paths: Any = None  # the lane-change path source planned with (stplan.services.PathSource), None: sumo planner
    planning: PlanStats = field(default_factory=PlanStats)  # what the truck's planning services did
    path_world_curvature: float = math.nan  # mean |curvature| of the started change's world curve (curved road) [1/m]
    replay_path: Any = None  # the sumo planner: SUMO's rear-axle path the roll model replayed (a ReferencePath)
    fleet: list[dict[str, Any]] = field(default_factory=list)  # the finished automated trucks' rows (trucks.parquet)

    def event(self, kind: str, time: float | None, **data: Any) -> None:
        """Record an event (and hand it to the sink at once)."""
        self.sink(kind, time, **data)
        self.events.append({"event": kind, "time": time, **data})

    def events_of(self, kind: str) -> list[dict[str, Any]]:
        """The events of one kind, in order."""
        return [e for e in self.events if e["event"] == kind]

    def set_invalid(self, reason: str, t: float) -> None:
        """The scenario cannot be realised as written: the run ends before the truck drives."""
        self.invalid = reason
        self.t_depart = t if math.isnan(self.t_depart) else self.t_depart
        self.event("invalid_scenario", self.t_depart, reason=reason)
        self.end_reason = "invalid_scenario"
        self.t_end = self.t_depart


class CollisionWatch:
    """New contacts from SUMO's collision list, step by step.

    A contact that stays (the same pair, still overlapping) is counted once. The truck's are
    recorded with both speeds and the other vehicle; the others are only counted.

    Parameters
    ----------
    truck_id
        SUMO id of the controlled truck whose contacts are recorded (the record's ``truck_id``).
    """

    def __init__(self, truck_id: str):
        self.truck_id = truck_id
        self._pairs: set[tuple[str, str]] = set()

    def poll(self, api, rec: RunRecord, count_only: bool = False) -> int:
        """Record the contacts of this step; the number of new ones of the truck.

        ``count_only``: every contact only counts as another vehicle's (the warm-up, and the
        contacts made by an insertion itself: those are the scenario's, not the truck's).
        """
        cols = api.simulation.getCollisions()
        if not cols and not self._pairs:
            return 0  # the usual step: no contact now and none to forget
        t = api.simulation.getTime()
        n_new = 0
        current = set()
        for c in cols:
            pair = (c.collider, c.victim)
            current.add(pair)
            if pair in self._pairs:
                continue  # the same contact, still overlapping
            if self.truck_id in pair and not count_only:
                rec.collisions.append({"time": t, **self._describe(c)})
                rec.event("collision", t, **self._describe(c))
                n_new += 1
            else:
                rec.other_collisions += 1
        self._pairs = current
        return n_new

    def _describe(self, c) -> dict[str, Any]:
        return describe_collision(c, self.truck_id)


def describe_collision(c, truck_id: str) -> dict[str, Any]:
    """One of SUMO's collisions as the record keeps it, seen from the truck ``truck_id`` (the ego or a fleet truck)."""
    ego_speed = c.colliderSpeed if c.collider == truck_id else c.victimSpeed
    return {"collider": c.collider, "victim": c.victim, "type": c.type, "lane": c.lane, "pos": c.pos,
            "collider_speed": c.colliderSpeed, "victim_speed": c.victimSpeed, "ego_speed": ego_speed,
            "relative_speed": abs(c.colliderSpeed - c.victimSpeed),
            "other": c.victim if c.collider == truck_id else c.collider}
