"""Roll-stability boundary interface shared by the planner and the boundary implementations.

Kept free of heavy imports (no torch, no path geometry) so that any boundary
implementation can import it; :mod:`stplan.planner` re-exports everything here.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, Sequence, runtime_checkable

import numpy as np

if TYPE_CHECKING:  # geometry only for the annotation: this module stays import-light
    from stplan.path import ReferencePath

__all__ = ["LTR_THRESHOLD", "TRACKING_LIMIT_M", "BoundaryVerdict", "StabilityBoundary", "UnconstrainedBoundary"]

LTR_THRESHOLD = 0.9  # roll-stability boundary on LTR_max (paper section 4) [-]
# A candidate the truck cannot follow is outside the boundary whatever its LTR: when friction
# saturates, LTR stays low while the truck slides off the path. 0.5 m of rear-axle cross-track
# error keeps a 2.55 m wide truck inside its 3.75 m lane (0.6 m each side).
TRACKING_LIMIT_M = 0.5  # largest admissible path-following error of the rear-axle centre [m]


@dataclass(frozen=True)
class BoundaryVerdict:
    """Stability verdict for a set of candidates (arrays, one entry per candidate).

    Attributes
    ----------
    ltr_max : ndarray
        Estimate of the maximum LTR over the manoeuvre [-]; NaN if not estimated.
    upper : ndarray
        The value compared with the threshold: the estimate itself, or a conservative
        upper bound of it (surrogate + conformal margin) [-]; NaN if not estimated.
    feasible : ndarray of bool
        Candidate inside the roll-stability boundary.
    failure_probability : ndarray or None
        Estimated probability that the truck cannot follow the candidate or does not stay
        upright (surrogate boundary only) [-].
    """

    ltr_max: np.ndarray
    upper: np.ndarray
    feasible: np.ndarray
    failure_probability: np.ndarray | None = None


@runtime_checkable
class StabilityBoundary(Protocol):
    """A roll-stability boundary: LTR_max estimate and verdict per candidate path."""

    name: str
    threshold: float

    def evaluate(
        self,
        paths: Sequence[ReferencePath],
        ratios: np.ndarray,
        mu: float,
        speed: float,
        payload_kg: float,
        road_curvature: float = 0.0,
    ) -> BoundaryVerdict:
        """Estimate LTR_max of each candidate at friction ``mu`` [-], ``speed`` [m/s], payload [kg].

        ``road_curvature`` [1/m] is the signed curvature of the road in the candidates' own
        frame: + = the road turns left, so a candidate with ``lateral_offset > 0`` (a change to
        the left) changes to the inside of the curve; 0 = a straight road.
        """
        ...


@dataclass(frozen=True)
class UnconstrainedBoundary:
    """No roll-stability boundary: every candidate is feasible, LTR not estimated."""

    name: str = "unconstrained"
    threshold: float = LTR_THRESHOLD

    def evaluate(self, paths, ratios, mu, speed, payload_kg, road_curvature: float = 0.0) -> BoundaryVerdict:
        n = len(paths)
        nan = np.full(n, np.nan)
        return BoundaryVerdict(ltr_max=nan, upper=nan.copy(), feasible=np.ones(n, dtype=bool))
