"""Lane-change planner: path cluster -> roll-stability boundary -> cost -> chosen path.

The planner of paper sections 3-5. The PSO-optimal B-spline paths (one per weight ratio
w2/w1) are computed offline (:mod:`stplan.cluster`). At planning time each candidate gets
a stability verdict from a pluggable :class:`StabilityBoundary` for the current road
friction, speed and payload, the infeasible ones are dropped, and the feasible one with
the lowest cost J (eq 33, :mod:`stplan.cost`) is chosen.

Boundaries (``make_boundary(name)``):

* ``surrogate`` - the Transformer surrogate of LTR_max with a conformal upper bound
  (:mod:`stplan.stability`), the paper's method;
* ``physics`` - every candidate simulated closed loop by the embedded roll model
  (:mod:`stplan.vehicle.boundary`), exact but slower;
* ``unconstrained`` - no roll boundary at all (the ablation ``stplan-unconstrained``);
  reported as such in every plan.
"""
from __future__ import annotations

import importlib
import math
from dataclasses import dataclass, field

import numpy as np

from stplan.boundary import LTR_THRESHOLD, BoundaryVerdict, StabilityBoundary, UnconstrainedBoundary
from stplan.cost import TERMS, CostWeights, cost_terms, normalise_terms, path_integrals, total_cost
from stplan.errors import InputError
from stplan.path import ReferencePath

__all__ = [
    "LTR_THRESHOLD",
    "BoundaryVerdict",
    "StabilityBoundary",
    "UnconstrainedBoundary",
    "BOUNDARIES",
    "make_boundary",
    "Candidate",
    "Plan",
    "Planner",
    "plan",
    "validate_conditions",
]

# name -> "module:factory"; imported lazily so that the planner does not pull torch in
# unless the surrogate is asked for.
BOUNDARIES: dict[str, str] = {
    "surrogate": "stplan.stability.boundary:SurrogateBoundary",
    "physics": "stplan.vehicle.boundary:PhysicsBoundary",
    "unconstrained": "stplan.boundary:UnconstrainedBoundary",
}


def make_boundary(name: str, **kwargs) -> StabilityBoundary:
    """Build a boundary by name (``surrogate``, ``physics`` or ``unconstrained``)."""
    try:
        target = BOUNDARIES[name]
    except KeyError:
        raise InputError(f"unknown boundary {name!r}; choose one of {', '.join(BOUNDARIES)}") from None
    module_name, attr = target.split(":")
    factory = getattr(importlib.import_module(module_name), attr)
    return factory(**kwargs)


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
            "conditions": {"mu": self.mu, "speed_mps": self.speed, "payload_kg": self.payload_kg, "lateral_offset_m": self.lateral_offset},
            "weights": self.weights.as_dict(),
            "candidates": [c.to_dict() for c in self.candidates],
            "chosen": self.chosen,
            "feasible_count": self.feasible_count,
        }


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
    """

    def __init__(self, cluster=None, boundary: StabilityBoundary | str | None = None, weights: CostWeights | None = None):
        if cluster is None:
            from stplan.cluster import load_cluster

            cluster = load_cluster()
        if boundary is None:
            boundary = UnconstrainedBoundary()
        elif isinstance(boundary, str):
            boundary = make_boundary(boundary)
        self.cluster = cluster
        self.boundary = boundary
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

    def _candidates(self, n: int, verdict: BoundaryVerdict, feasible, raw: dict, norm: dict, total) -> tuple:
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
                      cost={**{k: norm_l[k][i] for k in TERMS}, "total": tot[i]}, failure_probability=p_fail[i])
            for i, (r, k1, k2, length, xl, mk, xk) in zip(range(n), self._static)
        )

    def plan(self, mu: float, speed: float, payload_kg: float, lateral_offset: float | None = None) -> Plan:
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

        Returns
        -------
        Plan
            Every candidate with geometry, verdict and cost terms, and the chosen index.
        """
        validate_conditions(mu, speed, payload_kg)
        paths = self.paths if lateral_offset is None else self._paths_for(lateral_offset)
        # stability is symmetric left/right, so the boundary always sees the canonical paths
        verdict = self.boundary.evaluate(self.paths, self.ratios, float(mu), float(speed), float(payload_kg))
        feasible = np.asarray(verdict.feasible, dtype=bool)
        raw = cost_terms(self.integrals, float(speed))
        norm = normalise_terms(raw, feasible)
        total = total_cost(norm, self.weights)
        chosen = None
        if feasible.any():
            masked = np.where(feasible, total, np.inf)
            chosen = int(np.argmin(masked))
        candidates = self._candidates(len(paths), verdict, feasible, raw, norm, total)
        return Plan(
            # the surrogate hands conditions outside its training ranges to its fallback: name who judged
            boundary=getattr(self.boundary, "last_used", None) or self.boundary.name,
            threshold=float(self.boundary.threshold),
            mu=float(mu),
            speed=float(speed),
            payload_kg=float(payload_kg),
            lateral_offset=float(paths[0].lateral_offset),
            candidates=candidates,
            chosen=chosen,
            weights=self.weights,
            paths=paths,
        )


def _column_lists(d: dict) -> dict:
    return {k: np.asarray(v, dtype=float).tolist() for k, v in d.items()}


def plan(mu: float, speed: float, payload_kg: float, cluster=None, boundary: StabilityBoundary | str | None = None, weights: CostWeights | None = None, lateral_offset: float | None = None) -> Plan:
    """One-shot planning call (builds a :class:`Planner`; reuse a Planner in loops)."""
    return Planner(cluster=cluster, boundary=boundary, weights=weights).plan(mu, speed, payload_kg, lateral_offset=lateral_offset)


def default_boundary_name() -> str:
    """``surrogate`` when a trained surrogate ships with the package, else ``unconstrained``."""
    try:
        from stplan.stability import shipped_model_available  # noqa: PLC0415 - optional, heavy
    except ImportError:
        return "unconstrained"
    return "surrogate" if shipped_model_available() else "unconstrained"
