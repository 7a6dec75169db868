"""Lane changes of the ``sumo`` planner, read from SUMO's lateral motion (pure: no SUMO here).

With the ``sumo`` planner SUMO's own lane-change model moves the truck; the loop only sees
where its front bumper is, one lateral offset per step. :class:`SumoChangeTracker` turns
that trace into lane changes, one at a time:

* a change **starts** when the truck leaves the centre of the lane it is in by more than
  ``tol`` (0.05 m) and **ends** when it comes within ``tol`` of another lane's centre, or
  **returns** to the lane it left (an attempt SUMO gave up);
* the **requested** change is the first one that leaves the scenario's origin lane towards
  its target lane (``ego.change_direction``) and reaches the target lane: only it gives the
  ``lane_change_start`` / ``lane_change_end`` events the summary measures; a start towards
  the target that returns gives ``lane_change_abort``;
* every completed movement is a :class:`LaneChange` (``sumo_lane_change`` events), so a run
  that went 1 -> 2 -> 1 -> 0 for a right change reports three changes, and the requested
  one (1 -> 0) with its own duration, not one change of 35 s.

It also says how SUMO is held to the request while its own lane-change model chooses when:
the lanes on the other side of the origin lane are closed to the truck (:func:`closed_lanes`:
to its vehicle class :data:`EGO_LANE_CLASS`, which no other vehicle has), so that no motive of
SUMO's, cooperative ones included, can take it there; SUMO's default lane-change mode (1621)
until the requested change is done and 0 (no change of its own) from then on, so that it
makes only one and never goes past the target lane (:func:`lane_change_mode`). The controller applies both
(``libsumo.vehicle.setVehicleClass``, ``libsumo.lane.setDisallowed``,
``libsumo.vehicle.setLaneChangeMode``; docs/sumo_notes.md#the-sumo-planner).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

__all__ = ["LaneChange", "SumoStep", "SumoChangeTracker", "lane_change_mode", "closed_lanes", "detect_changes",
           "SUMO_DEFAULT_LC_MODE", "EGO_LANE_CLASS", "TOL_M"]

#: SUMO's default lane-change mode: strategic, cooperative, speed gain and keep-right changes unless
#: they conflict with TraCI, TraCI requests honoured, sublane alignment (SUMO docs, "lane change mode")
SUMO_DEFAULT_LC_MODE = 1621
#: the SUMO vehicle class the ``sumo`` planner's truck is given (no other vehicle has it), so that lane
#: permissions can close lanes to the truck alone; only the class changes, every parameter of its type stays
EGO_LANE_CLASS = "custom1"
TOL_M = 0.05  # lateral distance from a lane centre that counts as leaving it / having arrived [m]


def lane_change_mode(done: bool) -> int:
    """SUMO lane-change mode of the ``sumo`` planner's truck.

    Parameters
    ----------
    done : bool
        The requested change has been made.

    Returns
    -------
    int
        SUMO's default (:data:`SUMO_DEFAULT_LC_MODE`: every motive of SUMO's own, which chooses
        when) before; 0 (no change of SUMO's own) once ``done``, so that it makes only one. The
        side is held by the lanes closed to the truck (:func:`closed_lanes`), not by the mode.
    """
    return 0 if done else SUMO_DEFAULT_LC_MODE


def closed_lanes(lanes: int, origin: int, target: int) -> tuple[int, ...]:
    """The lanes closed to the ``sumo`` planner's truck: those on the other side of the origin lane.

    A change to them would leave the origin lane away from the target. The lanes beyond the
    target stay open: the truck reaches them only through the target lane, and once it is there
    SUMO makes no change of its own (:func:`lane_change_mode`); closing them too changed SUMO's
    own choice of the requested change (it moves towards the lane beyond the target as well:
    with it closed, 3 of the 46 changes of the density sweep were not made).

    Parameters
    ----------
    lanes : int
        Lanes of the road.
    origin, target : int
        The requested change's lanes (``ego.lane`` and the target lane, next to it).

    Returns
    -------
    tuple of int
        Lane indices (0 = rightmost), ascending; empty for a left change from lane 0 or a
        right change from the leftmost lane.
    """
    if not (0 <= origin < lanes and 0 <= target < lanes) or abs(origin - target) != 1:
        raise ValueError(f"origin {origin} and target {target} must be two neighbouring lanes of {lanes}")
    return tuple(range(origin + 1, lanes)) if target < origin else tuple(range(origin))


@dataclass(frozen=True)
class LaneChange:
    """One completed lateral movement of the truck: from the centre of ``from_lane`` to that of ``to_lane``
    (``to_lane == from_lane``: it returned). Times SUMO time [s], positions the front bumper's [m]."""

    t_start: float
    t_end: float
    from_lane: int
    to_lane: int
    x_start: float
    x_end: float

    @property
    def returned(self) -> bool:
        return self.to_lane == self.from_lane

    @property
    def direction(self) -> str:
        return "none" if self.returned else ("left" if self.to_lane > self.from_lane else "right")

    def as_event(self) -> dict:
        return {"from_lane": self.from_lane, "to_lane": self.to_lane, "direction": self.direction,
                "start_time": self.t_start, "duration": self.t_end - self.t_start, "distance": self.x_end - self.x_start}


@dataclass
class SumoStep:
    """What one step of the trace gave: the requested change started / ended / was given up, a movement
    completed, a lane-change mode to apply (None: keep the current one)."""

    start: bool = False
    end: bool = False
    abort: bool = False
    finished: LaneChange | None = None
    lc_mode: int | None = None


@dataclass
class SumoChangeTracker:
    """Follows the truck's lateral offset step by step (see the module docstring).

    Parameters
    ----------
    centres : sequence of float
        Lateral offset of every lane's centre, lane 0 first (increasing to the left) [m].
    origin, target : int
        The scenario's lanes of the requested change.
    tol : float
        :data:`TOL_M`.
    """

    centres: Sequence[float]
    origin: int
    target: int
    tol: float = TOL_M
    lane: int = field(init=False)
    changes: list[LaneChange] = field(init=False, default_factory=list)
    done: bool = field(init=False, default=False)
    t_done: float = field(init=False, default=math.nan)
    _moving: tuple | None = field(init=False, default=None)  # (t, x, from_lane, requested)
    _mode_sent: int | None = field(init=False, default=None)

    def __post_init__(self) -> None:
        self.centres = [float(c) for c in self.centres]
        if not (0 <= self.origin < len(self.centres) and 0 <= self.target < len(self.centres)) or self.origin == self.target:
            raise ValueError("origin and target must be two different lanes")
        self.lane = self.origin

    def _arrived(self, y: float) -> int | None:
        k = min(range(len(self.centres)), key=lambda i: abs(y - self.centres[i]))
        return k if abs(y - self.centres[k]) < self.tol else None

    def update(self, t: float, x: float, y: float) -> SumoStep:
        """One step: time [s], front-bumper position along the road and lateral offset [m]."""
        step = SumoStep()
        mode = lane_change_mode(self.done)
        if mode != self._mode_sent:
            step.lc_mode = self._mode_sent = mode
        if self._moving is None:
            off = y - self.centres[self.lane]
            if abs(off) > self.tol:
                towards = self.lane + (1 if off > 0 else -1)
                requested = not self.done and self.lane == self.origin and towards == self.target
                self._moving = (t, x, self.lane, requested)
                step.start = requested
            return step
        k = self._arrived(y)
        t0, x0, came_from, requested = self._moving
        if k is None:
            return step
        self._moving = None
        self.lane = k
        change = LaneChange(t0, t, came_from, k, x0, x)
        self.changes.append(change)
        step.finished = change
        if requested and k == self.target:
            step.end = True
            self.done, self.t_done = True, t
            step.lc_mode = self._mode_sent = lane_change_mode(True)
        elif requested:
            step.abort = True  # back in the origin lane (or past the target: not the change asked for)
        return step


def detect_changes(times: Sequence[float], xs: Sequence[float], ys: Sequence[float], centres: Sequence[float],
                   origin: int, target: int, tol: float = TOL_M) -> tuple[list[LaneChange], LaneChange | None]:
    """Every completed movement of a whole trace and the requested change among them (None: not made)."""
    tr = SumoChangeTracker(centres, origin, target, tol)
    requested = None
    for t, x, y in zip(times, xs, ys):
        step = tr.update(t, x, y)
        if step.end:
            requested = step.finished
    return tr.changes, requested
