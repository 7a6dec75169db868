"""Multi-objective path cost of paper section 5 (eq 29-33).

Reading taken (docs/paper_readings.md#r8-cost), for a candidate lane-change path y(x) of the
tractor rear-axle centre driven at the intended speed ``v_r``:

* The candidate is driven with constant longitudinal (road-direction) speed
  ``x_dot = v_r``, as in Frenet/Werling lane-change sampling. Then ``t = x / v_r``,
  ``y_dot = v_r y'``, ``y_ddd = v_r**3 y'''`` and the longitudinal jerk is zero.
  (The other possible reading, constant speed along the path, makes eq 30 vanish for
  every candidate; this one keeps every term informative.)
* eq 29, comfort: ``J_c = integral of (x_ddd**2 + y_ddd**2) dt = v_r**5 * integral y'''(x)**2 dx``
  [m^2 s^-5]. The paper writes the integrand without the square and with second
  derivatives; the integral of a signed jerk over a lane change is ~0, so the square
  of the jerk (the standard comfort functional) is used.
* eq 30, speed keeping: ``J_e = integral |v_r - sqrt(x_dot**2 + y_dot**2)| dt
  = integral (sqrt(1 + y'**2) - 1) dx`` [m] (speed independent).
* eq 31, offset: ``J_r = integral (y - y_r)**2 dt = (1/v_r) integral (y - y_r)**2 dx``
  [m^2 s], y_r the target-lane centreline.
* eq 32, efficiency: ``J_t = t_e - t_0 = x_length / v_r`` [s].
* eq 33: ``J = k_c J_c + k_e J_e + k_r J_r + k_t J_t``. The paper gives no weights. The
  terms have different units, so each is divided by its largest value over the
  *feasible* candidates (so every normalised term lies in [0, 1] and no term
  dominates by its units) before the weights (default 1 each, recorded in every plan)
  are applied.

On a curved road the candidate is the offset profile ``d(s)`` along the road (its x read as
the station s, its y as the offset d) and the same integrals are taken over it: the cost is
computed in the road frame and ranks the manoeuvre relative to the lane; the road's own
curvature is common to every candidate and is the roll boundary's business (docs/road.md).

The geometric integrals do not depend on the speed; they are computed once per path
(:func:`path_integrals`) and scaled per call (:func:`cost_terms`), so ranking a whole
path cluster costs microseconds.
"""
from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Sequence

import numpy as np

from stplan.path import ReferencePath

__all__ = ["CostWeights", "PathIntegrals", "path_integrals", "cost_terms", "normalise_terms", "total_cost", "TERMS"]

TERMS = ("comfort", "speed", "offset", "efficiency")


@dataclass(frozen=True)
class CostWeights:
    """Weights k of eq 33, applied to the normalised terms [-]."""

    comfort: float = 1.0  # k1 = k2 of eq 29 (lateral and longitudinal jerk)
    speed: float = 1.0  # k3 of eq 30
    offset: float = 1.0  # k4 of eq 31
    efficiency: float = 1.0  # k5 of eq 32

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if not np.isfinite(v) or v < 0:
                raise ValueError(f"cost weight {f.name} must be finite and >= 0, got {v}")
        if all(getattr(self, f.name) == 0 for f in fields(self)):
            # every candidate would cost 0: the "choice" would be the first feasible one, silently
            raise ValueError("at least one cost weight must be > 0 (all four are 0: no candidate would be better than another)")

    def as_dict(self) -> dict[str, float]:
        """The weights as a plain dict."""
        return {f.name: float(getattr(self, f.name)) for f in fields(self)}


@dataclass(frozen=True)
class PathIntegrals:
    """Speed-independent integrals of candidate paths (arrays, one entry per path)."""

    jerk_sq: np.ndarray  # integral of y'''(x)^2 dx [m^-3]
    speed_dev: np.ndarray  # integral of (sqrt(1 + y'^2) - 1) dx [m]
    offset_sq: np.ndarray  # integral of (y - y_r)^2 dx [m^3]
    x_length: np.ndarray  # longitudinal length of the manoeuvre [m]


def _trapezoid(f: np.ndarray, x: np.ndarray) -> float:
    return float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(x)))


def path_integrals(paths: Sequence[ReferencePath]) -> PathIntegrals:
    """Compute the speed-independent cost integrals of each path.

    Parameters
    ----------
    paths : sequence of ReferencePath
        Candidate paths in the canonical frame (start at y = 0, end on the target lane
        centre ``y_r = lateral_offset``).

    Returns
    -------
    PathIntegrals
        One entry per path.
    """
    jerk, sdev, off, xlen = [], [], [], []
    for p in paths:
        x = np.asarray(p.x, dtype=float)
        slope = np.tan(np.asarray(p.heading, dtype=float))
        # y'' from the analytic curvature, y''' by differencing it once on the dense grid
        ypp = np.asarray(p.curvature, dtype=float) * (1.0 + slope**2) ** 1.5
        yppp = np.gradient(ypp, x)
        y_r = float(p.y[-1])
        jerk.append(_trapezoid(yppp**2, x))
        sdev.append(_trapezoid(np.sqrt(1.0 + slope**2) - 1.0, x))
        off.append(_trapezoid((np.asarray(p.y) - y_r) ** 2, x))
        xlen.append(float(x[-1] - x[0]))
    return PathIntegrals(np.array(jerk), np.array(sdev), np.array(off), np.array(xlen))


def cost_terms(integrals: PathIntegrals, speed: float) -> dict[str, np.ndarray]:
    """Raw cost terms of eq 29-32 at the intended speed.

    Parameters
    ----------
    integrals : PathIntegrals
        From :func:`path_integrals`.
    speed : float
        Intended (longitudinal) speed v_r [m/s], > 0.

    Returns
    -------
    dict
        ``comfort`` [m^2 s^-5], ``speed`` [m], ``offset`` [m^2 s], ``efficiency`` [s].
    """
    if not speed > 0:
        raise ValueError(f"speed must be > 0 m/s, got {speed}")
    return {
        "comfort": speed**5 * integrals.jerk_sq,
        "speed": np.array(integrals.speed_dev, dtype=float),
        "offset": integrals.offset_sq / speed,
        "efficiency": integrals.x_length / speed,
    }


def normalise_terms(terms: dict[str, np.ndarray], mask: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Divide each term by its largest value over the candidates in ``mask``.

    Parameters
    ----------
    terms : dict of arrays
        Raw terms from :func:`cost_terms`.
    mask : bool array, optional
        Candidates that take part in the normalisation (the feasible ones). All if None.
        With an empty mask the raw scale of all candidates is used, so the result is
        still defined (and reported) for infeasible candidates.
    """
    out = {}
    for name, values in terms.items():
        values = np.asarray(values, dtype=float)
        ref = values[mask] if mask is not None and np.any(mask) else values
        scale = float(np.max(ref)) if ref.size else 0.0
        out[name] = values / scale if scale > 0 else np.zeros_like(values)
    return out


def total_cost(normalised: dict[str, np.ndarray], weights: CostWeights = CostWeights()) -> np.ndarray:
    """Weighted sum of the normalised terms (eq 33)."""
    w = weights.as_dict()
    return sum(w[name] * np.asarray(normalised[name]) for name in TERMS)
