"""Lane-change planner: path cluster -> roll-stability boundary -> cost -> chosen path.

The planner of paper sections 3-5. The PSO-optimal B-spline paths (one per weight ratio
w2/w1) are computed offline (:mod:`stplan.cluster`). At planning time each candidate gets
a stability verdict from a pluggable :class:`StabilityBoundary` for the current road
friction, speed and payload, the infeasible ones are dropped, and the feasible one with
the lowest cost J (eq 33, :mod:`stplan.cost`) is chosen.

Boundaries by name (``surrogate``, ``physics``, ``unconstrained``): :mod:`stplan.boundaries`
(re-exported here: :func:`make_boundary`, :func:`default_boundary_name`); an unconstrained
plan is reported as such.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from stplan.boundaries import BOUNDARIES, default_boundary_name, make_boundary
from stplan.boundary import LTR_THRESHOLD, BoundaryVerdict, StabilityBoundary, UnconstrainedBoundary
from stplan.cost import TERMS, CostWeights, cost_terms, normalise_terms, path_integrals, total_cost
from stplan.errors import InputError
from stplan.path import ReferencePath
from stplan.plancheck import CheckResult, PlanCheck, make_check

__all__ = [
    "LTR_THRESHOLD",
    "BoundaryVerdict",
    "StabilityBoundary",
    "UnconstrainedBoundary",
    "BOUNDARIES",
    "make_boundary",
    "default_boundary_name",
    "Candidate",
    "Plan",
    "Planner",
    "SpeedChoice",
    "SpeedSearch",
    "plan",
    "validate_conditions",
]

@dataclass(frozen=True)
class Candidate:
    """One candidate path of a plan with its verdict and cost terms."""

    index: int
    ratio: float  # weight ratio w2/w1 of the PSO fitness [-]
    k1: float  # longitudinal extent of A..C (and D..F) [m]
    k2: float  # longitudinal distance C..D [m]
    length: float  # arc length [m]
    x_length: float  # longitudinal length [m]
    mean_curvature: float  # mean |curvature| [1/m]
    max_curvature: float  # max |curvature| [1/m]
    ltr_max: float  # boundary's LTR_max estimate [-] (NaN if none)
    ltr_upper: float  # value compared with the threshold [-] (NaN if none)
    feasible: bool
    cost_raw: dict  # comfort [m^2/s^5], speed [m], offset [m^2 s], efficiency [s]
    cost: dict  # normalised terms and "total" [-]
    failure_probability: float = float("nan")  # surrogate: estimated P(off path / wheel lift / rollover) [-]; NaN if none
    # the roll model's check of this candidate before it was chosen (stplan.plancheck); None: not checked.
    # A candidate the check rejected is not feasible, whatever the boundary said
    check: CheckResult | None = None

    def to_dict(self) -> dict:
        """JSON-ready dict (the ``stplan plan --json`` candidate layout)."""
        return {
            "index": self.index,
            "ratio": self.ratio,
            "k1": self.k1,
            "k2": self.k2,
            "length": self.length,
            "x_length": self.x_length,
            "mean_curvature": self.mean_curvature,
            "max_curvature": self.max_curvature,
            "ltr_max": _nan_to_none(self.ltr_max),
            "ltr_upper": _nan_to_none(self.ltr_upper),
            "feasible": self.feasible,
            "failure_probability": _nan_to_none(self.failure_probability),
            "physics_check": None if self.check is None else self.check.to_dict(),
            "cost": {k: float(v) for k, v in self.cost.items()},
            "cost_raw": {k: float(v) for k, v in self.cost_raw.items()},
        }


def _nan_to_none(v: float):
    return None if v is None or not np.isfinite(v) else float(v)


@dataclass(frozen=True)
class Plan:
    """Result of one planning call."""

    boundary: str
    threshold: float
    mu: float  # [-]
    speed: float  # [m/s]
    payload_kg: float  # [kg]
    lateral_offset: float  # [m], + = to the left
    candidates: tuple[Candidate, ...]
    chosen: int | None  # index into candidates; None if no candidate is feasible
    weights: CostWeights
    paths: tuple[ReferencePath, ...] = field(repr=False)
    road_curvature: float = 0.0  # road curvature at the change [1/m], + = the road turns left
    speed_choice: "SpeedChoice | None" = None  # set by Planner.plan_speed: why the plan is at this speed
    checked_by: str | None = None  # who checked the chosen candidate before it was chosen ("physics"); None: no check
    checks: tuple[CheckResult, ...] = ()  # the checks of this call, in the order made (the last one passed if chosen)

    @property
    def chosen_path(self) -> ReferencePath | None:
        """The chosen path in the canonical frame, or None if nothing is feasible."""
        return None if self.chosen is None else self.paths[self.chosen]

    @property
    def feasible_count(self) -> int:
        """Number of feasible candidates."""
        return int(sum(c.feasible for c in self.candidates))

    def to_dict(self) -> dict:
        """JSON-ready dict (the ``stplan plan --json`` layout)."""
        return {
            "boundary": self.boundary,
            "threshold": self.threshold,
            "conditions": {"mu": self.mu, "speed_mps": self.speed, "payload_kg": self.payload_kg, "lateral_offset_m": self.lateral_offset,
                           "road_curvature_1_m": self.road_curvature},
            "speed_choice": None if self.speed_choice is None else self.speed_choice.to_dict(),
            "weights": self.weights.as_dict(),
            "candidates": [c.to_dict() for c in self.candidates],
            "chosen": self.chosen,
            "feasible_count": self.feasible_count,
            "checked_by": self.checked_by,
            "plan_check": [c.to_dict() for c in self.checks],
        }


@dataclass(frozen=True)
class SpeedSearch:
    """How :meth:`Planner.plan_speed` looks for a speed at which a lane change is feasible.

    Speeds are tried downwards from the current one in ``step_mps`` steps to ``floor_mps``;
    the first feasible step is then refined by bisection against the infeasible step above it
    to ``resolution_mps``. The floor is a highway's: a truck that would have to slow below it
    to change lanes stays in its lane (it would become the hazard it wants to avoid).
    """

    floor_mps: float = 40.0 / 3.6  # lowest speed proposed [m/s] (40 km/h)
    step_mps: float = 5.0 / 3.6  # coarse step [m/s] (5 km/h)
    resolution_mps: float = 1.0 / 3.6  # bisection resolution [m/s] (1 km/h)

    def __post_init__(self):
        for name in ("floor_mps", "step_mps", "resolution_mps"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError(f"SpeedSearch.{name} must be a positive number, got {v!r}")


@dataclass(frozen=True)
class SpeedChoice:
    """Why a plan is at its speed (the result of :meth:`Planner.plan_speed`).

    ``reason`` is ``"feasible"`` (a candidate is feasible at the requested speed),
    ``"slow_down"`` (none is; ``speed`` is the highest speed found at which one is) or
    ``"none"`` (no candidate is feasible at any speed down to the search floor: do not
    change lanes). ``tried`` lists every (speed [m/s], feasible candidates) evaluated.
    """

    requested: float  # [m/s]
    speed: float | None  # [m/s] the plan's speed; None when reason == "none"
    reason: str
    tried: tuple[tuple[float, int], ...]

    @property
    def reduction(self) -> float:
        """Requested minus proposed speed [m/s] (0 when feasible; NaN when none)."""
        return math.nan if self.speed is None else self.requested - self.speed

    def describe(self) -> str:
        """One line for people."""
        req = self.requested * 3.6
        if self.reason == "feasible":
            return f"feasible at the current speed {req:.1f} km/h"
        if self.reason == "slow_down":
            return (f"no candidate feasible at {req:.1f} km/h; highest feasible speed {self.speed * 3.6:.1f} km/h "
                    f"(slow down by {self.reduction * 3.6:.1f} km/h before the change)")
        low = min(v for v, _ in self.tried) * 3.6
        return f"no candidate feasible at any speed from {req:.1f} down to {low:.1f} km/h: do not change lanes"

    def to_dict(self) -> dict:
        """JSON-ready dict."""
        return {"requested_mps": self.requested, "speed_mps": self.speed, "reason": self.reason,
                "description": self.describe(), "tried": [{"speed_mps": v, "feasible": k} for v, k in self.tried]}


def validate_conditions(mu: float, speed: float, payload_kg: float) -> None:
    """Raise InputError for conditions outside the planner's domain."""
    from stplan.limits import MU, PAYLOAD

    # the speed has no lower bound here: in traffic the truck plans at whatever speed it has slowed to
    MU.check(mu, "mu")
    if not (np.isfinite(speed) and speed > 0.0):
        raise InputError(f"speed must be > 0, got {speed} m/s")
    if not PAYLOAD.contains_si(payload_kg):
        raise InputError(f"payload must be in {PAYLOAD.text()}, got {payload_kg / 1000.0:g} t")


class Planner:
    """Planner over a fixed path cluster; precomputes the speed-independent cost integrals.

    Parameters
    ----------
    cluster : PathCluster, optional
        Candidate paths (the shipped cluster by default).
    boundary : StabilityBoundary or str, optional
        The roll-stability boundary, or its name for :func:`make_boundary`.
        Default ``unconstrained``.
    weights : CostWeights, optional
        Weights of the normalised cost terms.
    check : "auto", bool or PlanCheck
        The plan-level guarantee (:mod:`stplan.plancheck`): the candidate about to be chosen is
        driven in the roll model at the plan's conditions and, if it fails there, the next
        cheapest is checked. ``"auto"`` (default) checks a learnt boundary's choice, not the
        physics or the unconstrained boundary's; ``False`` never checks (the boundary's verdict
        alone, as the candidate-level evaluation measures it).
    """

    def __init__(self, cluster=None, boundary: StabilityBoundary | str | None = None, weights: CostWeights | None = None,
                 check="auto"):
        if cluster is None:
            from stplan.cluster import load_cluster

            cluster = load_cluster()
        if boundary is None:
            boundary = UnconstrainedBoundary()
        elif isinstance(boundary, str):
            boundary = make_boundary(boundary)
        self.cluster = cluster
        self.boundary = boundary
        self.checker: PlanCheck | None = make_check(check, boundary)
        self.weights = weights or CostWeights()
        self.paths: tuple[ReferencePath, ...] = tuple(cluster.paths())
        self._mirrored: tuple[ReferencePath, ...] | None = None
        self.integrals = path_integrals(self.paths)
        self.ratios = np.asarray(cluster.ratios, dtype=float)
        c = cluster
        cols = (self.ratios, c.k1, c.k2, c.length, self.integrals.x_length, c.mean_curvature, c.max_curvature)
        # per candidate (ratio, k1, k2, length, x_length, mean and max curvature) as Python floats
        self._static = list(zip(*(np.asarray(a, dtype=float).tolist() for a in cols)))

    def _paths_for(self, lateral_offset: float) -> tuple[ReferencePath, ...]:
        base = float(self.paths[0].lateral_offset)
        if np.isclose(lateral_offset, base):
            return self.paths
        if np.isclose(lateral_offset, -base):
            if self._mirrored is None:
                self._mirrored = tuple(p.mirrored() for p in self.paths)
            return self._mirrored
        raise InputError(f"lateral offset {lateral_offset} m is not +/- the cluster's {base} m")

    def _candidates(self, n: int, verdict: BoundaryVerdict, feasible, raw: dict, norm: dict, total,
                    checks: dict[int, CheckResult]) -> tuple:
        """The plan's candidates (lists instead of per-element numpy indexing: a plan call is on the co-simulation's step)."""
        ltr, upper = np.asarray(verdict.ltr_max, dtype=float).tolist(), np.asarray(verdict.upper, dtype=float).tolist()
        p = verdict.failure_probability
        p_fail = [math.nan] * n if p is None else np.asarray(p, dtype=float).tolist()
        feas, tot = feasible.tolist(), np.asarray(total, dtype=float).tolist()
        raw_l, norm_l = _column_lists(raw), _column_lists(norm)
        return tuple(
            Candidate(index=i, ratio=r, k1=k1, k2=k2, length=length, x_length=xl, mean_curvature=mk, max_curvature=xk,
                      ltr_max=ltr[i], ltr_upper=upper[i], feasible=feas[i],
                      cost_raw={k: raw_l[k][i] for k in TERMS},
                      cost={**{k: norm_l[k][i] for k in TERMS}, "total": tot[i]}, failure_probability=p_fail[i],
                      check=checks.get(i))
            for i, (r, k1, k2, length, xl, mk, xk) in zip(range(n), self._static)
        )

    def plan(self, mu: float, speed: float, payload_kg: float, lateral_offset: float | None = None,
             road_curvature: float = 0.0, check: bool = True) -> Plan:
        """Plan a lane change.

        Parameters
        ----------
        mu : float
            Road friction coefficient [-], in stplan.limits.MU ([0.05, 1.2]).
        speed : float
            Truck speed [m/s] (the intended speed v_r of eq 30).
        payload_kg : float
            Semitrailer payload [kg], in [0, 40 000].
        lateral_offset : float, optional
            Signed lateral offset of the target lane centre [m] (+ = left). Default: the
            cluster's (one lane to the left).
        road_curvature : float or sequence of float
            Signed curvature of the road at the change [1/m] (+ = the road turns left);
            0 = straight (docs/road.md). Several values (the range of curvature the change
            will cover, e.g. on a clothoid) make a candidate feasible only where it is
            feasible at every one of them. The cost is the same on every road (it is taken
            along the lane, in the road frame); the roll boundary sees the curve.
        check : bool
            Apply the planner's plan-level check (``Planner(check=...)``) to the choice. False:
            the caller checks the candidate it commits itself (:meth:`check_candidate`).

        Returns
        -------
        Plan
            Every candidate with geometry, verdict and cost terms, and the chosen index.
        """
        validate_conditions(mu, speed, payload_kg)
        paths = self.paths if lateral_offset is None else self._paths_for(lateral_offset)
        verdict = self._verdict(mu, speed, payload_kg, float(paths[0].lateral_offset), road_curvature)
        feasible = np.array(verdict.feasible, dtype=bool)  # a copy: the check may reject some
        raw = cost_terms(self.integrals, float(speed))
        norm = normalise_terms(raw, feasible)
        total = total_cost(norm, self.weights)
        # the surrogate hands conditions outside its training ranges to its fallback: name who judged
        judged_by = getattr(self.boundary, "last_used", None) or self.boundary.name
        checker = self.checker_for(judged_by) if check else None
        chosen, checks = _checked_choice(feasible, total, None if checker is None else lambda i: self._check(
            i, mu, speed, payload_kg, float(paths[0].lateral_offset), road_curvature, checker))
        candidates = self._candidates(len(paths), verdict, feasible, raw, norm, total, {c.index: c for c in checks})
        return Plan(
            boundary=judged_by,
            threshold=float(self.boundary.threshold),
            mu=float(mu),
            speed=float(speed),
            payload_kg=float(payload_kg),
            lateral_offset=float(paths[0].lateral_offset),
            candidates=candidates,
            chosen=chosen,
            weights=self.weights,
            paths=paths,
            road_curvature=_signed_max(road_curvature),
            checked_by=None if checker is None else "physics",
            checks=checks,
        )

    def checker_for(self, judged_by: str) -> PlanCheck | None:
        """The plan-level check that applies to a plan whose candidates ``judged_by`` judged (``Plan.boundary``).

        None without a check, and when the physics boundary judged every candidate already (the
        surrogate's fallback, outside its training ranges): the check would drive the same runs again.
        """
        return None if judged_by == "physics" else self.checker

    def check_candidate(self, index: int, mu: float, speed: float, payload_kg: float, lateral_offset: float | None = None,
                        road_curvature: float = 0.0) -> CheckResult | None:
        """The roll model's check of candidate ``index`` at these conditions (memoised); None without a check.

        For a caller that commits another feasible candidate than the plan's cheapest (the traffic
        policy takes the cheapest one that fits the gap): the plan-level guarantee then holds for
        the one it commits.
        """
        if self.checker is None:
            return None
        offset = float(self.paths[0].lateral_offset) if lateral_offset is None else float(lateral_offset)
        return self._check(int(index), mu, speed, payload_kg, offset, road_curvature, self.checker)

    def _check(self, index: int, mu: float, speed: float, payload_kg: float, lateral_offset: float, road_curvature,
               checker: PlanCheck) -> CheckResult:
        """Drive canonical candidate ``index`` at the plan's conditions (curvatures in its own frame, as :meth:`_verdict`)."""
        sign = math.copysign(1.0, lateral_offset)
        kappas = sorted({sign * _curvature(k) for k in _values(road_curvature)})
        return checker.check(self.paths[index], index, float(mu), float(speed), float(payload_kg), kappas)

    def _verdict(self, mu: float, speed: float, payload_kg: float, lateral_offset: float, road_curvature: float) -> BoundaryVerdict:
        """The boundary's verdict on the canonical (left-changing) paths.

        Stability is mirror-symmetric, so the boundary always sees the canonical paths; a
        change to the right in a right-hand curve is the mirror of a change to the left in a
        left-hand curve, so the curvature is handed over in the canonical paths' frame. On a
        straight road the boundary is called without the keyword (any boundary works there).
        """
        args = (self.paths, self.ratios, float(mu), float(speed), float(payload_kg))
        kappas = sorted({_curvature(k) for k in _values(road_curvature)})
        sign = math.copysign(1.0, lateral_offset)
        verdicts = [self.boundary.evaluate(*args) if k == 0.0 else self.boundary.evaluate(*args, road_curvature=sign * k)
                    for k in kappas]
        return verdicts[0] if len(verdicts) == 1 else _worst(verdicts)

    def plan_speed(self, mu: float, speed: float, payload_kg: float, lateral_offset: float | None = None,
                   road_curvature: float = 0.0, search: SpeedSearch | None = None) -> Plan:
        """Plan at the highest speed (at most ``speed``) at which a candidate is feasible.

        Speed is part of the plan (docs/road.md#speed-as-part-of-the-plan): when no
        candidate is feasible at the current speed (in a curve, on a low-friction road),
        the truck can slow down to one at which a candidate is, or not change lanes.
        The returned plan is at the chosen speed, or at the requested speed with no chosen
        candidate when there is none; its ``speed_choice`` says which and why.

        Parameters are those of :meth:`plan`; ``search`` sets the floor and steps
        (:class:`SpeedSearch`).
        """
        search = search or SpeedSearch()
        tried: list[tuple[float, int]] = []

        def at(v: float) -> Plan:
            p = self.plan(mu, v, payload_kg, lateral_offset=lateral_offset, road_curvature=road_curvature)
            tried.append((float(v), p.feasible_count))
            return p

        first = at(speed)
        if first.chosen is not None:
            return replace(first, speed_choice=SpeedChoice(float(speed), float(speed), "feasible", tuple(tried)))
        found, above = None, float(speed)
        for v in _descending(float(speed), search):
            p = at(v)
            if p.chosen is not None:
                found = p
                break
            above = v
        if found is None:
            return replace(first, speed_choice=SpeedChoice(float(speed), None, "none", tuple(tried)))
        lo = found.speed
        while above - lo > search.resolution_mps:
            mid = 0.5 * (lo + above)
            p = at(mid)
            if p.chosen is not None:
                found, lo = p, mid
            else:
                above = mid
        return replace(found, speed_choice=SpeedChoice(float(speed), float(found.speed), "slow_down", tuple(tried)))


def _checked_choice(feasible: np.ndarray, total, check) -> tuple[int | None, tuple]:
    """The cheapest feasible candidate that passes ``check(index)``, and the checks made (cheapest first).

    A candidate the check rejects is set infeasible in ``feasible`` (in place); with ``check``
    None the cheapest feasible candidate is chosen unchecked.
    """
    if not feasible.any():
        return None, ()
    masked = np.where(feasible, np.asarray(total, dtype=float), np.inf)
    if check is None:
        return int(np.argmin(masked)), ()
    checks = []
    for i in np.argsort(masked, kind="stable").tolist():
        if not feasible[i]:
            break
        res = check(i)
        checks.append(res)
        if res.ok:
            return i, tuple(checks)
        feasible[i] = False
    return None, tuple(checks)


def _values(road_curvature) -> list[float]:
    """One curvature or several as a list of floats (a plain number needs no numpy: a plan call is on the SUMO step)."""
    if isinstance(road_curvature, (int, float)):
        return [float(road_curvature)]
    return np.atleast_1d(np.asarray(road_curvature, dtype=float)).tolist()


def _signed_max(road_curvature) -> float:
    """The curvature of largest magnitude (with its sign) of one value or several."""
    return max(_values(road_curvature), key=abs)


def _curvature(k: float) -> float:
    if not math.isfinite(k):
        raise InputError(f"road curvature must be a finite number, got {k!r} 1/m")
    return float(k)


def _worst(verdicts: list[BoundaryVerdict]) -> BoundaryVerdict:
    """One verdict over several road curvatures: feasible only where every one is, the largest estimates."""
    ltr = np.max([np.asarray(v.ltr_max, dtype=float) for v in verdicts], axis=0)
    upper = np.max([np.asarray(v.upper, dtype=float) for v in verdicts], axis=0)
    feasible = np.logical_and.reduce([np.asarray(v.feasible, dtype=bool) for v in verdicts])
    probs = [v.failure_probability for v in verdicts if v.failure_probability is not None]
    p = None if not probs else np.max([np.asarray(q, dtype=float) for q in probs], axis=0)
    return BoundaryVerdict(ltr_max=ltr, upper=upper, feasible=feasible, failure_probability=p)


def _descending(speed: float, search: SpeedSearch) -> list[float]:
    """Coarse speeds below ``speed`` down to the floor (the floor itself last)."""
    out, v = [], speed - search.step_mps
    while v > search.floor_mps + 1e-9:
        out.append(v)
        v -= search.step_mps
    if speed > search.floor_mps:
        out.append(search.floor_mps)
    return out


def _column_lists(d: dict) -> dict:
    return {k: np.asarray(v, dtype=float).tolist() for k, v in d.items()}


def plan(mu: float, speed: float, payload_kg: float, cluster=None, boundary: StabilityBoundary | str | None = None,
         weights: CostWeights | None = None, lateral_offset: float | None = None, road_curvature: float = 0.0,
         check="auto") -> Plan:
    """One-shot planning call (builds a :class:`Planner`; reuse a Planner in loops)."""
    return Planner(cluster=cluster, boundary=boundary, weights=weights, check=check).plan(
        mu, speed, payload_kg, lateral_offset=lateral_offset, road_curvature=road_curvature)
