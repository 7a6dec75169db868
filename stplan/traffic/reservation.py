"""Two controlled trucks never commit to the same target-lane space at once: claims and their conflicts.

Controlled trucks see each other through the traffic simulator, but one that starts a change
in a step is seen moving only from the next one: two trucks deciding in the same step (one from
either side of a lane, or one behind the other) could both start into the same space. A start
therefore *claims* its target lane for the time of the change plus the settling after it
(``after_change_s``): the claim is the truck's footprint moving at its planned speed,

    front(t) = x0 + speed (t - t0),   rear(t) = front(t) - length,   t in [t0, t1],

and a start whose own claim would *conflict* with a claim held by another truck is refused
(``target lane reserved``), exactly as a gap that fails the enter thresholds: the truck waits,
brakes or follows as it would for a taken gap. Two claims conflict when they are for the same
lane, their times overlap, and somewhere in the common time the follower's front is less than
``headway_s`` x its speed behind the leader's rear, or the two pass each other (their fronts'
order changes). The footprints move linearly, so the gap is linear in time and its two ends
decide.

Who wins within a step is the caller's order (docs/fleet.md#two-trucks-one-gap-the-reservation-rule):
the trucks act one after the other, the ego first, then the fleet from the front of the road
back, and a claim counts for every truck after it at once. A held claim is released when its
change ends, is cancelled or aborted, or at ``t1``.

Written by hand: a few lines of arithmetic over a handful of claims; no library has this rule.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

__all__ = ["Claim", "conflicts", "first_conflict", "start_claim", "HEADWAY_S"]

HEADWAY_S = 1.0  # the time gap two claims must keep between a follower's front and a leader's rear [s]


@dataclass(frozen=True)
class Claim:
    """A start's claim on its target lane (see the module docstring)."""

    owner: str  # the claiming truck's id [-]
    lane: int  # the target lane [-]
    t0: float  # start [s]
    t1: float  # end of the change plus its settling [s]
    x0: float  # front-bumper station at t0 [m]
    speed: float  # planned speed [m/s]
    length: float  # footprint length [m]

    def front(self, t: float) -> float:
        """Front-bumper station at time ``t`` [m]."""
        return self.x0 + self.speed * (t - self.t0)

    def to_dict(self) -> dict:
        return asdict(self)


def conflicts(a: Claim, b: Claim, headway_s: float = HEADWAY_S) -> bool:
    """Whether two claims of different trucks want the same lane space at the same time."""
    if a.lane != b.lane or a.owner == b.owner:
        return False
    lo, hi = max(a.t0, b.t0), min(a.t1, b.t1)
    if lo > hi:
        return False
    d_lo, d_hi = a.front(lo) - b.front(lo), a.front(hi) - b.front(hi)
    if d_lo * d_hi < 0.0:
        return True  # one passes the other
    for t, d in ((lo, d_lo), (hi, d_hi)):
        lead, foll = (a, b) if d >= 0.0 else (b, a)
        if lead.front(t) - lead.length - foll.front(t) < headway_s * max(foll.speed, 0.0):
            return True
    return False


def first_conflict(claim: Claim, held, headway_s: float = HEADWAY_S) -> Claim | None:
    """The first of the ``held`` claims that ``claim`` conflicts with (None: the space is free)."""
    for other in held:
        if conflicts(claim, other, headway_s):
            return other
    return None


def start_claim(owner: str, lane: int, t: float, x_rear: float, x_front: float, x_end_rear: float, speed: float,
                length: float, after_s: float) -> Claim:
    """The claim of a change started at ``t`` into ``lane``: from the truck's front now until its rear
    axle reaches the path's end ``x_end_rear`` at ``speed``, plus ``after_s`` of settling."""
    v = max(float(speed), 1e-6)
    return Claim(owner, int(lane), float(t), float(t) + (x_end_rear - x_rear) / v + after_s, float(x_front), v,
                 float(length))
