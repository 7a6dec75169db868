"""Which of the flow's trucks are automated, and their payloads (issue 22; docs/fleet.md#which-trucks-are-automated).

A deterministic draw per SUMO seed and vehicle id, made by the bridge and not by SUMO: the
route file, SUMO's random streams and the saved warm-up stay the same for every share, so runs
at shares 0, 10, 25, 50 and 100 % of one (flow, seed) load the same state and meet the same
traffic until their trucks first drive differently. A flow vehicle of type ``bg_truck`` is
automated when

    u(seed, vid) = int(sha256(f"{seed}/{vid}/automated").hexdigest()[:16], 16) / 2**64 < share

and its payload is ``low + (high - low) * u'``, with ``u'`` the same hash salted ``payload``.
The sets are nested: a truck automated at 10 % is automated at every larger share. Pure
functions, no SUMO; the runner that drives the automated trucks is the next step of the fleet.

Written by hand: a keyed uniform draw from a hash is a few lines of the standard library.
"""
from __future__ import annotations

import hashlib
import math
from typing import Any, Iterable

from .demand import BG_TRUCK_TYPE

__all__ = ["unit_draw", "is_automated", "fleet_payload_t", "automated_trucks", "TRUCK_COLUMNS", "FLEET_FIELDS",
           "fleet_figures", "add_conflicts", "CONFLICT_TTC_S"]

_SCALE = float(2 ** 64)


def unit_draw(seed: int, vid: str, salt: str) -> float:
    """A uniform number in [0, 1) fixed by (seed, vehicle id, salt): the first 64 bits of a SHA-256."""
    digest = hashlib.sha256(f"{int(seed)}/{vid}/{salt}".encode()).hexdigest()
    return int(digest[:16], 16) / _SCALE


def is_automated(vid: str, type_id: str, seed: int, share: float) -> bool:
    """Whether the flow vehicle ``vid`` of type ``type_id`` is driven by the scenario's planner."""
    if not 0.0 <= share <= 1.0:
        raise ValueError(f"share must be in [0, 1], got {share}")
    return type_id == BG_TRUCK_TYPE and unit_draw(seed, vid, "automated") < share


def fleet_payload_t(vid: str, seed: int, low: float, high: float) -> float:
    """The payload [t] of the automated truck ``vid``: uniform in [low, high], its own draw."""
    if not 0.0 <= low <= high:
        raise ValueError(f"payload range must be 0 <= low <= high, got [{low}, {high}]")
    return low + (high - low) * unit_draw(seed, vid, "payload")


def automated_trucks(vehicles: Iterable[tuple[str, str]], seed: int, share: float) -> list[str]:
    """The ids of the automated ones among ``(vehicle id, type id)`` pairs, in their order."""
    return [vid for vid, type_id in vehicles if is_automated(vid, type_id, seed, share)]


CONFLICT_TTC_S = 3.0  # an SSM encounter with a smaller TTC is a conflict (docs/fleet.md) [s]

#: the columns of ``trucks.parquet`` (one row per automated truck), with their units and meanings
TRUCK_COLUMNS: dict[str, str] = {
    "truck_id": "SUMO id [-]", "role": "ego or fleet [-]", "planner": "the scenario's planner [-]",
    "payload_t": "payload [t]", "payload_cg_m": "payload CG height (default rule) [m]", "mu": "road friction [-]",
    "set_speed_kmh": "set speed (SUMO's speed factor draw) [km/h]",
    "t_enter_s": "SUMO time of adoption [s]", "x_enter_m": "station of the front bumper then [m]",
    "t_leave_s": "SUMO time it was finished [s]", "x_leave_m": "station of the front bumper then [m]",
    "leave_reason": "road_end, arrived, end (the run's end), collision, vehicle_<status> [-]",
    "distance_km": "driven while controlled [km]", "travel_time_s": "time controlled [s]",
    "time_loss_s": "travel time - distance / set speed [s]",
    "outcome": "success (made a change), evaded, no_change, aborted, wheel_lift, rollover, off_path, collision [-]",
    "changes_wanted": "decisions that asked for a change [-]", "changes_made": "completed lane changes [-]",
    "changes_abandoned": "aborted lane changes [-]", "evasions": "evasive changes [-]",
    "ltr_max": "largest |LTR| of tractor, trailer and whole vehicle, 1 after a rollover [-]",
    "wheel_lift": "an axle lifted [bool]", "min_ttc_s": "smallest TTC with a laterally overlapping vehicle [s]",
    "emergency_brakes": "emergency braking episodes [-]", "collisions": "contacts of the truck [-]",
    "plan_calls": "plans asked for [-]", "plan_s": "wall-clock time its plans took [s]",
    "ssm": "it carried SUMO's SSM device (the trucks that departed during the run; not those already on the road) [bool]",
    "conflicts": f"SSM encounters of its device with a TTC below {CONFLICT_TTC_S:g} s [-] (NaN: no device)",
}

#: the summary's figures of the automated trucks (sumo_bridge.summary)
FLEET_FIELDS: dict[str, str] = {
    "fleet_trucks": "automated trucks of the flow that were controlled (trucks.parquet) [count]",
    "fleet_km": "distance they drove while controlled [km]",
    "fleet_changes_wanted": "their decisions that asked for a change [count]",
    "fleet_changes_made": "their completed lane changes [count]",
    "fleet_changes_abandoned": "their aborted lane changes [count]",
    "fleet_collisions": "their contacts [count]",
    "fleet_wheel_lifts": "automated trucks that lifted a wheel or rolled over [count]",
    "fleet_ltr_max": "largest ltr_max of any automated truck [-] (NaN: none)",
    "fleet_ltr_over_0_9": "automated trucks with ltr_max >= 0.9 [count]",
    "fleet_min_ttc_s": "smallest min_ttc_s of any automated truck [s] (NaN: none)",
    "fleet_conflicts_per_km": f"SSM conflicts (TTC < {CONFLICT_TTC_S:g} s) of the automated trucks with a device per km "
                              "they drove [1/km] (NaN: none had one)",
}


def fleet_figures(rows: list[dict[str, Any]]) -> dict[str, float]:
    """The summary's :data:`FLEET_FIELDS` from the rows of ``trucks.parquet`` (zeros and NaN without any)."""
    def total(key: str) -> float:
        return float(sum(r[key] for r in rows if math.isfinite(r[key])))

    ltr = [r["ltr_max"] for r in rows if math.isfinite(r["ltr_max"])]
    ttc = [r["min_ttc_s"] for r in rows if math.isfinite(r["min_ttc_s"])]
    return {"fleet_trucks": len(rows), "fleet_km": total("distance_km"),
            "fleet_changes_wanted": int(total("changes_wanted")), "fleet_changes_made": int(total("changes_made")),
            "fleet_changes_abandoned": int(total("changes_abandoned")), "fleet_collisions": int(total("collisions")),
            "fleet_wheel_lifts": sum(bool(r["wheel_lift"]) or r["outcome"] == "rollover" for r in rows),
            "fleet_ltr_max": max(ltr) if ltr else math.nan, "fleet_ltr_over_0_9": sum(v >= 0.9 for v in ltr),
            "fleet_min_ttc_s": min(ttc) if ttc else math.nan, "fleet_conflicts_per_km": _per_km(rows)}


def _per_km(rows: list[dict[str, Any]]) -> float:
    """Conflicts per km of the rows whose truck carried an SSM device."""
    eq = [r for r in rows if r.get("ssm")]
    km = sum(r["distance_km"] for r in eq if math.isfinite(r["distance_km"]))
    return sum(r["conflicts"] for r in eq) / km if km > 0 else math.nan


def add_conflicts(rows: list[dict[str, Any]], ssm) -> None:
    """Each row's ``conflicts`` from the run's SSM table ``ssm`` (``ssm.parquet``; None: no SSM output)."""
    counts = {}
    if ssm is not None and len(ssm):
        close = ssm[ssm["min_ttc_s"] < CONFLICT_TTC_S]
        counts = close.groupby("ego").size().to_dict()
    for r in rows:
        r["conflicts"] = int(counts.get(r["truck_id"], 0)) if r.get("ssm") and ssm is not None else math.nan
