"""Roll-checked evasive paths: the candidates of an emergency lane change, braking and steering together.

An evasion is planned from the truck's state at the moment braking alone is found not to
be enough: the truck is at speed ``v`` and braking (or about to brake) at the deceleration
demand ``decel``. Each candidate is a quintic lateral transition (the Werling-style
polynomial of :func:`stplan.transitions.quintic_transition`) from the truck's current lateral
state to the centre of the adjacent lane, over a few short durations of travel; each is
driven by a copy of the roll model with the same brake demand held throughout (its speed
falls as it would in the manoeuvre), and admitted only if every LTR stays below the
boundary, the rear axle within the tracking limit and the model in its ``ok`` status (no
wheel lift at the boundary, no jackknife, no loss of the path). The shipped lane-change
cluster is planned for comfort at 90-120 m of path; an evasion needs 35-80 m, so these
candidates are made here rather than taken from the cluster (``docs/traffic_policy.md``).

Written by hand: a loop over a few what-if runs of the project's own roll model; no library
plans an emergency manoeuvre for an articulated vehicle with its roll dynamics.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from stplan.traffic import PathOption, PlanResult

from stplan.transitions import quintic_transition, with_straight_tail

__all__ = ["EVASION_DURATIONS_S", "EvasionCheck", "EvasionPaths"]

#: lengths of the evasive candidates, in seconds of travel at the speed the evasion starts at:
#: 2 s is about the shortest a 40 t truck turns into the next lane at 100 km/h below the roll
#: boundary on a dry road (shorter ones lift a wheel), 4 s the longest worth trying (by then
#: braking would have stopped it from most of the gaps that need an evasion)
EVASION_DURATIONS_S = (2.0, 2.5, 3.0, 3.5, 4.0)
_MIN_LENGTH_M = 12.0  # no candidate shorter than this, also at low speed [m]
_SETTLE_S = 2.0  # simulated time after the path ends (the trailer's roll settles) [s]


@dataclass(frozen=True)
class EvasionCheck:
    """The roll model's verdict on one evasive candidate."""

    duration_s: float  # [s] of travel at the start speed
    length_m: float  # [m]
    ltr_max: float  # [-], the largest of tractor, trailer and whole vehicle
    cross_track_m: float  # largest rear-axle path error [m]
    articulation_max: float  # largest |articulation| [rad]
    speed_end: float  # speed at the end of the check [m/s]
    status: str  # the model's status at the end
    feasible: bool

    def to_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


class EvasionPaths:
    """Callable ``(truck model, y_goal, decel) -> PlanResult`` of roll-checked evasive paths.

    Parameters
    ----------
    threshold : float
        LTR boundary on max(|LTR tractor|, |trailer|, |whole vehicle|) [-].
    tracking_limit : float
        Largest rear-axle cross-track error [m].
    step : float
        Step of the what-if runs [s] (the SUMO step).
    road : stplan.road.RoadReference, optional
        The road's reference line on a curved road (paths are offsets over its stations).
    durations : tuple of float
        Candidate lengths in seconds of travel at the start speed (shortest first).
    """

    def __init__(self, threshold: float, tracking_limit: float, step: float = 0.05, road=None,
                 durations: tuple[float, ...] = EVASION_DURATIONS_S):
        self.threshold = float(threshold)
        self.tracking_limit = float(tracking_limit)
        self.step = float(step)
        self.road = road
        self.durations = tuple(durations)

    def __call__(self, model, y_goal: float, decel: float) -> PlanResult:
        """Every feasible evasive path from ``model``'s state to the offset ``y_goal`` [m], shortest first.

        ``model`` is a :class:`stplan.vehicle.TruckModel` in the truck's current state (never
        changed: each check drives a copy); ``decel`` the brake demand held through the
        manoeuvre [m/s^2]. The options' paths are in the world (road) frame, starting at the
        rear axle's current station; their ``cost`` is the duration. The result's
        ``info["evasion_candidates"]`` holds the verdict on every candidate tried (feasible or
        not), which the policy puts into its ``evasion_start`` event.
        """
        st = model.state()
        x0 = st.x if self.road is None else st.station
        y0 = st.y if self.road is None else st.offset
        v = max(st.speed, 1.0)
        slope = math.tan(st.heading) if self.road is None else 0.0
        options, tried = [], []
        for dur in self.durations:
            length = max(dur * v, _MIN_LENGTH_M)
            path = quintic_transition(x0, y0, slope, 0.0, y_goal, length, name="evasion")
            check = self._check(model, path, dur, length, decel, v)
            tried.append(check.to_dict())
            if check.feasible:
                options.append(PathOption.of(len(options), path, dur))
        reason = "" if options else "no evasive path inside the roll-stability boundary"
        return PlanResult(v, 0.0, tuple(options), reason, {"evasion_candidates": tried})

    def _check(self, model, path, dur: float, length: float, decel: float, v0: float) -> EvasionCheck:
        """Drive a copy of ``model`` (at ``v0`` [m/s]) along ``path`` braking at ``decel``; its extremes and verdict."""
        twin = model.copy()
        if self.road is None:
            twin.set_path(with_straight_tail(path))
        else:
            twin.set_path(with_straight_tail(path), road=self.road)
        horizon = length / v0 + _SETTLE_S
        ltr = xt = gam = 0.0
        st = twin.state()
        for _ in range(max(int(math.ceil(horizon / self.step)), 1)):
            st = twin.advance(self.step, decel=decel) if decel > 0.0 and st.speed > 1.0 else twin.advance(self.step)
            ltr = max(ltr, abs(st.ltr_tractor), abs(st.ltr_trailer), abs(st.ltr_total))
            xt = max(xt, abs(st.cross_track))
            gam = max(gam, abs(st.articulation))
            if st.status != "ok" or ltr >= self.threshold or xt > self.tracking_limit:
                break
        ok = st.status == "ok" and ltr < self.threshold and xt <= self.tracking_limit
        return EvasionCheck(dur, length, min(ltr, 1.0), xt, gam, st.speed, st.status, ok)
