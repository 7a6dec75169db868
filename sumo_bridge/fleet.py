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
from typing import Iterable

from .demand import BG_TRUCK_TYPE

__all__ = ["unit_draw", "is_automated", "fleet_payload_t", "automated_trucks"]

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
