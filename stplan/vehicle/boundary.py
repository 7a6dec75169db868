"""Physics roll-stability boundary: simulate every candidate path closed-loop with the yaw-roll model.

:class:`PhysicsBoundary` implements :class:`stplan.boundary.StabilityBoundary`. For each
candidate it runs the default preview driver along the path at the given friction, speed and
payload (one batched call, :func:`stplan.vehicle.simulate_lane_changes`) and takes the run's
``ltr_max`` = largest of the tractor, trailer and whole-vehicle max |LTR| (docs/paper_readings.md#r9-ltr: the
boundary keeps the largest, the conservative reading of eq 17; the whole-vehicle value is
reported beside it everywhere), 1 for a
run that rolled over, jackknifed or did not follow the path (rear-axle cross-track error above
:data:`stplan.boundary.TRACKING_LIMIT_M`, status ``off_path``: with saturated tyres LTR stays low
while the truck slides off its lane). A candidate is feasible iff the run ended "ok" and
``ltr_max < threshold`` (0.9). ``upper`` is the estimate itself (the simulation is the
reference, there is no model error margin to add). Stability is symmetric, so the planner
passes the canonical (left) paths; on a curve it passes the road curvature in their frame
(``road_curvature``, + = the curve turns the way the candidate changes: a change to the inside),
and each candidate is driven on that circular road.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from stplan.boundary import LTR_THRESHOLD, BoundaryVerdict
from stplan.vehicle.driver import DEFAULT_DRIVER, DriverConfig
from stplan.vehicle.simulate import DT, BatchResult, simulate_lane_changes

__all__ = ["PhysicsBoundary"]


@dataclass(frozen=True)
class PhysicsBoundary:
    """Roll-stability boundary from closed-loop simulation of every candidate."""

    driver: DriverConfig = DEFAULT_DRIVER  # the same driver for every planner compared
    threshold: float = LTR_THRESHOLD  # boundary on LTR_max [-]
    dt: float = DT  # integration step [s]
    name: str = "physics"
    payload_cg_m: float | None = None  # payload CG height above ground [m]; None: the default payload rule

    def simulate(self, paths: Sequence, mu: float, speed: float, payload_kg: float, road_curvature: float = 0.0) -> BatchResult:
        """The batch of closed-loop runs behind :meth:`evaluate` (summaries only)."""
        return simulate_lane_changes(list(paths), speed, mu, payload_kg, driver=self.driver, dt=self.dt, keep_series=False,
                                     payload_cg_m=self.payload_cg_m, road_curvature=float(road_curvature))

    def evaluate(self, paths: Sequence, ratios: np.ndarray, mu: float, speed: float, payload_kg: float,
                 road_curvature: float = 0.0) -> BoundaryVerdict:
        """LTR_max and verdict per candidate at ``mu`` [-], ``speed`` [m/s], ``payload_kg`` [kg].

        ``road_curvature`` [1/m]: each candidate is driven on a circular road of this signed
        curvature in the candidate's own frame (+ = the road turns left; a candidate with
        ``lateral_offset > 0`` changes to the left, so with ``road_curvature > 0`` it changes to
        the inside of the curve); 0 = the straight road. The run starts in steady cornering.
        """
        return self.verdict(self.simulate(paths, mu, speed, payload_kg, road_curvature))

    def verdict(self, res: BatchResult) -> BoundaryVerdict:
        """The boundary's verdict on runs it simulated (:meth:`simulate`): LTR_max below the threshold and status ok."""
        ltr = np.asarray(res.ltr_max, dtype=float)
        feasible = (ltr < self.threshold) & (res.status == "ok")
        return BoundaryVerdict(ltr_max=ltr, upper=ltr.copy(), feasible=np.asarray(feasible, dtype=bool))
